#pragma once
// Contact stiffness by dither (velocity mode): a small sinusoidal motion of
// the probe along z_E at a frequency breathing does not reach, and a lock-in
// of the probe's travel and of the force at that frequency. k = |F| / |X|.
// Breathing (well under the dither frequency) and the force ramp are removed
// by the same high-pass on both signals and by a Hann window over whole
// dither cycles, so unlike a force-against-depth fit during the ramp the
// estimate does not take the skin's own motion for indentation.
//
// Both signals must see the same filtering: the probe travel is passed
// through the low-pass the force reading has (force_lowpass_hz); the
// sensor's latency shifts the phase only, and |F| / |X| ignores the phase.
// The tissue's damping c adds to the magnitude: |k + j w c| (1.03 k at 4 Hz
// for the twin's c = 0.01 s k at 3 Hz: 1.02 k).
#include "sonospine/control/high_pass.hpp"

namespace sonospine::control {

struct StiffnessDitherConfig {
  double frequency_hz = 3.0;          ///< above breathing (<= 1 Hz), slow enough that the arm's inertia barely shows in the joint torques
  double force_amplitude_N = 0.3;     ///< the amplitude sought, from a first stiffness guess
  double min_amplitude_m = 0.08e-3;
  double max_amplitude_m = 0.3e-3;    ///< 0.1 m/s^2 at 3 Hz
  int cycles = 6;                     ///< lock-in length (2 s at 3 Hz)
  int settle_cycles = 2;              ///< before the lock-in: the filters settle
  double highpass_hz = 1.5;           ///< removes breathing and the ramp, identically on both signals
  double force_lowpass_hz = 5.0;      ///< the force reading's own low-pass (scan::ScanSessionConfig::force_filter_hz)
  double min_travel_amplitude_m = 0.03e-3;  ///< a smaller measured motion gives no estimate
  /// Estimates outside this range are rejected (the subject schema's 0.2 .. 20 N/mm, widened 2x).
  double min_stiffness_N_per_m = 100.0;
  double max_stiffness_N_per_m = 40000.0;
};

class StiffnessDither {
 public:
  explicit StiffnessDither(const StiffnessDitherConfig& config = {}) : cfg_(config) {}
  const StiffnessDitherConfig& config() const { return cfg_; }
  /// Starts a dither sized for the stiffness guess (N/m; <= 0: the largest amplitude).
  void start(double k_guess_N_per_m);
  bool running() const { return running_; }
  bool finished() const { return finished_; }
  /// Dither velocity along z_E to add to the command at time `elapsed_s` of the dither.
  double velocity(double elapsed_s) const;
  /// One control period: the probe's travel along z_E and the force the loop sees.
  void add(double dt_s, double probe_travel_m, double force_N);
  /// N/m, once finished (0: no estimate: too little motion measured, or out of range).
  double stiffnessNPerM() const { return k_N_per_m_; }
  double amplitudeM() const { return amplitude_m_; }
  /// Total time of a dither (settling and lock-in), s.
  double durationS() const;

 private:
  StiffnessDitherConfig cfg_;
  bool running_ = false, finished_ = false;
  double elapsed_s_ = 0.0, amplitude_m_ = 0.0, k_N_per_m_ = 0.0;
  double travel_lowpass_m_ = 0.0;
  bool travel_started_ = false;
  HighPass2 hp_travel_, hp_force_;
  double xs_ = 0, xc_ = 0, fs_ = 0, fc_ = 0;  ///< lock-in sums
};

}  // namespace sonospine::control
