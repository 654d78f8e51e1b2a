#include "sonospine/imaging/curve_measure.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <numbers>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

namespace sonospine::imaging {

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kDeg = 180.0 / std::numbers::pi;

/// Normalised Gaussian blur of the pixels with data (value 0 = no data):
/// blur(I * M) / blur(M), so empty pixels do not darken their neighbours.
cv::Mat maskedBlur(const cv::Mat& img, const cv::Mat& mask, double sigma_x, double sigma_y) {
  cv::Mat num, den;
  cv::multiply(img, mask, num);
  const auto ksize = [](double s) { return 2 * std::max(1, static_cast<int>(std::ceil(3.0 * s))) + 1; };
  const cv::Size k(ksize(sigma_x), ksize(sigma_y));
  cv::GaussianBlur(num, num, k, sigma_x, sigma_y, cv::BORDER_CONSTANT);
  cv::GaussianBlur(mask, den, k, sigma_x, sigma_y, cv::BORDER_CONSTANT);
  cv::Mat out;
  cv::divide(num, cv::max(den, 1e-6), out);
  return out;
}

/// Row-wise box mean of the pixels with data over +-half pixels.
cv::Mat maskedRowMean(const cv::Mat& img, const cv::Mat& mask, int half) {
  cv::Mat num, den;
  cv::multiply(img, mask, num);
  const cv::Size k(2 * half + 1, 1);
  cv::boxFilter(num, num, -1, k, {-1, -1}, false, cv::BORDER_CONSTANT);
  cv::boxFilter(mask, den, -1, k, {-1, -1}, false, cv::BORDER_CONSTANT);
  cv::Mat out;
  cv::divide(num, cv::max(den, 1e-6), out);
  return out;
}

/// Weighted local polynomial fit of x(t) around t = 0: value and slope.
/// Quadratic when asked for and the points allow it, else linear; false when neither.
bool localFit(const std::vector<double>& t, const std::vector<double>& x, const std::vector<double>& w, bool quadratic,
              double& value, double& slope) {
  double s[5] = {0, 0, 0, 0, 0}, b[3] = {0, 0, 0};
  for (std::size_t i = 0; i < t.size(); ++i) {
    double p = w[i];
    for (int k = 0; k < 5; ++k) {
      s[k] += p;
      if (k < 3) b[k] += p * x[i];
      p *= t[i];
    }
  }
  if (s[0] <= 0.0) return false;
  // Quadratic: [s0 s1 s2; s1 s2 s3; s2 s3 s4] [a b c] = [b0 b1 b2].
  const double m00 = s[0], m01 = s[1], m02 = s[2], m11 = s[2], m12 = s[3], m22 = s[4];
  const double c00 = m11 * m22 - m12 * m12, c01 = m02 * m12 - m01 * m22, c02 = m01 * m12 - m02 * m11;
  const double det = m00 * c00 + m01 * c01 + m02 * c02;
  // Relative conditioning: the spread of t must be wide enough for a parabola.
  const double var = s[2] / s[0] - (s[1] / s[0]) * (s[1] / s[0]);
  if (quadratic && var > 0.0 && std::abs(det) > 1e-9 * s[0] * s[0] * s[0] * var * var * var) {
    const double c11 = m00 * m22 - m02 * m02, c12 = m01 * m02 - m00 * m12;
    value = (c00 * b[0] + c01 * b[1] + c02 * b[2]) / det;
    slope = (c01 * b[0] + c11 * b[1] + c12 * b[2]) / det;
    return std::isfinite(value) && std::isfinite(slope);
  }
  const double dl = s[0] * s[2] - s[1] * s[1];
  if (!(std::abs(dl) > 1e-12 * s[0] * s[0])) return false;
  value = (s[2] * b[0] - s[1] * b[1]) / dl;
  slope = (s[0] * b[1] - s[1] * b[0]) / dl;
  return std::isfinite(value) && std::isfinite(slope);
}

/// Turning points of the tangent profile over rows [first, last] (valid
/// tangents in between), with hysteresis; the first and last rows are turning points.
std::vector<int> turningRows(const std::vector<double>& tan, int first, int last, double hysteresis) {
  std::vector<int> turns{first};
  int extreme = first, dir = 0;
  int hi = first, lo = first;  // running maximum and minimum before the first direction is known
  for (int r = first + 1; r <= last; ++r) {
    const double v = tan[static_cast<std::size_t>(r)];
    if (std::isnan(v)) continue;
    if (dir == 0) {
      // Until the profile leaves its running maximum or minimum by the
      // hysteresis, the direction is open. When it does, that extreme is a
      // turning point (unless it is the first row): a profile that first
      // rises a little and then falls a lot ends its curve at the top of the rise.
      if (v > tan[static_cast<std::size_t>(hi)]) hi = r;
      if (v < tan[static_cast<std::size_t>(lo)]) lo = r;
      const bool falls = v < tan[static_cast<std::size_t>(hi)] - hysteresis;
      const bool rises = v > tan[static_cast<std::size_t>(lo)] + hysteresis;
      if (falls || rises) {
        const int from = falls ? hi : lo;
        if (from != first) turns.push_back(from);
        dir = falls ? -1 : 1;
        extreme = r;
      }
      continue;
    }
    const double e = tan[static_cast<std::size_t>(extreme)];
    if ((dir > 0 && v >= e) || (dir < 0 && v <= e)) {
      extreme = r;
    } else if (std::abs(v - e) > hysteresis) {
      turns.push_back(extreme);
      dir = -dir;
      extreme = r;
    }
  }
  // The tail after the last extreme never reversed by more than the
  // hysteresis: it belongs to the last curve, which ends at the extreme.
  if (dir != 0) turns.push_back(extreme);
  else turns.push_back(last);
  return turns;
}

void classify(CurveResult& res, const CurveConfig& cfg, double row_spacing_mm, const std::vector<double>* rotation) {
  res.primary = res.secondary = -1;
  const int n = static_cast<int>(res.curves.size());
  const auto angle = [&](int i) { return res.curves[static_cast<std::size_t>(i)].angle_deg; };
  const auto long_enough = [&](int i) {
    const CurveSegment& c = res.curves[static_cast<std::size_t>(i)];
    return (c.lower_row - c.upper_row) * row_spacing_mm >= cfg.min_curve_mm;
  };
  int m = -1;
  for (int i = 0; i < n; ++i)
    if (long_enough(i) && (m < 0 || angle(i) > angle(m))) m = i;
  if (m < 0) return;
  int nb = -1;
  for (int j : {m - 1, m + 1}) {
    if (j < 0 || j >= n || !long_enough(j)) continue;
    if (nb < 0 || angle(j) > angle(nb)) nb = j;
  }
  if (nb >= 0 && angle(nb) >= cfg.double_curve_ratio * angle(m) && angle(nb) >= cfg.min_structural_deg) {
    // Rotation per degree of curve: both curves of a double are structural,
    // so each turns its vertebrae towards its convexity about as much as the
    // other (the test needs rotation known in both and towards the convexity
    // in at least one; otherwise the angles alone decide).
    if (rotation && cfg.structural_rotation_ratio > 0.0) {
      const double rm = curveRotation(res.curves[static_cast<std::size_t>(m)], *rotation) / angle(m);
      const double rn = curveRotation(res.curves[static_cast<std::size_t>(nb)], *rotation) / angle(nb);
      const double hi = std::max(rm, rn), lo = std::min(rm, rn);
      if (std::isfinite(rm) && std::isfinite(rn) && hi > 0.0 && lo < cfg.structural_rotation_ratio * hi) {
        res.primary = m;
        return;
      }
    }
    res.primary = std::min(m, nb);
    res.secondary = std::max(m, nb);
    return;
  }
  res.primary = m;
}

/// analyseLine() of the detections, then once more without the detections
/// farther than cfg.refit_deviation_mm from the smoothed line.
CurveResult fitDetections(const std::vector<double>& detections, double sc, double sr, const CurveConfig& cfg) {
  CurveResult res = analyseLine(detections, sc, sr, cfg);
  if (!res.valid || !(cfg.refit_deviation_mm > 0.0)) return res;
  std::vector<double> kept = detections;
  int dropped = 0, left = 0;
  for (std::size_t r = 0; r < kept.size(); ++r) {
    const double v = kept[r], l = res.line_col[r];
    if (!std::isfinite(v)) continue;
    if (!std::isfinite(l) || std::abs(v - l) * sc > cfg.refit_deviation_mm) {
      kept[r] = kNaN;
      ++dropped;
    } else {
      ++left;
    }
  }
  if (dropped > 0 && left >= 3) {
    CurveResult again = analyseLine(kept, sc, sr, cfg);
    if (again.valid) res = std::move(again);
  }
  return res;
}

}  // namespace

CurveResult keepTipDetections(const CurveResult& spinous, const BoneSurface& bone, const CoronalImage& cor,
                              const CurveConfig& cfg, double margin_mm) {
  const int h = bone.height;
  if (!spinous.valid || !(cor.band_end_mm > cor.band_start_mm) || bone.empty() || bone.width != cor.image.width ||
      h != cor.image.height || spinous.detected_col.size() != static_cast<std::size_t>(h) ||
      cor.skin_depth_mm.size() != bone.depth_mm.size())
    return spinous;
  std::vector<double> kept = spinous.detected_col;
  int dropped = 0, left = 0;
  for (int r = 0; r < h; ++r) {
    double& c = kept[static_cast<std::size_t>(r)];
    if (!std::isfinite(c)) continue;
    const int col = std::clamp(static_cast<int>(std::lround(c)), 0, bone.width - 1);
    const std::size_t p = static_cast<std::size_t>(r) * static_cast<std::size_t>(bone.width) + static_cast<std::size_t>(col);
    const double below_skin = static_cast<double>(bone.depth_mm[p]) - static_cast<double>(cor.skin_depth_mm[p]);
    if (std::isfinite(below_skin) && below_skin > cor.band_end_mm + margin_mm) {
      c = kNaN;
      ++dropped;
    } else {
      ++left;
    }
  }
  if (dropped == 0 || left < 3) return spinous;
  CurveResult res = fitDetections(kept, cor.column_spacing_mm, cor.row_spacing_mm, cfg);
  if (!res.valid) return spinous;
  res.detected_fraction = spinous.detected_fraction * left / (left + dropped);
  res.line_contrast = spinous.line_contrast;
  return res;
}

double curveRotation(const CurveSegment& c, const std::vector<double>& rotation_deg) {
  const double q = 0.25 * (c.lower_row - c.upper_row);
  const int lo = std::max(0, static_cast<int>(std::ceil(c.upper_row + q)));
  const int hi = std::min(static_cast<int>(rotation_deg.size()) - 1, static_cast<int>(std::floor(c.lower_row - q)));
  double s = 0.0;
  int n = 0;
  for (int r = lo; r <= hi; ++r) {
    const double v = rotation_deg[static_cast<std::size_t>(r)];
    if (!std::isfinite(v)) continue;
    s += v;
    ++n;
  }
  if (n == 0) return kNaN;
  // Bulging towards +columns the bodies turn that way and the processes the other (negative rotation).
  return (c.convex_to_positive_columns ? -1.0 : 1.0) * s / n;
}

namespace {

/// Local quadratic regression with Gaussian weights (t and x in mm) of the
/// detections over rows [first, last]: res.line_col and res.tangent_deg.
void smoothLine(const std::vector<double>& detected_col, int first, int last, double sc, double sr,
                const CurveConfig& cfg, CurveResult& res) {
  const int reach = static_cast<int>(std::ceil(3.0 * cfg.smoothing_mm / sr));
  std::vector<double> t, x, w;
  for (int r = first; r <= last; ++r) {
    t.clear();
    x.clear();
    w.clear();
    double wsum_left = 0.0, wsum_right = 0.0;
    for (int j = std::max(first, r - reach); j <= std::min(last, r + reach); ++j) {
      const double v = detected_col[static_cast<std::size_t>(j)];
      if (!std::isfinite(v)) continue;
      const double tj = (j - r) * sr;
      const double wj = std::exp(-0.5 * tj * tj / (cfg.smoothing_mm * cfg.smoothing_mm));
      t.push_back(tj);
      x.push_back(v * sc);
      w.push_back(wj);
      (tj < 0 ? wsum_left : wsum_right) += wj;
    }
    // Enough support: at least a tenth of the kernel's full weight.
    const double wsum = wsum_left + wsum_right;
    if (t.size() < 3 || wsum < 0.25 * cfg.smoothing_mm / sr) continue;
    // A parabola where the row has support on both sides; near an end of the
    // line (one-sided support) a straight line, which does not extrapolate a curvature.
    const bool two_sided = std::min(wsum_left, wsum_right) >= 0.2 * wsum;
    double a = 0.0, b = 0.0;
    if (!localFit(t, x, w, two_sided, a, b)) continue;
    res.line_col[static_cast<std::size_t>(r)] = a / sc;
    res.tangent_deg[static_cast<std::size_t>(r)] = std::atan(b) * kDeg;
  }
}

/// The curve between two turning points of the smoothed line, with its apex:
/// the row farthest from the chord between the ends (mm).
CurveSegment curveBetween(const CurveResult& res, int upper_row, int lower_row, double sc, double sr) {
  CurveSegment c;
  c.upper_row = upper_row;
  c.lower_row = lower_row;
  c.upper_tangent_deg = res.tangent_deg[static_cast<std::size_t>(c.upper_row)];
  c.lower_tangent_deg = res.tangent_deg[static_cast<std::size_t>(c.lower_row)];
  c.angle_deg = std::abs(c.lower_tangent_deg - c.upper_tangent_deg);
  // The tangent falling going down: the middle lies beyond the chord towards +columns.
  c.convex_to_positive_columns = c.lower_tangent_deg < c.upper_tangent_deg;
  const double x0 = res.line_col[static_cast<std::size_t>(c.upper_row)] * sc, y0 = c.upper_row * sr;
  const double x1 = res.line_col[static_cast<std::size_t>(c.lower_row)] * sc, y1 = c.lower_row * sr;
  const double len = std::hypot(x1 - x0, y1 - y0);
  double best = -1.0;
  c.apex_row = (c.upper_row + c.lower_row) / 2;
  for (int r = c.upper_row; r <= c.lower_row && len > 0.0; ++r) {
    const double xr = res.line_col[static_cast<std::size_t>(r)];
    if (!std::isfinite(xr)) continue;
    const double d = std::abs((x1 - x0) * (y0 - r * sr) - (x0 - xr * sc) * (y1 - y0)) / len;
    if (d > best) {
      best = d;
      c.apex_row = r;
    }
  }
  return c;
}

}  // namespace

CurveResult analyseLine(const std::vector<double>& detected_col, double sc, double sr, const CurveConfig& cfg,
                        const std::vector<double>* rotation) {
  CurveResult res;
  const int h = static_cast<int>(detected_col.size());
  res.detected_col = detected_col;
  res.line_col.assign(static_cast<std::size_t>(h), kNaN);
  res.tangent_deg.assign(static_cast<std::size_t>(h), kNaN);
  if (!(sc > 0.0) || !(sr > 0.0) || !(cfg.smoothing_mm > 0.0)) {
    res.reason = "invalid pixel spacing or smoothing";
    return res;
  }
  int first = -1, last = -1, count = 0;
  for (int r = 0; r < h; ++r)
    if (std::isfinite(detected_col[static_cast<std::size_t>(r)])) {
      if (first < 0) first = r;
      last = r;
      ++count;
    }
  if (count < 3) {
    res.reason = "fewer than three points on the line";
    return res;
  }
  smoothLine(detected_col, first, last, sc, sr, cfg, res);
  int f = -1, l = -1;
  for (int r = 0; r < h; ++r)
    if (std::isfinite(res.tangent_deg[static_cast<std::size_t>(r)])) {
      if (f < 0) f = r;
      l = r;
    }
  if (f < 0 || l - f < 2) {
    res.reason = "the line is too short for tangents";
    return res;
  }
  // Curves between turning points of the tangent profile.
  const std::vector<int> turns = turningRows(res.tangent_deg, f, l, cfg.hysteresis_deg);
  for (std::size_t k = 0; k + 1 < turns.size(); ++k)
    res.curves.push_back(curveBetween(res, turns[k], turns[k + 1], sc, sr));
  classify(res, cfg, sr, rotation);
  if (res.primary < 0) {
    res.reason = "no curve found on the line";
    return res;
  }
  const CurveSegment& p = res.curves[static_cast<std::size_t>(res.primary)];
  res.spa_deg = p.angle_deg;
  const bool upper_max = p.upper_tangent_deg >= p.lower_tangent_deg;
  res.row_max_tilt = upper_max ? p.upper_row : p.lower_row;
  res.row_min_tilt = upper_max ? p.lower_row : p.upper_row;
  res.valid = true;
  return res;
}

namespace {

/// An invalid result for an image of h rows: every per-row profile NaN, with the reason.
CurveResult invalidCurve(int h, const std::string& why) {
  CurveResult r;
  r.line_col.assign(static_cast<std::size_t>(std::max(h, 0)), kNaN);
  r.tangent_deg = r.line_col;
  r.detected_col = r.line_col;
  r.reason = why;
  return r;
}

/// The coronal image smoothed over the pixels with data, and its contrast
/// against the local background of each row (0 where there is no data).
struct LocalContrast {
  cv::Mat smooth;    ///< CV_32F
  cv::Mat contrast;  ///< CV_32F, grey levels above the background
};

LocalContrast localContrast(const Image8& im, double sc, double sr, const CurveConfig& cfg) {
  cv::Mat img(im.height, im.width, CV_8UC1, const_cast<std::uint8_t*>(im.pixels.data()));
  cv::Mat f, mask;
  img.convertTo(f, CV_32F);
  cv::Mat m8 = img > 0;
  m8.convertTo(mask, CV_32F, 1.0 / 255.0);
  LocalContrast lc;
  lc.smooth = maskedBlur(f, mask, cfg.lateral_sigma_mm / sc, cfg.lateral_sigma_mm / sr);
  const int bg_half = std::max(1, static_cast<int>(std::lround(cfg.background_halfwidth_mm / sc)));
  const cv::Mat bg = maskedRowMean(lc.smooth, mask, bg_half);
  lc.contrast = lc.smooth - bg;
  lc.contrast.setTo(0.0f, m8 == 0);
  return lc;
}

/// The middle of each row's data (where the probe was centred; NaN: a row
/// without data) and how many rows hold data.
struct RowCentres {
  std::vector<double> centre;
  int rows_with_data = 0;
};

RowCentres rowCentres(const Image8& im) {
  RowCentres rc;
  rc.centre.assign(static_cast<std::size_t>(im.height), kNaN);
  for (int r = 0; r < im.height; ++r) {
    int lo = -1, hi = -1;
    for (int c = 0; c < im.width; ++c)
      if (im.at(c, r) != 0) {
        if (lo < 0) lo = c;
        hi = c;
      }
    if (lo >= 0) {
      rc.centre[static_cast<std::size_t>(r)] = 0.5 * (lo + hi);
      ++rc.rows_with_data;
    }
  }
  return rc;
}

/// Dynamic programming: the path (one column per row, bounded slope)
/// maximising contrast minus step and off-centre costs.
std::vector<int> bestPath(const cv::Mat& contrast, const std::vector<double>& centre, double sc, double sr,
                          const CurveConfig& cfg) {
  const int w = contrast.cols, h = contrast.rows;
  const int kmax = std::max(1, static_cast<int>(std::floor(cfg.max_slope * sr / sc + 1e-9)));
  std::vector<float> V(static_cast<std::size_t>(w)), Vn(static_cast<std::size_t>(w));
  std::vector<int> from(static_cast<std::size_t>(w) * static_cast<std::size_t>(h), -1);
  const auto score = [&](int c, int r) {
    const float* cr = contrast.ptr<float>(r);
    double s = std::clamp(static_cast<double>(cr[c]), -40.0, 80.0);
    const double cen = centre[static_cast<std::size_t>(r)];
    if (std::isfinite(cen)) {
      const double off = std::abs(c - cen) * sc - cfg.centre_free_mm;
      if (off > 0.0) s -= cfg.centre_cost_per_mm * off;
    }
    return s;
  };
  for (int c = 0; c < w; ++c) V[static_cast<std::size_t>(c)] = static_cast<float>(score(c, 0));
  for (int r = 1; r < h; ++r) {
    for (int c = 0; c < w; ++c) {
      float best = -std::numeric_limits<float>::infinity();
      int arg = c;
      for (int d = -kmax; d <= kmax; ++d) {
        const int q = c + d;
        if (q < 0 || q >= w) continue;
        const float v = V[static_cast<std::size_t>(q)] - static_cast<float>(cfg.step_cost_per_mm * std::abs(d) * sc);
        if (v > best) {
          best = v;
          arg = q;
        }
      }
      Vn[static_cast<std::size_t>(c)] = best + static_cast<float>(score(c, r));
      from[static_cast<std::size_t>(r) * static_cast<std::size_t>(w) + static_cast<std::size_t>(c)] = arg;
    }
    std::swap(V, Vn);
  }
  std::vector<int> path(static_cast<std::size_t>(h), 0);
  path[static_cast<std::size_t>(h - 1)] =
      static_cast<int>(std::max_element(V.begin(), V.end()) - V.begin());
  for (int r = h - 1; r > 0; --r)
    path[static_cast<std::size_t>(r - 1)] =
        from[static_cast<std::size_t>(r) * static_cast<std::size_t>(w) + static_cast<std::size_t>(path[static_cast<std::size_t>(r)])];
  return path;
}

/// Detections: path rows with enough contrast, refined to the local maximum
/// of the smoothed image (sub-pixel parabola); NaN elsewhere.
std::vector<double> pathPeaks(const std::vector<int>& path, const LocalContrast& lc, const Image8& im, double sc,
                              const CurveConfig& cfg) {
  const int w = im.width, h = im.height;
  std::vector<double> peak(static_cast<std::size_t>(h), kNaN);
  const int search = std::max(1, static_cast<int>(std::lround(2.0 / sc)));
  for (int r = 0; r < h; ++r) {
    const int p = path[static_cast<std::size_t>(r)];
    const float* cr = lc.contrast.ptr<float>(r);
    const float* sm = lc.smooth.ptr<float>(r);
    int best = p;
    for (int c = std::max(0, p - search); c <= std::min(w - 1, p + search); ++c)
      if (cr[c] > cr[best]) best = c;
    if (cr[best] < cfg.min_contrast || im.at(best, r) == 0) continue;
    double cc = best;
    if (best > 0 && best < w - 1) {
      const double a = sm[best - 1], b = sm[best], c2 = sm[best + 1];
      const double den = a - 2 * b + c2;
      if (den < 0.0) cc += std::clamp(0.5 * (a - c2) / den, -0.5, 0.5);
    }
    peak[static_cast<std::size_t>(r)] = cc;
  }
  return peak;
}

/// The accepted detections (NaN: none) with their count and summed contrast.
struct AcceptedDetections {
  std::vector<double> col;
  int count = 0;
  double contrast_sum = 0.0;
};

/// The peaks no farther than max_deviation from their running median.
AcceptedDetections keepNearMedian(const std::vector<double>& peak, const cv::Mat& contrast, double sc, double sr,
                                  const CurveConfig& cfg) {
  const int w = contrast.cols, h = contrast.rows;
  const int mw = std::max(1, static_cast<int>(std::lround(cfg.median_window_mm / sr / 2)));
  const double max_dev_px = cfg.max_deviation_mm / sc;
  AcceptedDetections acc;
  acc.col.assign(static_cast<std::size_t>(h), kNaN);
  std::vector<double> window;
  for (int r = 0; r < h; ++r) {
    if (std::isnan(peak[static_cast<std::size_t>(r)])) continue;
    window.clear();
    for (int q = std::max(0, r - mw); q <= std::min(h - 1, r + mw); ++q)
      if (!std::isnan(peak[static_cast<std::size_t>(q)])) window.push_back(peak[static_cast<std::size_t>(q)]);
    std::nth_element(window.begin(), window.begin() + static_cast<std::ptrdiff_t>(window.size() / 2), window.end());
    const double med = window[window.size() / 2];
    if (std::abs(peak[static_cast<std::size_t>(r)] - med) <= max_dev_px) {
      acc.col[static_cast<std::size_t>(r)] = peak[static_cast<std::size_t>(r)];
      ++acc.count;
      const int c = static_cast<int>(std::lround(peak[static_cast<std::size_t>(r)]));
      acc.contrast_sum += contrast.ptr<float>(r)[std::clamp(c, 0, w - 1)];
    }
  }
  return acc;
}

/// Drops the runs of accepted detections along the rows shorter than
/// min_run_mm: specks, not bone.
void dropShortRuns(AcceptedDetections& acc, const std::vector<double>& peak, const cv::Mat& contrast, double sr,
                   const CurveConfig& cfg) {
  const int w = contrast.cols, h = contrast.rows;
  std::vector<double>& accepted = acc.col;
  const int min_run = std::max(1, static_cast<int>(std::lround(cfg.min_run_mm / sr)));
  for (int r = 0; r < h;) {
    if (std::isnan(accepted[static_cast<std::size_t>(r)])) {
      ++r;
      continue;
    }
    int e = r;
    while (e + 1 < h && !std::isnan(accepted[static_cast<std::size_t>(e + 1)])) ++e;
    if (e - r + 1 < min_run)
      for (int q = r; q <= e; ++q) {
        accepted[static_cast<std::size_t>(q)] = kNaN;
        --acc.count;
        const int c = std::clamp(static_cast<int>(std::lround(peak[static_cast<std::size_t>(q)])), 0, w - 1);
        acc.contrast_sum -= contrast.ptr<float>(q)[c];
      }
    r = e + 1;
  }
}

}  // namespace

CurveResult measureCurve(const CoronalImage& cor, const CurveConfig& cfg) {
  const Image8& im = cor.image;
  const int w = im.width, h = im.height;
  if (im.empty() || w <= 0 || h <= 0 || im.pixels.size() != static_cast<std::size_t>(w) * static_cast<std::size_t>(h))
    return invalidCurve(h, "empty coronal image");
  if (!(cor.column_spacing_mm > 0.0) || !(cor.row_spacing_mm > 0.0))
    return invalidCurve(h, "coronal image without pixel spacing");
  const double sc = cor.column_spacing_mm, sr = cor.row_spacing_mm;

  // 1. Smoothed image, local background and contrast (pixels with data only).
  const LocalContrast lc = localContrast(im, sc, sr, cfg);
  const RowCentres rc = rowCentres(im);
  if (rc.rows_with_data == 0) return invalidCurve(h, "the coronal image holds no data");
  // 2. The tracked path, 3. its detections, 4. without outliers and specks.
  const std::vector<int> path = bestPath(lc.contrast, rc.centre, sc, sr, cfg);
  const std::vector<double> peak = pathPeaks(path, lc, im, sc, cfg);
  AcceptedDetections acc = keepNearMedian(peak, lc.contrast, sc, sr, cfg);
  dropShortRuns(acc, peak, lc.contrast, sr, cfg);

  const int n_acc = acc.count;
  const double fraction = static_cast<double>(n_acc) / rc.rows_with_data;
  if (n_acc < 3 || fraction < cfg.min_detected_fraction) {
    CurveResult r = invalidCurve(h, "spinous-process line found in " + std::to_string(n_acc) + " of " +
                                        std::to_string(rc.rows_with_data) + " rows with data (need a fraction of " +
                                        std::to_string(cfg.min_detected_fraction) + ")");
    r.detected_col = acc.col;
    r.detected_fraction = fraction;
    if (n_acc > 0) r.line_contrast = acc.contrast_sum / n_acc;
    return r;
  }
  if (acc.contrast_sum / n_acc < cfg.min_line_contrast) {
    char why[160];
    std::snprintf(why, sizeof why,
                  "line contrast %.1f below %.1f grey levels: the tracked line follows no clear bone ridge",
                  acc.contrast_sum / n_acc, cfg.min_line_contrast);
    CurveResult r = invalidCurve(h, why);
    r.detected_col = acc.col;
    r.detected_fraction = fraction;
    r.line_contrast = acc.contrast_sum / n_acc;
    return r;
  }
  CurveResult res = fitDetections(acc.col, sc, sr, cfg);
  res.detected_fraction = fraction;
  res.line_contrast = acc.contrast_sum / n_acc;
  return res;
}

int curveContaining(const CurveResult& res, int row) {
  for (std::size_t i = 0; i < res.curves.size(); ++i)
    if (res.curves[i].upper_row <= row && row <= res.curves[i].lower_row) return static_cast<int>(i);
  return -1;
}

namespace {

void addLine(CoronalOverlay& ov, const CurveResult& res, std::array<std::uint8_t, 3> rgb, int thickness) {
  OverlayPolyline pl;
  pl.rgb = rgb;
  pl.thickness = thickness;
  for (std::size_t r = 0; r < res.line_col.size(); ++r)
    pl.points.emplace_back(res.line_col[r], static_cast<double>(r));  // NaN breaks the line
  ov.lines.push_back(std::move(pl));
}

/// Tangent segments (+-half_mm along the tangent) at both ends of a curve.
void addTangents(CoronalOverlay& ov, const CoronalImage& cor, const CurveResult& res, const CurveSegment& c,
                 std::array<std::uint8_t, 3> rgb, double half_mm) {
  for (int row : {c.upper_row, c.lower_row}) {
    if (row < 0 || row >= static_cast<int>(res.line_col.size())) continue;
    const double col = res.line_col[static_cast<std::size_t>(row)], t = res.tangent_deg[static_cast<std::size_t>(row)] / kDeg;
    if (!std::isfinite(col) || !std::isfinite(t)) continue;
    const Eigen::Vector2d d(std::sin(t) * half_mm / cor.column_spacing_mm, std::cos(t) * half_mm / cor.row_spacing_mm);
    OverlayPolyline pl;
    pl.rgb = rgb;
    pl.thickness = 1;
    pl.points = {Eigen::Vector2d(col, row) - d, Eigen::Vector2d(col, row) + d};
    ov.lines.push_back(std::move(pl));
  }
}

std::string degText(double v) {
  char b[32];
  std::snprintf(b, sizeof b, "%.1f deg", v);
  return b;
}

}  // namespace

CoronalOverlay curveOverlay(const CoronalImage& cor, const CurveResult& spinous, const CurveResult* body) {
  CoronalOverlay ov;
  if (cor.image.empty() || !(cor.column_spacing_mm > 0.0) || !(cor.row_spacing_mm > 0.0)) return ov;
  constexpr std::array<std::uint8_t, 3> kSpinous{255, 210, 0}, kBody{0, 230, 120};
  const double tangent_half_mm = 30.0;
  const bool sp_ok = spinous.valid && spinous.line_col.size() == static_cast<std::size_t>(cor.image.height);
  const bool body_ok = body && body->valid && body->line_col.size() == static_cast<std::size_t>(cor.image.height);
  if (sp_ok) addLine(ov, spinous, kSpinous, 2);
  if (body_ok) addLine(ov, *body, kBody, 2);
  // The reported curves: those of the body line when there is one (the SPA
  // of the same curve is the spinous-line curve holding its apex), else the
  // spinous line's own.
  const CurveResult* ref = body_ok ? body : (sp_ok ? &spinous : nullptr);
  if (!ref) return ov;
  const bool two = ref->double_curve();
  int n = 0;
  for (int idx : {ref->primary, ref->secondary}) {
    if (idx < 0 || idx >= static_cast<int>(ref->curves.size())) continue;
    const CurveSegment& c = ref->curves[static_cast<std::size_t>(idx)];
    const CurveSegment* sc = nullptr;
    if (sp_ok) {
      const int k = body_ok ? curveContaining(spinous, c.apex_row) : idx;
      if (k >= 0) sc = &spinous.curves[static_cast<std::size_t>(k)];
    }
    if (sc) addTangents(ov, cor, spinous, *sc, kSpinous, tangent_half_mm);
    if (body_ok) addTangents(ov, cor, *body, c, kBody, tangent_half_mm);
    // Labels beside the apex, on the side away from the bulge.
    const double apex_col = ref->line_col[static_cast<std::size_t>(c.apex_row)];
    if (!std::isfinite(apex_col)) continue;
    const double side = c.convex_to_positive_columns ? -1.0 : 1.0;
    const double off_px = 22.0 / cor.column_spacing_mm;
    // Text grows to the right: on the negative side start farther out.
    const double x = side > 0 ? apex_col + off_px : std::max(1.0, apex_col - 2.6 * off_px);
    const std::string name = two ? (n == 0 ? "thoracic " : "lumbar ") : "";
    double y = c.apex_row;
    if (sc) {
      ov.labels.push_back({Eigen::Vector2d(x, y), name + "SPA " + degText(sc->angle_deg), kSpinous});
      y += 14.0 / cor.row_spacing_mm;
    }
    if (body_ok) ov.labels.push_back({Eigen::Vector2d(x, y), name + "Cobb est. " + degText(c.angle_deg), kBody});
    ++n;
  }
  return ov;
}

}  // namespace sonospine::imaging
