#pragma once
// Placing frame E: damped-least-squares inverse kinematics on RobotModel, and
// the probe orientation that sits a probe normal to the skin.
#include <Eigen/Core>

#include "sonospine/robot/robot_model.hpp"

namespace sonospine::sim {

struct IkOptions {
  int max_iterations = 300;
  double damping = 0.05;          ///< lambda of (J J^T + lambda^2 I)
  double tolerance_m = 1e-6;
  double tolerance_rad = 1e-5;
  double max_step_rad = 0.2;      ///< largest joint change per iteration
  double limit_margin_rad = 0.02; ///< stay this far inside the joint limits
};

struct IkResult {
  robot::VecN q = robot::VecN::Zero();
  bool converged = false;
  double position_error_m = 0.0;
  double orientation_error_rad = 0.0;
  int iterations = 0;
};

/// Joint angles that put frame E at (R_target, p_target), starting from q_seed.
IkResult solveProbeIk(const robot::RobotModel& model, robot::RobotWorkspace& ws, const Eigen::Matrix3d& R_target,
                      const Eigen::Vector3d& p_target, const robot::VecN& q_seed, const IkOptions& options = {});

/// Orientation of frame E with the probe normal to the skin: z_E = -normal
/// (into the body), y_E = `sweep` projected on the tangent plane, x_E = y_E x z_E.
Eigen::Matrix3d probeOrientationOnSkin(const Eigen::Vector3d& normal,
                                       const Eigen::Vector3d& sweep = Eigen::Vector3d::UnitY());

/// A configuration with the probe pointing down (-z), y_E along +y, above the
/// middle of the back (a good IK seed for the world layout of world.hpp).
robot::VecN probeDownSeed();

}  // namespace sonospine::sim
