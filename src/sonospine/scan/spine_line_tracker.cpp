#include "sonospine/scan/spine_line_tracker.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include <Eigen/Cholesky>

namespace sonospine::scan {

SpineLineTracker::SpineLineTracker(const Eigen::Vector3d& along, const Eigen::Vector3d& across,
                                   const SpineLineTrackerConfig& config)
    : along_(along.normalized()), across_(across.normalized()), config_(config) {
  if (!(config.window_m > 0.0) || !(config.min_span_m >= 0.0) || !(config.max_slope >= 0.0) ||
      !(config.max_extrapolation_m >= 0.0) || !(config.curve_window_m >= 0.0) || !(config.curvature_prior_per_m > 0.0) ||
      !(config.detection_noise_m > 0.0) || !(config.max_curvature_per_m >= 0.0)) {
    throw std::invalid_argument(
        "SpineLineTracker: the window, the curvature prior and the detection noise must be positive; span, slope, "
        "extrapolation, curve window and curvature cap at least 0");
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
  std::erase_if(points_, [&](const Point& p) { return p.v < v_newest_ - keptWindow(); });
  fit();
  fitBend();
}

/// The straight line through the detections of the last window_m.
void SpineLineTracker::fit() {
  const auto in_window = [&](const Point& p) { return p.v >= v_newest_ - config_.window_m; };
  double n = 0, sv = 0, su = 0, v_min = v_newest_;
  for (const Point& p : points_) {
    if (!in_window(p)) continue;
    n += 1;
    sv += p.v;
    su += p.u;
    v_min = std::min(v_min, p.v);
  }
  v_mean_ = sv / n;
  u_mean_ = su / n;
  double svv = 0, svu = 0, s3 = 0;
  for (const Point& p : points_) {
    if (!in_window(p)) continue;
    const double d = p.v - v_mean_;
    svv += d * d;
    svu += d * (p.u - u_mean_);
    s3 += d * d * d;
  }
  const bool spread = v_newest_ - v_min >= config_.min_span_m && svv > 0.0;
  slope_ = spread ? std::clamp(svu / svv, -config_.max_slope, config_.max_slope) : 0.0;
  d2_mean_ = svv / n;
  d3_over_d2_ = spread ? s3 / svv : 0.0;
}

/// The bend: u = a + b d + u'' d^2 / 2 through the detections of the last
/// curve_window_m (d from their mean), with the prior u'' ~ 0 +- curvature_prior
/// against detections of detection_noise spread (ridge regression).
void SpineLineTracker::fitBend() {
  bend_ = 0.0;
  if (!(config_.curve_window_m > 0.0) || points_.size() < 3) return;
  double sv = 0;
  for (const Point& p : points_) sv += p.v;
  const double vm = sv / static_cast<double>(points_.size());
  Eigen::Matrix3d A = Eigen::Matrix3d::Zero();
  Eigen::Vector3d b = Eigen::Vector3d::Zero();
  for (const Point& p : points_) {
    const double d = p.v - vm;
    const Eigen::Vector3d f(1.0, d, 0.5 * d * d);
    A += f * f.transpose();
    b += f * p.u;
  }
  const double ratio = config_.detection_noise_m / config_.curvature_prior_per_m;
  A(2, 2) += ratio * ratio;
  const Eigen::Vector3d x = A.ldlt().solve(b);
  if (x.allFinite()) bend_ = std::clamp(x[2], -config_.max_curvature_per_m, config_.max_curvature_per_m);
}

std::optional<double> SpineLineTracker::offsetAt(const Eigen::Vector3d& origin, const Eigen::Vector3d& axis) const {
  if (points_.empty()) return std::nullopt;
  const double v = std::min(origin.dot(along_), v_newest_ + config_.max_extrapolation_m);
  // The bend relative to the straight line, which has already taken its mean
  // and mean slope over the line's window.
  const double d = v - v_mean_;
  const double u = u_mean_ + slope_ * d + 0.5 * bend_ * (d * d - d2_mean_ - d3_over_d2_ * d);
  const double c = axis.dot(across_);
  return (u - origin.dot(across_)) / std::copysign(std::max(0.5, std::abs(c)), c);
}

}  // namespace sonospine::scan
