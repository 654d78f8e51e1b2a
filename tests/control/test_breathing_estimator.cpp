// The breathing estimator against analytic motions: a breathing-like
// periodic signal (fundamental and second harmonic) on a ramp, with noise.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <random>

#include "sonospine/control/breathing_estimator.hpp"

namespace sonospine::control {
namespace {

constexpr double kPi = std::numbers::pi;

struct Motion {
  double rate_hz, amp_m, second_m, ramp_m_per_s;
  double position(double t) const {
    const double w = 2 * kPi * rate_hz;
    return ramp_m_per_s * t + amp_m * std::sin(w * t) + second_m * std::sin(2 * w * t + 0.7);
  }
  double periodicVelocity(double t) const {
    const double w = 2 * kPi * rate_hz;
    return amp_m * w * std::cos(w * t) + second_m * 2 * w * std::cos(2 * w * t + 0.7);
  }
};

/// Runs the estimator for `duration_s` and returns the rms error of the
/// predicted velocity (0.05 s ahead) over the last quarter, relative to the
/// periodic velocity's rms.
double relativeVelocityError(BreathingEstimator& est, const Motion& m, double duration_s, double noise_m = 0.0) {
  const double dt = 0.002, ahead = 0.05;
  std::mt19937 rng(3);
  std::normal_distribution<double> noise(0.0, noise_m > 0 ? noise_m : 1e-12);
  double err2 = 0, ref2 = 0;
  for (double t = 0; t < duration_s; t += dt) {
    est.update(dt, m.position(t) + (noise_m > 0 ? noise(rng) : 0.0));
    if (t > 0.75 * duration_s) {
      const double e = est.velocityAhead(ahead) - m.periodicVelocity(t + dt + ahead);
      err2 += e * e;
      ref2 += m.periodicVelocity(t + dt + ahead) * m.periodicVelocity(t + dt + ahead);
    }
  }
  return std::sqrt(err2 / ref2);
}

TEST(BreathingEstimator, LocksOntoTheRateAcrossTheSchemaRange) {
  for (double rate : {0.08, 0.15, 0.25, 0.4, 0.7}) {
    BreathingEstimator est;
    const Motion m{rate, 0.002, 0.0, 0.0};
    const double err = relativeVelocityError(est, m, 30.0 / rate);
    EXPECT_NEAR(est.rateHz(), rate, 0.01 * rate) << rate;
    EXPECT_NEAR(est.amplitudeM(), 0.002, 1e-4) << rate;
    EXPECT_LT(err, 0.05) << rate;
  }
}

TEST(BreathingEstimator, SeparatesTheSecondHarmonicAndIgnoresTheRamp) {
  BreathingEstimator est;
  const Motion m{0.3, 0.003, 0.001, 0.002};  // 2 mm/s of drift: the back's shape under the sweep
  const double err = relativeVelocityError(est, m, 100.0);
  EXPECT_NEAR(est.rateHz(), 0.3, 0.003);
  EXPECT_LT(err, 0.1);
}

TEST(BreathingEstimator, PredictsThroughSensorNoise) {
  BreathingEstimator est;
  const Motion m{0.25, 0.002, 0.0, 0.0};
  const double err = relativeVelocityError(est, m, 120.0, 0.0003);  // 0.3 mm rms position noise
  EXPECT_NEAR(est.rateHz(), 0.25, 0.01);
  EXPECT_LT(err, 0.35);
}

TEST(BreathingEstimator, StaysQuietWithoutBreathingAndFadesIn) {
  BreathingEstimator est;
  EXPECT_EQ(est.velocityAhead(0.05), 0.0);
  // A ramp only (1 mm/s, the back's shape under the sweep): once the
  // high-pass has settled, no periodic motion is reported.
  for (int i = 0; i < 15000; ++i) est.update(0.002, 0.01 + 0.001 * i * 0.002);
  EXPECT_LT(std::abs(est.velocityAhead(0.05)), 0.05 * 0.001);
  EXPECT_LT(est.amplitudeM(), 1e-4);
  EXPECT_GE(est.rateHz(), est.config().min_rate_hz);
  EXPECT_LE(est.rateHz(), est.config().max_rate_hz);
}

/// Breathing as the twin makes it, (1 - cos) / 2 of an amplitude, on a ramp.
struct Breath {
  double rate_hz, amp_m;
  double position(double t) const { return 0.001 * t + amp_m * 0.5 * (1.0 - std::cos(2 * kPi * rate_hz * t)); }
  double velocity(double t) const { return amp_m * kPi * rate_hz * std::sin(2 * kPi * rate_hz * t); }
};

TEST(BreathingEstimator, AcquiresTheRateFromThePeriodWithinAFewBreaths) {
  // The estimator starts at 0.25 Hz; the rate is measured, not waited for:
  // two agreeing periods seed it (after 3 to 4.5 breaths, the high-pass
  // settling), and from 8 breaths on the prediction is within 10 %.
  for (double rate : {0.1, 0.25, 0.4, 0.7}) {
    BreathingEstimator est;
    const Breath b{rate, 0.005};
    const double dt = 0.002, ahead = 0.09, from = 8.0 / rate, to = 10.0 / rate;
    double err2 = 0, ref2 = 0;
    bool acquired_by_5 = false;
    for (double t = 0; t < to; t += dt) {
      est.update(dt, b.position(t));
      if (t < from) {
        if (t < 5.0 / rate) acquired_by_5 = est.acquired();
        continue;
      }
      const double e = est.velocityAhead(ahead) - b.velocity(t + dt + ahead);
      err2 += e * e;
      ref2 += b.velocity(t + dt + ahead) * b.velocity(t + dt + ahead);
    }
    EXPECT_TRUE(acquired_by_5) << rate;
    EXPECT_NEAR(est.rateHz(), rate, 0.03 * rate) << rate;
    EXPECT_LT(std::sqrt(err2 / ref2), 0.1) << rate;
  }
}

TEST(BreathingEstimator, ReseedsWhenTheBreathingRateJumps) {
  // 40 s at 0.2 Hz, then the patient breathes twice as fast: the measured
  // periods re-seed the rate within 4 breaths of the new rate.
  BreathingEstimator est;
  const double dt = 0.002;
  double t = 0, phase = 0;
  for (; t < 40.0; t += dt) {
    phase += 2 * kPi * 0.2 * dt;
    est.update(dt, 0.004 * 0.5 * (1 - std::cos(phase)));
  }
  EXPECT_NEAR(est.rateHz(), 0.2, 0.006);
  for (; t < 40.0 + 4.0 / 0.4; t += dt) {
    phase += 2 * kPi * 0.4 * dt;
    est.update(dt, 0.004 * 0.5 * (1 - std::cos(phase)));
  }
  EXPECT_NEAR(est.rateHz(), 0.4, 0.02);
}

TEST(BreathingEstimator, ShapesEachHarmonicOnItsOwn) {
  BreathingEstimator est;
  const Motion m{0.3, 0.003, 0.001, 0.0};
  for (double t = 0; t < 60.0; t += 0.002) est.update(0.002, m.position(t));
  using S = BreathingEstimator::Shaping;
  const double first = est.velocityAhead(S{0.05, 1.0}, S{0.05, 0.0}), second = est.velocityAhead(S{0.05, 0.0}, S{0.05, 1.0});
  EXPECT_NEAR(est.velocityAhead(0.05), first + second, 1e-12);
  EXPECT_NEAR(est.velocityAhead(S{0.05, 2.0}, S{0.05, 0.5}), 2.0 * first + 0.5 * second, 1e-12);
  // Predicting the fundamental a quarter period further turns it by 90 deg:
  // its value there is minus the derivative's direction now, i.e. the two
  // together trace a circle of the fundamental's speed amplitude.
  const double quarter = 0.25 / est.rateHz();
  const double later = est.velocityAhead(S{0.05 + quarter, 1.0}, S{0.0, 0.0});
  EXPECT_NEAR(std::hypot(first, later), 0.003 * 2 * kPi * 0.3, 0.05 * 0.003 * 2 * kPi * 0.3);
}

TEST(BreathingEstimator, MotionBelowItsMinimumAmplitudeIsLeftToTheFeedback) {
  // 0.1 mm of periodic motion (a stiff phantom's surface under the sweep, a
  // shallow breath): no period is timed, nothing is fed forward.
  BreathingEstimator est;
  const Breath small{0.3, 2 * 0.0001};
  for (double t = 0; t < 60.0; t += 0.002) est.update(0.002, small.position(t));
  EXPECT_FALSE(est.acquired());
  EXPECT_EQ(est.velocityAhead(0.05), 0.0);
  // Three times the minimum is acquired.
  BreathingEstimator seen;
  const Breath enough{0.3, 2 * 3 * seen.config().min_amplitude_m};
  for (double t = 0; t < 60.0; t += 0.002) seen.update(0.002, enough.position(t));
  EXPECT_TRUE(seen.acquired());
  EXPECT_NEAR(seen.rateHz(), 0.3, 0.01);
}

}  // namespace
}  // namespace sonospine::control
