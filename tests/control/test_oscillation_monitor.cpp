// The ringing monitor against analytic force signals: ringing above the
// breathing band cuts the gain, breathing, ramps and sensor noise do not.
#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <numbers>
#include <random>

#include "sonospine/control/oscillation_monitor.hpp"

namespace sonospine::control {
namespace {

constexpr double kPi = std::numbers::pi;

int cutsOver(OscillationMonitor& m, double duration_s, const std::function<double(double)>& force) {
  const double dt = 0.002;
  for (double t = 0; t < duration_s; t += dt) m.update(dt, force(t));
  return m.cuts();
}

TEST(OscillationMonitor, RingingAtAFewHertzCutsTheGainWithHoldoff) {
  OscillationMonitor m;
  // 1 N amplitude at 3 Hz (0.71 N rms) on 10 N: above the 0.6 N limit.
  const int cuts = cutsOver(m, 2.0, [](double t) { return 10.0 + std::sin(2 * kPi * 3.0 * t); });
  // One cut per holdoff (0.6 s) once the window has filled: 2 or 3 in 2 s.
  EXPECT_GE(cuts, 2);
  EXPECT_LE(cuts, 3);
  EXPECT_NEAR(m.gainShare(), std::pow(m.config().gain_factor, cuts), 1e-12);
  EXPECT_GT(m.lastCutRmsN(), m.config().rms_limit_N);
}

TEST(OscillationMonitor, BreathingRampsAndNoiseDoNot) {
  OscillationMonitor breathing;
  // 5 N amplitude at 0.4 Hz: a force error the breathing feed-forward handles.
  EXPECT_EQ(cutsOver(breathing, 20.0, [](double t) { return 10.0 + 5.0 * std::sin(2 * kPi * 0.4 * t); }), 0);
  OscillationMonitor ramp;
  EXPECT_EQ(cutsOver(ramp, 5.0, [](double t) { return 2.5 * t; }), 0);  // the contact ramp, 2.5 N/s
  OscillationMonitor noisy;
  std::mt19937 rng(5);
  std::normal_distribution<double> noise(0.0, 0.25);  // the filtered sensor's noise, and then some
  EXPECT_EQ(cutsOver(noisy, 20.0, [&](double) { return 10.0 + noise(rng); }), 0);
}

TEST(OscillationMonitor, NeverBelowItsFloor) {
  OscillationMonitor m;
  cutsOver(m, 30.0, [](double t) { return 10.0 + 3.0 * std::sin(2 * kPi * 4.0 * t); });
  EXPECT_GE(m.gainShare(), m.config().min_gain_share);
  EXPECT_LT(m.gainShare() * m.config().gain_factor, m.config().min_gain_share);
}

}  // namespace
}  // namespace sonospine::control
