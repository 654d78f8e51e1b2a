// The phases of a scan, one function each. Each sets this period's
// references and decides the transition; the table of transitions:
//
//   approach --(min-jerk move done)---------------------------> tare
//   tare     --(tare_time_s in free space)---------------------> descend
//            --(too few F/T samples: a force_stream fault)-----> retract (aborted)
//   descend  --(contact_samples over the threshold)------------> settle
//            --(no contact 15 mm below the planned skin)-------> retract (aborted)
//   settle   --(force within tolerance settle_time_s, velocity mode
//              also half a breath; or the timeout)--------------> sweep
//   sweep    --(sweep time reached)----------------------------> release
//   release  --(releaseTimeS(); after a fault: ramp done, probe off)> retract
//   retract  --(lift done)-------------------------------------> done
//            --(the force rises: retract_force)----------------> QP-free exit, then done
//            --(velocity mode, no joint state for 3 s)---------> done (aborted)
//   any      --(supervisor fault or operator stop)-------------> release (in contact) or retract
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>

#include "sonospine/math/min_jerk.hpp"
#include "sonospine/math/so3.hpp"
#include "sonospine/scan/session_run.hpp"

namespace sonospine::scan {

using Eigen::Matrix3d;
using Eigen::Vector3d;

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

control::TaskReferences PoseMove::at(double t, double force_N) const {
  const double u = (t - t0) / T, distance = (p1 - p0).norm();
  const double sigma = distance > 0.0 ? std::clamp(initial_speed_m_per_s * T / distance, 0.0, 1.0) : 0.0;
  const math::MinJerk m = math::minJerkFrom(u, sigma), turn = math::minJerk(u);
  const Vector3d w_body = math::logSO3(R0.transpose() * R1);
  control::TaskReferences r;
  r.p = p0 + m.s * (p1 - p0);
  r.pd = m.ds / T * (p1 - p0);
  r.R = R0 * math::expSO3(turn.s * w_body);
  r.w = turn.ds / T * (R0 * w_body);
  r.force_N = force_N;
  return r;
}

void StiffnessFit::add(double depth_m, double force_N) {
  ++n_;
  sx_ += depth_m;
  sy_ += force_N;
  sxx_ += depth_m * depth_m;
  sxy_ += depth_m * force_N;
  f_lo_ = std::min(f_lo_, force_N);
  f_hi_ = std::max(f_hi_, force_N);
}

double StiffnessFit::slope(double min_span_N) const {
  if (n_ < 10 || f_hi_ - f_lo_ < min_span_N) return 0.0;
  const double var = sxx_ - sx_ * sx_ / n_;
  if (!(var > 0.0)) return 0.0;
  const double k = (sxy_ - sx_ * sy_ / n_) / var;
  return k > 0.0 && std::isfinite(k) ? k : 0.0;
}

void ErrorStats::add(double e) {
  sum2 += e * e;
  max_abs = std::max(max_abs, std::abs(e));
  ++n;
}

namespace {

/// A backstop on the descent's time, whatever its depth bound.
constexpr double kDescentMax_s = 20.0;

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

void SessionRun::advancePhase() {
  switch (s_.phase) {
    case Phase::Approach: approach(); break;
    case Phase::Tare: tare(); break;
    case Phase::Descend: descend(); break;
    case Phase::Settle: settle(); break;
    case Phase::Sweep: sweep(); break;
    case Phase::Release: release(); break;
    case Phase::Retract: retract(); break;
    case Phase::Done: break;
  }
}

void SessionRun::enter(Phase p) {
  if (s_.phase == Phase::Sweep && p != Phase::Sweep) s_.sweep_end_t = s_.t;
  if (p == Phase::Retract) {
    s_.stop.retract_force_min_N = std::numeric_limits<double>::infinity();
    s_.stop.retract_channel = 0;
  }
  s_.phase = p;
  s_.phase_t0 = io_.time();
  if (hooks_.on_phase) hooks_.on_phase(p, s_.phase_t0);
}

void SessionRun::approach() {
  s_.ref = s_.move.at(s_.t, 0.0);
  if (s_.move.done(s_.t)) enter(Phase::Tare);
}

/// Still in free space: the F/T offset and the observer's are averaged.
void SessionRun::tare() {
  s_.ref = s_.move.at(s_.t, 0.0);
  if (s_.t - s_.phase_t0 < cfg_.tare_time_s) return;
  ForceSensing& f = s_.force;
  const int needed = static_cast<int>(std::ceil(cfg_.tare_min_sample_share * cfg_.tare_time_s / sup_.config().ft_period_s));
  if (f.tare_samples < needed) {  // no descent on a dead or stale sensor
    char cause[160];
    std::snprintf(cause, sizeof cause, "F/T: %d valid samples in the %.1f s tare, %d needed", f.tare_samples,
                  cfg_.tare_time_s, needed);
    sup_.raise(s_.t, control::Fault::ForceStream, cause);  // logged once; the safe stop starts this period
    return;
  }
  f.tare_offset_N = f.tare_samples ? f.tare_sum_N / f.tare_samples : 0.0;
  f.estimate_tare_N = f.estimate_tare_samples ? f.estimate_tare_sum_N / f.estimate_tare_samples : 0.0;
  enter(Phase::Descend);
}

/// Along the inward normal at descent_speed_m_per_s until the force shows contact.
void SessionRun::descend() {
  s_.ref = s_.move.at(s_.t, 0.0);
  s_.ref.p = s_.hover.p - start_.normal_out * cfg_.descent_speed_m_per_s * (s_.t - s_.phase_t0);
  s_.ref.pd = -start_.normal_out * cfg_.descent_speed_m_per_s;
  if (s_.force.samples_above_contact >= cfg_.contact_samples) {
    s_.in_contact = true;
    contact_ctl_.reset(s_.robot);
    s_.ramp_from_N = std::max(0.0, s_.force.measured_N);
    s_.hold_p = s_.terms.p_E;
    enter(Phase::Settle);
  } else if (cfg_.descent_speed_m_per_s * (s_.t - s_.phase_t0) > cfg_.hover_m + cfg_.descent_max_below_skin_m ||
             s_.t - s_.phase_t0 > kDescentMax_s) {
    char cause[120];
    std::snprintf(cause, sizeof cause, "no contact within %.0f mm below the planned skin", cfg_.descent_max_below_skin_m * 1e3);
    addEvent(EventKind::NoContact, EventSeverity::Fault, cause, "retract");
    noteAbort(cause);
    enter(Phase::Retract);
    s_.move = PoseMove{s_.terms.p_E, s_.terms.p_E + start_.normal_out * cfg_.retract_m, s_.terms.R_E, s_.terms.R_E,
                       s_.t, cfg_.retract_time_s};
  }
}

/// The force ramps to the reference at the contact point; the sweep starts
/// once it has held within tolerance for settle_time_s (or at the timeout).
void SessionRun::settle() {
  s_.f_ref_N = std::min(s_.f_d_N, s_.ramp_from_N + cfg_.force_ramp_N_per_s * (s_.t - s_.phase_t0));
  if (s_.force.have_sample && sup_.forceTrusted()) measureStiffness();
  result_.figures.admittance_m_per_s_per_N = s_.base_gains.admittance_m_per_s_per_N;
  s_.ref = planner_.sweepReference(0.0, 0.0);
  s_.ref.p = s_.hold_p;
  s_.ref.pd.setZero();
  s_.ref.force_N = s_.f_ref_N;
  const double f_meas = s_.force.measured_N;
  const bool at_reference = s_.f_ref_N >= s_.f_d_N;
  const auto holdWithin = [&](double tolerance_N, double& since) {
    if (at_reference && std::abs(f_meas - s_.f_d_N) < tolerance_N) {
      if (since < 0) since = s_.t;
    } else {
      since = -1.0;
    }
  };
  holdWithin(cfg_.settle_tolerance_N, s_.settled_since);
  holdWithin(cfg_.settle_breath_tolerance_N, s_.breath_settled_since);
  const bool dithering = ditherStiffness();
  // The dither gets its whole time, however late it started.
  const double allowed_s = s_.dither_t0 < 0.0 ? settleTimeoutS()
                                              : std::max(settleTimeoutS(), s_.dither_t0 - s_.phase_t0 + s_.dither.durationS());
  const bool timed_out = s_.t - s_.phase_t0 > allowed_s;
  const bool held = s_.settled_since >= 0 && s_.t - s_.settled_since >= cfg_.settle_time_s &&
                    s_.breath_settled_since >= 0 && s_.t - s_.breath_settled_since >= settleHoldS();
  if ((!dithering && held) || timed_out) {
    if (timed_out) addEvent(EventKind::ForceNotSettled, EventSeverity::Warning, "force did not settle", "sweep anyway");
    if (s_.dither.running()) s_.dither = control::StiffnessDither{ditherConfig()};  // not finished: the ramp's estimate stands
    s_.ref.normal_speed_m_per_s = 0.0;
    s_.sweep_t0 = s_.t;
    s_.lateral.next_image_t = s_.t;
    enter(Phase::Sweep);
  }
}

/// How long the force must hold within settle_breath_tolerance_N before the
/// sweep: in velocity mode half a breath (any half breath holds an extreme of
/// the error an unconverged breathing feed-forward leaves), else settle_time_s.
double SessionRun::settleHoldS() const {
  if (torque_mode_ || !cfg_.breathing_feedforward) return cfg_.settle_time_s;
  return std::max(cfg_.settle_time_s, cfg_.settle_breaths * breathS());
}

/// The breathing period the feed-forward tracks (its first guess until measured).
double SessionRun::breathS() const { return 1.0 / contact_ctl_.outerLoop().breathing().rateHz(); }

/// How long the settle may wait: in velocity mode long enough for the
/// breathing estimator to measure slow breathing (two agreeing periods after
/// the high-pass settles, then a steady breath), at most settle_timeout_max_s.
double SessionRun::settleTimeoutS() const {
  if (torque_mode_ || !cfg_.breathing_feedforward) return cfg_.settle_timeout_s;
  return std::clamp(cfg_.settle_timeout_breaths * breathS(), cfg_.settle_timeout_s, cfg_.settle_timeout_max_s);
}

/// Velocity mode, once the ramp has reached the reference: the dither runs
/// (its speed in the reference), and its stiffness replaces the ramp's.
/// True while it runs.
bool SessionRun::ditherStiffness() {
  if (torque_mode_ || !cfg_.stiffness_dither || s_.dither.finished()) return false;
  if (!s_.dither.running()) {
    if (s_.f_ref_N < s_.f_d_N || !sup_.forceTrusted()) return false;
    s_.dither = control::StiffnessDither{ditherConfig()};
    s_.dither.start(1e3 * result_.figures.contact_stiffness_N_per_mm);
    s_.dither_t0 = s_.t;
  }
  s_.ref.normal_speed_m_per_s = s_.dither.velocity(s_.t - s_.dither_t0);
  s_.dither.add(dt_, (s_.hold_p - s_.terms.p_E).dot(start_.normal_out), s_.force.measured_N);
  if (!s_.dither.finished()) return true;
  s_.ref.normal_speed_m_per_s = 0.0;
  s_.settled_since = s_.breath_settled_since = -1.0;  // the gains change now: hold settled under them before the sweep
  const double k_N_per_m = s_.dither.stiffnessNPerM();
  if (k_N_per_m > 0.0) {
    result_.figures.contact_stiffness_N_per_mm = 1e-3 * k_N_per_m;
    result_.figures.stiffness_by_dither = true;
    s_.oscillation = control::OscillationMonitor{s_.oscillation.config()};  // cuts made for the ramp's estimate no longer apply
    setAdmittance(k_N_per_m);
  }
  return false;
}

control::StiffnessDitherConfig SessionRun::ditherConfig() const {
  control::StiffnessDitherConfig c = cfg_.dither;
  c.force_lowpass_hz = cfg_.force_filter_hz;
  return c;
}

/// The tissue stiffness measured while the force ramps (slope of force
/// against indentation); velocity mode schedules the admittance by it until
/// the dither's measurement replaces it.
void SessionRun::measureStiffness() {
  if (s_.dither.running() || s_.dither.finished()) return;  // the dither's measurement stands
  s_.stiffness.add((s_.hold_p - s_.terms.p_E).dot(start_.normal_out), s_.force.measured_N);
  const double k_N_per_m = s_.stiffness.slope(cfg_.stiffness_min_span_N);
  if (!(k_N_per_m > 0.0)) return;
  result_.figures.contact_stiffness_N_per_mm = 1e-3 * k_N_per_m;
  if (torque_mode_) return;
  setAdmittance(k_N_per_m);
}

/// The admittance from the stiffness (scheduled gain, times the share the
/// ringing monitor has left), its integral, and the breathing feed-forward's
/// stiffness (with its margin).
void SessionRun::setAdmittance(double k_N_per_m) {
  control::ImpedanceGains& g = s_.base_gains;
  const double scheduled = cfg_.admittance_loop_gain_per_s > 0.0
                               ? std::clamp(cfg_.admittance_loop_gain_per_s / k_N_per_m, cfg_.admittance_min_m_per_s_per_N,
                                            cfg_.admittance_max_m_per_s_per_N)
                               : cfg_.base_gains.admittance_m_per_s_per_N;
  g.admittance_m_per_s_per_N = s_.oscillation.gainShare() * scheduled;
  g.admittance_i_m_per_s2_per_N = g.admittance_m_per_s_per_N * cfg_.admittance_integral_per_s;
  // The feed-forward is not cut: on a breathing back a weaker one leaves
  // a breathing force error far above the ringing it would remove.
  if (cfg_.breathing_feedforward) g.contact_stiffness_N_per_m = cfg_.breathing_stiffness_margin * k_N_per_m;
  s_.gains.admittance_m_per_s_per_N = g.admittance_m_per_s_per_N;
  s_.gains.admittance_i_m_per_s2_per_N = g.admittance_i_m_per_s2_per_N;
  s_.gains.contact_stiffness_N_per_m = g.contact_stiffness_N_per_m;
  result_.figures.admittance_m_per_s_per_N = g.admittance_m_per_s_per_N;
}

/// Velocity mode, in contact: ringing force cuts the admittance (the stability
/// bound of its adaptation, control/oscillation_monitor.hpp).
void SessionRun::watchForceRinging() {
  if (torque_mode_ || !s_.in_contact || s_.stop.aborting || !(s_.phase == Phase::Settle || s_.phase == Phase::Sweep)) return;
  if (s_.dither.running()) return;  // the dither's own force is in the monitor's band
  if (!s_.oscillation.update(dt_, s_.force.measured_N)) return;
  const double k_N_per_m = 1e3 * result_.figures.contact_stiffness_N_per_mm;
  const double before = s_.base_gains.admittance_m_per_s_per_N;
  if (k_N_per_m > 0.0) {
    setAdmittance(k_N_per_m);
  } else {
    s_.base_gains.admittance_m_per_s_per_N *= s_.oscillation.config().gain_factor;
    s_.gains.admittance_m_per_s_per_N = s_.base_gains.admittance_m_per_s_per_N;
  }
  result_.figures.admittance_m_per_s_per_N = s_.base_gains.admittance_m_per_s_per_N;
  ++result_.figures.admittance_cuts;
  char cause[160];
  std::snprintf(cause, sizeof cause, "force ringing (%.2f N rms above %.1f Hz)", s_.oscillation.lastCutRmsN(),
                s_.oscillation.config().highpass_hz);
  char action[160];
  std::snprintf(action, sizeof action, "admittance %.2f -> %.2f mm/s/N", before * 1e3, s_.base_gains.admittance_m_per_s_per_N * 1e3);
  addEvent(EventKind::AdmittanceCut, EventSeverity::Notice, cause, action);
}

void SessionRun::sweep() {
  const double ts = s_.t - s_.sweep_t0;
  const double progress = std::clamp(ts / sweep_T_, 0.0, 1.0);
  s_.ref = planner_.sweepReference(ts, 0.0);
  const Vector3d midline = s_.ref.p, across = s_.ref.R.col(0);
  steerLaterally(midline, across);
  s_.gains = gainsAt(schedule_, progress, s_.base_gains);
  s_.gains.kp_posture.setZero();
  s_.f_ref_N = s_.f_d_N;
  if (hooks_.on_image && !s_.stop.frames_failed && s_.t >= s_.lateral.next_image_t) takeImage(midline, across);
  if (ts >= sweep_T_) {
    s_.hold_p = s_.ref.p;
    s_.hold_R = s_.ref.R;
    enter(Phase::Release);
  }
}

/// Laterally the reference goes to the spinous process estimated from the
/// detections (smoothed over lateral_filter_s), plus the integral of the
/// lateral tracking error (the skin's slope pushes the probe sideways).
void SessionRun::steerLaterally(const Vector3d& midline, const Vector3d& across) {
  LateralSteering& l = s_.lateral;
  if (const std::optional<double> goal = spine_line_.offsetAt(midline, across)) {
    const double bounded = std::clamp(*goal, -cfg_.max_lateral_correction_m, cfg_.max_lateral_correction_m);
    const double step = (1.0 - std::exp(-dt_ / cfg_.lateral_filter_s)) * (bounded - l.correction_m);
    const double max_step = cfg_.lateral_max_speed_m_per_s * dt_;
    l.correction_m += std::clamp(step, -max_step, max_step);
  }
  l.integral_m = std::clamp(
      l.integral_m + dt_ / cfg_.lateral_integral_s * (l.correction_m - (s_.terms.p_E - midline).dot(across)),
      -cfg_.lateral_integral_max_m, cfg_.lateral_integral_max_m);
  s_.ref.p += (l.correction_m + l.integral_m) * across;
}

void SessionRun::takeImage(const Vector3d& midline, const Vector3d& across) {
  LateralSteering& l = s_.lateral;
  l.next_image_t += cfg_.image_period_s;
  const auto w0 = std::chrono::steady_clock::now();
  std::optional<FrameObservation> obs;
  try {
    obs = hooks_.on_image(s_.t, s_.terms.R_E, s_.terms.p_E, s_.force.measured_N);
  } catch (const std::exception& e) {  // a full disk, an I/O error: a fault of the scan, not of the process
    s_.stop.frames_failed = true;
    sup_.raise(s_.t, control::Fault::Recording, std::string("frame not recorded: ") + e.what());
    return;
  }
  s_.stats.image_wall_s += std::chrono::duration<double>(std::chrono::steady_clock::now() - w0).count();
  const bool received = !obs || obs->received;
  const bool usable = obs ? sup_.screenImage(s_.t, obs->received, obs->detected, obs->lateral_offset_m, obs->confidence)
                          : sup_.screenImage(s_.t, true, false, 0.0, 0.0);
  if (received) ++result_.figures.frames;
  if (!obs || !usable) return;
  l.last_confidence = obs->confidence;
  // The detected process in the world (the image's lateral axis is x_E).
  const Vector3d process = s_.terms.p_E + obs->lateral_offset_m * s_.terms.R_E.col(0);
  // A spinous process farther than this from the midline of the back is a
  // false detection (a lamina or transverse process), not a target.
  const bool plausible = std::abs((process - midline).dot(across)) <= cfg_.max_lateral_correction_m;
  if (obs->detected && obs->confidence >= cfg_.min_confidence && plausible) {
    ++l.frames_detected;
    l.last_offset_mm = obs->lateral_offset_m * 1e3;
    s_.stats.centring.add(l.last_offset_mm);
    spine_line_.add(process);
  }
}

/// The force ramps down no faster than velocity mode can withdraw the
/// indentation (f_d / k at the admittance's top speed, with a margin): on a
/// soft back at 15 N that is 27 mm, which 1 s would leave 5 N behind.
double SessionRun::releaseTimeS() const {
  const double k_N_per_m = 1e3 * result_.figures.contact_stiffness_N_per_mm;
  if (torque_mode_ || !(k_N_per_m > 0.0)) return cfg_.release_time_s;
  const double withdraw_s = s_.f_d_N / k_N_per_m / s_.base_gains.admittance_max_speed_m_per_s;
  return std::max(cfg_.release_time_s, cfg_.release_speed_margin * withdraw_s);
}

void SessionRun::release() {
  if (s_.stop.aborting) {
    // Open-loop force ramp: the reference only decreases, no feedback
    // term may add force (torque mode), the admittance may only retract
    // (velocity mode: the measured force is taken as at least the reference).
    const control::SupervisorConfig& safety = cfg_.safety;
    s_.f_ref_N = s_.stop.plan.forceAt(s_.t);
    s_.gains.kp_force = s_.gains.ki_force = s_.gains.kd_force_N_per_m_per_s = 0.0;
    s_.gains.admittance_m_per_s_per_N = safety.retract_admittance_m_per_s_per_N;
    s_.gains.admittance_i_m_per_s2_per_N = 0.0;
    s_.gains.admittance_max_speed_m_per_s = safety.retract_max_speed_m_per_s;
    s_.gains.admittance_velocity_gain = safety.retract_velocity_gain_per_s;
    s_.gains.contact_stiffness_N_per_m = 0.0;  // no skin feed-forward: only the force may move the probe
  } else {
    s_.f_ref_N = std::max(0.0, s_.f_d_N * (1.0 - (s_.t - s_.phase_t0) / releaseTimeS()));
  }
  s_.ref.p = s_.hold_p;
  s_.ref.pd.setZero();
  s_.ref.R = s_.hold_R;
  s_.ref.w.setZero();
  s_.ref.force_N = s_.f_ref_N;
  s_.ref.normal_speed_m_per_s = 0.0;  // no dither: only the force may move the probe
  // The abort lifts once the ramp is done and the probe is off (the patient
  // pushes it off a floating arm), or the F/T cannot tell.
  const control::RetractPlan& plan = s_.stop.plan;
  const bool lift = s_.stop.aborting
                        ? s_.t >= plan.liftStart() &&
                              (!sup_.forceTrusted() || sup_.lastForce() < cfg_.contact_threshold_N ||
                               s_.t >= plan.liftStart() + cfg_.safety.retract_float_max_s)
                        : s_.t - s_.phase_t0 >= releaseTimeS();
  if (!lift) return;
  s_.in_contact = false;
  free_ctl_.reset(s_.robot);
  if (s_.stop.aborting) {
    s_.stop.plan.t0 = s_.t - plan.ramp_s;  // lift from here, now
    s_.stop.plan.p0 = s_.terms.p_E;
    s_.stop.lift_planned = true;
  }
  // The lift leaves faster than the probe already moves out: a breathing
  // back rising under a probe that starts from rest would press into it.
  const double outward_m_per_s = std::max(0.0, -s_.terms.R_E.col(2).dot(s_.terms.twist.head<3>()));
  s_.move = PoseMove{s_.terms.p_E, s_.terms.p_E - s_.terms.R_E.col(2) * cfg_.retract_m, s_.terms.R_E, s_.terms.R_E, s_.t,
                     cfg_.retract_time_s, outward_m_per_s + cfg_.retract_start_speed_m_per_s};
  enter(Phase::Retract);
}

void SessionRun::retract() {
  if (!s_.stop.qp_free_exit) superviseRetractForce();
  if (s_.stop.qp_free_exit) {
    exitWithoutQp();
    return;
  }
  if (s_.stop.lift_planned) {
    liftAlongPlan();
    return;
  }
  s_.ref = s_.move.at(s_.t, 0.0);
  if (s_.move.done(s_.t) && s_.t - s_.phase_t0 > cfg_.retract_time_s + 0.3) enter(Phase::Done);
}

/// A retract takes the probe away from the patient, so the force only falls:
/// a rise above its lowest level since the retract began means the motion
/// pushes (unstable gains, a wrong direction); the arm then leaves without the QP.
void SessionRun::superviseRetractForce() {
  // One channel: the F/T while trusted, else the joint-torque estimate; the
  // lowest level restarts when the channel changes or the estimate restarts
  // (the observer starts from zero after a gap in the joint state).
  SafeStop& stop = s_.stop;
  const int channel = sup_.forceTrusted() ? 1 : (std::isfinite(s_.force.estimate_N) ? 2 : 0);
  if (channel != stop.retract_channel) stop.retract_force_min_N = std::numeric_limits<double>::infinity();
  stop.retract_channel = channel;
  if (channel == 0) return;
  const double f = channel == 1 ? s_.force.measured_N : s_.force.estimate_N;
  stop.retract_force_min_N = std::min(stop.retract_force_min_N, f);
  if (f <= stop.retract_force_min_N + cfg_.retract_force_rise_N) return;
  char cause[160];
  std::snprintf(cause, sizeof cause, "force %.1f N during the retract, %.1f N above its lowest since it began", f,
                f - stop.retract_force_min_N);
  if (!sup_.faulted()) stop.action = torque_mode_ ? "float on gravity compensation (no QP); hold" : "QP-free lift along -z_E; hold";
  sup_.raise(s_.t, control::Fault::RetractForce, cause);
  stop.aborting = true;
  noteAbort(firstSupervisorFault());
  stop.qp_free_exit = true;
  stop.qp_free_t0 = s_.t;
  stop.qp_free_out = -s_.terms.R_E.col(2);
}

/// The QP-free exit after a retract_force fault (its commands are
/// SessionRun::actuateWithoutQp): a min-jerk lift by retract_m over
/// retract_time_s (velocity mode) or floating as long (torque mode), then a
/// still period, then done.
void SessionRun::exitWithoutQp() {
  s_.ref = control::TaskReferences{};
  s_.ref.p = s_.terms.p_E;
  s_.ref.R = s_.terms.R_E;
  if (s_.t - s_.stop.qp_free_t0 > cfg_.retract_time_s + 0.3) enter(Phase::Done);
}

/// The safe stop's lift: along the fault-time -z_E, never pulled back towards
/// the patient, waiting while the pose is unknown.
void SessionRun::liftAlongPlan() {
  control::RetractPlan& plan = s_.stop.plan;
  if (!s_.joint_ok) plan.t0 += dt_;  // the lift waits for a valid joint state
  s_.ref = control::TaskReferences{};
  plan.liftAt(s_.t, s_.ref.p, s_.ref.pd);
  // Ratchet: when the probe is further out than the lift, the lift moves out
  // to it, so the reference never pulls towards the patient.
  const Vector3d out_dir = -plan.R0.col(2);
  const double ahead = (s_.terms.p_E - s_.ref.p).dot(out_dir);
  if (ahead > 0.0) {
    plan.p0 += ahead * out_dir;
    s_.ref.p += ahead * out_dir;
  }
  s_.ref.R = plan.R0;
  if (plan.done(s_.t) && s_.t - plan.liftStart() > plan.lift_s + 0.3) enter(Phase::Done);
  if (s_.phase != Phase::Done && !torque_mode_ && !s_.joint_ok) {
    abortAfterLiftWait();
  } else {
    s_.stop.lift_blocked_since = -1.0;
  }
}

/// Velocity mode: a lift that has waited lift_wait_max_s for a valid joint
/// state (a lost link) ends the scan; the arm's deadman holds it still.
void SessionRun::abortAfterLiftWait() {
  if (s_.stop.lift_blocked_since < 0) s_.stop.lift_blocked_since = s_.t;
  if (s_.t - s_.stop.lift_blocked_since <= cfg_.lift_wait_max_s) return;
  char cause[120];
  std::snprintf(cause, sizeof cause, "no valid joint state for %.1f s during the retract (link lost?)", cfg_.lift_wait_max_s);
  addEvent(EventKind::LiftWaitExceeded, EventSeverity::Fault, cause,
           "end the scan without the lift; the arm was commanded to stop (velocity deadman)");
  noteAbort(cause);
  enter(Phase::Done);
}

/// Retract from the current pose: ramp the force to 0 when in contact (torque
/// mode always: the ramp is open loop; velocity mode only with a usable F/T,
/// the admittance needs it), then lift along -z_E.
void SessionRun::startSafeStop() {
  s_.stop.aborting = true;
  noteAbort(firstSupervisorFault());
  // Already lifting off: that retract is the safe action; keep it.
  if (s_.phase == Phase::Retract) {
    s_.stop.action = "continue the retract; hold";
    return;
  }
  const double f0 = torque_mode_ ? std::min(s_.f_ref_N, s_.applied_force_N) : s_.f_ref_N;
  control::RetractPlan& plan = s_.stop.plan;
  plan = sup_.planRetract(s_.t, s_.terms.p_E, s_.terms.R_E, f0, s_.in_contact && (torque_mode_ || sup_.forceTrusted()));
  plan.lift_s = cfg_.safety.retract_time_s;
  if (plan.ramp_s > 0.0) {
    s_.hold_p = s_.terms.p_E;
    s_.hold_R = s_.terms.R_E;
    enter(Phase::Release);
  } else {
    s_.in_contact = false;
    free_ctl_.reset(s_.robot);
    s_.stop.lift_planned = true;
    enter(Phase::Retract);
  }
  s_.stop.action = describe(plan);
}

}  // namespace sonospine::scan
