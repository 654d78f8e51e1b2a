#include "sonospine/scan/scan_session.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>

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

ScanSession::ScanSession(const robot::RobotModel& model, ScanIo& io, const ScanPlanner& planner,
                         const lfd::ImpedanceSchedule& schedule, const ScanSessionConfig& cfg)
    : model_(model), io_(io), planner_(planner), schedule_(schedule), cfg_(cfg) {}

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
  ScanResult result;
  ScanFigures& fig = result.figures;
  const double dt = io_.controlPeriod_s();

  control::ControllerConfig free_cfg;
  free_cfg.dt_s = dt;
  free_cfg.qp.contact = control::ContactType::None;
  free_cfg.qp.mode = cfg_.mode;
  free_cfg.qp.weights = cfg_.weights;
  free_cfg.qp.force_max_N = cfg_.force_max_N;
  control::ControllerConfig contact_cfg = free_cfg;
  contact_cfg.qp.contact = control::ContactType::NormalPoint;
  control::Controller free_ctl(model_, free_cfg);
  control::Controller contact_ctl(model_, contact_cfg);
  io_.setMode(cfg_.mode);

  robot::RobotState state = io_.jointState();
  robot::RobotWorkspace ws(model_);
  robot::RobotTerms terms;
  robot::updateRobotTerms(model_, state, ws, terms);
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
  control::ImpedanceGains gains = gainsAt(schedule_, 0.0, cfg_.base_gains);
  gains.kp_posture.setZero();

  // Force sensing: tared, low-pass filtered normal force.
  double f_raw = 0.0, f_filt = 0.0, tare_sum = 0.0, tare_offset = 0.0;
  int tare_n = 0, above = 0;
  bool have_force = false;
  const double alpha_per_s = 2.0 * M_PI * cfg_.force_filter_hz;
  double last_sample_t = io_.time();

  double f_ref = 0.0, ramp_from = 0.0, settled_since = -1.0, sweep_t0 = 0.0;
  double lateral = 0.0, next_image_t = 0.0, next_log_t = io_.time(), next_progress_t = io_.time();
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

  auto enter = [&](Phase p) {
    phase = p;
    phase_t0 = io_.time();
  };

  while (phase != Phase::Done) {
    const double t = io_.time();
    state = io_.jointState();

    if (auto s = io_.takeForceSample()) {
      if (s->valid && std::isfinite(s->force_N)) {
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
          result.figures.events.push_back({t, "no contact within 10 s of descent", "retract"});
          fig.aborted = true;
          enter(Phase::Retract);
          move = PoseMove{terms.p_E, terms.p_E + start.normal_out * cfg_.retract_m, terms.R_E, terms.R_E, t,
                          cfg_.retract_time_s};
        }
        break;
      }
      case Phase::Settle:
        f_ref = std::min(f_d, ramp_from + cfg_.force_ramp_N_per_s * (t - phase_t0));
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
          if (t - phase_t0 > cfg_.settle_timeout_s) result.figures.events.push_back({t, "force did not settle", "sweep anyway"});
          sweep_t0 = t;
          next_image_t = t;
          enter(Phase::Sweep);
        }
        break;
      case Phase::Sweep: {
        const double ts = t - sweep_t0;
        const double progress = std::clamp(ts / sweep_T, 0.0, 1.0);
        ref = planner_.sweepReference(ts, lateral);
        gains = gainsAt(schedule_, progress, cfg_.base_gains);
        gains.kp_posture.setZero();
        f_ref = f_d;
        if (on_image && t >= next_image_t) {
          next_image_t += cfg_.image_period_s;
          const auto w0 = Clock::now();
          const std::optional<FrameObservation> obs = on_image(t, terms.R_E, terms.p_E, f_meas);
          image_wall_s += std::chrono::duration<double>(Clock::now() - w0).count();
          ++fig.frames;
          if (obs) {
            last_conf = obs->confidence;
            if (obs->detected && obs->confidence >= cfg_.min_confidence) {
              ++frames_detected;
              last_offset_mm = obs->lateral_offset_m * 1e3;
              centre_err.add(last_offset_mm);
              // Move the lateral reference so the spinous process comes to the centre.
              const PathStation st = planner_.path().at(planner_.config().speed_m_per_s * ts);
              const double current = (terms.p_E - st.point).dot(ref.R.col(0));
              const double target = current + obs->lateral_offset_m;
              const double a = 1.0 - std::exp(-cfg_.image_period_s / cfg_.lateral_filter_s);
              lateral += a * (target - lateral);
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
        f_ref = std::max(0.0, f_d * (1.0 - (t - phase_t0) / cfg_.release_time_s));
        ref.p = hold_p;
        ref.pd.setZero();
        ref.R = hold_R;
        ref.force_N = f_ref;
        if (t - phase_t0 >= cfg_.release_time_s) {
          ctl = &free_ctl;
          free_ctl.reset(state);
          move = PoseMove{terms.p_E, terms.p_E - terms.R_E.col(2) * cfg_.retract_m, terms.R_E, terms.R_E, t,
                          cfg_.retract_time_s};
          enter(Phase::Retract);
        }
        break;
      case Phase::Retract:
        ref = move.at(t, 0.0);
        if (move.done(t) && t - phase_t0 > cfg_.retract_time_s + 0.3) enter(Phase::Done);
        break;
      case Phase::Done: break;
    }
    if (phase == Phase::Done) break;
    ref.q = state.q;  // posture: joint damping only
    if (phase != Phase::Sweep && phase != Phase::Settle && phase != Phase::Release) ref.force_N = 0.0;

    // Safety (minimal; the supervisor extends it): hard force limit on the sensor.
    if (have_force && f_meas > cfg_.force_max_N && phase != Phase::Retract) {
      fig.events.push_back({t, "force " + std::to_string(f_meas) + " N above the limit", "retract"});
      fig.aborted = true;
      ctl = &free_ctl;
      free_ctl.reset(state);
      move = PoseMove{terms.p_E, terms.p_E - terms.R_E.col(2) * cfg_.retract_m, terms.R_E, terms.R_E, t,
                      cfg_.retract_time_s};
      enter(Phase::Retract);
      ref = move.at(t, 0.0);
      ref.q = state.q;
    }

    // Control step.
    const auto c0 = Clock::now();
    const bool contact = ctl == &contact_ctl;
    const control::ControlOutput& out = ctl->step({state, ref, gains, contact ? f_meas : 0.0, contact});
    step_us.push_back(std::chrono::duration<float, std::micro>(Clock::now() - c0).count());
    qp_us.push_back(static_cast<float>(out.qp_time_us));
    terms = ctl->terms();
    if (out.status != control::QpStatus::Optimal) {
      if (fig.qp_failures++ == 0) fig.events.push_back({t, std::string("QP ") + control::toString(out.status), "hold"});
    }
    if (cfg_.mode == control::ActuationMode::Torque) {
      io_.commandTorque(out.tau);
    } else if (out.velocity_command_due) {
      io_.commandVelocity(out.qd_command);
    }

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
    if (on_progress && t >= next_progress_t) {
      next_progress_t += 1.0;
      const double frac = phase == Phase::Sweep ? (t - sweep_t0) / sweep_T : (phase > Phase::Sweep ? 1.0 : 0.0);
      on_progress(frac, t - t_start, phase);
    }
    io_.step();
  }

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
  if (on_progress) on_progress(1.0, fig.simulated_s, Phase::Done);
  return result;
}

}  // namespace sonospine::scan
