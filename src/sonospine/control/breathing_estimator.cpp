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
  started_ = false;
  elapsed_s_ = 0.0;
  w_ = kTwoPi * cfg_.initial_rate_hz;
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
  started_ = true;
  elapsed_s_ += dt_s;
  const double x = highpass_.step(dt_s, highpassRate(), position_m);  // not the back's shape (a slow ramp)

  const double k = cfg_.sogi_gain;
  fundamental_.step(dt_s, w_, k, x - harmonic_.v);
  harmonic_.step(dt_s, 2.0 * w_, k, x - fundamental_.v);

  // FLL: the fundamental's error against its quadrature signal says whether
  // the input runs faster or slower than w (normalised by the amplitude).
  const double e = x - harmonic_.v - fundamental_.v;
  const double a2 = fundamental_.v * fundamental_.v + fundamental_.qv * fundamental_.qv;
  if (a2 > 1e-14 && elapsed_s_ * cfg_.initial_rate_hz > cfg_.warm_up_cycles) {
    w_ += dt_s * (-cfg_.fll_gain * k * w_ * w_ * e * fundamental_.qv / a2);
    w_ = std::clamp(w_, kTwoPi * cfg_.min_rate_hz, kTwoPi * cfg_.max_rate_hz);
  }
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
double BreathingEstimator::velocityAhead(double ahead_s) const {
  if (!started_) return 0.0;
  const auto unfiltered = [&](const Sogi& sogi, double w) {
    const Response h = highpassAt(w);
    return sogi.velocityAhead(w, ahead_s - h.lead_rad / w) / h.gain;
  };
  const double fade = std::clamp(elapsed_s_ * rateHz() / std::max(cfg_.fade_in_cycles, 1e-9), 0.0, 1.0);
  return fade * (unfiltered(fundamental_, w_) + unfiltered(harmonic_, 2.0 * w_));
}

}  // namespace sonospine::control
