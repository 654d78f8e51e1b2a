#include "sonospine/sim/ft_sensor.hpp"

#include <Eigen/Geometry>
#include <cmath>
#include <limits>

namespace sonospine::sim {

FtSensorModel::FtSensorModel(const FtSensorConfig& config, std::uint64_t seed) : config_(config) { reset(seed); }

void FtSensorModel::reset(std::uint64_t seed) {
  rng_.seed(seed);
  std::normal_distribution<double> unit(0.0, 1.0);
  for (int i = 0; i < 3; ++i) bias_[i] = config_.force_bias_std_N[i] * unit(rng_);
  for (int i = 0; i < 3; ++i) bias_[3 + i] = config_.torque_bias_std_Nm[i] * unit(rng_);
  bias_ += config_.bias_offset;
  history_.clear();
  latest_ = FtSample{};
  sequence_ = taken_ = 0;
  next_arrival_s_ = std::numeric_limits<double>::quiet_NaN();
}

void FtSensorModel::push(double t, const Wrench& true_wrench) {
  history_.emplace_back(t, true_wrench);
  const double period = 1.0 / config_.rate_hz;
  // The first sample arrives one latency after the first state it can measure.
  if (std::isnan(next_arrival_s_)) next_arrival_s_ = history_.front().first + config_.latency_s;
  constexpr double kEps = 1e-9;
  while (next_arrival_s_ <= t + kEps) {
    const double measured = next_arrival_s_ - config_.latency_s;
    // The newest state not after the measured time.
    const std::pair<double, Wrench>* pick = &history_.front();
    for (const auto& h : history_) {
      if (h.first <= measured + kEps) pick = &h;
      else break;
    }
    std::normal_distribution<double> unit(0.0, 1.0);
    Wrench noise;
    for (int i = 0; i < 3; ++i) noise[i] = config_.force_noise_std_N[i] * unit(rng_);
    for (int i = 0; i < 3; ++i) noise[3 + i] = config_.torque_noise_std_Nm[i] * unit(rng_);
    latest_.sequence = ++sequence_;
    latest_.arrival_s = next_arrival_s_;
    latest_.measured_s = pick->first;
    latest_.wrench = pick->second + bias_ + noise;
    next_arrival_s_ += period;
  }
  // Keep only what a future sample can still need.
  const double keep_from = next_arrival_s_ - config_.latency_s;
  while (history_.size() > 1 && history_[1].first <= keep_from + kEps) history_.pop_front();
}

bool FtSensorModel::takeNew(FtSample& out) {
  if (sequence_ == taken_) return false;
  taken_ = sequence_;
  out = latest_;
  return true;
}

}  // namespace sonospine::sim
