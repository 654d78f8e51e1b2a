#include "sonospine/control/contact_force_observer.hpp"

#include <algorithm>

namespace sonospine::control {

ContactForceObserver::ContactForceObserver(const robot::RobotModel& model, ContactForceObserverConfig cfg)
    : cfg_(cfg), damping_(model.jointDamping_Nm_s()) {
  reset();
}

void ContactForceObserver::reset() {
  started_ = false;
  M_prev_.setZero();
  integral_.setZero();
  r_.setZero();
  normal_N_ = 0.0;
}

void ContactForceObserver::update(const robot::RobotTerms& terms, const robot::VecN& qd, const robot::VecN& tau_applied,
                                  double dt_s) {
  const robot::VecN p = terms.M * qd;
  if (!started_ || !(dt_s > 0.0)) {
    integral_ = p;
    r_.setZero();
    M_prev_ = terms.M;
    started_ = true;
  } else {
    const robot::VecN Mdot_qd = (terms.M - M_prev_) * qd / dt_s;
    M_prev_ = terms.M;
    const robot::VecN friction =
        cfg_.friction_Nm.cwiseProduct((qd / cfg_.friction_speed_rad_per_s).array().tanh().matrix());
    const robot::VecN beta = terms.h + damping_.cwiseProduct(qd) + friction - Mdot_qd;
    integral_ += (tau_applied + r_ - beta) * dt_s;
    r_ = cfg_.bandwidth_per_s * (p - integral_);
  }
  // The contact pushes along -z_E at the face: r = J_n^T (-f_c) with
  // J_n = z_E^T J_v, so f_c is the least-squares fit over the six joints.
  // (A full wrench from J^T w = r would explain the wrist joints' torque
  // errors by moments at E, which their short lever arms turn into large
  // forces.)
  const Eigen::Matrix<double, 1, robot::kDof> Jn = terms.R_E.col(2).transpose() * terms.J.topRows<3>();
  normal_N_ = -Jn.dot(r_) / std::max(Jn.squaredNorm(), 1e-12);
}

}  // namespace sonospine::control
