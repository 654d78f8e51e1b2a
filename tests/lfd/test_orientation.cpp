#include <gtest/gtest.h>

#include <numbers>
#include <random>

#include "sonospine/lfd/orientation.hpp"

using namespace sonospine::lfd;
using sonospine::math::Mat3;
using sonospine::math::Vec3;

namespace {
Vec3 randomUnit(std::mt19937& g) {
  std::normal_distribution<double> n(0.0, 1.0);
  return Vec3(n(g), n(g), n(g)).normalized();
}
// Independent construction of a rotation (Eigen's AngleAxis).
Mat3 angleAxis(double angle, const Vec3& axis) { return Eigen::AngleAxisd(angle, axis).toRotationMatrix(); }
}  // namespace

TEST(Orientation, RoundTripAtAllAnglesIncludingNearZeroAndPi) {
  std::mt19937 g(3);
  const std::vector<double> angles = {0.0,  1e-12, 1e-8,  1e-5,  9.9e-5, 1e-4,        1.01e-4,          0.3,
                                      1.0,  2.0,   3.0,   std::numbers::pi - 1.01e-3, std::numbers::pi - 1e-3, std::numbers::pi - 0.99e-3, std::numbers::pi - 1e-6,
                                      std::numbers::pi - 1e-9, std::numbers::pi};
  for (int trial = 0; trial < 30; ++trial) {
    const Mat3 Rref = angleAxis(std::uniform_real_distribution<double>(0, std::numbers::pi)(g), randomUnit(g));
    for (double a : angles) {
      const Vec3 n = randomUnit(g);
      const Mat3 R = Rref * angleAxis(a, n);
      const Vec3 r = toExpCoordinates(R, Rref);
      // Angle and axis: r = a n (or -a n at exactly pi, which is the same rotation).
      EXPECT_NEAR(r.norm(), a, 1e-9) << a;
      if (a < std::numbers::pi - 1e-6) {
        EXPECT_LT((r - a * n).norm(), 1e-8 * std::max(1.0, a) + 1e-15) << a;
      }
      const Mat3 back = fromExpCoordinates(r, Rref);
      EXPECT_LT((back - R).norm(), 1e-12) << "angle " << a;
      // And from coordinates: exp then log is the identity on |r| < pi.
      if (a < std::numbers::pi - 1e-9) {
        const Vec3 v = a * n;
        EXPECT_LT((toExpCoordinates(fromExpCoordinates(v, Rref), Rref) - v).norm(), 1e-9) << a;
      }
    }
  }
}

TEST(Orientation, ClosestEquivalentPicksTheNearestRepresentative) {
  const Vec3 n = Vec3(1, 2, 2) / 3.0;
  const Vec3 r = (std::numbers::pi - 0.1) * n;
  // Near -r's direction, the representative beyond pi in the other direction wins.
  const Vec3 alt = closestEquivalent(r, -(std::numbers::pi + 0.05) * n);
  EXPECT_LT((alt - (std::numbers::pi - 0.1 - 2 * std::numbers::pi) * n).norm(), 1e-12);
  EXPECT_LT((sonospine::math::expSO3(alt) - sonospine::math::expSO3(r)).norm(), 1e-12);
  EXPECT_LT((closestEquivalent(r, r) - r).norm(), 1e-15);
  EXPECT_LT((closestEquivalent(Vec3::Zero(), Vec3::Zero())).norm(), 1e-15);
  // Identity next to a rotation of 2 pi - eps: the 2 pi multiple along that axis.
  EXPECT_LT((closestEquivalent(Vec3::Zero(), (2 * std::numbers::pi - 0.01) * n) - 2 * std::numbers::pi * n).norm(), 1e-12);
}

TEST(Orientation, TrajectoryThroughPiStaysContinuous) {
  const Vec3 n = Vec3(0.3, -0.5, 0.8).normalized();
  const Mat3 Rref = angleAxis(0.4, Vec3::UnitZ());
  std::vector<Mat3> Rs;
  std::vector<double> angle;
  for (int i = 0; i <= 60; ++i) {
    angle.push_back(2.8 + 0.01 * i);  // through pi at i = 34
    Rs.push_back(Rref * angleAxis(angle.back(), n));
  }
  const auto r = toExpCoordinates(Rs, Rref);
  ASSERT_EQ(r.size(), Rs.size());
  for (size_t i = 0; i < r.size(); ++i) {
    EXPECT_LT((r[i] - angle[i] * n).norm(), 1e-9) << i;  // beyond pi: |r| > pi, no jump
    EXPECT_LT((fromExpCoordinates(r[i], Rref) - Rs[i]).norm(), 1e-12) << i;
    if (i > 0) {
      EXPECT_LT((r[i] - r[i - 1]).norm(), 0.011);
    }
  }
  // The principal value alone jumps at pi.
  EXPECT_GT((toExpCoordinates(Rs[35], Rref) - toExpCoordinates(Rs[33], Rref)).norm(), 6.0);
}
