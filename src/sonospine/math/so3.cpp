#include "sonospine/math/so3.hpp"

#include <Eigen/SVD>
#include <cmath>
#include <numbers>

namespace sonospine::math {

Mat3 hat(const Vec3& w) {
  Mat3 S;
  S << 0.0, -w.z(), w.y(),
       w.z(), 0.0, -w.x(),
      -w.y(), w.x(), 0.0;
  return S;
}

Vec3 vee(const Mat3& S) {
  return 0.5 * Vec3(S(2, 1) - S(1, 2), S(0, 2) - S(2, 0), S(1, 0) - S(0, 1));
}

Mat3 expSO3(const Vec3& w) {
  const double t2 = w.squaredNorm();
  const double t = std::sqrt(t2);
  double a, b;  // R = I + a S + b S^2
  if (t < 1e-4) {
    a = 1.0 - t2 / 6.0 + t2 * t2 / 120.0;
    b = 0.5 - t2 / 24.0 + t2 * t2 / 720.0;
  } else {
    a = std::sin(t) / t;
    b = (1.0 - std::cos(t)) / t2;
  }
  const Mat3 S = hat(w);
  return Mat3::Identity() + a * S + b * S * S;
}

double rotationAngle(const Mat3& R) {
  const Vec3 s = vee(R);  // sin(theta) n
  const double c = 0.5 * (R.trace() - 1.0);
  return std::atan2(s.norm(), c);
}

Vec3 logSO3(const Mat3& R) {
  const Vec3 s = vee(R);  // sin(theta) n
  const double c = 0.5 * (R.trace() - 1.0);
  const double sn = s.norm();
  const double theta = std::atan2(sn, c);
  if (theta < 1e-4) {
    // theta / sin(theta) ~ 1 + theta^2 / 6
    return (1.0 + theta * theta / 6.0) * s;
  }
  if (theta < std::numbers::pi - 1e-3) {
    return (theta / sn) * s;
  }
  // Near pi: (R + R^T)/2 - cos(theta) I = (1 - cos(theta)) n n^T.
  const Mat3 B = 0.5 * (R + R.transpose()) - c * Mat3::Identity();
  int k = 0;
  B.diagonal().maxCoeff(&k);
  Vec3 n = B.col(k);
  n.normalize();
  if (n.dot(s) < 0.0) n = -n;
  return theta * n;
}

Vec3 rotationError(const Mat3& R, const Mat3& Rd) {
  const Mat3 E = Rd.transpose() * R - R.transpose() * Rd;
  return R * (0.5 * vee(E));
}

Mat6 adjoint(const Mat3& R, const Vec3& p) {
  Mat6 A = Mat6::Zero();
  A.topLeftCorner<3, 3>() = R;
  A.topRightCorner<3, 3>() = hat(p) * R;
  A.bottomRightCorner<3, 3>() = R;
  return A;
}

Mat3 orthonormalize(const Mat3& M) {
  Eigen::JacobiSVD<Mat3> svd(M, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Mat3 U = svd.matrixU();
  const Mat3 V = svd.matrixV();
  if ((U * V.transpose()).determinant() < 0.0) U.col(2) = -U.col(2);
  return U * V.transpose();
}

}  // namespace sonospine::math
