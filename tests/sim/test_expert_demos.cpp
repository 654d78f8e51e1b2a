// The scripted expert: demos in the file contract, reproducible, and with the
// variability profile the paper describes (larger over the spinous bumps,
// smaller over thick adipose tissue).
#include <gtest/gtest.h>

#include "sonospine/sim/expert_demos.hpp"
#include "sonospine/sim/ik.hpp"

using namespace sonospine;

namespace {
double lateralSpread(const std::vector<lfd::Demonstration>& demos, int i) {
  double m = 0, q = 0;
  for (const auto& d : demos) m += d.p_m(i, 0);
  m /= static_cast<double>(demos.size());
  for (const auto& d : demos) q += (d.p_m(i, 0) - m) * (d.p_m(i, 0) - m);
  return std::sqrt(q / static_cast<double>(demos.size()));
}
}  // namespace

TEST(ExpertDemos, TwoHundredSamplesFromWaistToNeckReproducibly) {
  const sim::Anatomy a(sim::builtinSubject("phantom"));
  const auto d1 = sim::expertDemonstrations(a, 5, 3), d2 = sim::expertDemonstrations(a, 5, 3);
  ASSERT_EQ(d1.size(), 5u);
  for (std::size_t k = 0; k < d1.size(); ++k) {
    ASSERT_EQ(d1[k].samples(), 200);
    EXPECT_DOUBLE_EQ(d1[k].t_s[199], 199 * 0.05);
    EXPECT_EQ(d1[k].p_m, d2[k].p_m);
    EXPECT_NEAR(d1[k].p_m(0, 0), 0.0, 1e-12);
    EXPECT_GT(d1[k].p_m(199, 1), 0.3);  // swept well up the spine along y_E
    EXPECT_TRUE(d1[k].r_rad.allFinite());
    EXPECT_NEAR(d1[k].fz_N.mean(), 10.0, 1.0);
  }
}

TEST(ExpertDemos, CoverTheSweepRangeOfTheTwinsScans) {
  // Progress in a learned schedule means the same place on the back as in a
  // scan only if the demonstrations start and end where the scans do.
  for (const char* name : {"phantom", "subject-4"}) {
    SCOPED_TRACE(name);
    const sim::Anatomy a(sim::builtinSubject(name));
    const Eigen::Vector3d start = a.sweepStartSkin(), end = a.sweepEndSkin();
    // The last sample is 199/200 of the way; the probe frame at the start is the skin's.
    const double y_last = start.y() + (199.0 / 200.0) * (end.y() - start.y());
    const Eigen::Vector2d line = a.midline(y_last);
    const Eigen::Vector3d p_last(line.x(), y_last, line.y());
    const Eigen::Vector3d p_start(start.x(), start.y(), a.midline(start.y()).y());
    const Eigen::Matrix3d R0 = sim::probeOrientationOnSkin(a.skin(start.x(), start.y(), 0.0).normal());
    const Eigen::Vector3d want = R0.transpose() * (p_last - p_start);
    for (const auto& d : sim::expertDemonstrations(a, 5, 3)) {
      EXPECT_NEAR(d.p_m(199, 1), want.y(), 0.005);  // the operator's lateral and pace noise: a few mm
    }
  }
}

TEST(ExpertDemos, VariabilityIsLargerOverBumpsAndSmallerOverThickFat) {
  sim::Subject thin = sim::builtinSubject("subject-1");
  const sim::Anatomy a(thin);
  const sim::ExpertDemoConfig cfg;
  const auto& v = a.vertebrae()[static_cast<std::size_t>(sim::levelIndex("T8"))];
  const auto& w = a.vertebrae()[static_cast<std::size_t>(sim::levelIndex("T9"))];
  const double on_bump = sim::expertVariability(a, v.skin_above_tip.y(), cfg);
  const double between = sim::expertVariability(a, 0.5 * (v.skin_above_tip.y() + w.skin_above_tip.y()), cfg);
  EXPECT_GT(on_bump, 1.3 * between);  // (1 + bump_gain) / (1 + bump_gain * 0.46) for bumps 25 mm apart
  sim::Subject thick = thin;
  thick.fat_thickness_mm = thin.fat_thickness_mm * 1.3;
  EXPECT_LT(sim::expertVariability(sim::Anatomy(thick), v.skin_above_tip.y(), cfg), on_bump);
  // Measured over many demos: the lateral spread follows the profile.
  const auto demos = sim::expertDemonstrations(a, 40, 5);
  double spread = 0;
  for (int i = 0; i < 200; ++i) spread = std::max(spread, lateralSpread(demos, i));
  EXPECT_GT(spread, 1e-3);
  EXPECT_LT(spread, 2e-2);  // includes the pace variation along the curved spine
}

TEST(ExpertDemos, LateralSpreadIsLargerOverTheLumbarSpineAndLargestAtTheJunction) {
  const sim::Anatomy a(sim::builtinSubject("subject-1"));
  const sim::ExpertDemoConfig cfg;
  auto tipY = [&](const char* level) { return a.vertebrae()[static_cast<std::size_t>(sim::levelIndex(level))].skin_above_tip.y(); };
  EXPECT_NEAR(sim::expertRegionalLateralSpread(a, tipY("T6"), cfg), 1.0, 1e-3);
  EXPECT_NEAR(sim::expertRegionalLateralSpread(a, tipY("L4"), cfg), cfg.lumbar_lateral_gain, 0.05);
  const double junction = sim::expertRegionalLateralSpread(a, 0.5 * (tipY("T12") + tipY("L1")), cfg);
  EXPECT_NEAR(junction, cfg.junction_lateral_gain, 1e-9);
  // Measured over many demonstrations, in progress: the spread around the
  // junction is larger than over the mid-thoracic spine.
  const auto demos = sim::expertDemonstrations(a, 60, 9);
  const double y0 = a.sweepStartSkin().y(), y1 = a.sweepEndSkin().y();
  auto spreadAt = [&](double y) {
    const int i = static_cast<int>(std::lround(200.0 * (y - y0) / (y1 - y0)));
    if (i < 3 || i > 196) ADD_FAILURE() << "height " << y << " outside the sweep";
    if (i < 3 || i > 196) return 0.0;
    double s = 0;
    for (int j = i - 3; j <= i + 3; ++j) s += lateralSpread(demos, j);
    return s / 7.0;
  };
  EXPECT_GT(spreadAt(0.5 * (tipY("T12") + tipY("L1"))), 1.5 * spreadAt(0.5 * (tipY("T6") + tipY("T7"))));
}

TEST(ExpertDemos, AllDemonstrationsShareTheStartsSkinFrame) {
  // Without lateral and pace variability the probe follows the same line every
  // time: the positions agree across demonstrations although each tilts the
  // probe differently from its first sample on. (In each one's own tilted first
  // frame the back's sagittal curve turned into millimetres of lateral spread.)
  const sim::Anatomy a(sim::builtinSubject("subject-1"));
  sim::ExpertDemoConfig cfg;
  cfg.lateral_std_mm = 0.0;
  cfg.pace_std = 0.0;
  const auto demos = sim::expertDemonstrations(a, 20, 11, cfg);
  double spread = 0.0;
  for (int i = 0; i < 200; ++i) spread = std::max(spread, lateralSpread(demos, i));
  EXPECT_LT(spread, 1e-6);
  // ... while their orientations do differ, from the first sample on.
  EXPECT_GT((demos[0].r_rad.row(0) - demos[1].r_rad.row(0)).norm(), 1e-3);
}
