// BackSurface against an analytic surface: a cloud sampled from a known
// height field with noise, outliers and holes; normals and nearest points
// are checked against the surface's own.
#include <gtest/gtest.h>

#include <numbers>
#include <random>
#include <string>

#include "sonospine/perception/back_surface.hpp"

using namespace sonospine::perception;

namespace {
// z = z0 + a cos(2 pi x / Lx) + b y^2 : a back-like patch.
double height(double x, double y) { return 0.05 + 0.01 * std::cos(2 * std::numbers::pi * (x - 0.4) / 0.3) - 0.1 * y * y; }
Eigen::Vector3d normal(double x, double y) {
  const double hx = -0.01 * 2 * std::numbers::pi / 0.3 * std::sin(2 * std::numbers::pi * (x - 0.4) / 0.3);
  const double hy = -0.2 * y;
  return Eigen::Vector3d(-hx, -hy, 1.0).normalized();
}
std::vector<Eigen::Vector3d> cloud(std::mt19937& g, int n_outliers) {
  std::normal_distribution<double> noise(0.0, 0.0008);
  std::vector<Eigen::Vector3d> pts;
  for (double x = 0.25; x <= 0.55; x += 0.0015) {
    for (double y = -0.25; y <= 0.25; y += 0.0015) {
      if (std::hypot(x - 0.45, y - 0.1) < 0.01) continue;  // a hole
      pts.emplace_back(x, y, height(x, y) + noise(g));
    }
  }
  std::uniform_real_distribution<double> u(0.0, 1.0);
  for (int i = 0; i < n_outliers; ++i) pts.emplace_back(0.25 + 0.3 * u(g), -0.25 + 0.5 * u(g), 0.2 + 0.3 * u(g));
  pts.emplace_back(std::nan(""), 0.0, 0.0);
  return pts;
}
}  // namespace

TEST(BackSurface, NormalsMatchTheAnalyticSurfaceAndPointTowardsTheCamera) {
  std::mt19937 g(41);
  const BackSurface s = BackSurface::fromCloud(cloud(g, 200));
  ASSERT_GT(s.size(), 1000u);
  double worst_deg = 0, sum_deg = 0;
  int n = 0;
  for (std::size_t i = 0; i < s.size(); i += 7) {
    const Eigen::Vector3d& p = s.points()[i];
    if (p.x() < 0.27 || p.x() > 0.53 || std::abs(p.y()) > 0.23) continue;  // away from the border
    const double ang = std::acos(std::clamp(s.normals()[i].dot(normal(p.x(), p.y())), -1.0, 1.0)) * 180 / std::numbers::pi;
    worst_deg = std::max(worst_deg, ang);
    sum_deg += ang;
    ++n;
  }
  EXPECT_LT(sum_deg / n, 2.0);
  EXPECT_LT(worst_deg, 8.0);
}

TEST(BackSurface, OutliersAreRemovedAndQueriesLieOnTheSurface) {
  std::mt19937 g(42);
  const BackSurface s = BackSurface::fromCloud(cloud(g, 300));
  for (const auto& p : s.points()) EXPECT_LT(std::abs(p.z() - height(p.x(), p.y())), 0.006);
  std::uniform_real_distribution<double> ux(0.3, 0.5), uy(-0.2, 0.2);
  for (int k = 0; k < 200; ++k) {
    const double x = ux(g), y = uy(g);
    const SurfaceSample b = s.below(x, y, 0.006);
    const bool in_hole = std::hypot(x - 0.45, y - 0.1) < 0.018;  // at the hole (r = 1 cm) data lie on one side
    EXPECT_NEAR(b.point.z(), height(x, y), in_hole ? 0.003 : 0.0015);
    EXPECT_LT(b.distance_m, in_hole ? 0.012 : 0.004) << x << " " << y;
    EXPECT_GT(b.normal_out.z(), 0.9);
    const SurfaceSample q = s.nearest(Eigen::Vector3d(x, y, height(x, y) + 0.01));
    EXPECT_LT(q.distance_m, 0.0125);
    const SurfaceSample m = s.smoothed(b.point, 0.01);
    EXPECT_LT(std::acos(std::clamp(m.normal_out.dot(normal(x, y)), -1.0, 1.0)), 3.0 * std::numbers::pi / 180);
  }
}

TEST(BackSurface, TooSmallCloudIsAClearError) {
  std::vector<Eigen::Vector3d> few(10, Eigen::Vector3d::Zero());
  EXPECT_THROW((void)BackSurface::fromCloud(few), SurfaceError);
}

TEST(BackSurface, PointsBeyondSinglePrecisionAreRefusedAndHugeExtentsFiltered) {
  std::mt19937 g(43);
  // A pose 1e308 m away moves every point out of float's range: none is finite for PCL.
  std::vector<Eigen::Vector3d> far = cloud(g, 0);
  for (auto& p : far) p.x() += 1e308;
  try {
    (void)BackSurface::fromCloud(far);
    ADD_FAILURE() << "a cloud beyond float's range was accepted";
  } catch (const SurfaceError& e) {
    EXPECT_NE(std::string(e.what()).find("0 finite points"), std::string::npos) << e.what();
  }
  // A back seen with the room around it (stray points kilometres away, far
  // more voxels than 32-bit indices reach): still filtered, and the back's
  // surface is the one of the back alone.
  std::vector<Eigen::Vector3d> room = cloud(g, 0);
  const BackSurface alone = BackSurface::fromCloud(room);
  for (int i = 0; i < 40; ++i) room.emplace_back(5000.0 + 7.0 * i, -3000.0 + 11.0 * i, 2000.0 - 5.0 * i);
  const BackSurface with_room = BackSurface::fromCloud(room);
  // (The far points weaken the outlier removal's global statistics, so a few
  // more noisy back points stay; the surface does not move.)
  EXPECT_GE(with_room.size(), alone.size());
  for (const double x : {0.35, 0.40, 0.45})
    for (const double y : {-0.1, 0.0, 0.1}) {
      const SurfaceSample a = alone.below(x, y, 0.004), b = with_room.below(x, y, 0.004);
      EXPECT_NEAR(a.point.z(), b.point.z(), 5e-4) << x << ", " << y;
    }
}
