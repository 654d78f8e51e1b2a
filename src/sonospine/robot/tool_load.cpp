#include "sonospine/robot/tool_load.hpp"

#include <Eigen/Geometry>

namespace sonospine::robot {

Wrench compensateGravity(const Wrench& reading, const Eigen::Matrix3d& R_S, const ToolLoad& tool, const Wrench& bias,
                         const Eigen::Vector3d& gravity) {
  const Eigen::Vector3d weight = tool.mass_kg * (R_S.transpose() * gravity);  // in the sensor frame
  Wrench out = reading - bias;
  out.head<3>() -= weight;
  out.tail<3>() -= tool.com_m.cross(weight);
  return out;
}

double contactForceEstimate_N(const Wrench& reading, const Eigen::Matrix3d& R_S, const ToolLoad& tool,
                              const Wrench& bias, const Eigen::Vector3d& gravity) {
  return -compensateGravity(reading, R_S, tool, bias, gravity)[2];
}

}  // namespace sonospine::robot
