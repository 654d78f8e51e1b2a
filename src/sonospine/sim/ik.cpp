#include "sonospine/sim/ik.hpp"

#include <Eigen/Cholesky>
#include <algorithm>

#include "sonospine/math/so3.hpp"

namespace sonospine::sim {

IkResult solveProbeIk(const robot::RobotModel& model, robot::RobotWorkspace& ws, const Eigen::Matrix3d& R_target,
                      const Eigen::Vector3d& p_target, const robot::VecN& q_seed, const IkOptions& opt) {
  const robot::JointLimits& lim = model.limits();
  const robot::VecN lo = lim.q_min_rad.array() + opt.limit_margin_rad;
  const robot::VecN hi = lim.q_max_rad.array() - opt.limit_margin_rad;
  IkResult res;
  res.q = q_seed.cwiseMax(lo).cwiseMin(hi);
  robot::RobotState state;
  robot::RobotTerms terms;
  const double lambda2 = opt.damping * opt.damping;
  for (int it = 0; it <= opt.max_iterations; ++it) {
    state.q = res.q;
    robot::updateRobotTerms(model, state, ws, terms);
    Eigen::Matrix<double, 6, 1> e;
    e.head<3>() = p_target - terms.p_E;
    e.tail<3>() = math::logSO3(R_target * terms.R_E.transpose());  // world-frame rotation still to go
    res.position_error_m = e.head<3>().norm();
    res.orientation_error_rad = e.tail<3>().norm();
    res.iterations = it;
    if (res.position_error_m < opt.tolerance_m && res.orientation_error_rad < opt.tolerance_rad) {
      res.converged = true;
      break;
    }
    if (it == opt.max_iterations) break;
    const Eigen::Matrix<double, 6, 6> JJt = terms.J * terms.J.transpose() + lambda2 * Eigen::Matrix<double, 6, 6>::Identity();
    robot::VecN dq = terms.J.transpose() * JJt.ldlt().solve(e);
    const double big = dq.cwiseAbs().maxCoeff();
    if (big > opt.max_step_rad) dq *= opt.max_step_rad / big;
    res.q = (res.q + dq).cwiseMax(lo).cwiseMin(hi);
  }
  return res;
}

Eigen::Matrix3d probeOrientationOnSkin(const Eigen::Vector3d& normal, const Eigen::Vector3d& sweep) {
  const Eigen::Vector3d z = -normal.normalized();
  Eigen::Vector3d y = sweep - sweep.dot(z) * z;
  if (y.norm() < 1e-9) y = z.unitOrthogonal();
  y.normalize();
  Eigen::Matrix3d R;
  R.col(0) = y.cross(z);
  R.col(1) = y;
  R.col(2) = z;
  return R;
}

robot::VecN probeDownSeed() {
  robot::VecN q;
  q << 0.0, 0.35, -0.9, 0.0, 0.55, 3.14159265358979323846;
  return q;
}

}  // namespace sonospine::sim
