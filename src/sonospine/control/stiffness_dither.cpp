#include "sonospine/control/stiffness_dither.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>

namespace sonospine::control {

namespace {
constexpr double kTwoPi = 2.0 * std::numbers::pi;
}

void StiffnessDither::start(double k_guess_N_per_m) {
  const double a = k_guess_N_per_m > 0.0 ? cfg_.force_amplitude_N / k_guess_N_per_m : cfg_.max_amplitude_m;
  *this = StiffnessDither{cfg_};
  amplitude_m_ = std::clamp(a, cfg_.min_amplitude_m, cfg_.max_amplitude_m);
  running_ = true;
}

double StiffnessDither::durationS() const { return (cfg_.settle_cycles + cfg_.cycles) / cfg_.frequency_hz; }

/// x = a sin(w t): v = a w cos(w t).
double StiffnessDither::velocity(double elapsed_s) const {
  if (!running_) return 0.0;
  const double w = kTwoPi * cfg_.frequency_hz;
  return amplitude_m_ * w * std::cos(w * elapsed_s);
}

void StiffnessDither::add(double dt_s, double probe_travel_m, double force_N) {
  if (!running_) return;
  elapsed_s_ += dt_s;
  // The travel gets the force reading's low-pass, then both the same high-pass.
  if (!travel_started_) travel_lowpass_m_ = probe_travel_m;
  travel_started_ = true;
  travel_lowpass_m_ += (1.0 - std::exp(-dt_s * kTwoPi * cfg_.force_lowpass_hz)) * (probe_travel_m - travel_lowpass_m_);
  const double wh = kTwoPi * cfg_.highpass_hz;
  const double x = hp_travel_.step(dt_s, wh, travel_lowpass_m_);
  const double f = hp_force_.step(dt_s, wh, force_N);

  const double t0 = cfg_.settle_cycles / cfg_.frequency_hz, T = cfg_.cycles / cfg_.frequency_hz;
  const double u = (elapsed_s_ - t0) / T;  // 0..1 over the lock-in
  if (u >= 0.0 && u < 1.0) {
    const double window = 0.5 * (1.0 - std::cos(kTwoPi * u));  // Hann
    const double ph = kTwoPi * cfg_.frequency_hz * elapsed_s_;
    xs_ += window * x * std::sin(ph);
    xc_ += window * x * std::cos(ph);
    fs_ += window * f * std::sin(ph);
    fc_ += window * f * std::cos(ph);
  }
  if (u >= 1.0) {
    running_ = false;
    finished_ = true;
    const double x_amp = std::hypot(xs_, xc_), f_amp = std::hypot(fs_, fc_);
    // The sums scale alike, so the ratio needs no normalisation; for the
    // travel's amplitude, a sum is amplitude x (samples x mean window 1/2) / 2.
    const double scale = 0.25 * T / dt_s;
    const double k = f_amp / x_amp;
    const bool plausible = x_amp / scale >= cfg_.min_travel_amplitude_m && k >= cfg_.min_stiffness_N_per_m &&
                           k <= cfg_.max_stiffness_N_per_m;
    k_N_per_m_ = plausible ? k : 0.0;
  }
}

}  // namespace sonospine::control
