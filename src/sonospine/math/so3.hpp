#pragma once
// SO(3) and SE(3) helpers. Rotations are 3x3 matrices; angular vectors are in
// the frame stated by each function. Conventions: DESIGN.md section 3.
#include <Eigen/Core>
#include <Eigen/Geometry>

namespace sonospine::math {

using Vec3 = Eigen::Vector3d;
using Mat3 = Eigen::Matrix3d;
using Mat6 = Eigen::Matrix<double, 6, 6>;

/// Skew-symmetric matrix S(w) with S(w) v = w x v.
Mat3 hat(const Vec3& w);
/// Inverse of hat, reading the skew-symmetric part of S.
Vec3 vee(const Mat3& S);
/// Rodrigues' formula: rotation by |w| about w/|w|; exact to rounding for tiny |w|.
Mat3 expSO3(const Vec3& w);
/// Rotation vector w = theta n with theta in [0, pi], expSO3(logSO3(R)) == R.
/// Well conditioned near theta = 0 and theta = pi (where the axis comes from
/// the symmetric part of R and its sign from the skew part).
Vec3 logSO3(const Mat3& R);
/// Rotation angle of R in [0, pi], computed with atan2 for accuracy at both ends.
double rotationAngle(const Mat3& R);

/// Orientation error of eq. (8), in the base frame I:
///   e = R * 1/2 vee(Rd^T R - R^T Rd).
/// The paper prints 1/2 vee(R^T Rd - Rd^T R) together with a "-K e" law, which
/// drives R away from Rd; with this sign, w_dot = -Kp e - Kd w (w the spatial
/// angular velocity) makes R converge to Rd. For small errors e ~ -log(Rd R^T).
Vec3 rotationError(const Mat3& R, const Mat3& Rd);

/// Adjoint of the rigid transform (R, p): maps a twist [v; w] in the moving
/// frame to the reference frame: [R, hat(p) R; 0, R].
Mat6 adjoint(const Mat3& R, const Vec3& p);

/// Closest rotation matrix (polar decomposition via SVD).
Mat3 orthonormalize(const Mat3& M);

}  // namespace sonospine::math
