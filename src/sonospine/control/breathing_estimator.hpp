#pragma once
// Breathing estimator: tracks the periodic part of a measured motion (the
// skin's position along the probe axis, velocity mode) and predicts its
// velocity a little ahead, so the force loop can follow breathing instead of
// reacting to it through a lagging force sensor.
//
// Structure: a second-order high-pass (cut-off below the breathing rates)
// removes the back's shape and slow drift; two second-order generalised
// integrators (SOGI) at the tracked rate and at twice it, each fed with the
// input minus the other's in-phase output, split the motion into its
// fundamental and second harmonic (breathing is periodic but not sinusoidal:
// inspiration is shorter than expiration); a frequency-locked loop (FLL)
// adapts the rate from the fundamental's error and quadrature signal. At the
// tracked rate a SOGI's in-phase output has no phase lag, so the prediction
// needs no look-ahead other than the loop's own delay.
//
// The rate is acquired, not guessed: two successive periods between rising
// zero crossings of the high-passed motion (with a hysteresis of 0.3 of its
// recent peak, timed while that peak is at least min_amplitude_m) that agree
// within 20 % seed the FLL, and the prediction fades in from then on. The
// crossings keep being timed: a later measurement pulls
// the rate half-way to it, and one that disagrees with the FLL's rate by more
// than a quarter re-seeds it (an FLL started far off can lock onto a beat or
// drift away while the amplitude is small). A seed restarts the two SOGIs:
// their states belong to the old rate.
#include "sonospine/control/high_pass.hpp"

namespace sonospine::control {

struct BreathingEstimatorConfig {
  double initial_rate_hz = 0.25;    ///< until a period has been measured (typical rest breathing, 12 to 20 breaths a minute)
  double min_rate_hz = 0.05;        ///< the subject schema's range
  double max_rate_hz = 1.0;
  double sogi_gain = 0.8;           ///< SOGI damping k: bandwidth k x rate around each harmonic
  double fll_gain = 0.15;           ///< normalised FLL gain (rate adaptation speed, 1/cycle)
  double highpass_hz = 0.075;       ///< high-pass cut-off (fixed, so it cannot chase the rate; its phase and gain at the rate are compensated)
  double hysteresis = 0.3;          ///< zero-crossing hysteresis, times the recent peak of the high-passed motion
  double min_amplitude_m = 0.0003;  ///< periods are timed only while that peak is at least this (smaller motion is left to the feedback)
  double peak_decay_cycles = 1.5;   ///< the peak it is relative to decays by e over this many breaths
  double period_agreement = 0.2;    ///< two successive periods this close (relative) are a measurement
  double period_blend = 0.5;        ///< each later measurement within tolerance moves the rate this part of the way to it
  double reseed_tolerance = 0.25;   ///< a measured period this far (relative) from the FLL's re-seeds it
  double max_rate_change_per_cycle = 0.3;  ///< the FLL moves the rate at most this much (relative) per breath
  double fade_in_cycles = 1.0;      ///< the prediction is faded in over this many breaths once the rate is acquired
};

class BreathingEstimator {
 public:
  explicit BreathingEstimator(const BreathingEstimatorConfig& config = {});
  const BreathingEstimatorConfig& config() const { return cfg_; }
  void reset();
  /// One sample of the measured motion, dt_s after the previous one.
  void update(double dt_s, double position_m);
  double rateHz() const;
  /// A breathing period has been measured (the prediction is 0 before).
  bool acquired() const { return acquired_t_s_ >= 0.0; }
  /// Amplitude (half of peak to peak) of the tracked fundamental.
  double amplitudeM() const;
  /// Velocity of the tracked periodic motion `ahead_s` seconds from the last
  /// sample, faded in once the rate is acquired (0 before).
  double velocityAhead(double ahead_s) const { return velocityAhead(Shaping{ahead_s, 1.0}, Shaping{ahead_s, 1.0}); }
  /// The same with each harmonic shaped on its own: predicted `ahead_s`
  /// ahead and scaled by `gain` (e.g. the inverse of what follows).
  struct Shaping {
    double ahead_s, gain;
  };
  double velocityAhead(const Shaping& fundamental, const Shaping& second) const;

 private:
  struct Response {
    double gain, lead_rad;
  };
  double highpassRate() const;  ///< rad/s
  Response highpassAt(double w) const;
  struct Sogi {
    double v = 0.0, qv = 0.0;  ///< in-phase and quadrature outputs
    void step(double dt, double w, double k, double input);
    double velocityAhead(double w, double ahead_s) const;
  };
  void timeCrossings(double dt_s, double x);
  void seed(double w);
  void adaptRate(double dt_s, double error, double a2);
  BreathingEstimatorConfig cfg_;
  double elapsed_s_ = 0.0;
  double w_ = 0.0;                   ///< tracked rate, rad/s
  double peak_m_ = 0.0;              ///< recent peak of |high-passed motion| (decays over peak_decay_cycles breaths)
  bool below_ = false;               ///< the motion has gone below -hysteresis since the last rising crossing
  double last_rise_s_ = -1.0;        ///< time of the last rising crossing
  double last_period_s_ = 0.0;       ///< the last period measured in range (0: none)
  double acquired_t_s_ = -1.0;       ///< when the first period was measured
  double a2_slow_ = 0.0;             ///< the fundamental's squared amplitude, low-passed over a breath
  HighPass2 highpass_;
  Sogi fundamental_, harmonic_;
};

}  // namespace sonospine::control
