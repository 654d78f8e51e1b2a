#include "sonospine/control/oscillation_monitor.hpp"

#include <cmath>
#include <numbers>

namespace sonospine::control {

void OscillationMonitor::reset() { *this = OscillationMonitor{cfg_}; }

bool OscillationMonitor::update(double dt_s, double force_N) {
  const double ringing = highpass_.step(dt_s, 2.0 * std::numbers::pi * cfg_.highpass_hz, force_N);  // not the ramps and steps of the reference
  mean_square_ += (1.0 - std::exp(-dt_s / cfg_.window_s)) * (ringing * ringing - mean_square_);
  since_cut_s_ += dt_s;
  if (ringingRmsN() <= cfg_.rms_limit_N || since_cut_s_ < cfg_.holdoff_s) return false;
  if (share_ * cfg_.gain_factor < cfg_.min_gain_share) return false;
  share_ *= cfg_.gain_factor;
  last_cut_rms_N_ = ringingRmsN();
  ++cuts_;
  since_cut_s_ = 0.0;
  mean_square_ = 0.0;  // judge the new gain afresh
  return true;
}

double OscillationMonitor::ringingRmsN() const { return std::sqrt(mean_square_); }

}  // namespace sonospine::control
