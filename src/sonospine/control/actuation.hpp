#pragma once
// Actuation modes (DESIGN.md section 4). torque: the QP's torques go to the
// joints. velocity: the real xArm 6 takes joint-velocity commands (mode 4) at
// up to 250 Hz, so the QP's q'' is integrated at the control rate and a
// command is issued every command period.
#include "sonospine/control/tasks.hpp"

namespace sonospine::control {

struct VelocityCommandConfig {
  double control_period_s = 0.001;
  double command_period_s = 0.004;  ///< 250 Hz, the xArm's maximum
  double max_speed_rad_per_s = robot::kJointSpeedLimit_rad_per_s;
};

class VelocityCommandIntegrator {
 public:
  explicit VelocityCommandIntegrator(const VelocityCommandConfig& cfg = {});
  /// Starts integrating from the measured joint velocity.
  void reset(const VecN& qd_measured);
  /// Integrates q'' over one control period; returns true when a command is
  /// due, with the command in qd_command.
  bool update(const VecN& qdd, VecN& qd_command);
  const VecN& command() const { return qd_cmd_; }

 private:
  VelocityCommandConfig cfg_;
  VecN qd_cmd_ = VecN::Zero();
  int steps_per_command_ = 4;
  int step_ = 0;
};

}  // namespace sonospine::control
