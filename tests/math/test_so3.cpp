#include <gtest/gtest.h>

#include <numbers>
#include <random>

#include "sonospine/math/so3.hpp"

using namespace sonospine::math;

namespace {
Vec3 randomUnit(std::mt19937& g) {
  std::normal_distribution<double> n(0.0, 1.0);
  return Vec3(n(g), n(g), n(g)).normalized();
}
// Rotation from an independent construction (Eigen's AngleAxis).
Mat3 angleAxis(double angle, const Vec3& axis) { return Eigen::AngleAxisd(angle, axis).toRotationMatrix(); }
}  // namespace

TEST(So3, HatVeeRoundTripAndCross) {
  const Vec3 w(0.3, -1.2, 2.5), v(-0.7, 0.1, 0.4);
  EXPECT_TRUE(vee(hat(w)).isApprox(w));
  EXPECT_TRUE((hat(w) * v).isApprox(w.cross(v)));
  EXPECT_TRUE((hat(w) + hat(w).transpose()).isZero());
}

TEST(So3, ExpMatchesAngleAxis) {
  std::mt19937 g(1);
  std::uniform_real_distribution<double> a(0.0, std::numbers::pi);
  for (int i = 0; i < 1000; ++i) {
    const Vec3 n = randomUnit(g);
    const double t = a(g);
    EXPECT_LT((expSO3(t * n) - angleAxis(t, n)).norm(), 1e-13);
  }
  EXPECT_LT((expSO3(Vec3(1e-9, 0, 0)) - angleAxis(1e-9, Vec3::UnitX())).norm(), 1e-16);
}

TEST(So3, ExpLogRoundTripIncludingNearZeroAndPi) {
  std::mt19937 g(2);
  std::uniform_real_distribution<double> a(0.0, std::numbers::pi);
  std::uniform_real_distribution<double> tiny(0.0, 1e-6);
  int count = 0;
  for (int i = 0; i < 10000; ++i) {
    const Vec3 n = randomUnit(g);
    double t;
    switch (i % 4) {
      case 0: t = tiny(g); break;              // within 1e-6 of 0
      case 1: t = std::numbers::pi - tiny(g); break;       // within 1e-6 of pi
      default: t = a(g);
    }
    const Mat3 R = angleAxis(t, n);
    const Vec3 w = logSO3(R);
    ASSERT_LE(w.norm(), std::numbers::pi + 1e-12);
    EXPECT_LT((expSO3(w) - R).norm(), 1e-9) << "angle " << t;
    EXPECT_NEAR(rotationAngle(R), t, 1e-9);
    if (t < std::numbers::pi - 1e-5) {
      // Away from pi the rotation vector is unique.
      EXPECT_LT((w - t * n).norm(), 1e-9) << "angle " << t;
    }
    ++count;
  }
  EXPECT_EQ(count, 10000);
}

TEST(So3, LogOfExactPiRotations) {
  for (const Vec3& n : {Vec3(Vec3::UnitX()), Vec3(Vec3::UnitY()), Vec3(Vec3::UnitZ()), Vec3(Vec3(1, 1, 0).normalized())}) {
    const Mat3 R = angleAxis(std::numbers::pi, n);
    const Vec3 w = logSO3(R);
    EXPECT_NEAR(w.norm(), std::numbers::pi, 1e-12);
    EXPECT_LT((expSO3(w) - R).norm(), 1e-12);
  }
}

TEST(So3, RotationErrorDrivesTowardsTarget) {
  // Integrate R' = hat(w) R with w' = -Kp e - Kd w: the angle to Rd must decay.
  std::mt19937 g(3);
  for (int trial = 0; trial < 20; ++trial) {
    const Mat3 Rd = angleAxis(2.0, randomUnit(g));
    Mat3 R = angleAxis(2.5, randomUnit(g)) * Rd;
    Vec3 w = Vec3::Zero();
    const double kp = 25.0, kd = 10.0, dt = 1e-3;
    double prev = rotationAngle(Rd.transpose() * R);
    for (int k = 0; k < 4000; ++k) {
      const Vec3 e = rotationError(R, Rd);
      w += dt * (-kp * e - kd * w);
      R = orthonormalize(expSO3(dt * w) * R);
      const double ang = rotationAngle(Rd.transpose() * R);
      if (k % 100 == 0) {
        EXPECT_LE(ang, prev + 1e-9);  // critically damped: monotone decay
        prev = ang;
      }
    }
    EXPECT_LT(rotationAngle(Rd.transpose() * R), 1e-4);
  }
}

TEST(So3, RotationErrorSmallAngleIsLogOfRelativeRotation) {
  const Mat3 Rd = angleAxis(0.7, Vec3(1, 2, 3).normalized());
  const Vec3 d(1e-4, -2e-4, 3e-4);
  const Mat3 R = expSO3(d) * Rd;  // rotated by d in I
  EXPECT_LT((rotationError(R, Rd) - d).norm(), 1e-10);
}

TEST(So3, AdjointMapsTwists) {
  // A body twist [v; w] at frame B = (R, p) equals the twist of a point at p in I.
  const Mat3 R = angleAxis(0.4, Vec3(0, 1, 1).normalized());
  const Vec3 p(0.1, -0.2, 0.3), v_b(0.01, 0.02, -0.03), w_b(0.5, -0.1, 0.2);
  Eigen::Matrix<double, 6, 1> tw;
  tw << v_b, w_b;
  const Eigen::Matrix<double, 6, 1> ts = adjoint(R, p) * tw;
  // Spatial angular velocity R w_b; spatial linear velocity at the origin of I: R v_b + p x (R w_b).
  EXPECT_TRUE(ts.tail<3>().isApprox(R * w_b));
  EXPECT_TRUE(ts.head<3>().isApprox(R * v_b + p.cross(R * w_b)));
}
