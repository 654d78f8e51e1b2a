#include "sonospine/sim/cobb.hpp"

#include <cmath>

namespace sonospine::sim {

std::vector<CobbCurve> measureCobb(const std::vector<double>& tilt, const std::vector<double>& lateral,
                                   const std::vector<double>& height, double hysteresis_deg) {
  std::vector<CobbCurve> curves;
  const int n = static_cast<int>(tilt.size());
  if (n < 2) return curves;
  // Turning points with hysteresis: follow the running extreme in the current
  // direction; a reversal larger than the hysteresis confirms it.
  std::vector<int> turns{0};
  int extreme = 0;
  int dir = 0;  // +1 rising, -1 falling, 0 not yet beyond the hysteresis
  for (int i = 1; i < n; ++i) {
    const double v = tilt[static_cast<size_t>(i)];
    if (dir == 0) {
      const double base = tilt[0];
      if (std::abs(v - base) > hysteresis_deg) {
        dir = v > base ? 1 : -1;
        extreme = i;
      }
      continue;
    }
    const double e = tilt[static_cast<size_t>(extreme)];
    if ((dir > 0 && v >= e) || (dir < 0 && v <= e)) {
      extreme = i;
    } else if (std::abs(v - e) > hysteresis_deg) {
      turns.push_back(extreme);
      dir = -dir;
      extreme = i;
    }
  }
  // A tail after the last extreme that never reversed by more than the
  // hysteresis belongs to the last curve.
  turns.push_back(dir == 0 ? n - 1 : extreme);
  for (size_t k = 0; k + 1 < turns.size(); ++k) {
    CobbCurve c;
    c.upper_end = turns[k];
    c.lower_end = turns[k + 1];
    const double tu = tilt[static_cast<size_t>(c.upper_end)], tl = tilt[static_cast<size_t>(c.lower_end)];
    c.cobb_deg = std::abs(tl - tu);
    c.convex_right = tl > tu;
    c.apex = (c.upper_end + c.lower_end) / 2;
    if (lateral.size() == tilt.size() && height.size() == tilt.size() && c.lower_end - c.upper_end > 1) {
      // Furthest from the chord in the coronal plane (x lateral, y height).
      const double x0 = lateral[static_cast<size_t>(c.upper_end)], y0 = height[static_cast<size_t>(c.upper_end)];
      const double x1 = lateral[static_cast<size_t>(c.lower_end)], y1 = height[static_cast<size_t>(c.lower_end)];
      const double len = std::hypot(x1 - x0, y1 - y0);
      double best = -1.0;
      for (int i = c.upper_end + 1; i < c.lower_end; ++i) {
        const double xi = lateral[static_cast<size_t>(i)], yi = height[static_cast<size_t>(i)];
        const double dist = len > 0 ? std::abs((x1 - x0) * (y0 - yi) - (x0 - xi) * (y1 - y0)) / len : 0.0;
        if (dist > best) {
          best = dist;
          c.apex = i;
        }
      }
    }
    curves.push_back(c);
  }
  return curves;
}

int curveContaining(const std::vector<CobbCurve>& curves, int level) {
  for (size_t i = 0; i < curves.size(); ++i) {
    if (curves[i].upper_end < level && level < curves[i].lower_end) return static_cast<int>(i);
  }
  for (size_t i = 0; i < curves.size(); ++i) {
    if (curves[i].upper_end <= level && level <= curves[i].lower_end) return static_cast<int>(i);
  }
  return curves.empty() ? -1 : 0;
}

}  // namespace sonospine::sim
