// Spinous-process line and angle from a coronal image.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <random>

#include "sonospine/imaging/curve_measure.hpp"

using namespace sonospine::imaging;

namespace {

/// Coronal image (0.5 mm pixels) with a bright 2 mm wide line at column
/// x(r) = 100 + a * sin(2 pi r / period) (pixels) on speckle.
CoronalImage sineLine(double amp_px, double period_px, unsigned seed = 1) {
  CoronalImage c;
  c.image = Image8(200, 800);
  c.column_spacing_mm = c.row_spacing_mm = 0.5;
  std::mt19937 rng(seed);
  for (int r = 0; r < 800; ++r) {
    const double x = 100 + amp_px * std::sin(2 * std::numbers::pi * r / period_px);
    for (int col = 0; col < 200; ++col) {
      int v = 20 + static_cast<int>(rng() % 40);
      if (std::abs(col - x) <= 2.0) v = 200 + static_cast<int>(rng() % 40);
      c.image.at(col, r) = static_cast<std::uint8_t>(v);
    }
  }
  return c;
}

}  // namespace

TEST(CurveMeasure, SineLineGivesTheAngleBetweenItsSteepestTangents) {
  const double amp = 30.0, period = 800.0;  // 15 mm amplitude over 400 mm
  const CurveResult r = measureCurve(sineLine(amp, period));
  ASSERT_TRUE(r.valid) << r.reason;
  EXPECT_GT(r.detected_fraction, 0.95);
  // Steepest slopes +-2 pi a / period at r = 0, 400 and 800; the ends are
  // excluded by the smoothing margin, so the tangent at r = 400 and the
  // steepest one inside the margin bound the angle.
  const double steep = std::atan(2 * std::numbers::pi * amp / period) * 180 / std::numbers::pi;
  EXPECT_NEAR(r.spa_deg, 2 * steep, 0.1 * 2 * steep);
  EXPECT_NEAR(r.row_min_tilt, 400, 30);
  // The smoothed line follows the truth within a pixel in the middle.
  for (int row = 100; row < 700; row += 50)
    EXPECT_NEAR(r.line_col[static_cast<std::size_t>(row)], 100 + amp * std::sin(2 * std::numbers::pi * row / period), 1.0);
}

TEST(CurveMeasure, StraightLineHasNoAngle) {
  const CurveResult r = measureCurve(sineLine(0.0, 800.0, 5));
  ASSERT_TRUE(r.valid) << r.reason;
  EXPECT_LT(r.spa_deg, 1.0);
}

TEST(CurveMeasure, OutliersAreRejected) {
  CoronalImage c = sineLine(0.0, 800.0, 9);
  // A few rows where something brighter sits far to the side.
  for (int r = 300; r < 306; ++r)
    for (int col = 20; col < 25; ++col) c.image.at(col, r) = 255;
  const CurveResult res = measureCurve(c);
  ASSERT_TRUE(res.valid);
  EXPECT_LT(res.spa_deg, 1.0);
  // The tracked path stays on the line (column 100) through the bright rows.
  EXPECT_NEAR(res.detected_col[302], 100.0, 1.5);
}

TEST(CurveMeasure, NoLineIsInvalidNotACrash) {
  CoronalImage c;
  c.image = Image8(50, 100, 0);
  c.column_spacing_mm = c.row_spacing_mm = 0.5;
  const CurveResult r = measureCurve(c);
  EXPECT_FALSE(r.valid);
  EXPECT_FALSE(r.reason.empty());
  EXPECT_FALSE(measureCurve(CoronalImage{}).valid);
}

TEST(CurveMeasure, FaintLineIsNotMeasured) {
  // A faint ridge (55 grey levels above a quiet background, some 27 after the
  // smoothing): tracked, but below the line contrast a bone ridge gives.
  CoronalImage c;
  c.image = Image8(200, 800);
  c.column_spacing_mm = c.row_spacing_mm = 0.5;
  std::mt19937 rng(3);
  for (int r = 0; r < 800; ++r) {
    const double x = 100 + 30.0 * std::sin(2 * std::numbers::pi * r / 800.0);
    for (int col = 0; col < 200; ++col) {
      int v = 30 + static_cast<int>(rng() % 20);
      if (std::abs(col - x) <= 2.0) v = 85 + static_cast<int>(rng() % 20);
      c.image.at(col, r) = static_cast<std::uint8_t>(v);
    }
  }
  const CurveResult r = measureCurve(c);
  EXPECT_FALSE(r.valid);
  EXPECT_NE(r.reason.find("line contrast"), std::string::npos) << r.reason;
  EXPECT_GT(r.line_contrast, 20.0);
  EXPECT_LT(r.line_contrast, 40.0);
  CurveConfig any;
  any.min_line_contrast = 0.0;
  EXPECT_TRUE(measureCurve(c, any).valid);
}
