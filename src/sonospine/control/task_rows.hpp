#pragma once
// The tasks of eq. (10) as values. Each task gives its rows of the stacked map
//   v = A u + b,   u = [tau; f_c],
// its desired value v* from the outer loop and its weight in W; the
// inverse-dynamics QP stacks them (inverse_dynamics_qp.hpp). A task function
// knows only its own rows: the motion tasks see the joint accelerations as the
// affine map q'' = B u + gamma of the dynamics (eq. 9).
//
// The functions fill a TaskRows of the task's size in place (it is never
// resized). The products of the motion tasks are assigned through Eigen's
// temporaries, as the former in-place build did: Eigen's rounding of an entry
// depends on which evaluation path it takes, and this keeps every entry, and so
// every scan, bit for bit what it was.
#include <Eigen/Core>

#include "sonospine/control/tasks.hpp"

namespace sonospine::control {

/// Rows v_k = A u + b of one task, tracked towards `target` with `weight`.
struct TaskRows {
  Eigen::MatrixXd A;       ///< rows x nu
  Eigen::VectorXd b;       ///< rows
  Eigen::VectorXd target;  ///< v*_k, rows
  double weight = 0.0;

  TaskRows() = default;
  /// Zero rows of this size (rows may be 0: the task is absent).
  TaskRows(int rows, int nu, double w);
  int rows() const { return static_cast<int>(b.size()); }
};

/// q'' = B u + gamma (B = M^-1 [I, J_c^T], gamma = M^-1 (J_u^T f_u - h)).
struct JointAccelerationMap {
  const Eigen::MatrixXd& B;  ///< kDof x nu
  const VecN& gamma;
};

/// Posture: q'' itself, towards q''*.
void postureTask(const JointAccelerationMap& qdd, const VecN& qdd_target, TaskRows& out);

/// Position of frame E along the first `out.rows()` columns of `directions`
/// (in I): S'(Jv q'' + Jv' q'), towards S' p''*.
void positionTask(const JointAccelerationMap& qdd, const robot::RobotTerms& t, const Mat3& directions,
                  const Vec3& pdd_target, TaskRows& out);

/// Orientation of frame E: Jw q'' + Jw' q' (the angular acceleration in I), towards w'*.
void orientationTask(const JointAccelerationMap& qdd, const robot::RobotTerms& t, const Vec3& wd_target,
                     TaskRows& out);

/// Contact force (torque mode): the force variables of u, the normal one
/// towards f*, the tangential ones (FrictionPyramid) towards zero.
/// `out.rows()` is the number of force variables, the last columns of u.
void forceTask(double force_target_N, TaskRows& out);

/// Normal admittance (velocity mode, one row): n'(Jv q'' + Jv' q'), the
/// acceleration of E into the body, towards the admittance's value.
void normalAccelerationTask(const JointAccelerationMap& qdd, const robot::RobotTerms& t, const Vec3& normal_in,
                            double normal_acc_target, TaskRows& out);

}  // namespace sonospine::control
