#pragma once
// Second-order Butterworth high-pass, x - l1 with l1 a type-2 low-pass: it
// removes offsets, steps and ramps (the back's shape under a constant-speed
// sweep, a force ramp) without a steady error. Starts on its first sample
// (no step into it). Semi-implicit Euler at the caller's period.
#include <numbers>

namespace sonospine::control {

struct HighPass2 {
  bool started = false;
  double l1 = 0.0, l2 = 0.0;  ///< the low-passed input and its rate

  /// One sample x, dt after the previous, cut-off w (rad/s); the high-passed value.
  double step(double dt, double w, double x) {
    if (!started) {
      l1 = x;
      started = true;
    }
    const double err = x - l1;
    l2 += dt * w * w * err;
    l1 += dt * (l2 + std::numbers::sqrt2 * w * err);
    return x - l1;
  }
};

}  // namespace sonospine::control
