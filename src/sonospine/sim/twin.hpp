#pragma once
// The digital twin: a MuJoCo scene of the xArm 6 with FT300 and probe, a
// subject's back as an explicit tissue model, and simulated sensors.
//
// The Subject/Anatomy (or any TissueSurface) stay immutable; the Twin owns the
// mutable state: the MuJoCo data, the actuation inputs, the sensor models and
// their random streams (all derived from one seed, no globals).
//
// One step() is one physics step (1 kHz, the model's timestep):
//   1. kinematics and velocities at the current state (mj_step1),
//   2. the tissue model on the probe face -> xfrc_applied on the probe body,
//   3. actuation: the torque input, or the velocity servo's torque,
//   4. dynamics and integration (mj_step2); the F/T sensor sees the state of 1-3.
#include <Eigen/Core>
#include <cstdint>
#include <deque>
#include <filesystem>
#include <memory>
#include <random>

#include "sonospine/robot/actuation_mode.hpp"
#include "sonospine/robot/robot_model.hpp"
#include "sonospine/sim/anatomy.hpp"
#include "sonospine/sim/depth_camera.hpp"
#include "sonospine/sim/ft_sensor.hpp"
#include "sonospine/sim/ik.hpp"
#include "sonospine/sim/tissue.hpp"

struct mjModel_;
struct mjData_;

namespace sonospine::sim {

/// models/scene/twin.xml.
std::filesystem::path defaultSceneModelPath();

/// Torque or joint-velocity drives (robot/actuation_mode.hpp).
using robot::ActuationMode;

/// The joint-velocity mode of the real xArm (mode 4): commands are latched at
/// the servo rate after a latency; a stiff PD in the twin tracks the
/// integrated command, torque-limited by the actuator ranges.
struct VelocityServoConfig {
  double rate_hz = 250.0;
  double latency_s = 0.004;
  double kp_per_s2 = 6400.0;  ///< position gain (acceleration per rad), computed torque M (kp e + kd e')
  double kd_per_s = 160.0;
  double max_lead_rad = 0.05; ///< the reference never runs further than this ahead of q
  double max_speed_rad_per_s = robot::kJointSpeedLimit_rad_per_s;
};

struct TwinConfig {
  std::filesystem::path scene = defaultSceneModelPath();
  std::uint64_t seed = 1;
  ActuationMode mode = ActuationMode::Torque;
  VelocityServoConfig velocity;
  /// Share of the description's joint friction (frictionloss) left in torque
  /// mode: a torque-controlled drive compensates most of its own friction
  /// (the xArm has no torque interface, so this mode is an idealisation).
  /// Velocity mode keeps the full friction; the arm's servo overcomes it.
  double torque_mode_friction_fraction = 0.1;
  FtSensorConfig ft;
  TissueContactConfig contact;
  DepthCameraConfig camera;
};

class Twin {
 public:
  /// A twin around a subject's back.
  Twin(const TwinConfig& config, std::shared_ptr<const Anatomy> anatomy);
  /// A twin around any soft surface (for example a FlatPatch).
  Twin(const TwinConfig& config, std::shared_ptr<const TissueSurface> surface);
  ~Twin();
  Twin(const Twin&) = delete;
  Twin& operator=(const Twin&) = delete;

  // Time.
  double time() const;
  double timestep() const;
  void step();
  /// Steps until time() has advanced by `seconds` (rounded to whole steps).
  void advance(double seconds);

  /// Back to time 0 at (q, qd): clears inputs, servo and sensor histories; the
  /// random streams restart from the seed.
  void reset(const robot::VecN& q, const robot::VecN& qd = robot::VecN::Zero());

  // Inputs.
  void setMode(ActuationMode mode);
  ActuationMode mode() const { return mode_; }
  /// Joint torques for `torque` mode (clamped to the actuator ranges).
  void setTorque(const robot::VecN& tau);
  /// Joint-velocity command for `velocity` mode; takes effect after the latency at the next servo tick.
  void setJointVelocityCommand(const robot::VecN& qd);
  /// Rigid displacement of the patient (fault injection: a shift, a cough):
  /// from the next step the tissue contact sees the surface translated by
  /// `offset_m` (world) and moving at `rate_m_per_s`, until set again. The
  /// anatomy, depth camera and heightfield keep the resting surface; reset()
  /// clears the offset.
  void setSurfaceOffset(const Eigen::Vector3d& offset_m, const Eigen::Vector3d& rate_m_per_s = Eigen::Vector3d::Zero());
  const Eigen::Vector3d& surfaceOffset() const { return surface_offset_; }

  // Outputs.
  robot::RobotState jointState() const;
  /// Torque applied by the actuators in the last step.
  robot::VecN appliedTorque() const;
  /// True contact of the last step (the state before its integration).
  const ContactState& contact() const { return contact_; }
  /// Pose of frame E at the current state (after the last step or reset).
  void probePose(Eigen::Matrix3d& R_E, Eigen::Vector3d& p_E) const;
  /// Orientation of the F/T sensor frame (site ft_frame) in the world, current state.
  Eigen::Matrix3d sensorRotation() const;
  /// The noise-free sensor wrench of the last step (reading convention of ft_sensor.hpp).
  const Wrench& trueSensorWrench() const { return true_ft_; }
  /// A new F/T sample, once per sample.
  bool takeFtSample(FtSample& out) { return ft_.takeNew(out); }
  const FtSensorModel& ftSensor() const { return ft_; }
  /// Mass and centre of mass of the probe below the sensor (from the model).
  ToolLoad toolLoad() const;
  /// One depth image of the surface now (config().camera unless given).
  PointCloud captureDepth();
  PointCloud captureDepth(const DepthCameraConfig& camera);

  /// Solves IK so that frame E sits `depth_m` below the skin point above
  /// (x, y), normal to the skin, y_E along +y, and resets the twin there at
  /// rest. Returns the IK result (the twin is reset only when it converged).
  IkResult placeProbeOnSkin(double x, double y, double depth_m = 0.0);

  // Models.
  const TwinConfig& config() const { return config_; }
  const TissueSurface& surface() const { return *surface_; }
  /// The subject's anatomy, or null for a plain surface.
  const Anatomy* anatomy() const { return anatomy_.get(); }
  /// The robot alone (same dynamics as the scene), for controllers and IK.
  const robot::RobotModel& robotModel() const { return robot_; }
  const mjModel_* mujocoModel() const { return model_; }
  const mjData_* mujocoData() const { return data_; }

 private:
  Twin(const TwinConfig& config, std::shared_ptr<const TissueSurface> surface, std::shared_ptr<const Anatomy> anatomy);
  void fillHeightfield();
  void servoTorque(robot::VecN& tau);
  void applyJointFriction();

  TwinConfig config_;
  std::shared_ptr<const TissueSurface> surface_;
  std::shared_ptr<const Anatomy> anatomy_;
  robot::RobotModel robot_;
  mjModel_* model_ = nullptr;
  mjData_* data_ = nullptr;
  int probe_body_ = -1, probe_site_ = -1, ft_site_ = -1, force_adr_ = -1, torque_adr_ = -1;
  TissueContactModel tissue_;
  ContactState contact_;
  Wrench true_ft_ = Wrench::Zero();
  FtSensorModel ft_;
  std::mt19937_64 camera_rng_;

  ActuationMode mode_ = ActuationMode::Torque;
  robot::VecN tau_cmd_ = robot::VecN::Zero();
  // Velocity servo.
  std::deque<std::pair<double, robot::VecN>> pending_;  ///< (time it becomes visible, command)
  robot::VecN qd_latched_ = robot::VecN::Zero();
  robot::VecN q_ref_ = robot::VecN::Zero();
  long step_count_ = 0;
  int servo_period_steps_ = 4;
  robot::VecN scratch_a_ = robot::VecN::Zero(), scratch_b_ = robot::VecN::Zero();
  Eigen::Vector3d surface_offset_ = Eigen::Vector3d::Zero(), surface_offset_rate_ = Eigen::Vector3d::Zero();
};

}  // namespace sonospine::sim
