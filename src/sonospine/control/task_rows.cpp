// The assignments below deliberately avoid noalias() and keep the operand
// types of the former in-place build (a dynamic map for S'Jv, fixed blocks of
// J elsewhere): with them every entry of A and b rounds as before (checked bit
// for bit on random states of all contact types and modes when the tasks were
// split out). noalias() saves the temporaries but evaluates some entries by
// another path and moves their last bits.
#include "sonospine/control/task_rows.hpp"

namespace sonospine::control {

TaskRows::TaskRows(int rows, int nu, double w)
    : A(Eigen::MatrixXd::Zero(rows, nu)), b(Eigen::VectorXd::Zero(rows)), target(Eigen::VectorXd::Zero(rows)),
      weight(w) {}

void postureTask(const JointAccelerationMap& qdd, const VecN& qdd_target, TaskRows& out) {
  out.A = qdd.B;
  out.b = qdd.gamma;
  out.target = qdd_target;
}

void positionTask(const JointAccelerationMap& qdd, const robot::RobotTerms& t, const Mat3& directions,
                  const Vec3& pdd_target, TaskRows& out) {
  const int k = out.rows();
  if (k == 0) return;
  const auto S = directions.leftCols(k);
  const Vec3 Jv_dot_qd = t.Jdot_qdot.head<3>();
  // S' Jv (k x kDof) in a stack buffer.
  alignas(16) double J_storage[3 * kDof];
  Eigen::Map<Eigen::MatrixXd> J(J_storage, k, kDof);
  J = S.transpose() * t.J.topRows<3>();
  out.A = J * qdd.B;
  out.b = J * qdd.gamma + S.transpose() * Jv_dot_qd;
  out.target = S.transpose() * pdd_target;
}

void orientationTask(const JointAccelerationMap& qdd, const robot::RobotTerms& t, const Vec3& wd_target,
                     TaskRows& out) {
  const auto Jw = t.J.bottomRows<3>();
  const Vec3 Jw_dot_qd = t.Jdot_qdot.tail<3>();
  out.A = Jw * qdd.B;
  out.b = Jw * qdd.gamma + Jw_dot_qd;
  out.target = wd_target;
}

void forceTask(double force_target_N, TaskRows& out) {
  const int nc = out.rows();
  if (nc == 0) return;
  out.A.setZero();
  out.A.rightCols(nc).setIdentity();
  out.b.setZero();
  out.target.setZero();
  out.target[0] = force_target_N;
}

void normalAccelerationTask(const JointAccelerationMap& qdd, const robot::RobotTerms& t, const Vec3& normal_in,
                            double normal_acc_target, TaskRows& out) {
  if (out.rows() == 0) return;
  const auto Jv = t.J.topRows<3>();
  const Vec3 Jv_dot_qd = t.Jdot_qdot.head<3>();
  out.A.row(0) = normal_in.transpose() * Jv * qdd.B;
  out.b[0] = normal_in.dot(Jv * qdd.gamma + Jv_dot_qd);
  out.target[0] = normal_acc_target;
}

}  // namespace sonospine::control
