#include "sonospine/control/controller.hpp"

namespace sonospine::control {

Controller::Controller(const robot::RobotModel& model, const ControllerConfig& cfg)
    : model_(&model),
      cfg_(cfg),
      ws_(model),
      idqp_(cfg.qp, model.limits()),
      solver_(cfg.solver),
      integrator_(cfg.velocity) {}

void Controller::reset(const robot::RobotState& s) {
  outer_.reset();
  solver_.resetWarmStart();
  integrator_.reset(s.qd);
}

const ControlOutput& Controller::step(const StepInput& in) {
  robot::updateRobotTerms(*model_, in.state, ws_, terms_);
  out_.virtual_input = outer_.compute(
      {in.state, terms_, in.ref, in.gains, in.measured_force_N, cfg_.dt_s, in.in_contact});
  ContactGeometry c = in.contact ? *in.contact : contactFromProbe(terms_);
  c.measured_force_N = in.measured_force_N;
  const QpProblem& qp = idqp_.build(terms_, c, out_.virtual_input);
  const auto t0 = std::chrono::steady_clock::now();
  const QpResult& res = solver_.solve(qp);
  out_.qp_time_us = std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - t0).count();
  out_.status = res.status;
  out_.qp_iterations = res.iterations;
  if (res.status == QpStatus::Optimal) {
    out_.tau = idqp_.torques(res.x);
    out_.qdd = idqp_.jointAcceleration(res.x);
    out_.planned_force_N = idqp_.normalForce(res.x);
  } else {
    // Hold: compensate gravity and Coriolis, damp the joints; never push.
    const VecN hold = terms_.h - cfg_.fallback_damping_Nm_s * in.state.qd;
    const auto& lim = model_->limits().tau_max_Nm;
    out_.tau = hold.cwiseMax(-lim).cwiseMin(lim);
    out_.qdd = -in.state.qd / 0.1;  // velocity mode: decay the command over ~0.1 s
    out_.planned_force_N = 0.0;
  }
  out_.velocity_command_due = integrator_.update(out_.qdd, out_.qd_command);
  return out_;
}

}  // namespace sonospine::control
