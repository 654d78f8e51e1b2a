#pragma once
// Force-loop oscillation monitor (velocity mode): the stability bound of the
// admittance's online adaptation. The admittance gain is set from the tissue
// stiffness measured at contact; when that measurement is wrong (breathing
// during the ramp, a stiffer layer over bone) the loop gain is too high and
// the force rings at a few hertz. The monitor sees that ringing in the
// measured force (a second-order high-pass above the breathing band, its
// rms over a short window) and asks for the gain to be cut; the gain only
// goes down (until a new stiffness measurement replaces the one the cuts were
// made for), so the adaptation cannot itself destabilise the loop.
#include "sonospine/control/high_pass.hpp"

namespace sonospine::control {

struct OscillationMonitorConfig {
  double highpass_hz = 2.0;     ///< above breathing: 0.4 Hz is attenuated 25x, the schema's fastest (1 Hz) 4x
  double window_s = 0.3;        ///< time constant of the mean square
  double rms_limit_N = 0.6;     ///< ringing above this cuts the gain (3x the filtered sensor noise)
  double holdoff_s = 0.6;       ///< between cuts, so the loop shows the effect of the last one
  double gain_factor = 0.6;     ///< each cut multiplies the gain by this
  double min_gain_share = 0.1;  ///< never below this share of the initial gain
};

class OscillationMonitor {
 public:
  explicit OscillationMonitor(const OscillationMonitorConfig& config = {}) : cfg_(config) {}
  const OscillationMonitorConfig& config() const { return cfg_; }
  void reset();
  /// One sample of the force the loop acts on; true when the gain should be
  /// multiplied by gainShare() / (the previous share) from now on.
  bool update(double dt_s, double force_N);
  double ringingRmsN() const;
  /// Product of all cuts so far (1: none).
  double gainShare() const { return share_; }
  int cuts() const { return cuts_; }
  /// The ringing that caused the last cut.
  double lastCutRmsN() const { return last_cut_rms_N_; }

 private:
  OscillationMonitorConfig cfg_;
  HighPass2 highpass_;
  double mean_square_ = 0.0;
  double since_cut_s_ = 0.0;
  double share_ = 1.0;
  double last_cut_rms_N_ = 0.0;
  int cuts_ = 0;
};

}  // namespace sonospine::control
