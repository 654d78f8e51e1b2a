#include "sonospine/scan/scan_path.hpp"

#include <algorithm>
#include <cmath>
#include <map>
#include <optional>
#include <stdexcept>
#include <string>

namespace sonospine::scan {

Eigen::Matrix3d probeOrientation(const Eigen::Vector3d& normal_out, const Eigen::Vector3d& tangent) {
  const Eigen::Vector3d z = -normal_out.normalized();
  Eigen::Vector3d y = tangent - tangent.dot(z) * z;
  if (y.norm() < 1e-9) y = Eigen::Vector3d::UnitY() - z.y() * z;
  y.normalize();
  Eigen::Matrix3d R;
  R.col(0) = y.cross(z);
  R.col(1) = y;
  R.col(2) = z;
  return R;
}

namespace {
/// x of the lowest point of the smoothed height profile across the slice.
std::optional<double> grooveX(const perception::BackSurface& surface, double y, double x_centre, const ScanPathConfig& c) {
  const double bin = 0.002;
  std::map<int, std::pair<double, int>> bins;  // bin -> (sum z, count)
  for (const auto& p : surface.points()) {
    if (std::abs(p.y() - y) > c.band_m || std::abs(p.x() - x_centre) > c.search_halfwidth_m + 0.01) continue;
    auto& b = bins[static_cast<int>(std::floor(p.x() / bin))];
    b.first += p.z();
    b.second += 1;
  }
  if (bins.size() < 5) return std::nullopt;
  // Smooth over +-3 bins, then take the lowest bin within the search range.
  std::optional<double> best_x;
  double best_z = 1e9;
  for (const auto& [k, v] : bins) {
    double sz = 0;
    int n = 0;
    for (int j = k - 3; j <= k + 3; ++j) {
      const auto it = bins.find(j);
      if (it == bins.end()) continue;
      sz += it->second.first;
      n += it->second.second;
    }
    const double x = (k + 0.5) * bin;
    if (std::abs(x - x_centre) > c.search_halfwidth_m) continue;
    if (sz / n < best_z) {
      best_z = sz / n;
      best_x = x;
    }
  }
  return best_x;
}
}  // namespace

ScanPath ScanPath::fromSurface(const perception::BackSurface& surface, const ScanPathConfig& c) {
  const double dir = c.end_y_m >= c.start_y_m ? 1.0 : -1.0;
  const int n = static_cast<int>(std::floor(std::abs(c.end_y_m - c.start_y_m) / c.station_spacing_m)) + 1;
  if (n < 3) throw std::runtime_error("scan path: start and end are closer than three stations");
  std::vector<double> ys(n), xs(n);
  double x_prev = c.midline_guess_x_m;
  for (int i = 0; i < n; ++i) {
    ys[i] = c.start_y_m + dir * i * c.station_spacing_m;
    const auto x = grooveX(surface, ys[i], x_prev, c);
    if (!x) {
      throw std::runtime_error("scan path: the point cloud does not cover the back at y = " + std::to_string(ys[i]) + " m");
    }
    xs[i] = *x;
    x_prev = *x;
  }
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

}  // namespace sonospine::scan
