// B-mode simulator invariants: geometry and determinism, shadow under bone,
// the spinous-process tip at its ground-truth pixel, nothing between lumbar
// processes, coupling loss at low force and tilt, clarity growing with force.
#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>

#include <cmath>
#include <cstdio>
#include <numbers>

#include "sonospine/sim/ultrasound_simulator.hpp"

namespace {

using namespace sonospine::sim;

constexpr int kL3 = 14;  // vertebra index (subject.hpp)

const Anatomy& anatomy() {
  static const Anatomy a(builtinSubject("subject-1"));
  return a;
}

const UltrasoundSimulator& simulator() {
  static const UltrasoundSimulator us;
  return us;
}

double tipY(int level) { return anatomy().vertebrae()[static_cast<size_t>(level)].spinous_tip.y(); }

/// Mean grey of rows [r0, r1) of one column.
double columnMean(const cv::Mat& img, int col, int r0, int r1) {
  r0 = std::max(0, r0);
  r1 = std::min(img.rows, r1);
  if (r1 <= r0) return 0.0;
  return cv::mean(img(cv::Range(r0, r1), cv::Range(col, col + 1)))[0];
}

TEST(UltrasoundSimulator, FrameGeometryAndSeededSpeckle) {
  const ProbePose p = probePoseOnBack(anatomy(), tipY(kL3), 0.0, 0.0, 0.0, 10.0);
  UltrasoundWorkspace a(5), b(5), c(6);
  const UltrasoundFrame fa = simulator().render(anatomy(), p.R_E, p.p_E, 0.0, 10.0, a);
  const UltrasoundFrame fb = simulator().render(anatomy(), p.R_E, p.p_E, 0.0, 10.0, b);
  const UltrasoundFrame fc = simulator().render(anatomy(), p.R_E, p.p_E, 0.0, 10.0, c);
  ASSERT_EQ(fa.image.cols, 640);
  ASSERT_EQ(fa.image.rows, 480);
  ASSERT_EQ(fa.image.type(), CV_8UC1);
  EXPECT_EQ(cv::norm(fa.image, fb.image, cv::NORM_INF), 0.0) << "same seed, same frame";
  EXPECT_GT(cv::norm(fa.image, fc.image, cv::NORM_L1) / (640.0 * 480.0), 5.0) << "another seed, other speckle";
  // The frame owns its pixels: the next render does not overwrite it.
  const cv::Mat copy = fa.image.clone();
  simulator().render(anatomy(), p.R_E, p.p_E, 0.0, 10.0, a);
  EXPECT_EQ(cv::norm(fa.image, copy, cv::NORM_INF), 0.0);
  EXPECT_NEAR(simulator().pixelOf(0.0, 0.0).x(), 320.0, 1e-12);
  EXPECT_NEAR(simulator().pixelOf(0.010, 0.030).y(), 240.0, 1e-9);
  EXPECT_NEAR(simulator().lateralOffset_mm(400.0), 10.0, 1e-12);
}

TEST(UltrasoundSimulator, RejectsBadConfig) {
  UltrasoundConfig cfg;
  cfg.columns_per_ray = 3;
  EXPECT_THROW(UltrasoundSimulator{cfg}, std::invalid_argument);
  cfg = UltrasoundConfig{};
  cfg.texture_cols = 100;
  EXPECT_THROW(UltrasoundSimulator{cfg}, std::invalid_argument);
}

TEST(UltrasoundSimulator, ShadowUnderBone) {
  // Over the L3 spinous process, 5 mm aside so laminae and a transverse process are in view too.
  const ProbePose p = probePoseOnBack(anatomy(), tipY(kL3), 0.005, 0.0, 0.0, 10.0);
  UltrasoundWorkspace ws(11);
  const UltrasoundFrame f = simulator().render(anatomy(), p.R_E, p.p_E, 0.0, 10.0, ws);
  int bone_cols = 0, open_cols = 0;
  double shadow_sum = 0.0, open_sum = 0.0;
  const double px = 0.125e-3;
  for (int col = 10; col < 630; col += 4) {
    const Eigen::Vector3d o = p.p_E + p.R_E.col(0) * ((col - 320) * px);
    const RayHit hit = anatomy().raycastBone(o, p.R_E.col(2), 0.06, 0.0);
    if (f.image.at<std::uint8_t>(0, col) < 60) continue;  // uncoupled edge column
    // Columns with bone on both sides too (the PSF spreads tissue 1 mm into the edge of a shadow).
    auto bone = [&](int c) {
      return anatomy().raycastBone(p.p_E + p.R_E.col(0) * ((c - 320) * px), p.R_E.col(2), 0.06, 0.0).hit;
    };
    if (hit.hit && hit.t < 0.045 && bone(col - 8) && bone(col + 8)) {
      const int r = static_cast<int>(hit.t / px);
      const double below = columnMean(f.image, col, r + 16, 480);  // from 2 mm below the bone
      EXPECT_LT(below, 20.0) << "column " << col << " bone at row " << r;
      shadow_sum += below;
      ++bone_cols;
    } else if (!hit.hit) {
      open_sum += columnMean(f.image, col, 200, 480);
      ++open_cols;
    }
  }
  ASSERT_GT(bone_cols, 20);
  ASSERT_GT(open_cols, 10);
  std::printf("shadow: mean grey %.1f below bone (%d columns) vs %.1f in soft tissue (%d columns)\n",
              shadow_sum / bone_cols, bone_cols, open_sum / open_cols, open_cols);
  EXPECT_GT(open_sum / open_cols, 40.0);
}

TEST(UltrasoundSimulator, TipAtItsGroundTruthPixel) {
  for (double offset_mm : {0.0, 6.0}) {
    const ProbePose p = probePoseOnBack(anatomy(), tipY(kL3), 1e-3 * offset_mm, 0.0, 0.0, 10.0);
    const SpinousGroundTruth gt = simulator().groundTruth(anatomy(), p.R_E, p.p_E, 0.0, 10.0);
    ASSERT_TRUE(gt.visible) << "offset " << offset_mm;
    EXPECT_TRUE(gt.tip_in_slice);
    EXPECT_EQ(gt.level, kL3);
    EXPECT_EQ(gt.tip_level, kL3);
    EXPECT_NEAR(gt.tip_elevation_mm, 0.0, 0.5);
    // Over a tip the summit of the cut is the tip itself.
    EXPECT_NEAR(gt.u, gt.tip_u, 2.0);
    EXPECT_NEAR(gt.v, gt.tip_v, 2.0);
    // The probe sits offset_mm towards +x (world) of the tip: the tip lies at -offset along x in the world.
    EXPECT_NEAR(gt.lateral_mm, -offset_mm * p.R_E(0, 0), 1.0);

    // The brightest echo within +-5 mm of the truth is at the truth.
    UltrasoundWorkspace ws(3);
    const UltrasoundFrame f = simulator().render(anatomy(), p.R_E, p.p_E, 0.0, 10.0, ws);
    cv::Mat smooth;
    cv::GaussianBlur(f.image, smooth, cv::Size(0, 0), 8.0, 2.0);  // 1 mm laterally: the cap, not its speckle
    const int u0 = static_cast<int>(std::lround(gt.u));
    const cv::Rect roi(u0 - 40, 0, 81, 480);
    cv::Point at;
    cv::minMaxLoc(smooth(roi), nullptr, nullptr, nullptr, &at);
    const double du = (at.x + roi.x - gt.u) * 0.125, dv = (at.y - gt.v) * 0.125;
    std::printf("offset %.0f mm: truth (%.1f, %.1f) px, brightest echo (%d, %d) px, %.2f mm apart\n", offset_mm, gt.u,
                gt.v, at.x + roi.x, at.y, std::hypot(du, dv));
    EXPECT_LT(std::hypot(du, dv), 1.0);
  }
}

TEST(UltrasoundSimulator, LateralOffsetMovesTheTip) {
  const ProbePose a = probePoseOnBack(anatomy(), tipY(kL3), 0.0, 0.0, 0.0, 10.0);
  const ProbePose b = probePoseOnBack(anatomy(), tipY(kL3), 0.008, 0.0, 0.0, 10.0);
  const SpinousGroundTruth ga = simulator().groundTruth(anatomy(), a.R_E, a.p_E, 0.0, 10.0);
  const SpinousGroundTruth gb = simulator().groundTruth(anatomy(), b.R_E, b.p_E, 0.0, 10.0);
  ASSERT_TRUE(ga.visible && gb.visible);
  EXPECT_NEAR(std::abs(gb.lateral_mm - ga.lateral_mm), 8.0, 0.5);
  // Moving the probe towards +x (world) moves the tip towards -x in the world as seen by the probe: along +x_E
  // when x_E points to -x.
  const double expected_sign = b.R_E(0, 0) < 0.0 ? 1.0 : -1.0;
  EXPECT_GT(expected_sign * (gb.lateral_mm - ga.lateral_mm), 0.0);
}

TEST(UltrasoundSimulator, NoSpinousProcessBetweenLumbarVertebrae) {
  const double y = 0.5 * (tipY(kL3) + tipY(kL3 - 1));
  const ProbePose p = probePoseOnBack(anatomy(), y, 0.0, 0.0, 0.0, 10.0);
  const SpinousGroundTruth gt = simulator().groundTruth(anatomy(), p.R_E, p.p_E, 0.0, 10.0);
  EXPECT_FALSE(gt.visible);
  EXPECT_FALSE(gt.tip_in_slice);
  EXPECT_GT(std::abs(gt.tip_elevation_mm), 10.0);
  // The centre rays miss the spinous processes; the first bone on the centre line is deep.
  const RayHit hit = anatomy().raycastBone(p.p_E, p.R_E.col(2), 0.06, 0.0);
  const ProbePose q = probePoseOnBack(anatomy(), tipY(kL3), 0.0, 0.0, 0.0, 10.0);
  const SpinousGroundTruth over = simulator().groundTruth(anatomy(), q.R_E, q.p_E, 0.0, 10.0);
  ASSERT_TRUE(over.visible);
  if (hit.hit) {
    EXPECT_GT(1e3 * hit.t, over.depth_mm + 10.0);
  }
  // No bright echo on the centre line above that depth.
  UltrasoundWorkspace ws(9);
  const UltrasoundFrame f = simulator().render(anatomy(), p.R_E, p.p_E, 0.0, 10.0, ws);
  const int rows = static_cast<int>((over.depth_mm + 8.0) / 0.125);
  double peak = 0.0;
  cv::minMaxLoc(f.image(cv::Range(24, rows), cv::Range(300, 341)), nullptr, &peak);
  EXPECT_LT(peak, 235.0);
}

TEST(UltrasoundSimulator, APressDeeperThanTheTissueOverBonePushesTheSpine) {
  // The twin's tissue model has no bone contact: a hard press on a thin
  // subject can put the face 2 mm inside a spinous process. The image shows
  // what a real press does: the tissue over the tip squeezed to
  // min_tissue_over_bone_mm and the spine pushed down the beam by the rest.
  const ProbePose over = probePoseOnBack(anatomy(), tipY(kL3), 0.0, 0.0, 0.0, 10.0);
  const Eigen::Vector3d tip = anatomy().vertebrae()[kL3].spinous_tip;
  ProbePose p = over;
  p.p_E = tip + 0.002 * over.R_E.col(2);  // 2 mm inside the bone
  ASSERT_LT(anatomy().boneDistance(p.p_E).distance, 0.0);
  const double layer_mm = UltrasoundConfig{}.min_tissue_over_bone_mm;
  const SpinousGroundTruth gt = simulator().groundTruth(anatomy(), p.R_E, p.p_E, 0.0, 10.0);
  EXPECT_TRUE(gt.visible);
  EXPECT_NEAR(gt.depth_mm, layer_mm, 1e-6);
  EXPECT_NEAR(gt.bone_displacement_mm, 2.0 + layer_mm, 0.05);  // the tip is the shallowest bone
  EXPECT_NEAR(gt.lateral_mm, 0.0, 1.5);
  EXPECT_NEAR(gt.tip_v * 0.125, layer_mm, 0.1);
  UltrasoundWorkspace ws(2);
  const UltrasoundFrame f = simulator().render(anatomy(), p.R_E, p.p_E, 0.0, 10.0, ws);
  EXPECT_NEAR(f.bone_displacement_mm, gt.bone_displacement_mm, 0.02);
  // The brightest echo of the centre line is the tip, shadow below it.
  cv::Point at;
  cv::minMaxLoc(f.image(cv::Range(0, 480), cv::Range(320, 321)), nullptr, nullptr, nullptr, &at);
  EXPECT_NEAR(at.y * 0.125, layer_mm, 0.5);
  EXPECT_LT(columnMean(f.image, 320, static_cast<int>((layer_mm + 2.5) / 0.125), 300), 10.0);
  EXPECT_GT(columnMean(f.image, 20, 24, 300), 30.0);
  // An ordinary press leaves the spine in place.
  const SpinousGroundTruth normal = simulator().groundTruth(anatomy(), over.R_E, over.p_E, 0.0, 10.0);
  EXPECT_EQ(normal.bone_displacement_mm, 0.0);
}

/// Columns whose top 40 mm are dark (no coupling).
int darkColumns(const cv::Mat& img) {
  int n = 0;
  for (int c = 0; c < img.cols; ++c) n += columnMean(img, c, 0, 320) < 12.0 ? 1 : 0;
  return n;
}

TEST(UltrasoundSimulator, CouplingLossAtLowForceAndTilt) {
  const double y = tipY(10);  // T11
  const ProbePose level = probePoseOnBack(anatomy(), y, 0.0, 0.0, 0.0, 10.0);
  const ProbePose tilted = probePoseOnBack(anatomy(), y, 0.0, 10.0 * std::numbers::pi / 180.0, 0.0, 10.0);
  UltrasoundWorkspace ws(21);
  const int level_10 = darkColumns(simulator().render(anatomy(), level.R_E, level.p_E, 0.0, 10.0, ws).image);
  const int level_1 = darkColumns(simulator().render(anatomy(), level.R_E, level.p_E, 0.0, 1.0, ws).image);
  const int tilted_10 = darkColumns(simulator().render(anatomy(), tilted.R_E, tilted.p_E, 0.0, 10.0, ws).image);
  const int tilted_3 = darkColumns(simulator().render(anatomy(), tilted.R_E, tilted.p_E, 0.0, 3.0, ws).image);
  const int none = darkColumns(simulator().render(anatomy(), level.R_E, level.p_E, 0.0, 0.0, ws).image);
  std::printf("dark columns: level 10 N %d, level 1 N %d, tilted 10 deg 10 N %d, tilted 3 N %d, 0 N %d\n", level_10,
              level_1, tilted_10, tilted_3, none);
  EXPECT_LT(level_10, 20);
  EXPECT_GT(level_1, level_10 + 100);
  EXPECT_GT(tilted_3, level_10 + 100);
  EXPECT_GT(tilted_10, level_10);
  EXPECT_GT(none, 600);
  const std::vector<double> c1 = simulator().columnCoupling(anatomy(), level.R_E, level.p_E, 0.0, 1.0);
  const std::vector<double> c10 = simulator().columnCoupling(anatomy(), level.R_E, level.p_E, 0.0, 10.0);
  for (size_t k = 0; k < c1.size(); ++k) EXPECT_LE(c1[k], c10[k] + 1e-12);
}

TEST(UltrasoundSimulator, ClarityIncreasesWithForce) {
  double previous = -1e9;
  for (double force : {7.0, 10.0, 15.0}) {
    double sum = 0.0;
    int n = 0;
    for (int level : {12, 13, 14, 15}) {  // L1..L4
      const ProbePose p = probePoseOnBack(anatomy(), tipY(level), 0.0, 0.0, 0.0, force);
      const SpinousGroundTruth gt = simulator().groundTruth(anatomy(), p.R_E, p.p_E, 0.0, force);
      ASSERT_TRUE(gt.visible) << "level " << level << " at " << force << " N";
      for (unsigned seed = 1; seed <= 3; ++seed) {
        UltrasoundWorkspace ws(seed);
        const UltrasoundFrame f = simulator().render(anatomy(), p.R_E, p.p_E, 0.0, force, ws);
        sum += echoContrast(f.image, gt.u, gt.v);
        ++n;
      }
    }
    const double contrast = sum / n;
    std::printf("force %.0f N: spinous echo contrast %.1f grey levels\n", force, contrast);
    EXPECT_GT(contrast, previous + 2.0);
    previous = contrast;
  }
}

TEST(UltrasoundSimulator, RayPerTwoColumnsMatchesRayPerColumn) {
  UltrasoundConfig cfg;
  cfg.columns_per_ray = 2;
  const UltrasoundSimulator half(cfg);
  const ProbePose p = probePoseOnBack(anatomy(), tipY(8), 0.003, 0.0, 0.0, 10.0);
  UltrasoundWorkspace a(4), b(4);
  const cv::Mat fa = simulator().render(anatomy(), p.R_E, p.p_E, 0.0, 10.0, a).image;
  const cv::Mat fb = half.render(anatomy(), p.R_E, p.p_E, 0.0, 10.0, b).image;
  cv::Mat diff;
  cv::absdiff(fa, fb, diff);
  const double differing = cv::countNonZero(diff > 40) / (640.0 * 480.0);
  EXPECT_LT(differing, 0.01);
}

}  // namespace
