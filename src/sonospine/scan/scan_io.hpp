#pragma once
// What the scan session needs from the world, so the same session runs on the
// digital twin and on real devices: a clock that advances one control period
// per step, joint state, force samples, and the two actuation inputs.
#include <Eigen/Core>
#include <optional>

#include "sonospine/control/inverse_dynamics_qp.hpp"
#include "sonospine/robot/robot_model.hpp"

namespace sonospine::scan {

/// One F/T sample turned into the normal contact force (gravity-compensated,
/// bias-removed as far as the back-end knows), f_c >= 0 pushing on the probe.
struct ForceSample {
  double arrival_s = 0.0;
  double force_N = 0.0;
  bool valid = true;
};

/// Ground truth that only a simulation knows (for the summary figures).
struct TruthSample {
  double contact_force_N = 0.0;   ///< true f_c along -z_E
  double spine_line_x_m = 0.0;    ///< x of the spinous-process line at the probe's y
  Eigen::Vector3d skin_normal_out = Eigen::Vector3d::UnitZ();  ///< under the probe face
};

class ScanIo {
 public:
  virtual ~ScanIo() = default;
  virtual double time() const = 0;
  virtual double controlPeriod_s() const = 0;
  virtual robot::RobotState jointState() const = 0;
  /// The joint torques the drives applied over the last period (the twin's
  /// motors; the xArm reports an estimate from its motor currents), when the
  /// back-end knows them: the contact force observer's input.
  virtual std::optional<robot::VecN> jointTorque() const = 0;
  /// A new force sample since the last call, if any.
  virtual std::optional<ForceSample> takeForceSample() = 0;
  virtual void setMode(control::ActuationMode mode) = 0;
  virtual void commandTorque(const robot::VecN& tau) = 0;
  virtual void commandVelocity(const robot::VecN& qd) = 0;
  /// Advances to the next control period.
  virtual void step() = 0;
  /// Ground truth at the current state, when the back-end is a simulation.
  virtual std::optional<TruthSample> truth() const { return std::nullopt; }
};

}  // namespace sonospine::scan
