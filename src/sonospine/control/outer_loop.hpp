#pragma once
// Outer loop (eq. 7): PD posture, PD position, PD orientation with the SO(3)
// error of eq. (8) (sign corrected, see math/so3.hpp), PI force with
// anti-windup; in velocity mode an admittance along z_E instead of the force
// task, with the breathing motion fed forward. The state is the force
// integrators and the breathing estimator.
#include "sonospine/control/breathing_estimator.hpp"
#include "sonospine/control/tasks.hpp"

namespace sonospine::control {

struct OuterLoopInput {
  const robot::RobotState& state;
  const robot::RobotTerms& terms;
  const TaskReferences& ref;
  const ImpedanceGains& gains;
  double measured_force_N;  ///< normal contact force estimate (>= 0 pushes on the probe)
  double dt_s;
  bool in_contact;          ///< integrate the force error only in contact
};

/// The shaping that makes a breathing harmonic at w (rad/s) come out of the
/// normal speed tracking as it went in: predicted over the force reading's
/// lag and the tracking's phase lag, and divided by its gain. The tracking is
/// T(s) = (kv s + kx) / (s^2 + kv s + kx) e^{-s tau} (admittance_velocity_gain
/// kv, admittance_position_gain_per_s2 kx, velocity_servo_lag_s tau).
BreathingEstimator::Shaping throughNormalTracking(const ImpedanceGains& g, double w);

class OuterLoop {
 public:
  VirtualInput compute(const OuterLoopInput& in);
  void reset() { *this = OuterLoop{}; }
  double forceIntegral() const { return force_integral_Ns_; }
  const BreathingEstimator& breathing() const { return breathing_; }

 private:
  double force_integral_Ns_ = 0.0;    ///< integral of (f - f_d)
  double admittance_integral_m_per_s_ = 0.0;  ///< integral of a_i (f_d - f), velocity mode
  double normal_track_error_m_ = 0.0;  ///< integral of (v_n* - v_n) in contact, velocity mode
  double vn_slow_ = 0.0;              ///< low-passed normal speed (the skin's own motion)
  /// Breathing feed-forward (velocity mode): the probe's travel along z_E,
  /// its copy lagged like the force, and the breathing estimator.
  bool skin_started_ = false;
  double probe_travel_m_ = 0.0, probe_travel_lagged_m_ = 0.0;
  double skin_stiffness_N_per_m_ = 0.0;  ///< the stiffness the skin position was last computed with
  BreathingEstimator breathing_;
  double skinRate(const OuterLoopInput& in, double vn);
};

}  // namespace sonospine::control
