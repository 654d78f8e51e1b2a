#pragma once
// Safety supervisor (DESIGN section 9): it sits between the sensors, the
// controller and the actuators. Every control period the session passes it
// the streams (joint state, F/T samples, image frames), the QP status, the
// pose of frame E and the commands; the supervisor
//   - screens each sample (NaN/inf, implausible values, inconsistent joint
//     state) and hands the controller only accepted values (the last good one
//     otherwise),
//   - runs the watchdogs (stale streams, force limit, force rate, force above
//     the reference, F/T against the force the arm applies, joint position,
//     speed and torque limits, workspace box, QP failures, lost contact,
//     operator stop),
//   - limits the commanded force reference (hard limit, slew rate),
//   - sanitises every actuator command (never NaN/inf, inside the limits),
// and raises a fault on the first violation. What to do on a fault (stop the
// sweep, ramp the force reference to 0, lift along -z_E, hold) is a
// RetractPlan that the session follows. Single-sample glitches that the
// scan can ride through are "notices": logged, never a fault (docs/safety.md).
#include <Eigen/Core>
#include <limits>
#include <string>
#include <vector>

#include "sonospine/control/qp_solver.hpp"
#include "sonospine/robot/robot_model.hpp"

namespace sonospine::control {

/// What went wrong (one per watchdog).
enum class Fault {
  None,
  ForceLimit,          ///< sensed force above the hard limit
  ForceRate,           ///< sensed force rising faster than the rate limit, above the reference
  ForceAboveReference, ///< sensed force above the reference by the margin for too long
  ForceStream,         ///< F/T: no accepted sample for more than 3 periods (dropout, stale, NaN, implausible)
  ForceInconsistent,   ///< F/T disagrees with the force from the joint torques (drifting bias)
  JointStream,         ///< joint state rejected (NaN, implausible, inconsistent) or frozen for more than 3 periods
  JointLimit,          ///< a joint within the margin of its position limit
  JointSpeed,          ///< a joint faster than the allowed share of its speed limit
  TorqueSaturation,    ///< torque commands clipped at the limit for too long
  Workspace,           ///< frame E outside the box around the back
  ImageStream,         ///< no usable image for more than 3 periods during the sweep
  QpFailure,           ///< the QP failed on more consecutive steps than allowed
  LostContact,         ///< force below the contact threshold during the sweep
  OperatorStop,        ///< stop command (SIGINT, SIGTERM or SIGHUP in sonospine scan, ScanSession::requestStop)
  NonFiniteCommand,    ///< the controller produced NaN/inf (replaced by the hold command)
  Recording,           ///< the frames or the log could not be written (disk full, I/O error)
  RetractForce,        ///< the force rose during the retract: the QP is dropped and the arm leaves without it
};
/// "force_limit", "force_rate", ... (the keys used in summary.json and docs/safety.md).
const char* toString(Fault f);
/// True when the fault makes the F/T stream unusable for the retract.
bool isForceSensorFault(Fault f);

struct SupervisorConfig {
  // Force.
  double force_limit_N = 25.0;             ///< hard limit on the sensed force (lower it, never raise it)
  int force_limit_samples = 2;             ///< consecutive samples above it
  double force_implausible_N = 150.0;      ///< |F| beyond this is a sensor fault, not a force to obey
  double force_max_step_N = 30.0;          ///< a jump larger than this in one sample is a spike
  double force_rate_limit_N_per_s = 80.0;  ///< sensed rise faster than this ...
  double force_rate_window_s = 0.03;       ///< ... over this window ...
  double force_rate_above_ref_N = 2.5;     ///< ... while above the reference by this much
  // During the sweep (checkContact(..., sweeping = true) in the last period)
  // the rate watchdog may be tighter. 50 N/s and 1.5 N trip a cough on the
  // stiff phantom one F/T sample (10 ms) earlier, but the F/T noise alone
  // tripped them once in a full (150 s) sweep of subject-1, so the defaults
  // are the limits above (docs/safety.md).
  double force_rate_limit_sweep_N_per_s = 80.0;
  double force_rate_above_ref_sweep_N = 2.5;
  double force_above_ref_N = 5.0;          ///< margin above the reference ...
  double force_above_ref_time_s = 0.05;    ///< ... tolerated this long
  double reference_rate_N_per_s = 20.0;    ///< slew limit of the commanded force reference (rising)
  // Fast channel: the contact force estimated from the joint torques
  // (ContactForceObserver, no F/T lag), brought to the F/T's level by a slow
  // offset (F/T - estimate). It trips the hard limit and the rate watchdog
  // 10-20 ms before the F/T can (a cough on a stiff back).
  bool check_force_estimate = true;
  double estimate_offset_filter_s = 0.3;      ///< time constant of the offset ...
  double estimate_steady_rate_N_per_s = 20.0; ///< ... learnt only while the estimate changes slower than this
  double estimate_limit_time_s = 0.003;       ///< above the hard limit this long: ForceLimit
  double estimate_rate_limit_N_per_s = 120.0; ///< rising faster than this over ...
  double estimate_rate_window_s = 0.01;       ///< ... this window ...
  double estimate_rate_above_ref_N = 1.5;     ///< ... while above the reference by this much: ForceRate
  // F/T against the contact force from the joint torques (the fast channel's estimate, before its offset).
  bool check_force_consistency = true;
  double consistency_tolerance_N = 3.0;    ///< change of (applied - sensed) from its baseline ...
  double consistency_time_s = 0.2;         ///< ... sustained this long
  double consistency_filter_s = 0.1;       ///< time constant of the low-pass of both
  // Streams: stale when nothing accepted for more than `stale_periods` periods.
  double ft_period_s = 0.01;
  double joint_period_s = 0.001;
  double image_period_s = 0.1;
  int stale_periods = 3;
  /// F/T: the first valid sample must arrive within this long of the first
  /// period that expects one (power-up), else a force_stream fault: no
  /// motion towards the patient without a live force measurement.
  double first_force_sample_s = 0.25;
  // Joint state screening and limits.
  double joint_consistency_rad = 5e-4;     ///< |dq - mean(qd) dt| per joint beyond this: inconsistent
  double joint_frozen_min_speed_rad_per_s = 1e-3;  ///< an identical state repeated while faster than this is stale
  int joint_resync_samples = 3;            ///< after a gap, this many self-consistent states in a row are accepted
  double joint_implausible_margin_rad = 0.1;  ///< q beyond its limit by this much is a sensor fault
  double joint_limit_margin_rad = 0.05;    ///< fault when closer than this to a limit
  double joint_speed_fraction = 0.5;       ///< fault above this share of qd_max
  double torque_saturation_time_s = 0.1;
  // Workspace box of frame E (world); empty (min > max) disables it.
  Eigen::Vector3d workspace_min = Eigen::Vector3d::Constant(1.0);
  Eigen::Vector3d workspace_max = Eigen::Vector3d::Constant(-1.0);
  // QP and contact.
  int max_qp_failures = 3;                 ///< consecutive failed solves ridden through
  double lost_contact_N = 1.0;
  double lost_contact_time_s = 0.2;
  // Images.
  double image_max_offset_m = 0.04;        ///< a detection beyond half the image width is out of range
  // Retract.
  double retract_force_rate_N_per_s = 40.0;  ///< force reference ramp down on a fault ...
  double retract_overload_rate_N_per_s = 1000.0;  ///< ... and when the patient pushes (force limit, rate, above the reference)
  // Velocity mode: the abort's admittance (retract only) is faster than the scan's.
  double retract_admittance_m_per_s_per_N = 0.02;
  double retract_max_speed_m_per_s = 0.25;
  double retract_velocity_gain_per_s = 150.0;
  double retract_float_max_s = 0.5;        ///< after the ramp the arm floats (no normal force) until the probe is off, at most this long
  double retract_m = 0.05;                 ///< lift along -z_E after the ramp
  double retract_time_s = 1.0;
  double hold_damping_Nm_s = 2.0;          ///< joint damping of the QP-free hold command
  double notice_interval_s = 1.0;          ///< ride-through notices of one kind logged at most this often
};

struct SupervisorEvent {
  double t = 0.0;
  Fault fault = Fault::None;  ///< None for a ride-through notice
  std::string cause;
  std::string action;
};

/// The safe stop the session follows after a fault: the force reference
/// ramps from f0 to 0 (only ever decreasing), then frame E lifts along the
/// fault-time -z_E by `lift_m` (min-jerk: the commanded normal motion only
/// moves away from the patient), then the pose is held.
struct RetractPlan {
  double t0 = 0.0;
  double f0_N = 0.0;
  double ramp_s = 0.0;        ///< 0: no force phase (not in contact, or the sensor is not needed)
  Eigen::Vector3d p0 = Eigen::Vector3d::Zero();
  Eigen::Matrix3d R0 = Eigen::Matrix3d::Identity();
  double lift_m = 0.05, lift_s = 1.0;
  double forceAt(double t) const;
  double liftStart() const { return t0 + ramp_s; }
  /// Lift position and velocity at t (p0 until the ramp ends).
  void liftAt(double t, Eigen::Vector3d& p, Eigen::Vector3d& v) const;
  bool done(double t) const { return t >= liftStart() + lift_s; }
};

class Supervisor {
 public:
  Supervisor(const robot::JointLimits& limits, const SupervisorConfig& cfg = {});
  const SupervisorConfig& config() const { return cfg_; }

  // ---- streams -------------------------------------------------------
  /// Screens the joint state read at t; returns the state the controller may
  /// use (the last accepted one when this one is rejected).
  const robot::RobotState& screenJointState(double t, const robot::RobotState& s);
  /// False while no state has been accepted for more than 3 periods: the
  /// pose is unknown, so nothing may move the arm by position (hold only).
  bool jointStateValid(double t) const;
  /// Screens one F/T sample (normal contact force, bias removed as far as
  /// known) against the current force reference. True when accepted.
  bool screenForceSample(double t, double arrival_s, double force_N, bool valid, double force_ref_N);
  /// Lets the stale watchdogs of the force stream run from now (after the first sample).
  void expectForce(bool on) { expect_force_ = on; }
  /// One image period: `received` false for a dropped frame; the detection
  /// is checked for NaN and range. The stream watchdog runs while `expectImages(true)`.
  bool screenImage(double t, bool received, bool detected, double lateral_offset_m, double confidence);
  void expectImages(bool on, double t);

  // ---- checks once per control period --------------------------------
  /// Stale streams, joint limits and speed, workspace.
  void checkPeriod(double t, const Eigen::Vector3d& p_E);
  /// The force reference and the filtered sensed force; `sweeping` arms the
  /// lost-contact watchdog.
  void checkContact(double t, double sensed_N, double force_ref_N, bool sweeping);
  /// F/T against an independent contact force (the joint-torque estimate).
  /// `calibrate`: record the baseline (settled contact); `armed`: trip on a drift from it.
  void checkForceConsistency(double t, double sensed_N, double applied_N, bool calibrate, bool armed);
  /// The fast channel, once per period: the observer's contact force (tared;
  /// NaN when there is none this period) against the force reference.
  void checkForceEstimate(double t, double estimate_N, double force_ref_N);
  /// The estimate at the F/T's level (NaN while the channel has none): the
  /// contact force as it is now, where the F/T tells how it was 10-20 ms ago.
  double fastForce() const { return fast_force_; }
  /// Status of this period's solve; true when the command may be used.
  bool checkQp(double t, QpStatus status);
  void operatorStop(double t, const std::string& source);

  // ---- commands ------------------------------------------------------
  /// The commanded force reference: never above the hard limit, rising at
  /// most at the slew rate (or at once up to the force already sensed,
  /// which asks for no harder push).
  double limitForceReference(double t, double f_ref_N, double sensed_N);
  /// Torque command for the actuators: non-finite -> the hold command (last
  /// good one if even that is not finite) and a fault; clamped to the limits.
  robot::VecN sanitizeTorque(double t, const robot::VecN& tau, const robot::VecN& hold);
  /// Velocity command: non-finite -> 0 and a fault; clamped to qd_max; no
  /// joint commanded further into its limit margin.
  robot::VecN sanitizeVelocity(double t, const robot::VecN& qd, const robot::VecN& q);
  /// QP-free hold: gravity and Coriolis compensation with joint damping
  /// (torque mode; in contact the patient pushes the probe off), clamped.
  robot::VecN holdTorque(const robot::VecN& h, const robot::VecN& qd) const;
  /// QP-free lift (velocity mode): joint velocities moving frame E at
  /// `v_lin` without rotating it (damped least squares).
  static robot::VecN liftVelocity(const robot::Mat6N& J, const Eigen::Vector3d& v_lin);

  // ---- state ---------------------------------------------------------
  bool faulted() const { return fault_ != Fault::None; }
  Fault fault() const { return fault_; }
  double faultTime() const { return fault_t_; }
  /// False once the F/T stream has failed (the retract must not rely on it).
  bool forceTrusted() const { return force_trusted_; }
  /// The retract for the current pose, last applied force and mode.
  RetractPlan planRetract(double t, const Eigen::Vector3d& p_E, const Eigen::Matrix3d& R_E, double applied_force_N,
                          bool in_contact) const;
  const std::vector<SupervisorEvent>& events() const { return events_; }
  /// Raises a fault (the first one decides the action; later ones are logged).
  void raise(double t, Fault f, const std::string& cause);
  /// Replaces the logged action of the first fault with what is being done.
  void describeAction(const std::string& action);
  void notice(double t, Fault kind, const std::string& cause, const std::string& action);
  /// The accepted force sample (tared by the caller), and when it arrived.
  double lastForce() const { return last_force_; }
  long rejectedForceSamples() const { return rejected_force_; }
  long rejectedJointStates() const { return rejected_joint_; }
  long sanitizedCommands() const { return sanitized_; }

 private:
  robot::JointLimits lim_;
  SupervisorConfig cfg_;
  std::vector<SupervisorEvent> events_;
  Fault fault_ = Fault::None;
  double fault_t_ = 0.0;
  bool force_trusted_ = true;
  std::vector<double> last_notice_t_;

  // Joint stream.
  bool have_joint_ = false, have_raw_ = false;
  robot::RobotState joint_good_, joint_prev_raw_;
  double joint_good_t_ = 0.0, joint_change_t_ = 0.0, joint_prev_raw_t_ = 0.0;
  int raw_consistent_run_ = 0;
  long rejected_joint_ = 0;
  // Force stream.
  bool expect_force_ = false, have_force_ = false;
  double expect_force_since_ = -1.0;  ///< the first period that expected a sample
  double last_force_ = 0.0, last_force_t_ = 0.0, last_force_arrival_ = -1.0;
  int above_limit_ = 0;
  long rejected_force_ = 0;
  std::vector<std::pair<double, double>> recent_;  ///< (arrival, force) of accepted samples in the rate window
  double above_ref_since_ = -1.0;
  // Fast channel.
  bool have_offset_ = false;
  double estimate_offset_ = 0.0, estimate_t_ = 0.0, fast_force_ = std::numeric_limits<double>::quiet_NaN();
  double estimate_above_limit_since_ = -1.0;
  std::vector<std::pair<double, double>> recent_fast_;  ///< (t, estimate) in the rate window
  // Consistency.
  bool cons_init_ = false;
  double cons_sensed_ = 0.0, cons_applied_ = 0.0, cons_t_ = 0.0;
  double baseline_sum_ = 0.0;
  long baseline_n_ = 0;
  double cons_bad_since_ = -1.0;
  // Images.
  bool expect_images_ = false;
  double image_good_t_ = 0.0;
  // Contact, QP, torques, reference.
  double low_force_since_ = -1.0;
  bool sweeping_ = false;  ///< as given to the last checkContact
  int qp_fail_run_ = 0;
  double saturated_since_ = -1.0;
  double ref_out_ = 0.0, ref_t_ = -1.0;
  robot::VecN last_good_tau_ = robot::VecN::Zero();
  long sanitized_ = 0;
};

}  // namespace sonospine::control
