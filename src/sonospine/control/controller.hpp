#pragma once
// One control step: model update -> outer loop (eq. 7) -> QP build (eq. 10-13)
// -> solve -> actuator command in the chosen mode. Every solve's status is
// checked; on failure the command falls back to holding (gravity
// compensation with joint damping, or a decaying velocity command) and the
// status is reported so a supervisor can act.
#include <chrono>
#include <optional>

#include "sonospine/control/actuation.hpp"
#include "sonospine/control/inverse_dynamics_qp.hpp"
#include "sonospine/control/outer_loop.hpp"
#include "sonospine/control/qp_solver.hpp"

namespace sonospine::control {

struct ControllerConfig {
  InverseDynamicsConfig qp{};
  VelocityCommandConfig velocity{};
  QpSettings solver{};
  double dt_s = 0.001;
  double fallback_damping_Nm_s = 2.0;  ///< joint damping of the hold command after a failed solve
};

struct ControlOutput {
  QpStatus status = QpStatus::InvalidInput;
  VecN tau = VecN::Zero();          ///< torque mode: the command
  VecN qdd = VecN::Zero();          ///< q'' planned by the QP
  double planned_force_N = 0.0;     ///< f_c of the solution (torque mode)
  bool velocity_command_due = false;
  VecN qd_command = VecN::Zero();   ///< velocity mode: the latest command
  VirtualInput virtual_input{};
  int qp_iterations = 0;
  double qp_time_us = 0.0;          ///< wall time of the solve
};

class Controller {
 public:
  Controller(const robot::RobotModel& model, const ControllerConfig& cfg);

  struct StepInput {
    const robot::RobotState& state;
    const TaskReferences& ref;
    const ImpedanceGains& gains;
    double measured_force_N = 0.0;
    bool in_contact = false;
    std::optional<ContactGeometry> contact{};  ///< default: from frame E
  };
  const ControlOutput& step(const StepInput& in);
  /// Clears integrators and the warm start (before a new phase).
  void reset(const robot::RobotState& s);

  const robot::RobotTerms& terms() const { return terms_; }
  const InverseDynamicsQp& qp() const { return idqp_; }
  const OuterLoop& outerLoop() const { return outer_; }
  const ControllerConfig& config() const { return cfg_; }

 private:
  const robot::RobotModel* model_;
  ControllerConfig cfg_;
  robot::RobotWorkspace ws_;
  robot::RobotTerms terms_;
  OuterLoop outer_;
  InverseDynamicsQp idqp_;
  QpSolver solver_;
  VelocityCommandIntegrator integrator_;
  ControlOutput out_;
};

}  // namespace sonospine::control
