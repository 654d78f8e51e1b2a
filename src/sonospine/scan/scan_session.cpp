#include "sonospine/scan/scan_session.hpp"

#include <algorithm>
#include <numeric>
#include <cmath>
#include <numbers>
#include <stdexcept>
#include <string>

#include "sonospine/math/min_jerk.hpp"
#include "sonospine/math/so3.hpp"
#include "sonospine/scan/session_run.hpp"

namespace sonospine::scan {

using Clock = std::chrono::steady_clock;
using Eigen::Matrix3d;
using Eigen::Vector3d;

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

const char* severityName(EventSeverity s) {
  switch (s) {
    case EventSeverity::Notice: return "notice";
    case EventSeverity::Warning: return "warning";
    case EventSeverity::Fault: return "fault";
  }
  return "fault";
}

std::string SafetyEvent::text() const {
  if (kind != EventKind::Supervisor) return cause;
  if (fault == control::Fault::None) return "notice: " + cause;
  return std::string(control::toString(fault)) + ": " + cause;
}

ScanSession::ScanSession(const robot::RobotModel& model, ScanIo& io, const ScanPlanner& planner,
                         const lfd::ImpedanceSchedule& schedule, const ScanSessionConfig& cfg)
    : model_(model), io_(io), planner_(planner), schedule_(schedule), cfg_(cfg) {
  if (!(cfg.lateral_filter_s > 0.0) || !(cfg.lateral_integral_s > 0.0) || !(cfg.lateral_integral_max_m >= 0.0) ||
      !(cfg.max_lateral_correction_m >= 0.0)) {
    throw std::invalid_argument(
        "ScanSessionConfig: lateral_filter_s and lateral_integral_s must be positive, lateral_integral_max_m and "
        "max_lateral_correction_m at least 0");
  }
  if (!(cfg.tare_min_sample_share >= 0.0 && cfg.tare_min_sample_share <= 1.0) || !(cfg.descent_speed_m_per_s > 0.0) ||
      !(cfg.descent_max_below_skin_m >= 0.0) || !(cfg.retract_force_rise_N > 0.0)) {
    throw std::invalid_argument(
        "ScanSessionConfig: tare_min_sample_share must be within 0..1, descent_speed_m_per_s and retract_force_rise_N "
        "positive, descent_max_below_skin_m at least 0");
  }
}

ScanResult ScanSession::run(const ImageCallback& on_image, const ProgressCallback& on_progress) {
  SessionHooks hooks;
  hooks.on_image = on_image;
  hooks.on_progress = on_progress;
  return run(hooks);
}

ScanResult ScanSession::run(const SessionHooks& hooks) {
  stop_.store(false);
  SessionRun run(model_, io_, planner_, schedule_, cfg_, hooks, stop_);
  while (run.phase() != Phase::Done) {
    run.sense();
    run.supervise();
    run.advancePhase();
    if (run.phase() == Phase::Done) break;
    run.control();
    run.actuate();
    run.record();
    run.nextPeriod();
  }
  return run.finish();
}

// ---- set-up -----------------------------------------------------------------

namespace {

robot::RobotTerms termsAt(const robot::RobotModel& model, const robot::RobotState& state) {
  robot::RobotWorkspace ws(model);
  robot::RobotTerms terms;
  robot::updateRobotTerms(model, state, ws, terms);
  return terms;
}

/// The joint friction the observer subtracts: velocity mode, the arm's servo
/// overcomes the description's (MJCF frictionloss); torque mode, the share a
/// torque-controlled drive leaves after compensating its own.
control::ContactForceObserverConfig observerConfig(const ScanSessionConfig& cfg, const robot::RobotModel& model) {
  control::ContactForceObserverConfig c = cfg.force_observer;
  if (c.friction_Nm.isZero()) {
    const double share = cfg.mode == control::ActuationMode::Velocity ? 1.0 : cfg.torque_drive_friction_share;
    c.friction_Nm = share * model.jointFriction_Nm();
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

/// The controller for free space or for contact, in the session's actuation mode.
control::ControllerConfig controllerConfig(const ScanSessionConfig& cfg, double dt, double force_limit_N,
                                           control::ContactType contact) {
  control::ControllerConfig c;
  c.dt_s = dt;
  c.velocity.control_period_s = dt;  // the command integrator runs at the back-end's rate (4 ms on the xArm)
  c.qp.contact = contact;
  c.qp.mode = cfg.mode;
  c.qp.weights = cfg.weights;
  c.qp.force_max_N = force_limit_N;
  return c;
}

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

}  // namespace

SessionRun::SessionRun(const robot::RobotModel& model, ScanIo& io, const ScanPlanner& planner,
                       const lfd::ImpedanceSchedule& schedule, const ScanSessionConfig& cfg,
                       const SessionHooks& hooks, const std::atomic<bool>& stop_flag)
    : model_(model),
      io_(io),
      planner_(planner),
      schedule_(schedule),
      cfg_(cfg),
      hooks_(hooks),
      stop_flag_(stop_flag),
      dt_(io.controlPeriod_s()),
      torque_mode_(cfg.mode == control::ActuationMode::Torque),
      start_(planner.path().at(0.0)),
      sweep_T_(std::min(planner.sweepDuration_s(), cfg.sweep_limit_s.value_or(1e18))),
      alpha_per_s_(2.0 * std::numbers::pi * cfg.force_filter_hz),
      sup_(model.limits(), supervisorConfig(cfg, planner.path(), termsAt(model, io.jointState()).p_E, dt_)),
      free_ctl_(model, controllerConfig(cfg, dt_, sup_.config().force_limit_N, control::ContactType::None)),
      contact_ctl_(model, controllerConfig(cfg, dt_, sup_.config().force_limit_N, control::ContactType::NormalPoint)),
      observer_(model, observerConfig(cfg, model)),
      spine_line_(planner.path().alongBody(), planner.path().acrossBody(), cfg.spine_line),
      wall0_(Clock::now()) {
  s_.robot = io_.jointState();
  s_.terms = termsAt(model_, s_.robot);
  io_.setMode(cfg_.mode);
  free_ctl_.reset(s_.robot);

  s_.t = s_.t_start = s_.phase_t0 = s_.next_log_t = s_.next_progress_t = io_.time();
  s_.force.last_sample_t = s_.t;
  s_.hover = planner_.approachReference(cfg_.hover_m);
  s_.move = PoseMove{s_.terms.p_E, s_.hover.p, s_.terms.R_E, s_.hover.R, s_.t, cfg_.approach_time_s};
  s_.hold_p = s_.hover.p;
  s_.hold_R = s_.hover.R;
  s_.f_d_N = planner_.config().force_N;
  s_.ref = s_.move.at(s_.t, 0.0);
  s_.base_gains = cfg_.base_gains;
  s_.gains = gainsAt(schedule_, 0.0, s_.base_gains);
  s_.gains.kp_posture.setZero();
  s_.stats.step_us.reserve(1 << 18);
  s_.stats.qp_us.reserve(1 << 18);

  result_.figures.planned_sweep_duration_s = sweep_T_;
  result_.figures.planned_sweep_length_m = sweep_T_ * planner_.config().speed_m_per_s;
  if (hooks_.on_phase) hooks_.on_phase(s_.phase, s_.phase_t0);
}

// ---- sense ------------------------------------------------------------------

void SessionRun::sense() {
  s_.t = io_.time();
  s_.robot = sup_.screenJointState(s_.t, io_.jointState());
  s_.joint_ok = sup_.jointStateValid(s_.t);
  // The force the watchdogs judge against: the reference, except in the
  // scan's own release, where the force follows the falling reference with
  // the loop's lag (soft tissue in velocity mode): the level it fell from.
  const bool contact_phase = s_.phase == Phase::Settle || s_.phase == Phase::Sweep || s_.phase == Phase::Release;
  s_.watch_ref_N = !contact_phase ? 0.0 : (s_.phase == Phase::Release && !s_.stop.aborting ? s_.f_d_N : s_.f_ref_N);

  sup_.expectForce(true);
  if (auto sample = io_.takeForceSample()) screenForceSample(*sample);
  s_.force.measured_N = s_.force.filtered_N - s_.force.tare_offset_N;
  watchForceRinging();
}

/// The supervisor screens the sample; an accepted one is filtered, summed
/// for the tare, counted for the contact and for the sensor's figures.
void SessionRun::screenForceSample(const ForceSample& sample) {
  ForceSensing& f = s_.force;
  if (!sup_.screenForceSample(s_.t, sample.arrival_s, sample.force_N - f.tare_offset_N, sample.valid, s_.watch_ref_N)) {
    return;
  }
  f.raw_N = sample.force_N;
  const double h = std::max(1e-4, sample.arrival_s - f.last_sample_t);
  f.last_sample_t = sample.arrival_s;
  const double a = 1.0 - std::exp(-alpha_per_s_ * h);
  f.filtered_N = f.have_sample ? f.filtered_N + a * (f.raw_N - f.filtered_N) : f.raw_N;
  f.have_sample = true;
  if (s_.phase == Phase::Tare) {
    f.tare_sum_N += f.raw_N;
    ++f.tare_samples;
  }
  const double f_meas = f.filtered_N - f.tare_offset_N;
  f.samples_above_contact =
      (s_.phase == Phase::Descend && f_meas > cfg_.contact_threshold_N) ? f.samples_above_contact + 1 : 0;
  if (s_.phase == Phase::Sweep && s_.t - s_.sweep_t0 > 0.0) s_.stats.sensor.add(f_meas - s_.f_ref_N);
  result_.figures.sensor_max_N = std::max(result_.figures.sensor_max_N, f_meas);
}

// ---- supervise --------------------------------------------------------------

void SessionRun::supervise() {
  sup_.checkPeriod(s_.t, s_.terms.p_E);
  sup_.checkContact(s_.t, s_.force.measured_N, s_.f_ref_N, s_.phase == Phase::Sweep && !s_.stop.aborting);
  if (!s_.stop.stop_seen && (stop_flag_.load() || (hooks_.stop_requested && hooks_.stop_requested(s_.t)))) {
    s_.stop.stop_seen = true;
    sup_.operatorStop(s_.t, stop_flag_.load() ? "stop command" : "stop request");
  }
  s_.stop.action.clear();
  if (sup_.faulted() && !s_.stop.aborting) startSafeStop();
}

// ---- control ----------------------------------------------------------------

void SessionRun::control() {
  limitReferences();
  const auto c0 = Clock::now();
  const bool contact = s_.in_contact;
  const bool aborting = s_.stop.aborting;
  // During the abort ramp in velocity mode the admittance sees at least the
  // reference (and the newest accepted sample and the fast force, not only
  // the filtered force: no lag), so it can only move the probe away from the patient.
  const double f_meas = s_.force.measured_N;
  const double f_fast = std::isfinite(sup_.fastForce()) ? sup_.fastForce() : 0.0;
  const double f_ctl = !contact ? 0.0
                                : (aborting && !torque_mode_ ? std::max({f_meas, sup_.lastForce(), f_fast, s_.ref.force_N})
                                                             : f_meas);
  control::Controller& ctl = controller();
  out_ = &ctl.step({s_.robot, s_.ref, s_.gains, f_ctl, contact && !aborting});
  s_.stats.step_us.push_back(std::chrono::duration<float, std::micro>(Clock::now() - c0).count());
  s_.stats.qp_us.push_back(static_cast<float>(out_->qp_time_us));
  s_.terms = ctl.terms();
  observeContactForce();

  const bool qp_fault = hooks_.qp_fault && hooks_.qp_fault(s_.t);
  const control::QpStatus status = qp_fault ? control::QpStatus::MaxIterations : out_->status;
  if (status != control::QpStatus::Optimal) ++result_.figures.qp_failures;
  qp_ok_ = sup_.checkQp(s_.t, status);
  s_.applied_force_N = (qp_ok_ && contact) ? out_->planned_force_N : (contact ? s_.applied_force_N : 0.0);
  if (sup_.faulted() && !s_.stop.aborting) startSafeStop();  // acts from the next period
}

/// Images are expected only while sweeping; the force reference is zero out
/// of contact and never beyond what the supervisor allows.
void SessionRun::limitReferences() {
  const Phase p = s_.phase;
  sup_.expectImages(!s_.stop.aborting && p == Phase::Sweep && static_cast<bool>(hooks_.on_image), s_.t);
  s_.ref.q = s_.robot.q;  // posture: joint damping only
  if (p != Phase::Sweep && p != Phase::Settle && p != Phase::Release) s_.ref.force_N = 0.0;
  s_.ref.force_N = sup_.limitForceReference(s_.t, s_.ref.force_N, s_.force.measured_N);
}

/// The contact force from the joint torques of the last period (no F/T lag):
/// the supervisor's fast channel, and its check of the F/T against it.
void SessionRun::observeContactForce() {
  const std::optional<robot::VecN> tau_drive = io_.jointTorque();
  if (s_.joint_ok && tau_drive && tau_drive->allFinite()) {
    observer_.update(s_.terms, s_.robot.qd, *tau_drive, dt_);
  } else {
    observer_.reset();
  }
  ForceSensing& f = s_.force;
  f.estimate_N = observer_.started() ? observer_.normalForce_N() - f.estimate_tare_N : std::nan("");
  if (s_.phase == Phase::Tare && observer_.started()) {
    f.estimate_tare_sum_N += observer_.normalForce_N();
    ++f.estimate_tare_samples;
  }
  sup_.checkForceEstimate(s_.t, s_.phase > Phase::Tare ? f.estimate_N : std::nan(""), s_.watch_ref_N);
  if (s_.in_contact && !s_.stop.aborting && std::isfinite(f.estimate_N)) {
    sup_.checkForceConsistency(s_.t, f.measured_N, f.estimate_N, s_.phase == Phase::Settle && s_.settled_since >= 0,
                               s_.phase == Phase::Sweep);
  }
}

// ---- actuate ----------------------------------------------------------------

/// Actuators get only sanitised commands; a failed solve gets the QP-free
/// command; without a valid joint state the arm only holds (torque mode:
/// gravity compensation, no contact force, so the patient can push it off;
/// velocity mode: stop, the arm's servo holds it).
void SessionRun::actuate() {
  if (s_.stop.qp_free_exit) {
    actuateWithoutQp();
  } else if (torque_mode_) {
    const robot::VecN hold = sup_.holdTorque(s_.terms.h, s_.joint_ok ? s_.robot.qd : robot::VecN::Zero());
    io_.commandTorque(sup_.sanitizeTorque(s_.t, qp_ok_ && s_.joint_ok ? out_->tau : hold, hold));
  } else if (out_->velocity_command_due) {
    s_.qd_hold = sup_.sanitizeVelocity(s_.t, velocityCommand(*out_), s_.robot.q);
    io_.commandVelocity(s_.qd_hold);
  }
  if (!s_.stop.action.empty()) sup_.describeAction(s_.stop.action);
}

/// After a retract_force fault: torque mode floats on gravity compensation
/// with joint damping (the patient pushes the probe off); velocity mode lifts
/// along the fault-time -z_E by retract_m in retract_time_s (min-jerk, so it
/// ends at rest), plus an escape speed that grows with the contact force (a
/// push is outrun at once, not after the min-jerk start), by damped least
/// squares. Neither depends on the QP or the gains.
void SessionRun::actuateWithoutQp() {
  const SafeStop& stop = s_.stop;
  if (torque_mode_) {
    const robot::VecN hold = sup_.holdTorque(s_.terms.h, s_.joint_ok ? s_.robot.qd : robot::VecN::Zero());
    io_.commandTorque(sup_.sanitizeTorque(s_.t, hold, hold));
    return;
  }
  if (!out_->velocity_command_due) return;
  const double lift = cfg_.retract_m * math::minJerk((s_.t - stop.qp_free_t0) / cfg_.retract_time_s).ds / cfg_.retract_time_s;
  const double speed = lift + escapeSpeed();
  robot::VecN qd = robot::VecN::Zero();
  if (s_.joint_ok) qd = control::Supervisor::liftVelocity(s_.terms.J, stop.qp_free_out * speed);
  s_.qd_hold = sup_.sanitizeVelocity(s_.t, qd, s_.robot.q);
  io_.commandVelocity(s_.qd_hold);
}

/// The QP-free exit's speed away from a patient who pushes: proportional to
/// the largest current reading of the contact force (filtered, fast, last
/// sample, or the joint-torque estimate when the F/T is not trusted).
double SessionRun::escapeSpeed() const {
  double f = std::max(sup_.forceTrusted() ? s_.force.measured_N : s_.force.estimate_N, 0.0);
  if (sup_.forceTrusted()) {
    if (std::isfinite(sup_.fastForce())) f = std::max(f, sup_.fastForce());
    f = std::max(f, sup_.lastForce());
  }
  if (!std::isfinite(f)) return 0.0;
  return std::min(cfg_.retract_escape_m_per_s_per_N * f, cfg_.retract_escape_max_m_per_s);
}

/// Velocity mode: the QP's command, or after a failed solve the supervisor's
/// lift (in the abort's retract) or a decay to a stop over about 0.1 s.
robot::VecN SessionRun::velocityCommand(const control::ControlOutput& out) const {
  if (!s_.joint_ok) return robot::VecN::Zero();
  if (qp_ok_) return out.qd_command;
  if (s_.stop.aborting && s_.phase == Phase::Retract) {
    Vector3d p_lift, v_lift;
    s_.stop.plan.liftAt(s_.t, p_lift, v_lift);
    return control::Supervisor::liftVelocity(s_.terms.J, v_lift);
  }
  return s_.qd_hold * std::exp(-free_ctl_.config().velocity.command_period_s / 0.1);
}

// ---- record -----------------------------------------------------------------

void SessionRun::record() {
  const std::optional<TruthSample> truth = io_.truth();
  double lat_mm = 0, ori_deg = 0;
  if (truth) {
    ScanFigures& fig = result_.figures;
    fig.has_truth = true;
    fig.force_max_N = std::max(fig.force_max_N, truth->contact_force_N);
    lat_mm = (s_.terms.p_E.x() - truth->spine_line_x_m) * 1e3;
    ori_deg = std::acos(std::clamp(s_.terms.R_E.col(2).dot(-truth->skin_normal_out), -1.0, 1.0)) * 180.0 /
              std::numbers::pi;
    if (s_.phase == Phase::Sweep) {
      s_.stats.force.add(truth->contact_force_N - s_.f_ref_N);
      s_.stats.lateral.add(lat_mm);
      s_.stats.orientation.add(ori_deg);
    }
  }
  if (s_.t >= s_.next_log_t) {
    s_.next_log_t += cfg_.log_period_s;
    logRow(truth ? truth->contact_force_N : std::nan(""), lat_mm, ori_deg);
  }
  if (hooks_.on_progress && s_.t >= s_.next_progress_t) {
    s_.next_progress_t += 1.0;
    const double frac =
        s_.phase == Phase::Sweep ? (s_.t - s_.sweep_t0) / sweep_T_ : (s_.phase > Phase::Sweep ? 1.0 : 0.0);
    hooks_.on_progress(frac, s_.t - s_.t_start, s_.phase);
  }
  if (hooks_.on_step) hooks_.on_step(s_);
}

void SessionRun::logRow(double true_force_N, double lateral_mm, double orientation_deg) {
  LogRow row;
  row.t = s_.t - s_.t_start;
  row.phase = s_.phase;
  row.q = s_.robot.q;
  row.qd = s_.robot.qd;
  row.p = s_.terms.p_E;
  row.p_ref = s_.ref.p;
  row.rotvec = math::logSO3(s_.terms.R_E);
  row.rotvec_ref = math::logSO3(s_.ref.R);
  row.force_true_N = true_force_N;
  row.force_sensor_N = s_.force.measured_N;
  row.force_estimate_N = s_.force.estimate_N;
  row.force_ref_N = s_.ref.force_N;
  row.kp_x = s_.gains.kp_position(0, 0);
  row.kp_y = s_.gains.kp_position(1, 1);
  row.kp_rot = s_.gains.kp_orientation.trace() / 3.0;
  row.lateral_offset_mm = s_.lateral.last_offset_mm;
  row.confidence = s_.lateral.last_confidence;
  row.lateral_error_mm = lateral_mm;
  row.orientation_error_deg = orientation_deg;
  if (hooks_.on_log_row && !s_.stop.log_failed) {
    try {
      hooks_.on_log_row(row);
    } catch (const std::exception& e) {  // the rows stay in the result
      s_.stop.log_failed = true;
      sup_.raise(s_.t, control::Fault::Recording, std::string("log row not written: ") + e.what());
    }
  }
  result_.log.push_back(row);
}

void SessionRun::nextPeriod() {
  const auto w0 = Clock::now();
  io_.step();
  s_.stats.physics_wall_s += std::chrono::duration<double>(Clock::now() - w0).count();
}

// ---- finish -----------------------------------------------------------------

ScanResult SessionRun::finish() {
  ScanFigures& fig = result_.figures;
  // Safety events (supervisor and session) in time order, on the scan clock.
  for (const control::SupervisorEvent& e : sup_.events()) {
    const EventSeverity severity = e.fault == control::Fault::None ? EventSeverity::Notice : EventSeverity::Fault;
    fig.events.push_back({e.t - s_.t_start, EventKind::Supervisor, severity, e.fault, e.cause, e.action});
  }
  std::stable_sort(fig.events.begin(), fig.events.end(), [](const SafetyEvent& a, const SafetyEvent& b) { return a.t < b.t; });

  recordSweptExtent();
  SessionStatistics& st = s_.stats;
  const double wall = std::chrono::duration<double>(Clock::now() - wall0_).count();
  fig.simulated_s = io_.time() - s_.t_start;
  fig.session_wall_s = wall;
  fig.physics_wall_s = st.physics_wall_s;
  fig.image_wall_s = st.image_wall_s;
  fig.control_wall_s = 1e-6 * std::accumulate(st.step_us.begin(), st.step_us.end(), 0.0);
  fig.real_time_factor = fig.simulated_s / std::max(1e-9, wall);
  fig.control_real_time_factor = fig.simulated_s / std::max(1e-9, wall - st.image_wall_s);
  fig.control_step_us_median = median(st.step_us);
  fig.qp_us_median = median(st.qp_us);
  fig.qp_us_p99 = quantile(st.qp_us, 0.99);
  fig.force_rms_error_N = st.force.rms();
  fig.force_max_abs_error_N = st.force.max_abs;
  fig.sensor_rms_error_N = st.sensor.rms();
  fig.sensor_max_abs_error_N = st.sensor.max_abs;
  fig.lateral_rms_mm = st.lateral.rms();
  fig.orientation_rms_deg = st.orientation.rms();
  fig.centering_offset_rms_mm = st.centring.rms();
  fig.detected_fraction = fig.frames ? static_cast<double>(s_.lateral.frames_detected) / fig.frames : 0.0;
  if (hooks_.on_progress) hooks_.on_progress(1.0, fig.simulated_s, Phase::Done);
  return std::move(result_);
}

/// The planned sweep when it ran to its end; else what was swept before the stop.
void SessionRun::recordSweptExtent() {
  ScanFigures& fig = result_.figures;
  // The loop ends in Done, so a sweep that started was left (sweep_end_t set).
  const bool started = s_.sweep_end_t >= 0.0;
  const double swept_s = started ? s_.sweep_end_t - s_.sweep_t0 : 0.0;
  fig.sweep_completed = started && swept_s >= sweep_T_;
  fig.sweep_duration_s = fig.sweep_completed ? sweep_T_ : std::clamp(swept_s, 0.0, sweep_T_);
  fig.sweep_length_m = fig.sweep_duration_s * planner_.config().speed_m_per_s;
}

void SessionRun::addEvent(EventKind kind, EventSeverity severity, const std::string& cause, const std::string& action) {
  result_.figures.events.push_back({s_.t - s_.t_start, kind, severity, control::Fault::None, cause, action});
}

void SessionRun::noteAbort(const std::string& reason) {
  result_.figures.aborted = true;
  if (!s_.stop.reason.empty()) return;
  s_.stop.reason = reason.empty() ? "stopped" : reason;
  s_.stop.reason_phase = s_.phase;
  s_.stop.reason_t = s_.t - s_.t_start;
}

std::string SessionRun::firstSupervisorFault() const {
  for (const control::SupervisorEvent& e : sup_.events())
    if (e.fault != control::Fault::None) return SafetyEvent{e.t, EventKind::Supervisor, EventSeverity::Fault, e.fault, e.cause, e.action}.text();
  return "";
}

}  // namespace sonospine::scan
