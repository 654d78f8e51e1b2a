#include "sonospine/control/oscillation_monitor.hpp"

#include <cmath>
#include <numbers>

namespace sonospine::control {

void OscillationMonitor::reset() { *this = OscillationMonitor{cfg_}; }

bool OscillationMonitor::update(double dt_s, double force_N) {
  if (!started_) {
    l1_ = force_N;
    started_ = true;
  }
  // Butterworth high-pass force - l1 (l1 follows steps and ramps of the reference).
  const double wh = 2.0 * std::numbers::pi * cfg_.highpass_hz;
  const double err = force_N - l1_;
  l2_ += dt_s * wh * wh * err;
  l1_ += dt_s * (l2_ + std::numbers::sqrt2 * wh * err);
  const double ringing = force_N - l1_;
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
