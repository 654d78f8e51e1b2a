#include "sonospine/imaging/curve_measure.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>

namespace sonospine::imaging {

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

std::vector<double> gaussianKernel(double sigma_px) {
  const int r = std::max(1, static_cast<int>(std::ceil(3.0 * sigma_px)));
  std::vector<double> k(2 * r + 1);
  for (int i = -r; i <= r; ++i) k[i + r] = std::exp(-0.5 * (i * i) / (sigma_px * sigma_px));
  return k;
}

/// Normalised convolution of values with weights (NaN = missing).
std::vector<double> smoothMissing(const std::vector<double>& v, double sigma_px, double min_weight) {
  const std::vector<double> k = gaussianKernel(sigma_px);
  const int r = static_cast<int>(k.size() / 2);
  double ksum = 0.0;
  for (double x : k) ksum += x;
  const int n = static_cast<int>(v.size());
  std::vector<double> out(v.size(), kNaN);
  for (int i = 0; i < n; ++i) {
    double s = 0.0, w = 0.0;
    for (int j = -r; j <= r; ++j) {
      const int q = i + j;
      if (q < 0 || q >= n || std::isnan(v[q])) continue;
      s += k[j + r] * v[q];
      w += k[j + r];
    }
    if (w >= min_weight * ksum) out[i] = s / w;
  }
  return out;
}

}  // namespace

CurveResult measureCurve(const CoronalImage& cor, const CurveConfig& cfg) {
  CurveResult res;
  const Image8& im = cor.image;
  const int w = im.width, h = im.height;
  res.line_col.assign(h, kNaN);
  res.tangent_deg.assign(h, kNaN);
  res.detected_col.assign(h, kNaN);
  if (im.empty() || !(cor.column_spacing_mm > 0.0) || !(cor.row_spacing_mm > 0.0)) {
    res.reason = "empty coronal image";
    return res;
  }
  // 1. Peak of each row's smoothed lateral profile.
  const std::vector<double> lk = gaussianKernel(cfg.lateral_sigma_mm / cor.column_spacing_mm);
  const int lr = static_cast<int>(lk.size() / 2);
  std::vector<double> peak(h, kNaN);
  std::vector<double> prof(w);
  for (int r = 0; r < h; ++r) {
    double best = -1.0;
    int best_c = -1;
    for (int c = 0; c < w; ++c) {
      double s = 0.0, sw = 0.0;
      for (int j = -lr; j <= lr; ++j) {
        const int q = c + j;
        if (q < 0 || q >= w) continue;
        s += lk[j + lr] * im.at(q, r);
        sw += lk[j + lr];
      }
      prof[c] = s / sw;
      if (prof[c] > best) {
        best = prof[c];
        best_c = c;
      }
    }
    if (best_c < 0 || best < cfg.min_peak) continue;
    // Sub-pixel refinement by a parabola through the peak and its neighbours.
    double cc = best_c;
    if (best_c > 0 && best_c < w - 1) {
      const double a = prof[best_c - 1], b = prof[best_c], c2 = prof[best_c + 1];
      const double den = a - 2 * b + c2;
      if (den < 0.0) cc += 0.5 * (a - c2) / den;
    }
    peak[r] = cc;
  }
  // 2. Running median along the rows, outliers dropped.
  const int mw = std::max(1, static_cast<int>(std::lround(cfg.median_window_mm / cor.row_spacing_mm / 2)));
  const double max_dev_px = cfg.max_deviation_mm / cor.column_spacing_mm;
  std::size_t accepted = 0;
  std::vector<double> window;
  for (int r = 0; r < h; ++r) {
    if (std::isnan(peak[r])) continue;
    window.clear();
    for (int q = std::max(0, r - mw); q <= std::min(h - 1, r + mw); ++q)
      if (!std::isnan(peak[q])) window.push_back(peak[q]);
    std::nth_element(window.begin(), window.begin() + window.size() / 2, window.end());
    const double med = window[window.size() / 2];
    if (std::abs(peak[r] - med) <= max_dev_px) {
      res.detected_col[r] = peak[r];
      ++accepted;
    }
  }
  // Fraction over the rows that hold data at all.
  int rows_with_data = 0;
  for (int r = 0; r < h; ++r) {
    bool any = false;
    for (int c = 0; c < w && !any; ++c) any = im.at(c, r) != 0;
    rows_with_data += any;
  }
  res.detected_fraction = rows_with_data > 0 ? static_cast<double>(accepted) / rows_with_data : 0.0;
  if (accepted < 3 || res.detected_fraction < cfg.min_detected_fraction) {
    res.reason = "spinous-process line found in " + std::to_string(accepted) + " of " + std::to_string(rows_with_data) +
                 " rows with data (need " + std::to_string(cfg.min_detected_fraction) + ")";
    return res;
  }
  // 3. Smooth along the spine, 4. tangents.
  const double sig_px = cfg.smoothing_mm / cor.row_spacing_mm;
  res.line_col = smoothMissing(res.detected_col, sig_px, 0.3);
  int first = -1, last = -1;
  for (int r = 0; r < h; ++r)
    if (!std::isnan(res.line_col[r])) {
      if (first < 0) first = r;
      last = r;
    }
  const int margin = static_cast<int>(std::ceil(sig_px));
  double tmax = -1e9, tmin = 1e9;
  for (int r = 1; r + 1 < h; ++r) {
    if (std::isnan(res.line_col[r - 1]) || std::isnan(res.line_col[r + 1])) continue;
    const double dx_mm = (res.line_col[r + 1] - res.line_col[r - 1]) * cor.column_spacing_mm;
    const double dy_mm = 2.0 * cor.row_spacing_mm;
    const double t = std::atan2(dx_mm, dy_mm) * 180.0 / std::numbers::pi;
    res.tangent_deg[r] = t;
    if (r < first + margin || r > last - margin) continue;
    if (t > tmax) {
      tmax = t;
      res.row_max_tilt = r;
    }
    if (t < tmin) {
      tmin = t;
      res.row_min_tilt = r;
    }
  }
  if (res.row_max_tilt < 0) {
    res.reason = "the spinous-process line is too short for tangents (shorter than twice the smoothing)";
    return res;
  }
  res.spa_deg = tmax - tmin;
  res.valid = true;
  return res;
}

}  // namespace sonospine::imaging
