#include "sonospine/scan/scan_path.hpp"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <optional>
#include <stdexcept>
#include <string>

namespace sonospine::scan {

namespace {

/// Kernel-smoothed height of the cloud (Gaussian in x and y) at the points
/// xs of one slice at y; NaN where no data lies near.
std::vector<double> smoothedProfile(const std::vector<Eigen::Vector3d>& pts, double y, const std::vector<double>& xs,
                                    double sx, double sy) {
  std::vector<double> num(xs.size(), 0.0), den(xs.size(), 0.0);
  const double x_lo = xs.front() - 3 * sx, x_hi = xs.back() + 3 * sx;
  for (const auto& p : pts) {
    const double dy = p.y() - y;
    if (std::abs(dy) > 3 * sy || p.x() < x_lo || p.x() > x_hi) continue;
    const double wy = std::exp(-0.5 * dy * dy / (sy * sy));
    for (std::size_t j = 0; j < xs.size(); ++j) {
      const double dx = p.x() - xs[j];
      if (std::abs(dx) > 3 * sx) continue;
      const double w = wy * std::exp(-0.5 * dx * dx / (sx * sx));
      num[j] += w * p.z();
      den[j] += w;
    }
  }
  std::vector<double> z(xs.size());
  for (std::size_t j = 0; j < xs.size(); ++j) z[j] = den[j] > 1e-3 ? num[j] / den[j] : std::nan("");
  return z;
}

/// The midline groove x at each y: the depression of the smoothed height
/// profile, d(x) = z(x) - (z(x - w) + z(x + w)) / 2 with w = 20 mm (so the
/// rounded shape of the back does not pull the answer outwards), chosen
/// jointly over all slices by dynamic programming with a penalty on lateral
/// jumps between neighbouring slices. Candidates span the whole back but only
/// its top (within crest_band_m of each slice's highest point) can win.
std::vector<double> grooveLine(const perception::BackSurface& surface, const std::vector<double>& ys, double x_centre,
                               const ScanPathConfig& c) {
  const double step = 0.001, w = 0.02;
  const int nw = static_cast<int>(std::lround(w / step));
  const int half = static_cast<int>(std::lround(c.search_halfwidth_m / step));
  std::vector<double> xs;
  for (int j = -half - nw; j <= half + nw; ++j) xs.push_back(x_centre + j * step);
  const int ncand = 2 * half + 1;
  const std::size_t n = ys.size();
  std::vector<std::vector<double>> score(n, std::vector<double>(static_cast<std::size_t>(ncand), 1e9));
  for (std::size_t i = 0; i < n; ++i) {
    const std::vector<double> z = smoothedProfile(surface.points(), ys[i], xs, 0.004, 0.006);
    int valid = 0, in_band = 0;
    double crest = -1e9;
    for (int k = 0; k < ncand; ++k) {
      const double zk = z[static_cast<std::size_t>(k + nw)];
      if (std::isfinite(zk)) crest = std::max(crest, zk);
    }
    for (int k = 0; k < ncand; ++k) {
      const std::size_t j = static_cast<std::size_t>(k + nw);
      const double d = z[j] - 0.5 * (z[j - static_cast<std::size_t>(nw)] + z[j + static_cast<std::size_t>(nw)]);
      if (std::isfinite(d)) {
        ++valid;
        if (z[j] >= crest - c.crest_band_m) {
          score[i][static_cast<std::size_t>(k)] = d;
          ++in_band;
        }
      }
    }
    // The window is wider than a back: the cloud must cover 60 mm of it, and the top of the back.
    if (valid < std::min(ncand / 2, static_cast<int>(std::lround(0.06 / step))) || in_band == 0) {
      throw std::runtime_error("scan path: the point cloud does not cover the back at y = " + std::to_string(ys[i]) + " m");
    }
  }
  // Viterbi: cost = sum of depressions (m) + lambda * (dx / station)^2.
  const double lambda = 2e-4 * c.station_spacing_m / 0.004;
  std::vector<std::vector<double>> cost(n, std::vector<double>(static_cast<std::size_t>(ncand)));
  std::vector<std::vector<int>> from(n, std::vector<int>(static_cast<std::size_t>(ncand), 0));
  cost[0] = score[0];
  const int max_jump = std::max(1, static_cast<int>(std::lround(c.max_midline_slope * c.station_spacing_m / step)));
  for (std::size_t i = 1; i < n; ++i) {
    for (int k = 0; k < ncand; ++k) {
      double best = 1e18;
      int arg = k;
      for (int d = -max_jump; d <= max_jump; ++d) {
        const int kp = k + d;
        if (kp < 0 || kp >= ncand) continue;
        const double jump = d * step / c.station_spacing_m;
        const double v = cost[i - 1][static_cast<std::size_t>(kp)] + lambda * jump * jump;
        if (v < best) {
          best = v;
          arg = kp;
        }
      }
      cost[i][static_cast<std::size_t>(k)] = best + score[i][static_cast<std::size_t>(k)];
      from[i][static_cast<std::size_t>(k)] = arg;
    }
  }
  std::vector<double> line(n);
  int k = static_cast<int>(std::min_element(cost[n - 1].begin(), cost[n - 1].end()) - cost[n - 1].begin());
  for (std::size_t i = n; i-- > 0;) {
    line[i] = xs[static_cast<std::size_t>(k + nw)];
    k = from[i][static_cast<std::size_t>(k)];
  }
  return line;
}
}  // namespace

ScanPath ScanPath::fromSurface(const perception::BackSurface& surface, const ScanPathConfig& c) {
  const double dir = c.end_y_m >= c.start_y_m ? 1.0 : -1.0;
  const int n = static_cast<int>(std::floor(std::abs(c.end_y_m - c.start_y_m) / c.station_spacing_m)) + 1;
  if (n < 3) throw std::runtime_error("scan path: start and end are closer than three stations");
  std::vector<double> ys(n);
  for (int i = 0; i < n; ++i) ys[i] = c.start_y_m + dir * i * c.station_spacing_m;
  const std::vector<double> xs = grooveLine(surface, ys, c.midline_guess_x_m, c);
  // Moving average of the midline along y.
  const int half = std::max(1, static_cast<int>(std::lround(0.5 * c.smoothing_window_m / c.station_spacing_m)));
  std::vector<Eigen::Vector3d> points(n), normals(n);
  for (int i = 0; i < n; ++i) {
    double sx = 0;
    int m = 0;
    for (int j = std::max(0, i - half); j <= std::min(n - 1, i + half); ++j) {
      sx += xs[j];
      ++m;
    }
    const perception::SurfaceSample b = surface.below(sx / m, ys[i], 0.004);
    points[i] = Eigen::Vector3d(sx / m, ys[i], b.point.z());
    normals[i] = surface.smoothed(points[i], c.normal_radius_m).normal_out;
  }
  return fromStations(std::move(points), std::move(normals));
}

ScanPath ScanPath::fromStations(std::vector<Eigen::Vector3d> points, std::vector<Eigen::Vector3d> normals) {
  if (points.size() < 2 || points.size() != normals.size()) {
    throw std::runtime_error("scan path: need at least two stations with one normal each");
  }
  ScanPath path;
  const std::size_t n = points.size();
  path.stations_.resize(n);
  double s = 0;
  for (std::size_t i = 0; i < n; ++i) {
    if (i > 0) s += (points[i] - points[i - 1]).norm();
    const std::size_t a = i == 0 ? 0 : i - 1, b = i + 1 < n ? i + 1 : n - 1;
    PathStation& st = path.stations_[i];
    st.s_m = s;
    st.point = points[i];
    st.normal_out = normals[i].normalized();
    Eigen::Vector3d t = points[b] - points[a];
    t -= t.dot(st.normal_out) * st.normal_out;
    st.tangent = t.normalized();
  }
  return path;
}

PathStation ScanPath::at(double s_m) const {
  const double s = std::clamp(s_m, 0.0, length_m());
  auto it = std::upper_bound(stations_.begin(), stations_.end(), s, [](double v, const PathStation& p) { return v < p.s_m; });
  if (it == stations_.begin()) return stations_.front();
  if (it == stations_.end()) return stations_.back();
  const PathStation& b = *it;
  const PathStation& a = *(it - 1);
  const double u = (b.s_m > a.s_m) ? (s - a.s_m) / (b.s_m - a.s_m) : 0.0;
  PathStation r;
  r.s_m = s;
  r.point = (1 - u) * a.point + u * b.point;
  r.normal_out = ((1 - u) * a.normal_out + u * b.normal_out).normalized();
  r.tangent = ((1 - u) * a.tangent + u * b.tangent).normalized();
  return r;
}

Eigen::Vector3d ScanPath::alongBody() const {
  const Eigen::Vector3d along = stations_.back().point - stations_.front().point;
  return along.norm() > 0.0 ? Eigen::Vector3d(along.normalized()) : stations_.front().tangent;
}

Eigen::Vector3d ScanPath::acrossBody() const {
  Eigen::Vector3d normal = Eigen::Vector3d::Zero();
  for (const PathStation& st : stations_) normal += st.normal_out;
  const Eigen::Vector3d along = alongBody();
  const Eigen::Vector3d across = normal.cross(along);
  return across.norm() > 0.0 ? Eigen::Vector3d(across.normalized()) : Eigen::Vector3d(along.unitOrthogonal());
}

}  // namespace sonospine::scan
