#include "sonospine/sim/surface.hpp"

#include <cmath>

namespace sonospine::sim {

std::optional<double> raycastSurface(const TissueSurface& surface, const Eigen::Vector3d& origin,
                                     const Eigen::Vector3d& dir, double s_max, double t) {
  auto gap = [&](double s) {
    const Eigen::Vector3d p = origin + s * dir;
    return p.z() - surface.skin(p.x(), p.y(), t).z;
  };
  // Moving by ds changes the gap by at most ds (|dir_z| + L |dir_xy|).
  const double rate = std::abs(dir.z()) + 1.05 * surface.maxSlope() * std::hypot(dir.x(), dir.y());
  if (rate <= 0.0) return std::nullopt;
  double s = 0.0;
  if (gap(0.0) < 0.0) return std::nullopt;
  // Nothing can be hit above the surface's height bound: start there.
  const double top = surface.maxHeight() + 1e-6;
  if (origin.z() > top) {
    if (dir.z() >= 0.0) return std::nullopt;
    s = (origin.z() - top) / -dir.z();
    if (s > s_max) return std::nullopt;
  }
  double g = gap(s);
  constexpr double kTol = 1e-7;  // m
  double s_prev = 0.0;
  for (int it = 0; it < 400; ++it) {
    if (g <= kTol) return s;
    s_prev = s;
    s += std::max(g / rate, 1e-6);
    if (s > s_max) {
      if (gap(s_max) > 0.0) return std::nullopt;
      s = s_max;
    }
    g = gap(s);
    if (g < 0.0) break;  // stepped over (slope bound exceeded locally): bisect below
  }
  if (g > kTol) return std::nullopt;
  double lo = s_prev, hi = s;
  for (int it = 0; it < 60 && hi - lo > 1e-9; ++it) {
    const double mid = 0.5 * (lo + hi);
    if (gap(mid) > 0.0) lo = mid;
    else hi = mid;
  }
  return 0.5 * (lo + hi);
}

}  // namespace sonospine::sim
