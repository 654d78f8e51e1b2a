#pragma once
// The minimum-jerk profile s(u) = 10u^3 - 15u^4 + 6u^5 on u in [0, 1]: zero
// velocity and acceleration at both ends. Every point-to-point motion of the
// scan (approach, retract, the safe lift, a simulated patient motion) uses it.
#include <algorithm>

namespace sonospine::math {

struct MinJerk {
  double s = 0.0;   ///< progress, 0..1
  double ds = 0.0;  ///< ds/du
};

/// s(u) and s'(u), with u clamped to [0, 1].
inline MinJerk minJerk(double u) {
  u = std::clamp(u, 0.0, 1.0);
  return {u * u * u * (10 - 15 * u + 6 * u * u), 30 * u * u * (1 - 2 * u + u * u)};
}

}  // namespace sonospine::math
