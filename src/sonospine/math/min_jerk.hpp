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

/// The quintic that starts at speed s'(0) = sigma instead of at rest (zero
/// acceleration at the start, at rest at the end):
/// s = sigma u + (10 - 6 sigma) u^3 + (8 sigma - 15) u^4 + (6 - 3 sigma) u^5.
/// Monotonic for 0 <= sigma <= 1.
inline MinJerk minJerkFrom(double u, double sigma) {
  u = std::clamp(u, 0.0, 1.0);
  const double c3 = 10 - 6 * sigma, c4 = 8 * sigma - 15, c5 = 6 - 3 * sigma;
  return {u * (sigma + u * u * (c3 + u * (c4 + u * c5))), sigma + u * u * (3 * c3 + u * (4 * c4 + u * 5 * c5))};
}

}  // namespace sonospine::math
