#include "sonospine/scan/spine_line_tracker.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace sonospine::scan {

SpineLineTracker::SpineLineTracker(const Eigen::Vector3d& along, const Eigen::Vector3d& across,
                                   const SpineLineTrackerConfig& config)
    : along_(along.normalized()), across_(across.normalized()), config_(config) {
  if (!(config.window_m > 0.0) || !(config.min_span_m >= 0.0) || !(config.max_slope >= 0.0) ||
      !(config.max_extrapolation_m >= 0.0)) {
    throw std::invalid_argument("SpineLineTracker: the window must be positive, span, slope and extrapolation at least 0");
  }
  if (!along_.allFinite() || !across_.allFinite() || std::abs(along_.dot(across_)) > 1e-6) {
    throw std::invalid_argument("SpineLineTracker: the body axes must be non-zero and perpendicular");
  }
}

void SpineLineTracker::add(const Eigen::Vector3d& process) {
  if (!process.allFinite()) return;
  const double v = process.dot(along_);
  v_newest_ = points_.empty() ? v : std::max(v_newest_, v);
  points_.push_back({v, process.dot(across_)});
  // Detections arrive in sweep order, but their v can step back a little
  // when the probe's lateral axis turns: drop by distance, not by age.
  std::erase_if(points_, [&](const Point& p) { return p.v < v_newest_ - config_.window_m; });
  fit();
}

void SpineLineTracker::fit() {
  double sv = 0, su = 0, v_min = v_newest_;
  for (const Point& p : points_) {
    sv += p.v;
    su += p.u;
    v_min = std::min(v_min, p.v);
  }
  const double n = static_cast<double>(points_.size());
  v_mean_ = sv / n;
  u_mean_ = su / n;
  double svv = 0, svu = 0;
  for (const Point& p : points_) {
    svv += (p.v - v_mean_) * (p.v - v_mean_);
    svu += (p.v - v_mean_) * (p.u - u_mean_);
  }
  const bool spread = v_newest_ - v_min >= config_.min_span_m && svv > 0.0;
  slope_ = spread ? std::clamp(svu / svv, -config_.max_slope, config_.max_slope) : 0.0;
}

std::optional<double> SpineLineTracker::offsetAt(const Eigen::Vector3d& origin, const Eigen::Vector3d& axis) const {
  if (points_.empty()) return std::nullopt;
  const double v = std::min(origin.dot(along_), v_newest_ + config_.max_extrapolation_m);
  const double u = u_mean_ + slope_ * (v - v_mean_);
  const double c = axis.dot(across_);
  return (u - origin.dot(across_)) / std::copysign(std::max(0.5, std::abs(c)), c);
}

}  // namespace sonospine::scan
