// Cobb estimate (axial rotation and vertebral-body line) on the twin's bone
// surface seen straight from above, and the curve analysis of synthetic lines.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <cstdio>
#include <numbers>

#include "sonospine/imaging/cobb_estimate.hpp"
#include "sonospine/imaging/curve_measure.hpp"
#include "sonospine/sim/anatomy.hpp"
#include "sonospine/sim/subject.hpp"
#include "sonospine/sim/world.hpp"

using namespace sonospine::imaging;
namespace sim = sonospine::sim;

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kDeg = 180.0 / std::numbers::pi;

/// The twin's bone surface on a coronal grid (no scan): columns along +x,
/// rows from the neck towards the feet (-y), depth down (-z) from 10 mm above
/// the highest spinous-process tip; every pixel has data.
struct TwinView {
  CoronalImage coronal;
  BoneSurface bone;
  double x0_mm = 0.0, y0_mm = 0.0, z0_mm = 0.0;  ///< world position of pixel (0, 0), depth 0
  double col(double x_m) const { return (x_m * 1e3 - x0_mm) / coronal.column_spacing_mm; }
  double row(double y_m) const { return (y0_mm - y_m * 1e3) / coronal.row_spacing_mm; }
};

TwinView viewFromAbove(const sim::Anatomy& a, double spacing_mm) {
  const auto& vs = a.vertebrae();
  double ymax = -1e9, ymin = 1e9, ztop = -1e9;
  for (const sim::Vertebra& v : vs) {
    if (v.level >= sim::levelIndex("S1")) continue;
    ymax = std::max(ymax, v.spinous_tip.y());
    ymin = std::min(ymin, v.spinous_tip.y());
    ztop = std::max(ztop, v.spinous_tip.z());
  }
  TwinView t;
  t.x0_mm = sim::kMidlineX_m * 1e3 - 70.0;
  t.y0_mm = ymax * 1e3 + 10.0;
  t.z0_mm = ztop * 1e3 + 10.0;
  const int w = static_cast<int>(140.0 / spacing_mm), h = static_cast<int>(((ymax - ymin) * 1e3 + 20.0) / spacing_mm);
  CoronalImage& c = t.coronal;
  c.image = Image8(w, h, 100);
  c.column_spacing_mm = c.row_spacing_mm = spacing_mm;
  c.skin_depth_mm.assign(static_cast<std::size_t>(w) * static_cast<std::size_t>(h), 0.0f);
  t.bone.width = w;
  t.bone.height = h;
  t.bone.depth_mm.assign(c.skin_depth_mm.size(), static_cast<float>(kNaN));
  t.bone.echo.assign(c.skin_depth_mm.size(), 0);
  for (int r = 0; r < h; ++r)
    for (int col = 0; col < w; ++col) {
      const Eigen::Vector3d o((t.x0_mm + col * spacing_mm) * 1e-3, (t.y0_mm - r * spacing_mm) * 1e-3, t.z0_mm * 1e-3);
      const sim::RayHit hit = a.raycastBone(o, -Eigen::Vector3d::UnitZ(), 0.12);
      if (!hit.hit) continue;
      const std::size_t p = static_cast<std::size_t>(r) * static_cast<std::size_t>(w) + static_cast<std::size_t>(col);
      t.bone.depth_mm[p] = static_cast<float>(t.z0_mm - hit.point.z() * 1e3);
      t.bone.echo[p] = 200;
    }
  return t;
}

/// The spinous-process line as a detector would give it: the tips' columns,
/// linear between neighbouring tips (T1..L5).
std::vector<double> tipLine(const sim::Anatomy& a, const TwinView& t) {
  std::vector<Eigen::Vector2d> tips;  // (row, col)
  for (const sim::Vertebra& v : a.vertebrae())
    if (v.level < sim::levelIndex("S1")) tips.emplace_back(t.row(v.spinous_tip.y()), t.col(v.spinous_tip.x()));
  std::sort(tips.begin(), tips.end(), [](const auto& p, const auto& q) { return p.x() < q.x(); });
  std::vector<double> line(static_cast<std::size_t>(t.coronal.image.height), kNaN);
  for (std::size_t k = 0; k + 1 < tips.size(); ++k)
    for (int r = static_cast<int>(std::ceil(tips[k].x())); r <= static_cast<int>(std::floor(tips[k + 1].x())); ++r) {
      if (r < 0 || r >= static_cast<int>(line.size())) continue;
      const double f = (r - tips[k].x()) / (tips[k + 1].x() - tips[k].x());
      line[static_cast<std::size_t>(r)] = (1 - f) * tips[k].y() + f * tips[k + 1].y();
    }
  return line;
}

struct TwinCobb {
  double max_rotation_error_deg = 0.0;  ///< over the vertebrae rotated by more than 3 degrees
  double max_tilt_error_deg = 0.0;      ///< body line's tangent against the vertebrae's tilt, T2..L4
  double estimated_deg = 0.0, spa_deg = 0.0;
  int rotated = 0;                      ///< vertebrae checked for their rotation
  bool valid = false;
};

TwinCobb estimateOnTwin(const sim::Subject& subject_spec) {
  const sim::Anatomy a(subject_spec);
  const std::string subject = subject_spec.name;
  const TwinView t = viewFromAbove(a, 0.5);
  const CurveResult spinous = analyseLine(tipLine(a, t), 0.5, 0.5);
  CobbEstimateConfig cfg = scaledToHeight({}, a.subject().height_m);  // as the scan does: the height is known
  cfg.motion_smoothing_mm = 0.0;                         // no breathing in a single instant
  const CobbEstimate e = estimateCobb(t.coronal, t.bone, spinous, cfg);
  TwinCobb res;
  res.valid = e.valid && spinous.valid;
  if (!res.valid) {
    ADD_FAILURE() << subject << ": " << e.reason;
    return res;
  }
  res.spa_deg = spinous.spa_deg;
  res.estimated_deg = e.body.curves[static_cast<std::size_t>(e.body.primary)].angle_deg;
  const int h = t.coronal.image.height;
  for (const sim::Vertebra& v : a.vertebrae()) {
    if (v.level < sim::levelIndex("T2") || v.level > sim::levelIndex("L4")) continue;
    const int rt = static_cast<int>(std::lround(t.row(v.spinous_tip.y())));
    const int rc = static_cast<int>(std::lround(t.row(v.centre.y())));
    if (rt >= 0 && rt < h && std::abs(v.axial_rotation_deg) > 3.0 && std::isfinite(e.rotation_deg[static_cast<std::size_t>(rt)])) {
      res.max_rotation_error_deg =
          std::max(res.max_rotation_error_deg, std::abs(e.rotation_deg[static_cast<std::size_t>(rt)] - v.axial_rotation_deg));
      ++res.rotated;
      std::printf("  %s %s: rotation %.1f deg, true %.1f\n", subject.c_str(), sim::levelName(v.level),
                  e.rotation_deg[static_cast<std::size_t>(rt)], v.axial_rotation_deg);
    }
    // The body line's tangent at the vertebra's centre against the vertebra's coronal tilt
    // (the tilts define the true Cobb angle; the tangent grows towards +columns going down).
    if (rc >= 0 && rc < h && std::isfinite(e.body.tangent_deg[static_cast<std::size_t>(rc)]))
      res.max_tilt_error_deg =
          std::max(res.max_tilt_error_deg, std::abs(e.body.tangent_deg[static_cast<std::size_t>(rc)] + v.coronal_tilt_deg));
  }
  return res;
}

void printTwinCobb(const TwinCobb& r, const sim::Anatomy& a) {
  std::printf("%s on the anatomy: rotation error <= %.2f deg over %d vertebrae, body tilt error <= %.2f deg, "
              "SPA %.1f, estimate %.1f, true %.1f deg\n",
              a.subject().name.c_str(), r.max_rotation_error_deg, r.rotated, r.max_tilt_error_deg, r.spa_deg,
              r.estimated_deg, a.trueCobb_deg());
}

}  // namespace

TEST(CobbEstimate, RecoversTheTwinsAxialRotationAndBodyLine) {
  // subject-4: 45 degrees thoracic with marked apical rotation.
  const sim::Anatomy a(sim::builtinSubject("subject-4"));
  double max_rot = 0.0;
  for (const sim::Vertebra& v : a.vertebrae()) max_rot = std::max(max_rot, std::abs(v.axial_rotation_deg));
  ASSERT_GT(max_rot, 10.0);  // the case the estimate is for
  const TwinCobb r = estimateOnTwin(sim::builtinSubject("subject-4"));
  ASSERT_TRUE(r.valid);
  printTwinCobb(r, a);
  EXPECT_GE(r.rotated, 4);
  EXPECT_LT(r.max_rotation_error_deg, 3.5);
  EXPECT_LT(r.max_tilt_error_deg, 5.0);
  EXPECT_NEAR(r.estimated_deg, a.trueCobb_deg(), 3.0);
}

TEST(CobbEstimate, RecoversALumbarCurveOfASubjectFromFile) {
  // The example subject outside the built-ins: right lumbar, 32 degrees. Its
  // apical rotation (L2, -9.6 degrees) is the case the rotation smoothing trades against noise.
  const sim::Subject s = sim::loadSubject(std::string(SONOSPINE_SOURCE_DIR) + "/models/subjects/examples/lumbar-right-32.yaml");
  const sim::Anatomy a(s);
  const TwinCobb r = estimateOnTwin(s);
  ASSERT_TRUE(r.valid);
  printTwinCobb(r, a);
  EXPECT_GE(r.rotated, 3);
  EXPECT_LT(r.max_rotation_error_deg, 3.5);
  EXPECT_LT(r.max_tilt_error_deg, 5.0);
  EXPECT_NEAR(r.estimated_deg, a.trueCobb_deg(), 3.0);
}

TEST(CobbEstimate, InvalidWithoutASpinousLine) {
  CoronalImage c;
  c.image = Image8(10, 10, 100);
  c.column_spacing_mm = c.row_spacing_mm = 0.5;
  const CobbEstimate e = estimateCobb(c, BoneSurface{}, CurveResult{});
  EXPECT_FALSE(e.valid);
  EXPECT_FALSE(e.reason.empty());
}

namespace {

/// Points of x(y) (mm) on rows of 0.5 mm, as columns of 0.5 mm.
template <class F>
std::vector<double> lineOf(int rows, F x_mm) {
  std::vector<double> v(static_cast<std::size_t>(rows));
  for (int r = 0; r < rows; ++r) v[static_cast<std::size_t>(r)] = x_mm(r * 0.5) / 0.5;
  return v;
}

double tiltDeg(double slope) { return std::atan(slope) * kDeg; }

}  // namespace

TEST(AnalyseLine, SingleArcIsOneCurveWithItsEndTangents) {
  // x = A sin(pi y / L) over [0, L]: tangents +-atan(A pi / L) at the ends.
  const double L = 400.0, A = 25.0;
  const CurveResult r = analyseLine(lineOf(800, [&](double y) { return 60.0 + A * std::sin(std::numbers::pi * y / L); }), 0.5, 0.5);
  ASSERT_TRUE(r.valid) << r.reason;
  EXPECT_FALSE(r.double_curve());
  const double truth = 2.0 * tiltDeg(A * std::numbers::pi / L);
  EXPECT_NEAR(r.spa_deg, truth, 1.0);
  const CurveSegment& c = r.curves[static_cast<std::size_t>(r.primary)];
  EXPECT_NEAR(c.apex_row, 400, 10);
  EXPECT_TRUE(c.convex_to_positive_columns);  // the middle of the arc lies at +columns
}

TEST(AnalyseLine, SCurveOfTwoEqualHalvesIsDouble) {
  // x = A sin(2 pi y / L): two curves of 2 atan(2 pi A / L) each.
  const double L = 400.0, A = 12.0;
  const CurveResult r =
      analyseLine(lineOf(800, [&](double y) { return 60.0 + A * std::sin(2.0 * std::numbers::pi * y / L); }), 0.5, 0.5);
  ASSERT_TRUE(r.valid) << r.reason;
  ASSERT_TRUE(r.double_curve());
  const double truth = 2.0 * tiltDeg(2.0 * std::numbers::pi * A / L);
  EXPECT_NEAR(r.curves[static_cast<std::size_t>(r.primary)].angle_deg, truth, 1.5);
  EXPECT_NEAR(r.curves[static_cast<std::size_t>(r.secondary)].angle_deg, truth, 1.5);
  EXPECT_LT(r.curves[static_cast<std::size_t>(r.primary)].apex_row, r.curves[static_cast<std::size_t>(r.secondary)].apex_row);
  EXPECT_NE(r.curves[static_cast<std::size_t>(r.primary)].convex_to_positive_columns,
            r.curves[static_cast<std::size_t>(r.secondary)].convex_to_positive_columns);
}

TEST(AnalyseLine, SmallCompensatoryCurveKeepsItSingle) {
  // A 30-degree arc over the upper 300 mm, then a 6-degree counter-bend.
  const auto x = [](double y) {
    const double L1 = 300.0, A1 = 300.0 * std::tan(15.0 / kDeg) / std::numbers::pi;
    if (y <= L1) return A1 * std::sin(std::numbers::pi * y / L1);
    const double L2 = 100.0, A2 = 100.0 * std::tan(3.0 / kDeg) / std::numbers::pi;
    return -A2 * std::sin(std::numbers::pi * (y - L1) / L2);
  };
  const CurveResult r = analyseLine(lineOf(800, x), 0.5, 0.5);
  ASSERT_TRUE(r.valid) << r.reason;
  EXPECT_FALSE(r.double_curve());
  EXPECT_NEAR(r.spa_deg, 30.0, 1.5);
    EXPECT_NEAR(r.curves[static_cast<std::size_t>(r.primary)].apex_row, 300, 15);
}

TEST(AnalyseLine, CurveEndsAtTheTopOfASmallFirstRise) {
  // The tangent rises from 10 to 14 degrees over the first 100 mm (less than
  // the hysteresis), then falls linearly to -14 at 400 mm: the curve's upper
  // end is the most tilted row, at 100 mm, and its angle is 28 degrees (not
  // the 24 from the first row).
  const auto tangent = [](double y) { return y <= 100.0 ? 10.0 + 4.0 * y / 100.0 : 14.0 - 28.0 * (y - 100.0) / 300.0; };
  std::vector<double> cols(800);
  double x = 60.0;
  for (int r = 0; r < 800; ++r) {
    cols[static_cast<std::size_t>(r)] = x / 0.5;
    x += 0.5 * std::tan(tangent(r * 0.5 + 0.25) / kDeg);
  }
  CurveConfig cfg;
  ASSERT_GT(cfg.hysteresis_deg, 4.0);
  const CurveResult r = analyseLine(cols, 0.5, 0.5, cfg);
  ASSERT_TRUE(r.valid) << r.reason;
  const CurveSegment& c = r.curves[static_cast<std::size_t>(r.primary)];
  EXPECT_NEAR(c.upper_row, 200, 20);
  EXPECT_NEAR(r.spa_deg, 28.0, 1.5);
}

TEST(AnalyseLine, StraightLineHasNoStructuralCurve) {
  const CurveResult r = analyseLine(lineOf(600, [](double y) { return 50.0 + 0.05 * y; }), 0.5, 0.5);
  if (r.valid) {
    EXPECT_LT(r.spa_deg, 1.0);
    EXPECT_FALSE(r.double_curve());
  }
}

TEST(AnalyseLine, ShortHookAtTheEndIsNotACurve) {
  // A 24-degree arc over 350 mm, then the line swings 40 mm sideways within its last 40 mm
  // (the tracking leaving the spine at the sacrum): steep, but too short for a Cobb curve.
  const double L = 350.0, A = L * std::tan(12.0 / kDeg) / std::numbers::pi;
  const auto x = [&](double y) {
    if (y <= L) return A * std::sin(std::numbers::pi * y / L);
    const double u = (y - L) / 40.0;
    return 40.0 * u * u * (3.0 - 2.0 * u);
  };
  const CurveResult r = analyseLine(lineOf(780, x), 0.5, 0.5);
  ASSERT_TRUE(r.valid) << r.reason;
  EXPECT_FALSE(r.double_curve());
  EXPECT_NEAR(r.spa_deg, 24.0, 2.0);
  EXPECT_NEAR(r.curves[static_cast<std::size_t>(r.primary)].apex_row, 350, 20);
  // Without the minimum length the hook would be the primary curve.
  CurveConfig any_length;
  any_length.min_curve_mm = 0.0;
  EXPECT_GT(analyseLine(lineOf(780, x), 0.5, 0.5, any_length).spa_deg, 40.0);
}

TEST(AnalyseLine, UnrotatedSecondCurveIsCompensatory) {
  // An S of two equal curves (double by the angles alone). With the axial
  // rotation of a structural curve in both halves it stays double; when the
  // lower half's vertebrae are barely rotated it is a compensatory curve.
  const double L = 400.0, A = 12.0;
  const std::vector<double> line = lineOf(800, [&](double y) { return 60.0 + A * std::sin(2.0 * std::numbers::pi * y / L); });
  // Upper half bulges towards +columns: its processes turn towards -columns (negative rotation).
  std::vector<double> both(800), upper_only(800);
  for (int r = 0; r < 800; ++r) {
    const double y = r * 0.5;
    both[static_cast<std::size_t>(r)] = -8.0 * std::sin(2.0 * std::numbers::pi * y / L);
    upper_only[static_cast<std::size_t>(r)] = y < L / 2 ? both[static_cast<std::size_t>(r)] : 0.2 * both[static_cast<std::size_t>(r)];
  }
  const CurveResult d = analyseLine(line, 0.5, 0.5, {}, &both);
  ASSERT_TRUE(d.valid) << d.reason;
  EXPECT_TRUE(d.double_curve());
  EXPECT_GT(curveRotation(d.curves[static_cast<std::size_t>(d.secondary)], both), 4.0);
  const CurveResult s = analyseLine(line, 0.5, 0.5, {}, &upper_only);
  ASSERT_TRUE(s.valid) << s.reason;
  EXPECT_FALSE(s.double_curve());
  // Rotated the wrong way round (towards the concavity) is no structural rotation either.
  std::vector<double> wrong = both;
  for (int r = 400; r < 800; ++r) wrong[static_cast<std::size_t>(r)] = -wrong[static_cast<std::size_t>(r)];
  EXPECT_FALSE(analyseLine(line, 0.5, 0.5, {}, &wrong).double_curve());
  // No rotation known: the angles decide.
  const std::vector<double> unknown(800, std::numeric_limits<double>::quiet_NaN());
  EXPECT_TRUE(analyseLine(line, 0.5, 0.5, {}, &unknown).double_curve());
}

namespace {

/// A w x h coronal grid of 0.5 mm pixels, all with data, the skin 10 mm below
/// the first depth layer and bone `bone_mm` deep everywhere.
struct FlatView {
  CoronalImage cor;
  BoneSurface bone;
  FlatView(int w, int h, float bone_mm) {
    cor.image = Image8(w, h, 100);
    cor.column_spacing_mm = cor.row_spacing_mm = 0.5;
    cor.skin_depth_mm.assign(static_cast<std::size_t>(w * h), 10.0f);
    bone.width = w;
    bone.height = h;
    bone.depth_mm.assign(static_cast<std::size_t>(w * h), bone_mm);
  }
};

}  // namespace

TEST(SpinousBand, BoneAtTheSkinIsNotATip) {
  // Every row: a tip 7 mm below the skin, and beside it an "echo" 0.25 mm below
  // the skin (the shadow under a probe edge without contact starts at the skin).
  const int w = 100, h = 100;
  FlatView v(w, h, 30.0f);
  const CoronalImage& cor = v.cor;
  BoneSurface& bone = v.bone;
  for (int r = 0; r < h; ++r) {
    for (int c = 40; c < 45; ++c) bone.depth_mm[static_cast<std::size_t>(r * w + c)] = 10.25f;
    bone.depth_mm[static_cast<std::size_t>(r * w + 50)] = 17.0f;
  }
  const auto [a, b] = spinousBand(bone, cor);
  EXPECT_NEAR(a, 4.0, 1e-4);
  EXPECT_NEAR(b, 19.0, 1e-4);
  // Counting the echo at the skin, the band would hold only the first 12 mm.
  EXPECT_NEAR(spinousBand(bone, cor, 3.0, 12.0, 2.0, 0.0).second, 12.25, 1e-4);
}

TEST(KeepTipDetections, DropsDetectionsOnBoneBelowTheBand) {
  // A straight line of tips 12 mm below the skin (band 4 to 19 mm) on rows
  // 0-349; on rows 350-399 the detections step 10 mm sideways onto bone 50 mm
  // below the skin (the line has left the processes).
  const int w = 200, h = 400;
  FlatView v(w, h, 22.0f);
  CoronalImage& cor = v.cor;
  BoneSurface& bone = v.bone;
  cor.band_start_mm = 4.0;
  cor.band_end_mm = 19.0;
  std::vector<double> detected(static_cast<std::size_t>(h));
  for (int r = 0; r < h; ++r) {
    const bool tip = r < 350;
    const int c = tip ? 100 : 120;
    detected[static_cast<std::size_t>(r)] = c;
    bone.depth_mm[static_cast<std::size_t>(r * w + c)] = tip ? 22.0f : 60.0f;
  }
  const CurveConfig cfg;
  const CurveResult line = analyseLine(detected, 0.5, 0.5, cfg);
  ASSERT_TRUE(line.valid) << line.reason;
  const CurveResult kept = keepTipDetections(line, bone, cor, cfg);
  ASSERT_TRUE(kept.valid) << kept.reason;
  for (int r = 0; r < h; ++r) EXPECT_EQ(std::isfinite(kept.detected_col[static_cast<std::size_t>(r)]), r < 350) << r;
  // The line keeps to the tips: straight, at column 100, and it ends with them.
  for (int r = 0; r < 350; ++r) EXPECT_NEAR(kept.line_col[static_cast<std::size_t>(r)], 100.0, 1e-6) << r;
  EXPECT_FALSE(std::isfinite(kept.line_col[380]));
  EXPECT_GT(line.spa_deg, 5.0);  // the step read as a curve before
  EXPECT_NEAR(kept.detected_fraction, line.detected_fraction * 350.0 / 400.0, 1e-12);
  // Bone 2 mm below the band (within the 3 mm margin) is kept.
  for (int r = 350; r < h; ++r) bone.depth_mm[static_cast<std::size_t>(r * w + 120)] = 10.0f + 19.0f + 2.0f;
  const CurveResult near = keepTipDetections(line, bone, cor, cfg);
  EXPECT_TRUE(std::isfinite(near.detected_col[380]));
  EXPECT_DOUBLE_EQ(near.spa_deg, line.spa_deg);
  // Unknown band (0, 0): nothing is dropped.
  for (int r = 350; r < h; ++r) bone.depth_mm[static_cast<std::size_t>(r * w + 120)] = 60.0f;
  cor.band_end_mm = 0.0;
  const CurveResult same = keepTipDetections(line, bone, cor, cfg);
  EXPECT_TRUE(std::isfinite(same.detected_col[380]));
  EXPECT_DOUBLE_EQ(same.spa_deg, line.spa_deg);
}
