#include "sonospine/control/inverse_dynamics_qp.hpp"

#include <Eigen/Cholesky>

namespace sonospine::control {

ContactGeometry contactFromProbe(const robot::RobotTerms& t) {
  ContactGeometry c;
  c.normal_in = t.R_E.col(2);
  c.tangent_x = t.R_E.col(0);
  c.tangent_y = t.R_E.col(1);
  return c;
}

InverseDynamicsQp::InverseDynamicsQp(const InverseDynamicsConfig& cfg, const robot::JointLimits& limits)
    : cfg_(cfg), limits_(limits) {
  const bool contact = cfg.contact != ContactType::None;
  const bool torque = cfg.mode == ActuationMode::Torque;
  nc_ = (contact && torque) ? (cfg.contact == ContactType::FrictionPyramid ? 3 : 1) : 0;
  nu_ = kDof + nc_;
  // Free space: all three linear directions; contact: x_E, y_E (a sticking
  // pyramid contact constrains all three, so no position rows remain).
  npos_ = !contact ? 3 : (cfg.contact == ContactType::FrictionPyramid && torque ? 0 : 2);
  const int nforce_rows = torque ? nc_ : (contact ? 1 : 0);  // velocity mode: the admittance row
  rows_ = kDof + npos_ + 3 + nforce_rows;

  const auto& W = cfg.weights;
  tasks_[kPosture] = TaskRows(kDof, nu_, W.posture);
  tasks_[kPosition] = TaskRows(npos_, nu_, W.position);
  tasks_[kOrientation] = TaskRows(3, nu_, W.orientation);
  tasks_[kForce] = TaskRows(nforce_rows, nu_, W.force);
  A_.setZero(rows_, nu_);
  B_.setZero(kDof, nu_);
  b_.setZero(rows_);
  vstar_.setZero(rows_);
  w_.setZero(rows_);
  Minv_.setZero(kDof, kDof);
  Jc_.setZero(std::max(nc_, 1), kDof);
  stackTasks();
  setBoundsAndPyramid();
}

void InverseDynamicsQp::setBoundsAndPyramid() {
  qp_.P.setZero(nu_, nu_);
  qp_.q.setZero(nu_);
  qp_.lb.setZero(nu_);
  qp_.ub.setZero(nu_);
  qp_.lb.head<kDof>() = -limits_.tau_max_Nm;
  qp_.ub.head<kDof>() = limits_.tau_max_Nm;
  if (nc_ > 0) {
    qp_.lb[kDof] = 0.0;
    qp_.ub[kDof] = cfg_.force_max_N;
  }
  if (nc_ == 3) {
    qp_.lb.tail<2>().setConstant(-1e20);
    qp_.ub.tail<2>().setConstant(1e20);
    // |f_t| <= mu f_n, as f_t - mu f_n <= 0 and -f_t - mu f_n <= 0.
    qp_.A.setZero(4, nu_);
    qp_.lA.setConstant(4, -1e20);
    qp_.uA.setZero(4);
    const double mu = cfg_.friction_coefficient;
    for (int k = 0; k < 2; ++k) {
      qp_.A(2 * k, kDof) = -mu;
      qp_.A(2 * k, kDof + 1 + k) = 1.0;
      qp_.A(2 * k + 1, kDof) = -mu;
      qp_.A(2 * k + 1, kDof + 1 + k) = -1.0;
    }
  }
  if (nc_ > 0) {
    qp_.A_eq.setZero(nc_, nu_);
    qp_.b_eq.setZero(nc_);
  }
}

double InverseDynamicsQp::normalForce(const Eigen::VectorXd& u) const { return nc_ > 0 ? u[kDof] : 0.0; }

VecN InverseDynamicsQp::jointAcceleration(const Eigen::VectorXd& u) const {
  return B_ * u + gamma_;
}

void InverseDynamicsQp::updateAccelerationMap(const robot::RobotTerms& t, const ContactGeometry& c) {
  const auto Jv = t.J.topRows<3>();
  // Contact Jacobian: the force on the robot is -n f_n + t_x f_x + t_y f_y.
  if (nc_ >= 1) Jc_.row(0) = -c.normal_in.transpose() * Jv;
  if (nc_ == 3) {
    Jc_.row(1) = c.tangent_x.transpose() * Jv;
    Jc_.row(2) = c.tangent_y.transpose() * Jv;
  }
  Eigen::LLT<robot::MatN> llt(t.M);
  Minv_ = llt.solve(robot::MatN::Identity());
  // Generalised forces known at this step: tangential friction, and in
  // velocity mode the measured normal force.
  VecN known = Jv.transpose() * c.force_u_on_robot - t.h;
  if (cfg_.mode == ActuationMode::Velocity && cfg_.contact != ContactType::None) {
    known += Jv.transpose() * (-c.normal_in * c.measured_force_N);
  }
  gamma_ = Minv_ * known;
  B_.leftCols<kDof>() = Minv_;
  if (nc_ > 0) B_.rightCols(nc_) = Minv_ * Jc_.topRows(nc_).transpose();
}

void InverseDynamicsQp::buildTasks(const robot::RobotTerms& t, const ContactGeometry& c, const VirtualInput& v) {
  const JointAccelerationMap qdd{B_, gamma_};
  postureTask(qdd, v.qdd, tasks_[kPosture]);
  Mat3 directions;  // x_E, y_E, then the normal (free space)
  directions.col(0) = c.tangent_x;
  directions.col(1) = c.tangent_y;
  directions.col(2) = c.normal_in;
  positionTask(qdd, t, directions, v.pdd, tasks_[kPosition]);
  orientationTask(qdd, t, v.wd, tasks_[kOrientation]);
  if (cfg_.mode == ActuationMode::Torque)
    forceTask(v.force_N, tasks_[kForce]);
  else
    normalAccelerationTask(qdd, t, c.normal_in, v.normal_acc, tasks_[kForce]);
}

void InverseDynamicsQp::stackTasks() {
  int r = 0;
  for (const TaskRows& task : tasks_) {
    const int k = task.rows();
    if (k == 0) continue;
    A_.middleRows(r, k) = task.A;
    b_.segment(r, k) = task.b;
    vstar_.segment(r, k) = task.target;
    w_.segment(r, k).setConstant(task.weight);
    r += k;
  }
}

void InverseDynamicsQp::setContactEquality(const robot::RobotTerms& t, const ContactGeometry& c) {
  // J_c q'' = -J_c' q' with a world-fixed contact frame, i.e.
  // J_c B u = -J_c' q' - J_c Gamma.
  if (nc_ == 0) return;
  const Eigen::Vector3d Jv_dot_qd = t.Jdot_qdot.head<3>();
  qp_.A_eq = Jc_.topRows(nc_) * B_;
  Eigen::Vector3d jdot;
  jdot[0] = -c.normal_in.dot(Jv_dot_qd);
  jdot[1] = c.tangent_x.dot(Jv_dot_qd);
  jdot[2] = c.tangent_y.dot(Jv_dot_qd);
  qp_.b_eq = -jdot.head(nc_) - Jc_.topRows(nc_) * gamma_;
}

const QpProblem& InverseDynamicsQp::build(const robot::RobotTerms& t, const ContactGeometry& c,
                                          const VirtualInput& v) {
  updateAccelerationMap(t, c);
  buildTasks(t, c, v);
  stackTasks();
  // Objective ||A u + b - v*||_W^2 (the factor 1/2 of the solver's form is immaterial).
  qp_.P.noalias() = A_.transpose() * w_.asDiagonal() * A_;
  qp_.q.noalias() = A_.transpose() * (w_.asDiagonal() * (b_ - vstar_));
  setContactEquality(t, c);
  return qp_;
}

}  // namespace sonospine::control
