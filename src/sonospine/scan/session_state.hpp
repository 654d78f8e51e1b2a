#pragma once
// Everything that changes during a scan, in one place (in the spirit of
// MuJoCo's mjData): the phase and its clock, the robot's screened state, the
// references and gains of this period, the force sensing, the lateral
// steering, the safe stop and the figures being accumulated. The session's
// stages read and advance it; a test can inspect it after every period
// (SessionHooks::on_step).
#include <Eigen/Core>
#include <cmath>
#include <limits>
#include <vector>

#include "sonospine/control/oscillation_monitor.hpp"
#include "sonospine/control/stiffness_dither.hpp"
#include "sonospine/control/controller.hpp"
#include "sonospine/control/supervisor.hpp"
#include "sonospine/robot/robot_model.hpp"

namespace sonospine::scan {

enum class Phase { Approach, Tare, Descend, Settle, Sweep, Release, Retract, Done };
const char* phaseName(Phase p);

/// A Cartesian min-jerk move of frame E from (p0, R0) to (p1, R1) over T seconds.
struct PoseMove {
  Eigen::Vector3d p0 = Eigen::Vector3d::Zero(), p1 = Eigen::Vector3d::Zero();
  Eigen::Matrix3d R0 = Eigen::Matrix3d::Identity(), R1 = Eigen::Matrix3d::Identity();
  double t0 = 0, T = 1;
  double initial_speed_m_per_s = 0.0;  ///< along p1 - p0 (the retract leaves at the probe's speed; the rotation starts at rest)
  control::TaskReferences at(double t, double force_N) const;
  bool done(double t) const { return t >= t0 + T; }
};

/// Least-squares slope of force against indentation, accumulated sample by sample.
class StiffnessFit {
 public:
  void add(double depth_m, double force_N);
  /// N/m; 0 until the samples span min_span_N of force with a positive slope.
  double slope(double min_span_N) const;

 private:
  double n_ = 0, sx_ = 0, sy_ = 0, sxx_ = 0, sxy_ = 0;
  double f_lo_ = 1e300, f_hi_ = -1e300;
};

/// Root mean square and largest magnitude of an error signal.
struct ErrorStats {
  double sum2 = 0, max_abs = 0;
  long n = 0;
  void add(double e);
  double rms() const { return n ? std::sqrt(sum2 / static_cast<double>(n)) : 0.0; }
};

/// The F/T stream as the session uses it: screened by the supervisor, tared in
/// free space, low-pass filtered; and the joint-torque estimate beside it.
struct ForceSensing {
  double raw_N = 0.0;           ///< last accepted sample, untared
  double filtered_N = 0.0;      ///< its low-pass, untared
  double measured_N = 0.0;      ///< filtered_N - tare_offset_N: the force the session acts on
  bool have_sample = false;
  double last_sample_t = 0.0;   ///< arrival time of the last accepted sample
  double tare_sum_N = 0.0, tare_offset_N = 0.0;
  int tare_samples = 0;
  int samples_above_contact = 0;  ///< consecutive samples over the contact threshold (descent)
  /// The observer's contact force from the joint torques (tared; NaN when it has none).
  double estimate_N = std::numeric_limits<double>::quiet_NaN();
  double estimate_tare_N = 0.0, estimate_tare_sum_N = 0.0;
  int estimate_tare_samples = 0;
};

/// The lateral reference: the spinous process from the detections, smoothed,
/// plus the integral of the lateral tracking error; and the image clock.
struct LateralSteering {
  double correction_m = 0.0;    ///< smoothed goal, along the across-body direction
  double integral_m = 0.0;
  double next_image_t = 0.0;
  double last_offset_mm = 0.0, last_confidence = 0.0;
  long frames_detected = 0;
};

/// The safe stop after a fault or an operator stop.
struct SafeStop {
  bool aborting = false;
  bool stop_seen = false;        ///< the operator stop has been passed to the supervisor
  bool lift_planned = false;     ///< the retract follows the supervisor's plan (not a plain move)
  double lift_blocked_since = -1.0;  ///< velocity mode: since when the lift waits for a valid joint state
  control::RetractPlan plan;
  /// Retract supervision: the lowest force seen since the retract began.
  double retract_force_min_N = std::numeric_limits<double>::infinity();
  int retract_channel = 0;  ///< 0 none, 1 the F/T, 2 the joint-torque estimate
  /// After a retract_force fault: the QP-free exit (lift or float) from this time.
  bool qp_free_exit = false;
  double qp_free_t0 = 0.0;
  Eigen::Vector3d qp_free_out = Eigen::Vector3d::Zero();  ///< away from the patient (-z_E at the fault)
  bool frames_failed = false;  ///< the image callback threw: no more frames are taken
  bool log_failed = false;     ///< the log-row hook threw: no more rows are streamed (they stay in the result)
  std::string action;            ///< this period's description of the stop, for the supervisor's log
  /// Why the scan is stopping ("force_rate: ..." as SafetyEvent::text), from
  /// the first fault on; empty while it is not. The console shows it live.
  std::string reason;
  Phase reason_phase = Phase::Approach;  ///< the phase it happened in
  double reason_t = 0.0;                 ///< when, on the scan clock
};

/// Figures accumulated during the scan (the truth only on the twin).
struct SessionStatistics {
  ErrorStats force, sensor, lateral, orientation, centring;
  std::vector<float> step_us, qp_us;
  double image_wall_s = 0.0, physics_wall_s = 0.0;
};

struct SessionState {
  // Clock and phase.
  Phase phase = Phase::Approach;
  double t = 0.0;          ///< this period's time (the back-end's clock)
  double t_start = 0.0;    ///< the scan clock's zero
  double phase_t0 = 0.0;   ///< when the current phase was entered
  double sweep_t0 = 0.0;
  double sweep_end_t = -1.0;  ///< when the sweep phase was left (-1: not yet)
  double next_log_t = 0.0, next_progress_t = 0.0;

  // Robot.
  robot::RobotState robot;     ///< screened joint state
  bool joint_ok = true;        ///< false: the pose is unknown, hold only
  robot::RobotTerms terms;     ///< rigid-body terms of the last control step
  bool in_contact = false;     ///< the contact controller runs (else the free-space one)

  // References and gains of this period.
  control::TaskReferences ref;
  control::TaskReferences hover;
  PoseMove move;
  Eigen::Vector3d hold_p = Eigen::Vector3d::Zero();
  Eigen::Matrix3d hold_R = Eigen::Matrix3d::Identity();
  control::ImpedanceGains base_gains;  ///< the admittance is rescheduled at contact
  control::ImpedanceGains gains;
  double f_d_N = 0.0;           ///< the scan's force reference
  double f_ref_N = 0.0;         ///< the force reference of this period
  double watch_ref_N = 0.0;     ///< the force the watchdogs judge against
  double ramp_from_N = 0.0;     ///< the force at contact, where the ramp starts
  double settled_since = -1.0;         ///< within settle_tolerance_N since
  double breath_settled_since = -1.0;  ///< within settle_breath_tolerance_N since
  double applied_force_N = 0.0; ///< what the arm applies: the QP's contact force (torque mode)
  robot::VecN qd_hold = robot::VecN::Zero();  ///< velocity mode: the last sanitised command
  StiffnessFit stiffness;
  control::OscillationMonitor oscillation;  ///< velocity mode: cuts the admittance when the force rings
  control::StiffnessDither dither;          ///< velocity mode: the stiffness at contact, by lock-in
  double dither_t0 = -1.0;                  ///< when the dither started (-1: not yet)

  ForceSensing force;
  LateralSteering lateral;
  SafeStop stop;
  SessionStatistics stats;
};

}  // namespace sonospine::scan
