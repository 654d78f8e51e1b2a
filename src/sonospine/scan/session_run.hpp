#pragma once
// One run of the scan session: the parts that act (supervisor, controllers,
// force observer, spine-line tracker), the SessionState they advance, and the
// stages of a control period as named functions. ScanSession::run is a loop
// over these stages; the phases (approach ... retract) are the functions of
// session_phases.cpp, dispatched by advancePhase().
#include <atomic>
#include <chrono>

#include "sonospine/control/contact_force_observer.hpp"
#include "sonospine/scan/scan_session.hpp"

namespace sonospine::scan {

class SessionRun {
 public:
  SessionRun(const robot::RobotModel& model, ScanIo& io, const ScanPlanner& planner,
             const lfd::ImpedanceSchedule& schedule, const ScanSessionConfig& cfg, const SessionHooks& hooks,
             const std::atomic<bool>& stop_flag);

  Phase phase() const { return s_.phase; }

  // ---- the stages of one control period, in order ----------------------
  /// Reads the clock, the joint state and the force sample of this period.
  void sense();
  /// The watchdogs of this period and the operator stop; starts the safe stop on a fault.
  void supervise();
  /// The current phase's references, and its transition to the next.
  void advancePhase();
  /// The supervisor's limits on the references, the control step, the force
  /// estimate from the joint torques, and the solve's status.
  void control();
  /// Sanitised commands to the actuators.
  void actuate();
  /// Figures on the truth, the log row and the progress report.
  void record();
  /// Advances the back-end one control period.
  void nextPeriod();
  /// The safety events in time order and the summary figures.
  ScanResult finish();

 private:
  // ---- phases (session_phases.cpp) ------------------------------------
  void approach();
  void tare();
  void descend();
  void settle();
  double settleHoldS() const;
  double breathS() const;
  double settleTimeoutS() const;
  double releaseTimeS() const;
  void sweep();
  void release();
  void retract();
  void enter(Phase p);
  /// The safe stop from the current pose: a force ramp to 0 when in contact, then a lift.
  void startSafeStop();
  /// The lateral reference during the sweep: smoothed detections plus the integral of the tracking error.
  void steerLaterally(const Eigen::Vector3d& midline, const Eigen::Vector3d& across);
  /// One image period of the sweep: the callback, the supervisor's screen, the spine line.
  void takeImage(const Eigen::Vector3d& midline, const Eigen::Vector3d& across);
  void measureStiffness();
  void setAdmittance(double k_N_per_m);
  bool ditherStiffness();
  control::StiffnessDitherConfig ditherConfig() const;
  void watchForceRinging();
  void liftAlongPlan();
  void superviseRetractForce();
  void exitWithoutQp();
  void abortAfterLiftWait();
  void recordSweptExtent();
  double escapeSpeed() const;
  void addEvent(EventKind kind, EventSeverity severity, const std::string& cause, const std::string& action);
  /// The scan is stopping for `reason` (the first reason is kept).
  void noteAbort(const std::string& reason);
  /// The supervisor's first fault, as SafetyEvent::text gives it (empty: none).
  std::string firstSupervisorFault() const;

  // ---- stage helpers (scan_session.cpp) --------------------------------
  void screenForceSample(const ForceSample& sample);
  void limitReferences();
  void observeContactForce();
  control::Controller& controller() { return s_.in_contact ? contact_ctl_ : free_ctl_; }
  robot::VecN velocityCommand(const control::ControlOutput& out) const;
  void actuateWithoutQp();
  void logRow(double true_force_N, double lateral_mm, double orientation_deg);

  const robot::RobotModel& model_;
  ScanIo& io_;
  const ScanPlanner& planner_;
  const lfd::ImpedanceSchedule& schedule_;
  const ScanSessionConfig& cfg_;
  const SessionHooks& hooks_;
  const std::atomic<bool>& stop_flag_;
  const double dt_;
  const bool torque_mode_;
  const PathStation start_;
  const double sweep_T_;
  const double alpha_per_s_;  ///< force low-pass, rad/s

  control::Supervisor sup_;
  control::Controller free_ctl_, contact_ctl_;
  control::ContactForceObserver observer_;
  SpineLineTracker spine_line_;
  const control::ControlOutput* out_ = nullptr;  ///< this period's control output
  bool qp_ok_ = true;                            ///< this period's command may be used

  SessionState s_;
  ScanResult result_;
  std::chrono::steady_clock::time_point wall0_;
};

}  // namespace sonospine::scan
