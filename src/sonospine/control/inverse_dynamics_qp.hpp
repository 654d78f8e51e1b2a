#pragma once
// Inner loop (eq. 9-13): the QP over u = [tau; f_c] that tracks the virtual
// input v* of the outer loop under torque, force, friction and contact
// constraints. Each task of eq. (10) gives its rows as a value (task_rows.hpp:
// posture, position, orientation, force); this class stacks them,
//   v = A u + b,  v = [q''; p_u''; w_E'; f_c],  W = diag(task weights),
// into  min 1/2 u'Pu + q'u  with P = A'WA, q = A'W(b - v*), and adds the contact
// equality in its corrected form (DESIGN.md section 4):
//   J_c M^-1 [I, J_c^T] u = -J_c' q' - J_c Gamma,  Gamma = M^-1 (J_u^T f_u - h).
// The solver never sees the robot; it sees only the QpProblem built here.
#include <Eigen/Core>
#include <array>

#include "sonospine/control/qp_solver.hpp"
#include "sonospine/control/task_rows.hpp"
#include "sonospine/control/task_weights.hpp"
#include "sonospine/control/tasks.hpp"
#include "sonospine/robot/actuation_mode.hpp"

namespace sonospine::control {

/// Contact models: none (free space), one normal force along z_E with x_E, y_E
/// and the rotations unconstrained, or a sticking contact with a normal and
/// two tangential forces inside a linearised friction pyramid.
enum class ContactType { None, NormalPoint, FrictionPyramid };
/// torque: u is applied as joint torques. velocity: the QP's q'' is integrated
/// into a joint-velocity command; the normal direction is an admittance task
/// and the contact force enters as the measured value (no contact equality).
/// One type with sim::ActuationMode (robot/actuation_mode.hpp).
using robot::ActuationMode;

struct InverseDynamicsConfig {
  ContactType contact = ContactType::NormalPoint;
  ActuationMode mode = ActuationMode::Torque;
  TaskWeights weights{};
  double force_max_N = 25.0;
  double friction_coefficient = 0.3;  ///< pyramid half-width mu (FrictionPyramid only)
};

/// Contact geometry at this step, in I. normal_in points into the body (the
/// probe pushes along it; the patient's force on the robot is -normal_in f_c).
struct ContactGeometry {
  Vec3 normal_in = Vec3::UnitZ();
  Vec3 tangent_x = Vec3::UnitX();  ///< lateral direction (x_E)
  Vec3 tangent_y = Vec3::UnitY();  ///< sweep direction (y_E)
  Vec3 force_u_on_robot = Vec3::Zero();  ///< known tangential (friction) force on the probe, f_u
  double measured_force_N = 0.0;   ///< velocity mode: the normal force used in the dynamics
};

/// Contact geometry from frame E (normal = z_E).
ContactGeometry contactFromProbe(const robot::RobotTerms& t);

class InverseDynamicsQp {
 public:
  InverseDynamicsQp(const InverseDynamicsConfig& cfg, const robot::JointLimits& limits);

  /// Fills the QP for this step from the model terms, the contact geometry
  /// and the outer loop's v*; returns it (owned by this object).
  const QpProblem& build(const robot::RobotTerms& t, const ContactGeometry& c, const VirtualInput& v);

  int numVariables() const { return nu_; }
  int numForces() const { return nc_; }
  /// Joint torques, contact forces and q'' from a solution u.
  VecN torques(const Eigen::VectorXd& u) const { return u.head<kDof>(); }
  double normalForce(const Eigen::VectorXd& u) const;
  VecN jointAcceleration(const Eigen::VectorXd& u) const;
  /// The stacked task map of eq. (10) of the last build (for tests).
  const Eigen::MatrixXd& taskMatrix() const { return A_; }
  const Eigen::VectorXd& taskBias() const { return b_; }
  const Eigen::VectorXd& taskTarget() const { return vstar_; }
  /// The diagonal of W (one weight per stacked row).
  const Eigen::VectorXd& taskWeights() const { return w_; }
  /// The tasks of the last build in stacking order: posture, position,
  /// orientation, force (a task with no rows is absent).
  enum TaskIndex { kPosture = 0, kPosition = 1, kOrientation = 2, kForce = 3 };
  const TaskRows& task(TaskIndex k) const { return tasks_[static_cast<std::size_t>(k)]; }
  const InverseDynamicsConfig& config() const { return cfg_; }

 private:
  void updateAccelerationMap(const robot::RobotTerms& t, const ContactGeometry& c);
  void buildTasks(const robot::RobotTerms& t, const ContactGeometry& c, const VirtualInput& v);
  void stackTasks();
  void setContactEquality(const robot::RobotTerms& t, const ContactGeometry& c);
  void setBoundsAndPyramid();

  InverseDynamicsConfig cfg_;
  robot::JointLimits limits_;
  int nc_ = 0;       ///< contact forces that are QP variables
  int nu_ = 0;       ///< variables: 6 torques + nc_
  int npos_ = 0;     ///< controlled linear directions of E
  int rows_ = 0;
  std::array<TaskRows, 4> tasks_;     ///< posture, position, orientation, force (or the admittance row)
  Eigen::MatrixXd A_, B_, Jc_;        ///< B_ = M^-1 [I, J_c^T]
  Eigen::VectorXd b_, vstar_, w_;
  Eigen::MatrixXd Minv_;
  VecN gamma_ = VecN::Zero();
  QpProblem qp_;
};

}  // namespace sonospine::control
