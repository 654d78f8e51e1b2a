#pragma once
// A contact force that does not wait for the F/T sensor. The generalised-
// momentum observer (De Luca and Mattone, ICRA 2003) estimates the external
// joint torque from the joint state and the torque the drives apply:
//   p = M(q) q',   p' = tau + tau_ext - beta,   beta = h(q, q') + D q' - M' q'
//   r = K (p - p(0) - integral of (tau + r - beta) dt)
// so that r' = K (tau_ext - r): a first-order filter of tau_ext with no
// acceleration measured. The normal force at the probe face is the least-
// squares fit of r = -J_v^T z_E f_c.
//
// It sees a change of the contact force within 1/K, where the FT300's stream
// arrives 10-20 ms late; its offset (unmodelled joint friction, a rough torque
// estimate on the xArm) is removed by the caller against the F/T.
#include "sonospine/robot/robot_model.hpp"

namespace sonospine::control {

struct ContactForceObserverConfig {
  double bandwidth_per_s = 200.0;   ///< K: the estimate follows tau_ext with time constant 1/K
  /// Coulomb friction the drives overcome, per joint (N m; 0: the drive
  /// compensates its own), as friction * tanh(q' / friction_speed).
  robot::VecN friction_Nm = robot::VecN::Zero();
  double friction_speed_rad_per_s = 0.002;
};

class ContactForceObserver {
 public:
  explicit ContactForceObserver(const robot::RobotModel& model, ContactForceObserverConfig cfg = {});

  /// Forgets the history; the next update starts the observer again (r = 0).
  void reset();
  /// One period: the terms at the current state (M, h, J, R_E), its joint
  /// velocity, and the joint torque the drives applied over the period that
  /// ended here.
  void update(const robot::RobotTerms& terms, const robot::VecN& qd, const robot::VecN& tau_applied, double dt_s);

  const robot::VecN& externalTorque() const { return r_; }
  /// Force the environment exerts on the probe along -z_E (N; > 0 pushing).
  double normalForce_N() const { return normal_N_; }
  bool started() const { return started_; }

 private:
  ContactForceObserverConfig cfg_;
  robot::VecN damping_;  ///< viscous joint damping of the description (N m s/rad)
  bool started_ = false;
  robot::MatN M_prev_;
  robot::VecN integral_, r_;
  double normal_N_ = 0.0;
};

}  // namespace sonospine::control
