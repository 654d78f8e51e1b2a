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
#include "sonospine/control/high_pass.hpp"

namespace sonospine::control {

struct BreathingEstimatorConfig {
  double initial_rate_hz = 0.25;    ///< typical rest breathing (12 to 20 breaths a minute)
  double min_rate_hz = 0.05;        ///< the subject schema's range
  double max_rate_hz = 1.0;
  double sogi_gain = 0.8;           ///< SOGI damping k: bandwidth k x rate around each harmonic
  double fll_gain = 0.4;            ///< normalised FLL gain (rate adaptation speed, 1/cycle)
  double highpass_hz = 0.075;       ///< high-pass cut-off (fixed, so it cannot chase the rate; its phase and gain at the rate are compensated)
  double warm_up_cycles = 1.0;      ///< the rate is held at initial_rate_hz for this many of its periods (the high-pass settles)
  double fade_in_cycles = 2.0;      ///< the prediction is faded in over this many breaths after a reset
};

class BreathingEstimator {
 public:
  explicit BreathingEstimator(const BreathingEstimatorConfig& config = {});
  const BreathingEstimatorConfig& config() const { return cfg_; }
  void reset();
  /// One sample of the measured motion, dt_s after the previous one.
  void update(double dt_s, double position_m);
  double rateHz() const;
  /// Amplitude (half of peak to peak) of the tracked fundamental.
  double amplitudeM() const;
  /// Velocity of the tracked periodic motion `ahead_s` seconds from the last
  /// sample, faded in after a reset (0 before the first sample).
  double velocityAhead(double ahead_s) const;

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
  BreathingEstimatorConfig cfg_;
  bool started_ = false;
  double elapsed_s_ = 0.0;
  double w_ = 0.0;                   ///< tracked rate, rad/s
  HighPass2 highpass_;
  Sogi fundamental_, harmonic_;
};

}  // namespace sonospine::control
