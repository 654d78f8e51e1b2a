// The dither's stiffness against a synthetic contact: f = k (x - s) with the
// skin s breathing 10 mm at 0.4 Hz, the probe following part of it, the force
// read through a 5 Hz low-pass with 15 ms of latency and sensor noise.
#include <gtest/gtest.h>

#include <cmath>
#include <deque>
#include <numbers>
#include <random>

#include "sonospine/control/stiffness_dither.hpp"

namespace sonospine::control {
namespace {

constexpr double kPi = std::numbers::pi;

double ditheredStiffness(double k_N_per_m, double breathing_m, double k_guess_N_per_m, double noise_N) {
  StiffnessDither d;
  d.start(k_guess_N_per_m);
  const double dt = 0.002, latency = 0.015, a_lp = 1.0 - std::exp(-dt * 2 * kPi * d.config().force_lowpass_hz);
  std::mt19937 rng(11);
  std::normal_distribution<double> noise(0.0, noise_N > 0 ? noise_N : 1e-12);
  std::deque<double> delayed;
  double travel = 0.0, f_filtered = 10.0, t = 0.0;
  while (!d.finished()) {
    const double skin = 0.5 * breathing_m * (1.0 - std::cos(2 * kPi * 0.4 * t));
    travel += d.velocity(t) * dt;
    const double x = travel + 0.7 * skin;  // the loop follows 70 % of the breathing
    delayed.push_back(10.0 + k_N_per_m * (x - skin));
    if (delayed.size() > static_cast<size_t>(latency / dt)) {
      f_filtered += a_lp * (delayed.front() + (noise_N > 0 ? noise(rng) : 0.0) - f_filtered);
      delayed.pop_front();
    }
    t += dt;
    d.add(dt, x, f_filtered);
  }
  EXPECT_NEAR(t, d.durationS(), 2 * dt);
  return d.stiffnessNPerM();
}

TEST(StiffnessDither, BreathingDoesNotFoolIt) {
  for (double k : {400.0, 1500.0, 3000.0, 20000.0}) {
    // The guess is off by 3x (what the ramp's fit reads with breathing).
    EXPECT_NEAR(ditheredStiffness(k, 0.010, k / 3.0, 0.0), k, 0.03 * k) << k;
  }
}

TEST(StiffnessDither, AmplitudeFollowsTheGuessWithinBounds) {
  StiffnessDither d;
  d.start(1000.0);
  EXPECT_NEAR(d.amplitudeM(), d.config().force_amplitude_N / 1000.0, 1e-12);
  d.start(1e6);
  EXPECT_EQ(d.amplitudeM(), d.config().min_amplitude_m);
  d.start(0.0);
  EXPECT_EQ(d.amplitudeM(), d.config().max_amplitude_m);
}

TEST(StiffnessDither, SensorNoiseCostsLittle) {
  // The filtered FT300 noise (0.5 N raw) on soft tissue, the hardest case:
  // a 0.3 mm dither on 0.6 N/mm is 0.18 N of force.
  const double k = 600.0;
  EXPECT_NEAR(ditheredStiffness(k, 0.004, k, 0.5), k, 0.15 * k);
}

TEST(StiffnessDither, NoMotionNoEstimate) {
  StiffnessDither d;
  d.start(1e9);  // the smallest amplitude ...
  double t = 0;
  while (!d.finished()) {
    d.add(0.002, 0.0, 10.0);  // ... and the probe does not move at all (blocked)
    t += 0.002;
  }
  EXPECT_EQ(d.stiffnessNPerM(), 0.0);
}

}  // namespace
}  // namespace sonospine::control
