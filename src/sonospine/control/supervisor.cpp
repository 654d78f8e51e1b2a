#include "sonospine/control/supervisor.hpp"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <cstdio>

#include "sonospine/math/min_jerk.hpp"

namespace sonospine::control {

namespace {

constexpr int kFaultKinds = static_cast<int>(Fault::RetractForce) + 1;

std::string fmt(const char* f, double a) {
  char buf[96];
  std::snprintf(buf, sizeof buf, f, a);
  return buf;
}
std::string fmt(const char* f, double a, double b) {
  char buf[128];
  std::snprintf(buf, sizeof buf, f, a, b);
  return buf;
}

/// "More than n periods": the (n+1)-th missing period, robust to rounding of the clock.
bool stale(double age_s, int periods, double period_s) { return age_s > (periods + 0.5) * period_s; }

}  // namespace

const char* toString(Fault f) {
  switch (f) {
    case Fault::None: return "none";
    case Fault::ForceLimit: return "force_limit";
    case Fault::ForceRate: return "force_rate";
    case Fault::ForceAboveReference: return "force_above_reference";
    case Fault::ForceStream: return "force_stream";
    case Fault::ForceInconsistent: return "force_inconsistent";
    case Fault::JointStream: return "joint_stream";
    case Fault::JointLimit: return "joint_limit";
    case Fault::JointSpeed: return "joint_speed";
    case Fault::TorqueSaturation: return "torque_saturation";
    case Fault::Workspace: return "workspace";
    case Fault::ImageStream: return "image_stream";
    case Fault::QpFailure: return "qp_failure";
    case Fault::LostContact: return "lost_contact";
    case Fault::OperatorStop: return "operator_stop";
    case Fault::NonFiniteCommand: return "non_finite_command";
    case Fault::Recording: return "recording";
    case Fault::RetractForce: return "retract_force";
  }
  return "?";
}

bool isForceSensorFault(Fault f) { return f == Fault::ForceStream || f == Fault::ForceInconsistent; }

double RetractPlan::forceAt(double t) const {
  if (ramp_s <= 0.0) return 0.0;
  const double u = std::clamp((t - t0) / ramp_s, 0.0, 1.0);
  return std::max(0.0, f0_N * (1.0 - u));
}

void RetractPlan::liftAt(double t, Eigen::Vector3d& p, Eigen::Vector3d& v) const {
  const double u = std::clamp((t - liftStart()) / std::max(lift_s, 1e-6), 0.0, 1.0);
  const math::MinJerk m = math::minJerk(u);
  const double ds = m.ds / std::max(lift_s, 1e-6);
  const Eigen::Vector3d out = -R0.col(2);
  p = p0 + out * (lift_m * m.s);
  v = out * (lift_m * ds);
}

Supervisor::Supervisor(const robot::JointLimits& limits, const SupervisorConfig& cfg)
    : lim_(limits), cfg_(cfg), last_notice_t_(kFaultKinds, -1e18) {}

void Supervisor::raise(double t, Fault f, const std::string& cause) {
  if (isForceSensorFault(f)) force_trusted_ = false;
  if (fault_ == Fault::None) {
    fault_ = f;
    fault_t_ = t;
    events_.push_back({t, f, cause, "retract"});
    return;
  }
  // Later faults: logged once per kind; the retract already runs.
  for (const auto& e : events_)
    if (e.fault == f) return;
  events_.push_back({t, f, cause, "logged (retract already running)"});
}

void Supervisor::describeAction(const std::string& action) {
  for (auto& e : events_) {
    if (e.fault != Fault::None) {
      e.action = action;
      return;
    }
  }
}

void Supervisor::notice(double t, Fault kind, const std::string& cause, const std::string& action) {
  double& last = last_notice_t_[static_cast<std::size_t>(kind)];
  if (t - last < cfg_.notice_interval_s) return;
  last = t;
  events_.push_back({t, Fault::None, cause, action});
}

// ---- joint state ---------------------------------------------------------

const robot::RobotState& Supervisor::screenJointState(double t, const robot::RobotState& s) {
  // Position change against the trapezoid of the velocities since `ref`.
  auto consistent = [&](const robot::RobotState& ref, double t_ref) {
    const double dt = t - t_ref;
    if (dt <= 0.0) return true;
    const robot::VecN predicted = ref.q + 0.5 * (ref.qd + s.qd) * dt;
    return ((s.q - predicted).array().abs() <= cfg_.joint_consistency_rad).all();
  };
  const char* why = nullptr;
  if (!s.q.allFinite() || !s.qd.allFinite()) {
    why = "joint state not finite";
    raw_consistent_run_ = 0;
  } else if ((s.q.array() < lim_.q_min_rad.array() - cfg_.joint_implausible_margin_rad).any() ||
             (s.q.array() > lim_.q_max_rad.array() + cfg_.joint_implausible_margin_rad).any() ||
             (s.qd.array().abs() > 2.0 * lim_.qd_max_rad_per_s.array()).any()) {
    why = "joint state out of range";
    raw_consistent_run_ = 0;
  } else {
    // Consistent with the last good state, or (after a gap) the stream is
    // self-consistent again for a few samples: resynchronised.
    raw_consistent_run_ = (have_raw_ && consistent(joint_prev_raw_, joint_prev_raw_t_)) ? raw_consistent_run_ + 1 : 0;
    if (have_joint_ && !consistent(joint_good_, joint_good_t_) && raw_consistent_run_ < cfg_.joint_resync_samples) {
      why = "joint positions inconsistent with the joint velocities";
    }
    have_raw_ = true;
  }
  if (why == nullptr) {
    // A still arm may report the same state again; a moving one cannot.
    const bool frozen = have_joint_ && s.q == joint_good_.q && s.qd == joint_good_.qd &&
                        s.qd.cwiseAbs().maxCoeff() > cfg_.joint_frozen_min_speed_rad_per_s;
    if (!frozen || !have_joint_) joint_change_t_ = t;
    joint_prev_raw_ = s;
    joint_prev_raw_t_ = t;
    joint_good_ = s;
    joint_good_t_ = t;
    have_joint_ = true;
    if (stale(t - joint_change_t_, cfg_.stale_periods, cfg_.joint_period_s)) {
      raise(t, Fault::JointStream, "joint state frozen (unchanged for more than 3 periods while moving)");
    }
    return joint_good_;
  }
  ++rejected_joint_;
  if (s.q.allFinite() && s.qd.allFinite()) {
    joint_prev_raw_ = s;
    joint_prev_raw_t_ = t;
  }
  if (!have_joint_) {
    raise(t, Fault::JointStream, std::string(why) + " (no valid joint state yet)");
    return joint_good_;
  }
  if (stale(t - joint_good_t_, cfg_.stale_periods, cfg_.joint_period_s)) {
    raise(t, Fault::JointStream, std::string(why) + " for more than 3 periods");
  } else {
    notice(t, Fault::JointStream, why, "state rejected, last good one used");
  }
  return joint_good_;
}

bool Supervisor::jointStateValid(double t) const {
  return have_joint_ && !stale(t - joint_good_t_, cfg_.stale_periods, cfg_.joint_period_s);
}

// ---- force ---------------------------------------------------------------

bool Supervisor::screenForceSample(double t, double arrival_s, double f, bool valid, double ref) {
  std::string why;
  if (!valid || !std::isfinite(f) || !std::isfinite(arrival_s)) {
    why = "F/T sample not valid (NaN/inf)";
  } else if (std::abs(f) > cfg_.force_implausible_N) {
    why = fmt("F/T reading %.0f N implausible: sensor fault", f);
  } else if (arrival_s <= last_force_arrival_) {
    why = "F/T sample repeated (stale time stamp)";
  } else if (stale(t - arrival_s, cfg_.stale_periods, cfg_.ft_period_s)) {
    why = fmt("F/T sample %.0f ms old", (t - arrival_s) * 1e3);
  } else if (have_force_ && std::abs(f - last_force_) > cfg_.force_max_step_N) {
    why = fmt("F/T jump of %.0f N in one sample: spike", f - last_force_);
  }
  if (!why.empty()) {
    ++rejected_force_;
    notice(t, Fault::ForceStream, why, "sample discarded, last good one held");
    return false;
  }
  have_force_ = true;
  last_force_ = f;
  last_force_t_ = t;
  last_force_arrival_ = arrival_s;

  // Hard limit.
  above_limit_ = f > cfg_.force_limit_N ? above_limit_ + 1 : 0;
  if (above_limit_ >= cfg_.force_limit_samples) raise(t, Fault::ForceLimit, fmt("force %.1f N above the %.0f N limit", f, cfg_.force_limit_N));
  // Rate of rise, over the window of accepted samples.
  recent_.emplace_back(arrival_s, f);
  while (recent_.size() > 2 && arrival_s - recent_[1].first >= cfg_.force_rate_window_s) recent_.erase(recent_.begin());
  const double span = arrival_s - recent_.front().first;
  if (span >= 0.9 * cfg_.force_rate_window_s) {
    const double rate = (f - recent_.front().second) / span;
    const double rate_limit = sweeping_ ? cfg_.force_rate_limit_sweep_N_per_s : cfg_.force_rate_limit_N_per_s;
    const double margin = sweeping_ ? cfg_.force_rate_above_ref_sweep_N : cfg_.force_rate_above_ref_N;
    if (rate > rate_limit && f > ref + margin) {
      raise(t, Fault::ForceRate, fmt("force rising at %.0f N/s (%.1f N)", rate, f));
    }
  }
  // Above the reference for too long.
  if (f > ref + cfg_.force_above_ref_N) {
    if (above_ref_since_ < 0.0) above_ref_since_ = t;
    if (t - above_ref_since_ > cfg_.force_above_ref_time_s) {
      raise(t, Fault::ForceAboveReference, fmt("force %.1f N above the reference %.1f N for too long", f, ref));
    }
  } else {
    above_ref_since_ = -1.0;
  }
  return true;
}

void Supervisor::checkContact(double t, double sensed, double ref, bool sweeping) {
  (void)ref;
  sweeping_ = sweeping;
  if (sweeping && sensed < cfg_.lost_contact_N) {
    if (low_force_since_ < 0.0) low_force_since_ = t;
    if (t - low_force_since_ > cfg_.lost_contact_time_s) raise(t, Fault::LostContact, fmt("contact lost (force %.2f N)", sensed));
  } else {
    low_force_since_ = -1.0;
  }
}

void Supervisor::checkForceEstimate(double t, double estimate, double ref) {
  if (!cfg_.check_force_estimate || !std::isfinite(estimate)) {
    fast_force_ = std::numeric_limits<double>::quiet_NaN();
    recent_fast_.clear();
    estimate_above_limit_since_ = -1.0;
    return;
  }
  // Rate of the estimate over the window.
  recent_fast_.emplace_back(t, estimate);
  while (recent_fast_.size() > 2 && t - recent_fast_[1].first >= cfg_.estimate_rate_window_s) recent_fast_.erase(recent_fast_.begin());
  const double span = t - recent_fast_.front().first;
  const bool rate_known = span >= 0.9 * cfg_.estimate_rate_window_s;
  const double rate = rate_known ? (estimate - recent_fast_.front().second) / span : 0.0;
  // Offset to the F/T: learnt while the force is steady (where the F/T's lag
  // does not matter) and the F/T trusted; held otherwise.
  if (have_force_ && force_trusted_ && (!have_offset_ || (rate_known && std::abs(rate) < cfg_.estimate_steady_rate_N_per_s))) {
    const double a = have_offset_ ? 1.0 - std::exp(-std::max(0.0, t - estimate_t_) / cfg_.estimate_offset_filter_s) : 1.0;
    estimate_offset_ += a * (last_force_ - estimate - estimate_offset_);
    have_offset_ = true;
  }
  estimate_t_ = t;
  if (!have_offset_) return;
  const double f = estimate + estimate_offset_;
  fast_force_ = f;

  if (f > cfg_.force_limit_N) {
    if (estimate_above_limit_since_ < 0.0) estimate_above_limit_since_ = t;
    if (t - estimate_above_limit_since_ >= cfg_.estimate_limit_time_s) {
      raise(t, Fault::ForceLimit, fmt("force %.1f N (from the joint torques) above the %.0f N limit", f, cfg_.force_limit_N));
    }
  } else {
    estimate_above_limit_since_ = -1.0;
  }
  if (rate > cfg_.estimate_rate_limit_N_per_s && f > ref + cfg_.estimate_rate_above_ref_N) {
    raise(t, Fault::ForceRate, fmt("force rising at %.0f N/s (%.1f N, from the joint torques)", rate, f));
  }
}

void Supervisor::checkForceConsistency(double t, double sensed, double applied, bool calibrate, bool armed) {
  if (!cfg_.check_force_consistency || !std::isfinite(sensed) || !std::isfinite(applied)) return;
  if (!cons_init_) {
    cons_sensed_ = sensed;
    cons_applied_ = applied;
    cons_t_ = t;
    cons_init_ = true;
  }
  const double a = 1.0 - std::exp(-std::max(0.0, t - cons_t_) / cfg_.consistency_filter_s);
  cons_t_ = t;
  cons_sensed_ += a * (sensed - cons_sensed_);
  cons_applied_ += a * (applied - cons_applied_);
  const double d = cons_applied_ - cons_sensed_;
  if (calibrate) {
    baseline_sum_ += d;
    ++baseline_n_;
  }
  if (!armed || baseline_n_ == 0) {
    cons_bad_since_ = -1.0;
    return;
  }
  const double drift = d - baseline_sum_ / static_cast<double>(baseline_n_);
  if (std::abs(drift) > cfg_.consistency_tolerance_N) {
    if (cons_bad_since_ < 0.0) cons_bad_since_ = t;
    if (t - cons_bad_since_ > cfg_.consistency_time_s) {
      raise(t, Fault::ForceInconsistent,
            fmt("F/T disagrees with the force from the joint torques by %.1f N (sensor bias drift?), that force %.1f N", drift, cons_applied_));
    }
  } else {
    cons_bad_since_ = -1.0;
  }
}

// ---- per period ------------------------------------------------------------

void Supervisor::expectImages(bool on, double t) {
  if (on && !expect_images_) image_good_t_ = t;
  expect_images_ = on;
}

bool Supervisor::screenImage(double t, bool received, bool detected, double offset_m, double confidence) {
  const char* why = nullptr;
  if (!received) {
    why = "image missing";
  } else if (detected && (!std::isfinite(offset_m) || !std::isfinite(confidence) || std::abs(offset_m) > cfg_.image_max_offset_m ||
                          confidence < 0.0 || confidence > 1.0)) {
    why = "image detection out of range";
  }
  if (why == nullptr) {
    image_good_t_ = t;
    return true;
  }
  notice(t, Fault::ImageStream, why, "frame ignored, last lateral estimate held");
  return false;
}

void Supervisor::checkPeriod(double t, const Eigen::Vector3d& p_E) {
  if (expect_force_ && expect_force_since_ < 0.0) expect_force_since_ = t;
  if (expect_force_ && have_force_ && stale(t - last_force_t_, cfg_.stale_periods, cfg_.ft_period_s)) {
    raise(t, Fault::ForceStream, fmt("F/T: no valid sample for %.0f ms", (t - last_force_t_) * 1e3));
  }
  if (expect_force_ && !have_force_ && t - expect_force_since_ > cfg_.first_force_sample_s) {
    raise(t, Fault::ForceStream, fmt("F/T: no valid sample in the %.0f ms since the start", (t - expect_force_since_) * 1e3));
  }
  if (expect_images_ && stale(t - image_good_t_, cfg_.stale_periods, cfg_.image_period_s)) {
    raise(t, Fault::ImageStream, fmt("images: no usable frame for %.0f ms", (t - image_good_t_) * 1e3));
  }
  if (have_joint_) {
    const robot::VecN& q = joint_good_.q;
    for (int i = 0; i < robot::kDof; ++i) {
      if (q[i] < lim_.q_min_rad[i] + cfg_.joint_limit_margin_rad || q[i] > lim_.q_max_rad[i] - cfg_.joint_limit_margin_rad) {
        raise(t, Fault::JointLimit, "joint " + std::to_string(i + 1) + fmt(" at %.3f rad, near its limit", q[i]));
      }
      if (std::abs(joint_good_.qd[i]) > cfg_.joint_speed_fraction * lim_.qd_max_rad_per_s[i]) {
        raise(t, Fault::JointSpeed, "joint " + std::to_string(i + 1) + fmt(" at %.2f rad/s, too fast", joint_good_.qd[i]));
      }
    }
  }
  const Eigen::Vector3d& lo = cfg_.workspace_min;
  const Eigen::Vector3d& hi = cfg_.workspace_max;
  if ((lo.array() <= hi.array()).all() && p_E.allFinite() && ((p_E.array() < lo.array()).any() || (p_E.array() > hi.array()).any())) {
    raise(t, Fault::Workspace, fmt("probe outside the workspace box (z %.3f m, x %.3f m)", p_E.z(), p_E.x()));
  }
}

bool Supervisor::checkQp(double t, QpStatus status) {
  if (status == QpStatus::Optimal) {
    qp_fail_run_ = 0;
    return true;
  }
  ++qp_fail_run_;
  if (qp_fail_run_ > cfg_.max_qp_failures) {
    raise(t, Fault::QpFailure, std::string("QP ") + toString(status) + " on " + std::to_string(qp_fail_run_) + " consecutive steps");
  } else {
    notice(t, Fault::QpFailure, std::string("QP ") + toString(status), "QP-free hold command for this step");
  }
  return false;
}

void Supervisor::operatorStop(double t, const std::string& source) { raise(t, Fault::OperatorStop, "operator stop (" + source + ")"); }

// ---- commands --------------------------------------------------------------

double Supervisor::limitForceReference(double t, double f_ref, double sensed_N) {
  double f = std::isfinite(f_ref) ? std::clamp(f_ref, 0.0, cfg_.force_limit_N) : 0.0;
  const double dt = ref_t_ < 0.0 ? 0.0 : std::max(0.0, t - ref_t_);
  ref_t_ = t;
  if (f > ref_out_) {
    // Rising: at most at the slew rate, except up to the force already sensed
    // (a reference there does not ask the arm to push harder).
    const double allowed = std::max(ref_out_ + cfg_.reference_rate_N_per_s * dt, std::isfinite(sensed_N) ? sensed_N : 0.0);
    f = std::min(f, allowed);
  }
  ref_out_ = f;
  return f;
}

robot::VecN Supervisor::holdTorque(const robot::VecN& h, const robot::VecN& qd) const {
  const robot::VecN tau = h - cfg_.hold_damping_Nm_s * qd;
  return tau.cwiseMax(-lim_.tau_max_Nm).cwiseMin(lim_.tau_max_Nm);
}

robot::VecN Supervisor::sanitizeTorque(double t, const robot::VecN& tau, const robot::VecN& hold) {
  robot::VecN out = tau;
  if (!out.allFinite()) {
    ++sanitized_;
    raise(t, Fault::NonFiniteCommand, "non-finite torque command");
    out = hold.allFinite() ? hold : last_good_tau_;
  }
  const robot::VecN clamped = out.cwiseMax(-lim_.tau_max_Nm).cwiseMin(lim_.tau_max_Nm);
  if ((clamped.array() != out.array()).any()) {
    if (saturated_since_ < 0.0) saturated_since_ = t;
    if (t - saturated_since_ > cfg_.torque_saturation_time_s) raise(t, Fault::TorqueSaturation, "torque commands at the limit");
  } else {
    saturated_since_ = -1.0;
  }
  last_good_tau_ = clamped;
  return clamped;
}

robot::VecN Supervisor::sanitizeVelocity(double t, const robot::VecN& qd, const robot::VecN& q) {
  robot::VecN out = qd;
  if (!out.allFinite()) {
    ++sanitized_;
    raise(t, Fault::NonFiniteCommand, "non-finite velocity command");
    out.setZero();
  }
  out = out.cwiseMax(-lim_.qd_max_rad_per_s).cwiseMin(lim_.qd_max_rad_per_s);
  if (q.allFinite()) {
    for (int i = 0; i < robot::kDof; ++i) {
      if (q[i] < lim_.q_min_rad[i] + cfg_.joint_limit_margin_rad && out[i] < 0.0) out[i] = 0.0;
      if (q[i] > lim_.q_max_rad[i] - cfg_.joint_limit_margin_rad && out[i] > 0.0) out[i] = 0.0;
    }
  }
  return out;
}

robot::VecN Supervisor::liftVelocity(const robot::Mat6N& J, const Eigen::Vector3d& v_lin) {
  Eigen::Matrix<double, 6, 1> twist;
  twist << v_lin, Eigen::Vector3d::Zero();
  const double lambda2 = 1e-4;
  const Eigen::Matrix<double, 6, 6> JJt = J * J.transpose() + lambda2 * Eigen::Matrix<double, 6, 6>::Identity();
  const robot::VecN qd = J.transpose() * JJt.ldlt().solve(twist);
  return qd.allFinite() ? qd : robot::VecN::Zero();
}

RetractPlan Supervisor::planRetract(double t, const Eigen::Vector3d& p_E, const Eigen::Matrix3d& R_E, double applied,
                                    bool in_contact) const {
  RetractPlan r;
  r.t0 = t;
  r.p0 = p_E;
  r.R0 = R_E;
  r.f0_N = in_contact && std::isfinite(applied) ? std::clamp(applied, 0.0, cfg_.force_limit_N) : 0.0;
  const bool overload = fault_ == Fault::ForceLimit || fault_ == Fault::ForceRate || fault_ == Fault::ForceAboveReference;
  const double rate = overload ? cfg_.retract_overload_rate_N_per_s : cfg_.retract_force_rate_N_per_s;
  r.ramp_s = in_contact ? std::max(0.01, r.f0_N / rate) : 0.0;
  r.lift_m = cfg_.retract_m;
  r.lift_s = cfg_.retract_time_s;
  return r;
}

}  // namespace sonospine::control
