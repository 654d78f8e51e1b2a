#pragma once
// Task references, gains and the virtual input of the outer loop (eq. 5-7).
// All vectors in the base frame I unless the name says otherwise.
#include <Eigen/Core>

#include "sonospine/robot/robot_model.hpp"

namespace sonospine::control {

using robot::kDof;
using robot::VecN;
using Vec2 = Eigen::Vector2d;
using Vec3 = Eigen::Vector3d;
using Mat2 = Eigen::Matrix2d;
using Mat3 = Eigen::Matrix3d;

/// Desired values of the tasks of eq. (5): posture q, position p of frame E
/// (only its components along x_E, y_E are controlled when in contact),
/// orientation R_E, and the normal contact force f_c.
struct TaskReferences {
  VecN q = VecN::Zero(), qd = VecN::Zero(), qdd = VecN::Zero();
  Vec3 p = Vec3::Zero(), pd = Vec3::Zero(), pdd = Vec3::Zero();
  Mat3 R = Mat3::Identity();
  Vec3 w = Vec3::Zero(), wd = Vec3::Zero();  ///< angular velocity and acceleration (I)
  double force_N = 0.0;
  double normal_speed_m_per_s = 0.0;  ///< velocity mode: added to the admittance's speed along z_E (the stiffness dither)
};

/// Gains of eq. (7). Position and orientation gains are expressed in frame E
/// (x_E lateral, y_E along the sweep, z_E into the body) and rotated to I
/// inside, so a learned variable-impedance schedule can drive them step by
/// step. In contact the z_E row of the position gains is unused (the force
/// task owns that direction).
struct ImpedanceGains {
  VecN kp_posture = VecN::Constant(4.0);    ///< 1/s^2
  VecN kd_posture = VecN::Constant(4.0);    ///< 1/s
  Mat3 kp_position = Mat3::Identity() * 400.0;  ///< 1/s^2
  Mat3 kd_position = Mat3::Identity() * 40.0;   ///< 1/s
  Mat3 kp_orientation = Mat3::Identity() * 400.0;
  Mat3 kd_orientation = Mat3::Identity() * 40.0;
  double kp_force = 0.5;    ///< N/N
  double ki_force = 5.0;    ///< 1/s
  /// Normal damping added to the force task: f* -= kd v_n (v_n the probe's
  /// speed into the body). The force loop closes on a delayed 100 Hz sensor,
  /// so the compliant contact needs this damping to settle without ringing.
  double kd_force_N_per_m_per_s = 100.0;
  double force_damping_highpass_s = 0.16;  ///< the damping sees the normal speed minus its low-pass (~1 Hz)
  double force_integral_limit_N = 10.0;  ///< anti-windup: |ki * integral| <= this
  // Velocity mode: admittance along z_E, force error -> normal velocity.
  double admittance_m_per_s_per_N = 0.004;      ///< proportional (loop gain = this x tissue stiffness, 1/s)
  double admittance_i_m_per_s2_per_N = 0.0;     ///< integral (the scan sets it from the proportional gain: ScanSessionConfig::admittance_integral_per_s)
  double admittance_velocity_gain = 30.0;       ///< 1/s, normal velocity tracking
  double admittance_position_gain_per_s2 = 100.0;  ///< on the integral of the tracking error (zeta 1.5 with the 30 1/s), while breathing is fed forward
  double admittance_position_error_limit_m = 0.001;  ///< clamp of that integral (a normal position error)
  double admittance_max_speed_m_per_s = 0.02;
  /// Velocity mode, breathing feed-forward: the skin's position along z_E
  /// is the probe's minus the indentation f / k; its periodic part
  /// (control/breathing_estimator.hpp) is predicted over the loop's lag and
  /// its speed added to the admittance's, so breathing is followed before it
  /// shows as a force error. Off while contact_stiffness_N_per_m is 0.
  double contact_stiffness_N_per_m = 0.0;
  double force_lag_s = 0.047;          ///< the force the loop sees: sensor latency 10 ms, half a 100 Hz sample, 5 Hz low-pass
  double velocity_servo_lag_s = 0.01;  ///< the arm's joint-velocity servo (250 Hz, 4 ms latency)
};

/// Output of the outer loop: the desired task derivatives v* of eq. (6).
struct VirtualInput {
  VecN qdd = VecN::Zero();     ///< posture task, rad/s^2
  Vec3 pdd = Vec3::Zero();     ///< linear acceleration of E (I); the QP uses the rows it controls
  Vec3 wd = Vec3::Zero();      ///< angular acceleration of E (I)
  double force_N = 0.0;        ///< contact force task
  double normal_acc = 0.0;     ///< velocity mode: acceleration along z_E from the force admittance
};

}  // namespace sonospine::control
