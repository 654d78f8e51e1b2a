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

  A_.setZero(rows_, nu_);
  B_.setZero(kDof, nu_);
  b_.setZero(rows_);
  vstar_.setZero(rows_);
  w_.setZero(rows_);
  Minv_.setZero(kDof, kDof);
  Jc_.setZero(std::max(nc_, 1), kDof);
  Jpos_.setZero(3, kDof);
  const auto& W = cfg.weights;
  w_.segment(0, kDof).setConstant(W.posture);
  w_.segment(kDof, npos_).setConstant(W.position);
  w_.segment(kDof + npos_, 3).setConstant(W.orientation);
  w_.tail(nforce_rows).setConstant(W.force);

  qp_.P.setZero(nu_, nu_);
  qp_.q.setZero(nu_);
  qp_.lb.setZero(nu_);
  qp_.ub.setZero(nu_);
  qp_.lb.head<kDof>() = -limits.tau_max_Nm;
  qp_.ub.head<kDof>() = limits.tau_max_Nm;
  if (nc_ > 0) {
    qp_.lb[kDof] = 0.0;
    qp_.ub[kDof] = cfg.force_max_N;
  }
  if (nc_ == 3) {
    qp_.lb.tail<2>().setConstant(-1e20);
    qp_.ub.tail<2>().setConstant(1e20);
    // |f_t| <= mu f_n, as f_t - mu f_n <= 0 and -f_t - mu f_n <= 0.
    qp_.A.setZero(4, nu_);
    qp_.lA.setConstant(4, -1e20);
    qp_.uA.setZero(4);
    const double mu = cfg.friction_coefficient;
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

const QpProblem& InverseDynamicsQp::build(const robot::RobotState& s, const robot::RobotTerms& t,
                                          const ContactGeometry& c, const VirtualInput& v) {
  const auto Jv = t.J.topRows<3>();
  const auto Jw = t.J.bottomRows<3>();
  const Eigen::Vector3d Jv_dot_qd = t.Jdot_qdot.head<3>();
  const Eigen::Vector3d Jw_dot_qd = t.Jdot_qdot.tail<3>();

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
  const bool contact = cfg_.contact != ContactType::None;
  if (cfg_.mode == ActuationMode::Velocity && contact) {
    known += Jv.transpose() * (-c.normal_in * c.measured_force_N);
  }
  gamma_ = Minv_ * known;
  B_.leftCols<kDof>() = Minv_;
  if (nc_ > 0) B_.rightCols(nc_) = Minv_ * Jc_.topRows(nc_).transpose();

  int r = 0;
  // Posture rows: q'' = B u + Gamma.
  A_.middleRows(r, kDof) = B_;
  b_.segment<kDof>(r) = gamma_;
  vstar_.segment<kDof>(r) = v.qdd;
  r += kDof;
  // Position rows along the controlled directions S: S'(Jv q'' + Jv' q').
  if (npos_ > 0) {
    Eigen::Matrix3d S;
    S.col(0) = c.tangent_x;
    S.col(1) = c.tangent_y;
    S.col(2) = c.normal_in;
    const auto Ss = S.leftCols(npos_);
    Jpos_.topRows(npos_) = Ss.transpose() * Jv;
    A_.middleRows(r, npos_) = Jpos_.topRows(npos_) * B_;
    b_.segment(r, npos_) = Jpos_.topRows(npos_) * gamma_ + Ss.transpose() * Jv_dot_qd;
    vstar_.segment(r, npos_) = Ss.transpose() * v.pdd;
    r += npos_;
  }
  // Orientation rows: Jw q'' + Jw' q'.
  A_.middleRows<3>(r) = Jw * B_;
  b_.segment<3>(r) = Jw * gamma_ + Jw_dot_qd;
  vstar_.segment<3>(r) = v.wd;
  r += 3;
  // Force rows (torque mode): select f_c; velocity mode: normal acceleration.
  if (cfg_.mode == ActuationMode::Torque && nc_ > 0) {
    A_.middleRows(r, nc_).setZero();
    A_.block(r, kDof, nc_, nc_).setIdentity();
    b_.segment(r, nc_).setZero();
    vstar_[r] = v.force_N;
    if (nc_ == 3) vstar_.segment<2>(r + 1).setZero();
    r += nc_;
  } else if (contact) {
    A_.row(r) = c.normal_in.transpose() * Jv * B_;
    b_[r] = c.normal_in.dot(Jv * gamma_ + Jv_dot_qd);
    vstar_[r] = v.normal_acc;
    r += 1;
  }

  // Objective ||A u + b - v*||_W^2 (the factor 1/2 of the solver's form is immaterial).
  qp_.P.noalias() = A_.transpose() * w_.asDiagonal() * A_;
  qp_.q.noalias() = A_.transpose() * (w_.asDiagonal() * (b_ - vstar_));

  // Contact equality: J_c q'' = -J_c' q' with a world-fixed contact frame,
  // i.e. J_c B u = -J_c' q' - J_c Gamma.
  if (nc_ > 0) {
    qp_.A_eq = Jc_.topRows(nc_) * B_;
    Eigen::Vector3d jdot;
    jdot[0] = -c.normal_in.dot(Jv_dot_qd);
    jdot[1] = c.tangent_x.dot(Jv_dot_qd);
    jdot[2] = c.tangent_y.dot(Jv_dot_qd);
    qp_.b_eq = -jdot.head(nc_) - Jc_.topRows(nc_) * gamma_;
  }
  (void)s;
  return qp_;
}

}  // namespace sonospine::control
