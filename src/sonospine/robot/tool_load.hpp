#pragma once
// What hangs below the wrist's force/torque sensor (probe and holder), and
// the gravity compensation of the sensor's readings. The simulated sensor
// (sim/) and the real one (robot/ft300) share it.
//
// Reading convention: the wrench the tool exerts on the sensor, in the sensor
// frame (axes parallel to frame E), force first. A probe hanging straight down
// reads +m g along z; pressing the probe onto the skin drives F_z negative.
#include <Eigen/Core>

namespace sonospine::robot {

using Wrench = Eigen::Matrix<double, 6, 1>;

/// Mass and centre of mass (in the sensor frame) of what hangs below the sensor.
struct ToolLoad {
  double mass_kg = 0.25;
  Eigen::Vector3d com_m{0.0, 0.0, 0.06};
};

/// Removes the tool's weight from a reading taken with the sensor at
/// orientation R_S (sensor axes in the world frame) and the known bias:
/// returns the external wrench on the tool, in the sensor frame, about the
/// sensor origin (static estimate: the tool's inertia is ignored).
Wrench compensateGravity(const Wrench& reading, const Eigen::Matrix3d& R_S, const ToolLoad& tool,
                         const Wrench& bias = Wrench::Zero(),
                         const Eigen::Vector3d& gravity = Eigen::Vector3d(0.0, 0.0, -9.81));

/// Contact force along -z_E (f_c of DESIGN section 3) estimated from a
/// reading: the compensated force's component along -z of the sensor frame
/// (parallel to z_E).
double contactForceEstimate_N(const Wrench& reading, const Eigen::Matrix3d& R_S, const ToolLoad& tool,
                              const Wrench& bias = Wrench::Zero(),
                              const Eigen::Vector3d& gravity = Eigen::Vector3d(0.0, 0.0, -9.81));

}  // namespace sonospine::robot
