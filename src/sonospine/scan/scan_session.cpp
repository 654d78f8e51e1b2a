#include "sonospine/scan/scan_session.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <stdexcept>
#include <string>

#include <mujoco/mujoco.h>

#include "sonospine/math/so3.hpp"

namespace sonospine::scan {

const char* phaseName(Phase p) {
  switch (p) {
    case Phase::Approach: return "approach";
    case Phase::Tare: return "tare";
    case Phase::Descend: return "descend";
    case Phase::Settle: return "settle";
    case Phase::Sweep: return "sweep";
    case Phase::Release: return "release";
    case Phase::Retract: return "retract";
    case Phase::Done: return "done";
  }
  return "?";
}

control::ImpedanceGains gainsAt(const lfd::ImpedanceSchedule& schedule, double progress,
                                const control::ImpedanceGains& base) {
  const lfd::ImpedanceGains g = schedule.at(progress);
  control::ImpedanceGains out = base;
  out.kp_position.topLeftCorner<2, 2>() = g.kp_position;
  out.kd_position.topLeftCorner<2, 2>() = g.kd_position;
  out.kp_orientation = g.kp_orientation;
  out.kd_orientation = g.kd_orientation;
  return out;
}

namespace {

/// Least-squares slope of force against indentation, accumulated sample by sample.
class StiffnessFit {
 public:
  void add(double depth_m, double force_N) {
    ++n_;
    sx_ += depth_m;
    sy_ += force_N;
    sxx_ += depth_m * depth_m;
    sxy_ += depth_m * force_N;
    f_lo_ = std::min(f_lo_, force_N);
    f_hi_ = std::max(f_hi_, force_N);
  }
  /// N/m; 0 until the samples span min_span_N of force with a positive slope.
  double slope(double min_span_N) const {
    if (n_ < 10 || f_hi_ - f_lo_ < min_span_N) return 0.0;
    const double var = sxx_ - sx_ * sx_ / n_;
    if (!(var > 0.0)) return 0.0;
    const double k = (sxy_ - sx_ * sy_ / n_) / var;
    return k > 0.0 && std::isfinite(k) ? k : 0.0;
  }

 private:
  double n_ = 0, sx_ = 0, sy_ = 0, sxx_ = 0, sxy_ = 0;
  double f_lo_ = 1e300, f_hi_ = -1e300;
};

}  // namespace

ScanSession::ScanSession(const robot::RobotModel& model, ScanIo& io, const ScanPlanner& planner,
                         const lfd::ImpedanceSchedule& schedule, const ScanSessionConfig& cfg)
    : model_(model), io_(io), planner_(planner), schedule_(schedule), cfg_(cfg) {
  if (!(cfg.lateral_filter_s > 0.0) || !(cfg.lateral_integral_s > 0.0) || !(cfg.lateral_integral_max_m >= 0.0) ||
      !(cfg.max_lateral_correction_m >= 0.0)) {
    throw std::invalid_argument(
        "ScanSessionConfig: lateral_filter_s and lateral_integral_s must be positive, lateral_integral_max_m and "
        "max_lateral_correction_m at least 0");
  }
}

namespace {

using Clock = std::chrono::steady_clock;
using Eigen::Matrix3d;
using Eigen::Vector3d;

/// Min-jerk interpolation s(u), s'(u) for u in [0, 1].
void minJerk(double u, double& s, double& ds) {
  u = std::clamp(u, 0.0, 1.0);
  s = u * u * u * (10 - 15 * u + 6 * u * u);
  ds = 30 * u * u * (1 - 2 * u + u * u);
}

/// A Cartesian move of frame E from (p0, R0) to (p1, R1) over T seconds.
struct PoseMove {
  Vector3d p0, p1;
  Matrix3d R0, R1;
  double t0 = 0, T = 1;
  control::TaskReferences at(double t, double force_N) const {
    double s, ds;
    minJerk((t - t0) / T, s, ds);
    ds /= T;
    const Vector3d w_body = math::logSO3(R0.transpose() * R1);
    control::TaskReferences r;
    r.p = p0 + s * (p1 - p0);
    r.pd = ds * (p1 - p0);
    r.R = R0 * math::expSO3(s * w_body);
    r.w = ds * (R0 * w_body);
    r.force_N = force_N;
    return r;
  }
  bool done(double t) const { return t >= t0 + T; }
};

double median(std::vector<float>& v) {
  if (v.empty()) return 0.0;
  std::nth_element(v.begin(), v.begin() + static_cast<long>(v.size() / 2), v.end());
  return v[v.size() / 2];
}
double quantile(std::vector<float>& v, double q) {
  if (v.empty()) return 0.0;
  const auto k = static_cast<long>(std::min<double>(static_cast<double>(v.size()) - 1, q * static_cast<double>(v.size())));
  std::nth_element(v.begin(), v.begin() + k, v.end());
  return v[static_cast<std::size_t>(k)];
}

struct ErrorStats {
  double sum2 = 0, max_abs = 0;
  long n = 0;
  void add(double e) {
    sum2 += e * e;
    max_abs = std::max(max_abs, std::abs(e));
    ++n;
  }
  double rms() const { return n ? std::sqrt(sum2 / static_cast<double>(n)) : 0.0; }
};

}  // namespace

ScanResult ScanSession::run(const ImageCallback& on_image, const ProgressCallback& on_progress) {
  SessionHooks hooks;
  hooks.on_image = on_image;
  hooks.on_progress = on_progress;
  return run(hooks);
}

namespace {

/// The joint friction the observer subtracts: velocity mode, the arm's servo
/// overcomes the description's (MJCF frictionloss); torque mode, the share a
/// torque-controlled drive leaves after compensating its own.
control::ContactForceObserverConfig observerConfig(const ScanSessionConfig& cfg, const robot::RobotModel& model) {
  control::ContactForceObserverConfig c = cfg.force_observer;
  if (c.friction_Nm.isZero()) {
    const double share = cfg.mode == control::ActuationMode::Velocity ? 1.0 : cfg.torque_drive_friction_share;
    for (int i = 0; i < robot::kDof && i < model.mj()->nv; ++i) c.friction_Nm[i] = share * model.mj()->dof_frictionloss[i];
  }
  return c;
}

/// The supervisor's settings for this scan: limits capped by the session's,
/// the workspace box from the path unless given.
control::SupervisorConfig supervisorConfig(const ScanSessionConfig& cfg, const ScanPath& path, const Vector3d& p_start,
                                           double dt) {
  control::SupervisorConfig s = cfg.safety;
  s.force_limit_N = std::min(s.force_limit_N, cfg.force_max_N);
  s.image_period_s = cfg.image_period_s;
  s.joint_period_s = std::max(s.joint_period_s, dt);
  s.retract_m = cfg.retract_m;
  if ((s.workspace_min.array() > s.workspace_max.array()).any()) {
    Vector3d lo = Vector3d::Constant(1e9), hi = Vector3d::Constant(-1e9);
    for (const PathStation& st : path.stations()) {
      lo = lo.cwiseMin(st.point);
      hi = hi.cwiseMax(st.point);
    }
    lo -= Vector3d(cfg.workspace_margin_m, cfg.workspace_margin_m, cfg.workspace_below_m);
    hi += Vector3d(cfg.workspace_margin_m, cfg.workspace_margin_m, cfg.workspace_above_m);
    s.workspace_min = lo.cwiseMin(p_start - Vector3d::Constant(0.02));
    s.workspace_max = hi.cwiseMax(p_start + Vector3d::Constant(0.02));
  }
  return s;
}

std::string describe(const control::RetractPlan& r) {
  char buf[200];
  if (r.ramp_s > 0.0) {
    std::snprintf(buf, sizeof buf, "stop the sweep; force reference %.1f -> 0 N in %.2f s; lift %.0f mm along -z_E in %.1f s; hold",
                  r.f0_N, r.ramp_s, r.lift_m * 1e3, r.lift_s);
  } else {
    std::snprintf(buf, sizeof buf, "stop; lift %.0f mm along -z_E in %.1f s; hold", r.lift_m * 1e3, r.lift_s);
  }
  return buf;
}

}  // namespace

ScanResult ScanSession::run(const SessionHooks& hooks) {
  ScanResult result;
  ScanFigures& fig = result.figures;
  const double dt = io_.controlPeriod_s();
  const bool torque_mode = cfg_.mode == control::ActuationMode::Torque;
  stop_.store(false);

  robot::RobotState state = io_.jointState();
  robot::RobotWorkspace ws(model_);
  robot::RobotTerms terms;
  robot::updateRobotTerms(model_, state, ws, terms);

  control::Supervisor sup(model_.limits(), supervisorConfig(cfg_, planner_.path(), terms.p_E, dt));
  const double force_limit_N = sup.config().force_limit_N;

  control::ControllerConfig free_cfg;
  free_cfg.dt_s = dt;
  free_cfg.velocity.control_period_s = dt;  // the command integrator runs at the back-end's rate (4 ms on the xArm)
  free_cfg.qp.contact = control::ContactType::None;
  free_cfg.qp.mode = cfg_.mode;
  free_cfg.qp.weights = cfg_.weights;
  free_cfg.qp.force_max_N = force_limit_N;
  control::ControllerConfig contact_cfg = free_cfg;
  contact_cfg.qp.contact = control::ContactType::NormalPoint;
  control::Controller free_ctl(model_, free_cfg);
  control::Controller contact_ctl(model_, contact_cfg);
  io_.setMode(cfg_.mode);
  free_ctl.reset(state);

  const control::TaskReferences hover = planner_.approachReference(cfg_.hover_m);
  PoseMove move{terms.p_E, hover.p, terms.R_E, hover.R, io_.time(), cfg_.approach_time_s};
  const PathStation start = planner_.path().at(0.0);
  const double f_d = planner_.config().force_N;
  const double sweep_T = std::min(planner_.sweepDuration_s(), cfg_.sweep_limit_s.value_or(1e18));
  fig.sweep_duration_s = sweep_T;
  fig.sweep_length_m = sweep_T * planner_.config().speed_m_per_s;

  Phase phase = Phase::Approach;
  double phase_t0 = io_.time();
  control::Controller* ctl = &free_ctl;
  control::TaskReferences ref = move.at(io_.time(), 0.0);
  control::ImpedanceGains base_gains = cfg_.base_gains;  // the admittance is rescheduled at contact
  StiffnessFit stiffness;
  control::ImpedanceGains gains = gainsAt(schedule_, 0.0, base_gains);
  gains.kp_posture.setZero();

  // Force sensing: screened by the supervisor, tared, low-pass filtered normal force.
  double f_raw = 0.0, f_filt = 0.0, tare_sum = 0.0, tare_offset = 0.0;
  int tare_n = 0, above = 0;
  bool have_force = false;
  const double alpha_per_s = 2.0 * M_PI * cfg_.force_filter_hz;
  double last_sample_t = io_.time();

  double f_ref = 0.0, ramp_from = 0.0, settled_since = -1.0, sweep_t0 = 0.0;
  const ScanPath& path = planner_.path();
  SpineLineTracker spine_line(path.alongBody(), path.acrossBody(), cfg_.spine_line);
  double lateral = 0.0, lateral_integral = 0.0, next_image_t = 0.0, next_log_t = io_.time(), next_progress_t = io_.time();
  double last_offset_mm = 0.0, last_conf = 0.0;
  Vector3d hold_p = hover.p;
  Matrix3d hold_R = hover.R;
  ErrorStats force_err, sensor_err, lateral_err, orient_err, centre_err;
  long frames_detected = 0;
  std::vector<float> step_us, qp_us;
  step_us.reserve(1 << 18);
  qp_us.reserve(1 << 18);
  double image_wall_s = 0.0;
  const auto wall0 = Clock::now();
  const double t_start = io_.time();

  // Safe stop after a fault.
  bool aborting = false, stop_seen = false, plan_lift = false;
  double lift_blocked_since = -1.0;  // velocity-mode abort: since when the lift has waited for a valid joint state
  control::RetractPlan plan;
  double applied_force_N = 0.0;  // what the arm applies: the QP's contact force (torque mode)
  robot::VecN qd_hold = robot::VecN::Zero();
  control::ContactForceObserver observer(model_, observerConfig(cfg_, model_));
  double estimate_tare = 0.0, estimate_tare_sum = 0.0;  // the observer's reading in free space (Tare), like the F/T's
  int estimate_tare_n = 0;

  auto enter = [&](Phase p) {
    phase = p;
    phase_t0 = io_.time();
    if (hooks.on_phase) hooks.on_phase(p, phase_t0);
  };
  if (hooks.on_phase) hooks.on_phase(phase, phase_t0);

  // Retract from the current pose: ramp the force to 0 when in contact (torque
  // mode always: the ramp is open loop; velocity mode only with a usable
  // F/T, the admittance needs it), then lift along -z_E.
  auto startAbort = [&](double t) -> std::string {
    aborting = true;
    fig.aborted = true;
    // Already lifting off: that retract is the safe action; keep it.
    if (phase == Phase::Retract) return "continue the retract; hold";
    const bool in_contact = ctl == &contact_ctl;
    const double f0 = torque_mode ? std::min(f_ref, applied_force_N) : f_ref;
    plan = sup.planRetract(t, terms.p_E, terms.R_E, f0, in_contact && (torque_mode || sup.forceTrusted()));
    plan.lift_s = cfg_.safety.retract_time_s;
    if (plan.ramp_s > 0.0) {
      hold_p = terms.p_E;
      hold_R = terms.R_E;
      enter(Phase::Release);
    } else {
      ctl = &free_ctl;
      free_ctl.reset(state);
      plan_lift = true;
      enter(Phase::Retract);
    }
    return describe(plan);
  };

  while (phase != Phase::Done) {
    const double t = io_.time();
    state = sup.screenJointState(t, io_.jointState());
    const bool joint_ok = sup.jointStateValid(t);  // false: the pose is unknown, hold only
    const bool contact_phase = phase == Phase::Settle || phase == Phase::Sweep || phase == Phase::Release;
    // The force the watchdogs judge against: the reference, except in the
    // scan's own release, where the force follows the falling reference with
    // the loop's lag (soft tissue in velocity mode): the level it fell from.
    const double watch_ref = !contact_phase ? 0.0 : (phase == Phase::Release && !aborting ? f_d : f_ref);

    sup.expectForce(true);
    if (auto s = io_.takeForceSample()) {
      if (sup.screenForceSample(t, s->arrival_s, s->force_N - tare_offset, s->valid, watch_ref)) {
        f_raw = s->force_N;
        const double h = std::max(1e-4, s->arrival_s - last_sample_t);
        last_sample_t = s->arrival_s;
        const double a = 1.0 - std::exp(-alpha_per_s * h);
        f_filt = have_force ? f_filt + a * (f_raw - f_filt) : f_raw;
        have_force = true;
        if (phase == Phase::Tare) {
          tare_sum += f_raw;
          ++tare_n;
        }
        const double f_meas = f_filt - tare_offset;
        above = (phase == Phase::Descend && f_meas > cfg_.contact_threshold_N) ? above + 1 : 0;
        if (phase == Phase::Sweep && t - sweep_t0 > 0.0) sensor_err.add(f_meas - f_ref);
        fig.sensor_max_N = std::max(fig.sensor_max_N, f_meas);
      }
    }
    const double f_meas = f_filt - tare_offset;

    // Watchdogs of this period.
    sup.checkPeriod(t, terms.p_E);
    sup.checkContact(t, f_meas, f_ref, phase == Phase::Sweep && !aborting);
    if (!stop_seen && (stop_.load() || (hooks.stop_requested && hooks.stop_requested(t)))) {
      stop_seen = true;
      sup.operatorStop(t, stop_.load() ? "stop command" : "stop request");
    }
    std::string abort_action;
    if (sup.faulted() && !aborting) abort_action = startAbort(t);

    // Phase logic and references.
    switch (phase) {
      case Phase::Approach:
        ref = move.at(t, 0.0);
        if (move.done(t)) enter(Phase::Tare);
        break;
      case Phase::Tare:
        ref = move.at(t, 0.0);
        if (t - phase_t0 >= cfg_.tare_time_s) {
          tare_offset = tare_n ? tare_sum / tare_n : 0.0;
          estimate_tare = estimate_tare_n ? estimate_tare_sum / estimate_tare_n : 0.0;
          enter(Phase::Descend);
        }
        break;
      case Phase::Descend: {
        ref = move.at(t, 0.0);
        ref.p = hover.p - start.normal_out * cfg_.descent_speed_m_per_s * (t - phase_t0);
        ref.pd = -start.normal_out * cfg_.descent_speed_m_per_s;
        if (above >= cfg_.contact_samples) {
          ctl = &contact_ctl;
          contact_ctl.reset(state);
          ramp_from = std::max(0.0, f_meas);
          hold_p = terms.p_E;
          enter(Phase::Settle);
        } else if (t - phase_t0 > 10.0) {
          result.figures.events.push_back({t - t_start, "no contact within 10 s of descent", "retract"});
          fig.aborted = true;
          enter(Phase::Retract);
          move = PoseMove{terms.p_E, terms.p_E + start.normal_out * cfg_.retract_m, terms.R_E, terms.R_E, t,
                          cfg_.retract_time_s};
        }
        break;
      }
      case Phase::Settle:
        f_ref = std::min(f_d, ramp_from + cfg_.force_ramp_N_per_s * (t - phase_t0));
        if (have_force && sup.forceTrusted()) {
          stiffness.add((hold_p - terms.p_E).dot(start.normal_out), f_meas);
          const double k_N_per_m = stiffness.slope(cfg_.stiffness_min_span_N);
          if (k_N_per_m > 0.0) {
            fig.contact_stiffness_N_per_mm = 1e-3 * k_N_per_m;
            if (!torque_mode && cfg_.admittance_loop_gain_per_s > 0.0) {
              base_gains.admittance_m_per_s_per_N =
                  std::clamp(cfg_.admittance_loop_gain_per_s / k_N_per_m, cfg_.admittance_min_m_per_s_per_N,
                             cfg_.admittance_max_m_per_s_per_N);
              gains.admittance_m_per_s_per_N = base_gains.admittance_m_per_s_per_N;
            }
          }
        }
        fig.admittance_m_per_s_per_N = base_gains.admittance_m_per_s_per_N;
        ref = planner_.sweepReference(0.0, 0.0);
        ref.p = hold_p;
        ref.pd.setZero();
        ref.force_N = f_ref;
        if (f_ref >= f_d && std::abs(f_meas - f_d) < cfg_.settle_tolerance_N) {
          if (settled_since < 0) settled_since = t;
        } else {
          settled_since = -1.0;
        }
        if ((settled_since >= 0 && t - settled_since >= cfg_.settle_time_s) || t - phase_t0 > cfg_.settle_timeout_s) {
          if (t - phase_t0 > cfg_.settle_timeout_s) result.figures.events.push_back({t - t_start, "force did not settle", "sweep anyway"});
          sweep_t0 = t;
          next_image_t = t;
          enter(Phase::Sweep);
        }
        break;
      case Phase::Sweep: {
        const double ts = t - sweep_t0;
        const double progress = std::clamp(ts / sweep_T, 0.0, 1.0);
        // Laterally the reference goes to the spinous process estimated from
        // the detections (smoothed over lateral_filter_s), plus the integral of
        // the lateral tracking error (the skin's slope pushes the probe sideways).
        ref = planner_.sweepReference(ts, 0.0);
        const Eigen::Vector3d midline = ref.p, across = ref.R.col(0);
        if (const std::optional<double> goal = spine_line.offsetAt(midline, across)) {
          const double bounded = std::clamp(*goal, -cfg_.max_lateral_correction_m, cfg_.max_lateral_correction_m);
          lateral += (1.0 - std::exp(-dt / cfg_.lateral_filter_s)) * (bounded - lateral);
        }
        lateral_integral = std::clamp(
            lateral_integral + dt / cfg_.lateral_integral_s * (lateral - (terms.p_E - midline).dot(across)),
            -cfg_.lateral_integral_max_m, cfg_.lateral_integral_max_m);
        ref.p += (lateral + lateral_integral) * across;
        gains = gainsAt(schedule_, progress, base_gains);
        gains.kp_posture.setZero();
        f_ref = f_d;
        if (hooks.on_image && t >= next_image_t) {
          next_image_t += cfg_.image_period_s;
          const auto w0 = Clock::now();
          const std::optional<FrameObservation> obs = hooks.on_image(t, terms.R_E, terms.p_E, f_meas);
          image_wall_s += std::chrono::duration<double>(Clock::now() - w0).count();
          const bool received = !obs || obs->received;
          const bool usable = obs ? sup.screenImage(t, obs->received, obs->detected, obs->lateral_offset_m, obs->confidence)
                                  : sup.screenImage(t, true, false, 0.0, 0.0);
          if (received) ++fig.frames;
          if (obs && usable) {
            last_conf = obs->confidence;
            // The detected process in the world (the image's lateral axis is x_E).
            const Eigen::Vector3d process = terms.p_E + obs->lateral_offset_m * terms.R_E.col(0);
            // A spinous process farther than this from the midline of the back is a
            // false detection (a lamina or transverse process), not a target.
            const bool plausible = std::abs((process - midline).dot(across)) <= cfg_.max_lateral_correction_m;
            if (obs->detected && obs->confidence >= cfg_.min_confidence && plausible) {
              ++frames_detected;
              last_offset_mm = obs->lateral_offset_m * 1e3;
              centre_err.add(last_offset_mm);
              spine_line.add(process);
            }
          }
        }
        if (ts >= sweep_T) {
          hold_p = ref.p;
          hold_R = ref.R;
          enter(Phase::Release);
        }
        break;
      }
      case Phase::Release:
        if (aborting) {
          // Open-loop force ramp: the reference only decreases, no feedback
          // term may add force (torque mode), the admittance may only retract
          // (velocity mode: the measured force is taken as at least the reference).
          f_ref = plan.forceAt(t);
          gains.kp_force = gains.ki_force = gains.kd_force_N_per_m_per_s = 0.0;
          gains.admittance_m_per_s_per_N = cfg_.safety.retract_admittance_m_per_s_per_N;
          gains.admittance_i_m_per_s2_per_N = 0.0;
          gains.admittance_max_speed_m_per_s = cfg_.safety.retract_max_speed_m_per_s;
          gains.admittance_velocity_gain = cfg_.safety.retract_velocity_gain_per_s;
        } else {
          f_ref = std::max(0.0, f_d * (1.0 - (t - phase_t0) / cfg_.release_time_s));
        }
        ref.p = hold_p;
        ref.pd.setZero();
        ref.R = hold_R;
        ref.w.setZero();
        ref.force_N = f_ref;
        // The abort lifts once the ramp is done and the probe is off (the
        // patient pushes it off a floating arm), or the F/T cannot tell.
        if (aborting ? t >= plan.liftStart() && (!sup.forceTrusted() || sup.lastForce() < cfg_.contact_threshold_N ||
                                                 t >= plan.liftStart() + cfg_.safety.retract_float_max_s)
                     : t - phase_t0 >= cfg_.release_time_s) {
          ctl = &free_ctl;
          free_ctl.reset(state);
          if (aborting) {
            plan.t0 = t - plan.ramp_s;  // lift from here, now
            plan.p0 = terms.p_E;
            plan_lift = true;
          }
          move = PoseMove{terms.p_E, terms.p_E - terms.R_E.col(2) * cfg_.retract_m, terms.R_E, terms.R_E, t,
                          cfg_.retract_time_s};
          enter(Phase::Retract);
        }
        break;
      case Phase::Retract:
        if (plan_lift) {
          if (!joint_ok) plan.t0 += dt;  // the lift waits for a valid joint state
          ref = control::TaskReferences{};
          plan.liftAt(t, ref.p, ref.pd);
          // Ratchet: when the probe is further out than the lift, the lift
          // moves out to it, so the reference never pulls towards the patient.
          const Vector3d out_dir = -plan.R0.col(2);
          const double ahead = (terms.p_E - ref.p).dot(out_dir);
          if (ahead > 0.0) {
            plan.p0 += ahead * out_dir;
            ref.p += ahead * out_dir;
          }
          ref.R = plan.R0;
          if (plan.done(t) && t - plan.liftStart() > plan.lift_s + 0.3) enter(Phase::Done);
          if (phase != Phase::Done && !torque_mode && !joint_ok) {
            if (lift_blocked_since < 0) lift_blocked_since = t;
            if (t - lift_blocked_since > cfg_.lift_wait_max_s) {
              char cause[120];
              std::snprintf(cause, sizeof cause, "no valid joint state for %.1f s during the retract (link lost?)", cfg_.lift_wait_max_s);
              fig.events.push_back({t - t_start, cause, "end the scan without the lift; the arm was commanded to stop (velocity deadman)"});
              fig.aborted = true;
              enter(Phase::Done);
            }
          } else {
            lift_blocked_since = -1.0;
          }
        } else {
          ref = move.at(t, 0.0);
          if (move.done(t) && t - phase_t0 > cfg_.retract_time_s + 0.3) enter(Phase::Done);
        }
        break;
      case Phase::Done: break;
    }
    if (phase == Phase::Done) break;
    if (aborting) sup.expectImages(false, t);
    else sup.expectImages(phase == Phase::Sweep && static_cast<bool>(hooks.on_image), t);
    ref.q = state.q;  // posture: joint damping only
    if (phase != Phase::Sweep && phase != Phase::Settle && phase != Phase::Release) ref.force_N = 0.0;
    ref.force_N = sup.limitForceReference(t, ref.force_N, f_meas);

    // Control step.
    const auto c0 = Clock::now();
    const bool contact = ctl == &contact_ctl;
    // During the abort ramp in velocity mode the admittance sees at least the
    // reference, so it can only move the probe away from the patient.
    // (and the newest accepted sample and the fast force, not only the
    // filtered force: no lag).
    const double f_fast = std::isfinite(sup.fastForce()) ? sup.fastForce() : 0.0;
    const double f_ctl =
        !contact ? 0.0 : (aborting && !torque_mode ? std::max({f_meas, sup.lastForce(), f_fast, ref.force_N}) : f_meas);
    const control::ControlOutput& out = ctl->step({state, ref, gains, f_ctl, contact && !aborting});
    step_us.push_back(std::chrono::duration<float, std::micro>(Clock::now() - c0).count());
    qp_us.push_back(static_cast<float>(out.qp_time_us));
    terms = ctl->terms();
    // The contact force from the joint torques of the last period (no F/T lag).
    const std::optional<robot::VecN> tau_drive = io_.jointTorque();
    if (joint_ok && tau_drive && tau_drive->allFinite()) {
      observer.update(terms, state.qd, *tau_drive, dt);
    } else {
      observer.reset();
    }
    const double f_estimate = observer.started() ? observer.normalForce_N() - estimate_tare : std::nan("");
    if (phase == Phase::Tare && observer.started()) {
      estimate_tare_sum += observer.normalForce_N();
      ++estimate_tare_n;
    }
    sup.checkForceEstimate(t, phase > Phase::Tare ? f_estimate : std::nan(""), watch_ref);
    // The F/T against the force the joints feel (a drifting bias).
    if (contact && !aborting && std::isfinite(f_estimate)) {
      sup.checkForceConsistency(t, f_meas, f_estimate, phase == Phase::Settle && settled_since >= 0, phase == Phase::Sweep);
    }
    const control::QpStatus status = (hooks.qp_fault && hooks.qp_fault(t)) ? control::QpStatus::MaxIterations : out.status;
    if (status != control::QpStatus::Optimal) ++fig.qp_failures;
    const bool qp_ok = sup.checkQp(t, status);
    applied_force_N = (qp_ok && contact) ? out.planned_force_N : (contact ? applied_force_N : 0.0);
    if (sup.faulted() && !aborting) abort_action = startAbort(t);  // acts from the next period

    // Actuators: only sanitised commands; a failed solve gets the QP-free
    // command; without a valid joint state the arm only holds (torque mode:
    // gravity compensation, no contact force, so the patient can push it
    // off; velocity mode: stop, the arm's servo holds it).
    if (torque_mode) {
      const robot::VecN hold = sup.holdTorque(terms.h, joint_ok ? state.qd : robot::VecN::Zero());
      io_.commandTorque(sup.sanitizeTorque(t, qp_ok && joint_ok ? out.tau : hold, hold));
    } else if (out.velocity_command_due) {
      robot::VecN qd_cmd = out.qd_command;
      if (!joint_ok) {
        qd_cmd.setZero();
      } else if (!qp_ok) {
        if (aborting && phase == Phase::Retract) {
          Vector3d p_lift, v_lift;
          plan.liftAt(t, p_lift, v_lift);
          qd_cmd = control::Supervisor::liftVelocity(terms.J, v_lift);
        } else {
          qd_cmd = qd_hold * std::exp(-free_cfg.velocity.command_period_s / 0.1);  // decay to a stop over ~0.1 s
        }
      }
      qd_hold = sup.sanitizeVelocity(t, qd_cmd, state.q);
      io_.commandVelocity(qd_hold);
    }
    if (!abort_action.empty()) sup.describeAction(abort_action);

    // Figures on the truth, during the sweep.
    const std::optional<TruthSample> truth = io_.truth();
    double lat_mm = 0, ori_deg = 0;
    if (truth) {
      fig.has_truth = true;
      fig.force_max_N = std::max(fig.force_max_N, truth->contact_force_N);
      lat_mm = (terms.p_E.x() - truth->spine_line_x_m) * 1e3;
      ori_deg = std::acos(std::clamp(terms.R_E.col(2).dot(-truth->skin_normal_out), -1.0, 1.0)) * 180.0 / M_PI;
      if (phase == Phase::Sweep) {
        force_err.add(truth->contact_force_N - f_ref);
        lateral_err.add(lat_mm);
        orient_err.add(ori_deg);
      }
    }

    if (t >= next_log_t) {
      next_log_t += cfg_.log_period_s;
      LogRow row;
      row.t = t - t_start;
      row.phase = phase;
      row.q = state.q;
      row.qd = state.qd;
      row.p = terms.p_E;
      row.p_ref = ref.p;
      row.rotvec = math::logSO3(terms.R_E);
      row.rotvec_ref = math::logSO3(ref.R);
      row.force_true_N = truth ? truth->contact_force_N : std::nan("");
      row.force_sensor_N = f_meas;
      row.force_estimate_N = f_estimate;
      row.force_ref_N = ref.force_N;
      row.kp_x = gains.kp_position(0, 0);
      row.kp_y = gains.kp_position(1, 1);
      row.kp_rot = gains.kp_orientation.trace() / 3.0;
      row.lateral_offset_mm = last_offset_mm;
      row.confidence = last_conf;
      row.lateral_error_mm = lat_mm;
      row.orientation_error_deg = ori_deg;
      result.log.push_back(row);
    }
    if (hooks.on_progress && t >= next_progress_t) {
      next_progress_t += 1.0;
      const double frac = phase == Phase::Sweep ? (t - sweep_t0) / sweep_T : (phase > Phase::Sweep ? 1.0 : 0.0);
      hooks.on_progress(frac, t - t_start, phase);
    }
    io_.step();
  }

  // Safety events (supervisor and session) in time order, on the scan clock.
  for (const control::SupervisorEvent& e : sup.events()) {
    const std::string cause = e.fault == control::Fault::None ? std::string("notice: ") + e.cause
                                                               : std::string(control::toString(e.fault)) + ": " + e.cause;
    fig.events.push_back({e.t - t_start, cause, e.action});
  }
  std::stable_sort(fig.events.begin(), fig.events.end(), [](const SafetyEvent& a, const SafetyEvent& b) { return a.t < b.t; });

  const double wall = std::chrono::duration<double>(Clock::now() - wall0).count();
  fig.simulated_s = io_.time() - t_start;
  fig.real_time_factor = fig.simulated_s / std::max(1e-9, wall - image_wall_s);
  fig.control_step_us_median = median(step_us);
  fig.qp_us_median = median(qp_us);
  fig.qp_us_p99 = quantile(qp_us, 0.99);
  fig.force_rms_error_N = force_err.rms();
  fig.force_max_abs_error_N = force_err.max_abs;
  fig.sensor_rms_error_N = sensor_err.rms();
  fig.sensor_max_abs_error_N = sensor_err.max_abs;
  fig.lateral_rms_mm = lateral_err.rms();
  fig.orientation_rms_deg = orient_err.rms();
  fig.centering_offset_rms_mm = centre_err.rms();
  fig.detected_fraction = fig.frames ? static_cast<double>(frames_detected) / fig.frames : 0.0;
  if (hooks.on_progress) hooks.on_progress(1.0, fig.simulated_s, Phase::Done);
  return result;
}

}  // namespace sonospine::scan
