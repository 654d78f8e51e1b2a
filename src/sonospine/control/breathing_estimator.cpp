#include "sonospine/control/breathing_estimator.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>

namespace sonospine::control {

namespace {
constexpr double kTwoPi = 2.0 * std::numbers::pi;
}

BreathingEstimator::BreathingEstimator(const BreathingEstimatorConfig& config) : cfg_(config) { reset(); }

void BreathingEstimator::reset() {
  elapsed_s_ = 0.0;
  w_ = kTwoPi * cfg_.initial_rate_hz;
  peak_m_ = 0.0;
  below_ = false;
  last_rise_s_ = acquired_t_s_ = -1.0;
  last_period_s_ = 0.0;
  a2_slow_ = 0.0;
  highpass_ = HighPass2{};
  fundamental_ = harmonic_ = Sogi{};
}

/// v' = k w (u - v) - w qv, qv' = w v: at the rate w, v follows u without
/// lag and qv lags it by a quarter period (semi-implicit Euler).
void BreathingEstimator::Sogi::step(double dt, double w, double k, double input) {
  v += dt * (k * w * (input - v) - w * qv);
  qv += dt * w * v;
}

/// For v = A sin(theta), qv = -A cos(theta): the velocity at theta + w ahead_s.
double BreathingEstimator::Sogi::velocityAhead(double w, double ahead_s) const {
  const double phase = w * ahead_s;
  return w * (-qv * std::cos(phase) - v * std::sin(phase));
}

void BreathingEstimator::update(double dt_s, double position_m) {
  elapsed_s_ += dt_s;
  const double x = highpass_.step(dt_s, highpassRate(), position_m);  // not the back's shape (a slow ramp)

  const double k = cfg_.sogi_gain;
  fundamental_.step(dt_s, w_, k, x - harmonic_.v);
  harmonic_.step(dt_s, 2.0 * w_, k, x - fundamental_.v);

  timeCrossings(dt_s, x);
  const double e = x - harmonic_.v - fundamental_.v;
  const double a2 = fundamental_.v * fundamental_.v + fundamental_.qv * fundamental_.qv;
  a2_slow_ += std::min(1.0, dt_s * w_ / kTwoPi) * (a2 - a2_slow_);
  if (acquired()) adaptRate(dt_s, e, a2);
}

/// Rising zero crossings of the high-passed motion, with hysteresis: two
/// successive periods that agree seed the rate (or re-seed it when the FLL
/// is far off).
void BreathingEstimator::timeCrossings(double dt_s, double x) {
  peak_m_ = std::max(std::abs(x), peak_m_ * std::exp(-dt_s * rateHz() / cfg_.peak_decay_cycles));
  const double h = cfg_.hysteresis * peak_m_;
  if (x < -h) below_ = true;
  if (!below_ || x <= h || !(peak_m_ >= cfg_.min_amplitude_m)) return;
  below_ = false;
  if (last_rise_s_ >= 0.0) {
    const double period_s = elapsed_s_ - last_rise_s_;
    const bool in_range = period_s * cfg_.max_rate_hz >= 1.0 && period_s * cfg_.min_rate_hz <= 1.0;
    const bool repeats = last_period_s_ > 0.0 && std::abs(period_s - last_period_s_) <= cfg_.period_agreement * last_period_s_;
    last_period_s_ = in_range ? period_s : 0.0;
    if (in_range && repeats) {
      const double w = 2.0 * kTwoPi / (period_s + last_period_s_);
      if (!acquired() || std::abs(w - w_) > cfg_.reseed_tolerance * w_) {
        seed(w);
      } else {
        w_ += cfg_.period_blend * (w - w_);
      }
    }
  }
  last_rise_s_ = elapsed_s_;
}

/// A new rate from the measured periods: the harmonics' states belong to the
/// old one, so they restart, and the prediction fades in again.
void BreathingEstimator::seed(double w) {
  w_ = w;
  fundamental_ = harmonic_ = Sogi{};
  a2_slow_ = 0.0;
  acquired_t_s_ = elapsed_s_;
}

/// FLL: the fundamental's error against its quadrature signal says whether
/// the input runs faster or slower than w (normalised by the amplitude, at
/// least half its recent mean, so a dip of the amplitude does not fling the
/// rate), rate-limited.
void BreathingEstimator::adaptRate(double dt_s, double error, double a2) {
  const double norm = std::max(a2, 0.5 * a2_slow_);
  if (!(norm > 1e-14)) return;
  const double max_step = dt_s * cfg_.max_rate_change_per_cycle * w_ * w_ / kTwoPi;
  const double step = std::clamp(dt_s * (-cfg_.fll_gain * cfg_.sogi_gain * w_ * w_ * error * fundamental_.qv / norm), -max_step, max_step);
  w_ = std::clamp(w_ + step, kTwoPi * cfg_.min_rate_hz, kTwoPi * cfg_.max_rate_hz);
}

double BreathingEstimator::rateHz() const { return w_ / kTwoPi; }

double BreathingEstimator::highpassRate() const { return kTwoPi * cfg_.highpass_hz; }

/// The high-pass at w: H(jw) = w^2 / (w^2 - wh^2 - j sqrt2 wh w), i.e. a
/// gain below 1 and a phase lead.
BreathingEstimator::Response BreathingEstimator::highpassAt(double w) const {
  const double wh = highpassRate();
  const double re = w * w - wh * wh, im = std::numbers::sqrt2 * wh * w;
  return {w * w / std::hypot(re, im), std::atan2(im, re)};
}

double BreathingEstimator::amplitudeM() const {
  return std::hypot(fundamental_.v, fundamental_.qv) / highpassAt(w_).gain;
}

/// Each harmonic's prediction is delayed by the high-pass's lead and divided
/// by its gain, so it describes the motion itself.
double BreathingEstimator::velocityAhead(const Shaping& fundamental, const Shaping& second) const {
  if (!acquired()) return 0.0;
  const auto unfiltered = [&](const Sogi& sogi, double w, const Shaping& shaping) {
    const Response h = highpassAt(w);
    return shaping.gain * sogi.velocityAhead(w, shaping.ahead_s - h.lead_rad / w) / h.gain;
  };
  const double fade = std::clamp((elapsed_s_ - acquired_t_s_) * rateHz() / std::max(cfg_.fade_in_cycles, 1e-9), 0.0, 1.0);
  return fade * (unfiltered(fundamental_, w_, fundamental) + unfiltered(harmonic_, 2.0 * w_, second));
}

}  // namespace sonospine::control
