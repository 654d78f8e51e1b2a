// The planner against an analytic back: a midline groove that follows a
// lateral curve; the path must find the groove, and the references must
// advance at the sweep speed with z_E along the inward normal.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <random>

#include "sonospine/scan/scan_planner.hpp"
#include "sonospine/scan/twin_scan_io.hpp"
#include "sonospine/sim/anatomy.hpp"
#include "sonospine/sim/subject.hpp"
#include "sonospine/sim/twin.hpp"

using namespace sonospine;
using namespace sonospine::scan;

namespace {
double grooveX(double y) { return 0.40 + 0.012 * std::sin(std::numbers::pi * (y + 0.25) / 0.5); }
// A rounded back (higher at the midline) with a 3 mm deep, 2 cm wide groove on the midline.
double height(double x, double y) {
  const double dx = x - grooveX(y);
  return -0.03 - 0.4 * dx * dx - 0.003 * std::exp(-dx * dx / (2 * 0.008 * 0.008)) - 0.05 * y * y;
}
perception::BackSurface surface() {
  std::mt19937 g(51);
  std::normal_distribution<double> noise(0.0, 0.0005);
  std::vector<Eigen::Vector3d> pts;
  for (double x = 0.28; x <= 0.52; x += 0.002)
    for (double y = -0.26; y <= 0.26; y += 0.002) pts.emplace_back(x, y, height(x, y) + noise(g));
  return perception::BackSurface::fromCloud(pts);
}
}  // namespace

TEST(ScanPath, FollowsTheMidlineGrooveOfTheBack) {
  const perception::BackSurface s = surface();
  ScanPathConfig cfg;
  const ScanPath path = ScanPath::fromSurface(s, cfg);
  ASSERT_GT(path.stations().size(), 50u);
  double worst = 0;
  for (const auto& st : path.stations()) {
    worst = std::max(worst, std::abs(st.point.x() - grooveX(st.point.y())));
    EXPECT_NEAR(st.point.z(), height(st.point.x(), st.point.y()), 0.0015);
  }
  EXPECT_LT(worst, 0.002);
  EXPECT_NEAR(path.length_m(), 0.44, 0.01);
}

TEST(ScanPlanner, ReferencesAdvanceAtSweepSpeedWithProbeAlongInwardNormal) {
  const ScanPath path = ScanPath::fromSurface(surface());
  ScanPlanner planner(path, SweepConfig{0.003, 10.0});
  EXPECT_NEAR(planner.sweepDuration_s(), path.length_m() / 0.003, 1e-9);
  for (double t = 0; t < planner.sweepDuration_s(); t += 10.0) {
    const control::TaskReferences r0 = planner.sweepReference(t, 0.0);
    const control::TaskReferences r1 = planner.sweepReference(t + 1.0, 0.0);
    EXPECT_NEAR((r1.p - r0.p).norm(), 0.003, 2e-4);
    EXPECT_NEAR(r0.pd.norm(), 0.003, 1e-12);
    EXPECT_NEAR((r0.R.transpose() * r0.R - Eigen::Matrix3d::Identity()).norm(), 0.0, 1e-12);
    EXPECT_NEAR(r0.R.determinant(), 1.0, 1e-12);
    const PathStation st = path.at(0.003 * t);
    EXPECT_GT(r0.R.col(2).dot(-st.normal_out), 1.0 - 1e-9);  // z_E into the body
    EXPECT_GT(r0.R.col(1).y(), 0.99);                         // y_E towards the neck
    EXPECT_DOUBLE_EQ(r0.force_N, 10.0);
    // A lateral offset moves the reference along x_E.
    const control::TaskReferences rl = planner.sweepReference(t, 0.005);
    EXPECT_NEAR((rl.p - r0.p).dot(r0.R.col(0)), 0.005, 1e-12);
  }
  EXPECT_TRUE(planner.sweepReference(planner.sweepDuration_s() + 5, 0).pd.isZero());
}

TEST(ScanPlanner, DefaultForceFollowsBmi) {
  EXPECT_EQ(defaultForceN(22.0, false), 10.0);
  EXPECT_EQ(defaultForceN(17.0, false), 7.0);
  EXPECT_EQ(defaultForceN(32.0, false), 15.0);
  EXPECT_EQ(defaultForceN(22.0, true), 15.0);
}

TEST(ScanPath, UncoveredRangeIsAClearError) {
  ScanPathConfig cfg;
  cfg.end_y_m = 0.6;  // beyond the cloud
  EXPECT_THROW((void)ScanPath::fromSurface(surface(), cfg), std::runtime_error);
}

TEST(ScanPath, BodyAxesFollowTheSweepAndTheSkin) {
  // A path that wanders sideways along a back rising towards the neck: the
  // axis across the body ignores the wander and is horizontal for level skin.
  std::vector<Eigen::Vector3d> points, normals;
  for (int i = 0; i <= 40; ++i) {
    const double y = -0.2 + 0.01 * i;
    points.emplace_back(0.4 + 0.004 * std::sin(10.0 * y), y, 0.1 + 0.05 * y);
    normals.emplace_back(Eigen::Vector3d(0.0, -0.05, 1.0).normalized());
  }
  const ScanPath path = ScanPath::fromStations(points, normals);
  const Eigen::Vector3d across = path.acrossBody();
  const Eigen::Vector3d along = (points.back() - points.front()).normalized();
  EXPECT_LT((path.alongBody() - along).norm(), 1e-12);
  EXPECT_NEAR(across.norm(), 1.0, 1e-12);
  EXPECT_NEAR(across.dot(along), 0.0, 1e-12);
  EXPECT_NEAR(std::abs(across.x()), 1.0, 1e-3);
}

// The twin's depth camera on the most curved spines the subject schema allows:
// the planned path stays on the spinous-process line (the detector steers the
// last millimetres; a path on the flank cannot be steered back).
TEST(ScanPath, FindsTheSpineOfTheMostCurvedBacksOnTheTwin) {
  // label, subject; single curves reach further from their waist end than the old +-60 mm search window.
  const std::vector<std::pair<std::string, std::string>> backs{
      {"thoracic 80", "name: t80\nheight_m: 1.62\nbmi: 18.5\nspine: {curve: thoracic, cobb_deg: 80, apex_level: T8}\n"},
      {"lumbar 80", "name: l80\nheight_m: 1.62\nbmi: 18.5\nspine: {curve: lumbar, cobb_deg: 80, apex_level: L2}\n"},
      {"double 80 + 75", "name: d80\nheight_m: 1.55\nbmi: 17\nspine: {curve: double, cobb_deg: 80, apex_level: T8, "
                         "secondary_cobb_deg: 75, secondary_apex_level: L2}\n"},
      {"thoracic 58 left", "name: t58\nheight_m: 1.75\nbmi: 21\nspine: {curve: thoracic, cobb_deg: 58, apex_level: T9, side: left}\n"},
  };
  for (const auto& [label, yaml] : backs) {
    auto anatomy = std::make_shared<const sim::Anatomy>(sim::parseSubject(yaml, label));
    sim::Twin twin(sim::TwinConfig{}, anatomy);
    const ScanPath path = planPathOnTwin(twin);
    double worst = 0, sum = 0, reach = 0;
    const double x0 = anatomy->midline(path.stations().front().point.y()).x();
    for (const auto& st : path.stations()) {
      const double line_x = anatomy->midline(st.point.y()).x();
      worst = std::max(worst, std::abs(st.point.x() - line_x));
      sum += std::abs(st.point.x() - line_x);
      reach = std::max(reach, std::abs(line_x - x0));
    }
    const double mean = sum / static_cast<double>(path.stations().size());
    if (label.rfind("double", 0) != 0) {
      EXPECT_GT(reach, 0.06) << label << ": the spine should leave a +-60 mm window";
    }
    EXPECT_LT(worst, 0.016) << label;
    EXPECT_LT(mean, 0.006) << label;
  }
}
