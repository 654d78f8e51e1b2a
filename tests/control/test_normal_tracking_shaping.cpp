// The feed-forward's shaping against a time-domain simulation of the normal
// speed tracking it inverts: a harmonic shaped by throughNormalTracking and
// passed through v' = kv (u - v) + kx int(u - v), delayed by the servo lag,
// comes out as the unshaped harmonic shifted by the force reading's lag.
#include <gtest/gtest.h>

#include <cmath>
#include <deque>
#include <numbers>

#include "sonospine/control/outer_loop.hpp"

namespace sonospine::control {
namespace {

double worstSteadyError(const ImpedanceGains& g, double w) {
  const BreathingEstimator::Shaping sh = throughNormalTracking(g, w);
  const double dt = 1e-4;
  const int delay_steps = static_cast<int>(std::lround(g.velocity_servo_lag_s / dt));
  std::deque<double> delayed(static_cast<std::size_t>(delay_steps), 0.0);
  double v = 0.0, e = 0.0, worst = 0.0;
  const double period = 2.0 * std::numbers::pi / w;
  for (double t = 0.0; t < 12.0 * period; t += dt) {
    const double u = sh.gain * std::sin(w * (t + sh.ahead_s - g.force_lag_s));
    const double a = g.admittance_velocity_gain * (u - v) + g.admittance_position_gain_per_s2 * e;
    e += (u - v) * dt;
    v += a * dt;
    delayed.push_back(v);
    const double y = delayed.front();
    delayed.pop_front();
    if (t > 8.0 * period) worst = std::max(worst, std::abs(y - std::sin(w * (t + dt))));
  }
  return worst;
}

TEST(NormalTrackingShaping, InvertsTheTrackingAtEachBreathingHarmonic) {
  ImpedanceGains g;
  for (double kx : {0.0, 100.0, 225.0}) {
    g.admittance_position_gain_per_s2 = kx;
    for (double hz : {0.1, 0.4, 0.8, 2.0}) {
      EXPECT_LT(worstSteadyError(g, 2.0 * std::numbers::pi * hz), 3e-3) << "kx " << kx << " at " << hz << " Hz";
    }
  }
}

TEST(NormalTrackingShaping, WithoutTheIntegralItIsTheFirstOrderLag) {
  ImpedanceGains g;
  g.admittance_position_gain_per_s2 = 0.0;
  g.velocity_servo_lag_s = 0.0;
  const double w = 2.0;
  const BreathingEstimator::Shaping sh = throughNormalTracking(g, w);
  const double kv = g.admittance_velocity_gain;
  EXPECT_NEAR(sh.gain, std::hypot(1.0, w / kv), 1e-12);
  EXPECT_NEAR(sh.ahead_s, g.force_lag_s + std::atan(w / kv) / w, 1e-12);
}

}  // namespace
}  // namespace sonospine::control
