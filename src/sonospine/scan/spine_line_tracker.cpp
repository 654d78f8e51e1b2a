#include "sonospine/scan/spine_line_tracker.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace sonospine::scan {

SpineLineTracker::SpineLineTracker(const SpineLineTrackerConfig& config) : config_(config) {
  if (!(config.decay_m > 0.0)) throw std::invalid_argument("SpineLineTracker: decay_m must be positive");
}

void SpineLineTracker::add(double s_m, const Eigen::Vector3d& process) {
  if (!std::isfinite(s_m) || !process.allFinite()) return;
  const double keep = weight_ > 0.0 ? std::exp(-std::max(0.0, s_m - s_last_) / config_.decay_m) : 0.0;
  weight_ = keep * weight_ + 1.0;
  sum_ = keep * sum_ + process;
  s_last_ = s_m;
}

std::optional<Eigen::Vector3d> SpineLineTracker::process() const {
  if (weight_ <= 0.0) return std::nullopt;
  return Eigen::Vector3d(sum_ / weight_);
}

double offsetLevelWith(const Eigen::Vector3d& process, const Eigen::Vector3d& origin, const Eigen::Vector3d& across,
                       const Eigen::Vector3d& across_body) {
  const double c = across.dot(across_body);
  return (process - origin).dot(across_body) / std::copysign(std::max(0.5, std::abs(c)), c);
}

}  // namespace sonospine::scan
