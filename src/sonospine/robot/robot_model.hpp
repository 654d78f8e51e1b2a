#pragma once
// Robot description and rigid-body terms of the xArm 6 with its tool stack
// (FT300 + probe), computed by MuJoCo from models/xarm6/xarm6.xml.
//
//   RobotModel     immutable: the compiled MuJoCo model of the robot alone.
//   RobotState     the joint state (q, q').
//   RobotWorkspace mutable scratch memory (mjData) for one thread.
//   RobotTerms     what the controller needs at one state: pose of frame E,
//                  Jacobian at E, J' q', M, h = c + g.
// updateRobotTerms() allocates nothing.
#include <Eigen/Core>
#include <Eigen/Geometry>
#include <filesystem>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

struct mjModel_;
struct mjData_;

namespace sonospine::robot {

inline constexpr int kDof = 6;
using VecN = Eigen::Matrix<double, kDof, 1>;
using MatN = Eigen::Matrix<double, kDof, kDof>;
using Mat6N = Eigen::Matrix<double, 6, kDof>;

/// A model file that is missing or cannot be compiled. what() is one line: "file: reason".
class ModelError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// Default location of the robot description (the source tree's models/ folder).
std::filesystem::path defaultRobotModelPath();

/// The xArm 6's joint speed limit (its URDF's velocity limit, every joint);
/// MJCF has no velocity limit, so the description cannot carry it.
inline constexpr double kJointSpeedLimit_rad_per_s = 3.14;

struct JointLimits {
  VecN q_min_rad, q_max_rad, qd_max_rad_per_s, tau_max_Nm;
};

class RobotModel {
 public:
  /// Loads and compiles an MJCF (or URDF) file; throws ModelError. Frame E is
  /// the site named `probe_frame` or, when there is none (a URDF, whose
  /// frames are links), the body of that name (the link of a fixed joint, kept
  /// by `fusestatic="false"` in the URDF's <mujoco> element).
  static RobotModel load(const std::filesystem::path& file, const std::string& probe_frame = "probe_face");

  const mjModel_* mj() const { return model_.get(); }
  const JointLimits& limits() const { return limits_; }
  /// The site of frame E, or -1 when frame E is a body (probeBody()).
  int probeSite() const { return probe_site_; }
  /// The body frame E moves with (the site's body, or frame E's own body).
  int probeBody() const { return probe_body_; }
  const std::filesystem::path& file() const { return file_; }
  /// Reflected rotor inertia added to the diagonal of M (MJCF armature).
  const VecN& armature() const { return armature_; }
  /// Dry (Coulomb) friction of each joint, N m (MJCF frictionloss).
  const VecN& jointFriction_Nm() const { return friction_Nm_; }
  /// Viscous damping of each joint, N m s/rad (MJCF damping).
  const VecN& jointDamping_Nm_s() const { return damping_Nm_s_; }

 private:
  RobotModel() = default;
  std::shared_ptr<const mjModel_> model_;
  std::filesystem::path file_;
  JointLimits limits_{};
  VecN armature_ = VecN::Zero();
  VecN friction_Nm_ = VecN::Zero();
  VecN damping_Nm_s_ = VecN::Zero();
  int probe_site_ = -1;
  int probe_body_ = -1;
};

struct RobotState {
  VecN q = VecN::Zero();
  VecN qd = VecN::Zero();
};

/// Rigid-body terms at one state; spatial quantities in the base frame I.
struct RobotTerms {
  Eigen::Matrix3d R_E = Eigen::Matrix3d::Identity();  ///< orientation of frame E in I
  Eigen::Vector3d p_E = Eigen::Vector3d::Zero();      ///< origin of frame E in I (m)
  Mat6N J = Mat6N::Zero();          ///< rows 0-2: linear velocity of E, rows 3-5: angular velocity, in I
  Eigen::Matrix<double, 6, 1> Jdot_qdot = Eigen::Matrix<double, 6, 1>::Zero();  ///< J' q' (classical acceleration of E at q'' = 0)
  Eigen::Matrix<double, 6, 1> twist = Eigen::Matrix<double, 6, 1>::Zero();      ///< J q' = [v_E; w_E]
  MatN M = MatN::Zero();            ///< joint-space mass matrix (with armature)
  VecN h = VecN::Zero();            ///< c(q, q') + g(q)
};

class RobotWorkspace {
 public:
  explicit RobotWorkspace(const RobotModel& model);
  ~RobotWorkspace();
  RobotWorkspace(const RobotWorkspace&) = delete;
  RobotWorkspace& operator=(const RobotWorkspace&) = delete;
  RobotWorkspace(RobotWorkspace&&) noexcept;
  RobotWorkspace& operator=(RobotWorkspace&&) noexcept;
  mjData_* data() { return data_; }

 private:
  friend void updateRobotTerms(const RobotModel&, const RobotState&, RobotWorkspace&, RobotTerms&);
  mjData_* data_ = nullptr;
  std::vector<double> jacp_, jacr_, fullM_;
};

/// Forward kinematics, Jacobian, J' q', M and h at (q, q').
void updateRobotTerms(const RobotModel& model, const RobotState& state, RobotWorkspace& ws, RobotTerms& out);

/// Pose of frame E only (forward kinematics), for tests and planners.
void probePose(const RobotModel& model, const VecN& q, RobotWorkspace& ws, Eigen::Matrix3d& R_E, Eigen::Vector3d& p_E);

}  // namespace sonospine::robot
