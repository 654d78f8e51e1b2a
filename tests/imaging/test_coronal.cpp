// Coronal projection over a skin-following depth band.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>

#include <opencv2/imgcodecs.hpp>

#include "sonospine/imaging/coronal_projector.hpp"

using namespace sonospine::imaging;

namespace {

/// Scan-aligned volume (0.5 mm): tissue (30) from a wavy skin down, a bright
/// "spinous" target (250) 15 mm below the skin along a curved line, and a bright
/// deep target (240) 40 mm below the skin at column 10 that the band must exclude.
Volume phantom(double* skin_mm_at = nullptr) {
  Volume v;
  v.size = {80, 200, 120};
  v.spacing_mm = Eigen::Vector3d::Constant(0.5);
  v.origin_mm = Eigen::Vector3d(-20, 100, 5);
  v.voxels.assign(v.voxelCount(), 0);
  for (int b = 0; b < v.size[1]; ++b)
    for (int a = 0; a < v.size[0]; ++a) {
      const int skin = 10 + static_cast<int>(std::lround(6.0 * std::sin(b / 30.0) + 3.0 * std::cos(a / 20.0)));
      const int line = 40 + static_cast<int>(std::lround(12.0 * std::sin(b / 50.0)));
      for (int c = skin; c < v.size[2]; ++c) {
        std::uint8_t val = 30;
        if (std::abs(a - line) <= 1 && c == skin + 30) val = 250;
        if (a == 10 && c == skin + 80) val = 240;
        v.at(a, b, c) = val;
      }
      if (skin_mm_at && a == 7 && b == 9) *skin_mm_at = skin * 0.5;
    }
  return v;
}

}  // namespace

TEST(Coronal, ProjectsTheBandBelowTheSkin) {
  double skin_mm = 0.0;
  const Volume v = phantom(&skin_mm);
  const CoronalImage cor = projectCoronal(v);
  ASSERT_EQ(cor.image.width, 80);
  ASSERT_EQ(cor.image.height, 200);
  EXPECT_EQ(cor.pixels_with_data, 80u * 200u);
  // Posterior view with the neck (+y) up: column = 79 - a, row = 199 - b.
  const auto pix = [&](int a, int b) { return cor.image.at(79 - a, 199 - b); };
  for (int b = 0; b < 200; ++b) {
    const int line = 40 + static_cast<int>(std::lround(12.0 * std::sin(b / 50.0)));
    EXPECT_EQ(pix(line, b), 250) << b;
    EXPECT_EQ(pix(10, b), 30) << b;  // the deep target lies below the 5-25 mm band
    EXPECT_EQ(pix(line + 5, b), 30) << b;
  }
  EXPECT_FLOAT_EQ(cor.skin_depth_mm[static_cast<std::size_t>((199 - 9) * 80 + (79 - 7))], skin_mm);
  // Geometry: pixel centres map to the voxel columns behind them.
  EXPECT_TRUE(cor.pixelToPoint(79 - 7, 199 - 9).isApprox(v.indexToPoint(Eigen::Vector3d(7, 9, 0))));
  EXPECT_TRUE(cor.column_direction.isApprox(-Eigen::Vector3d::UnitX()));
  EXPECT_TRUE(cor.row_direction.isApprox(-Eigen::Vector3d::UnitY()));
  EXPECT_DOUBLE_EQ(cor.column_spacing_mm, 0.5);

  // A deeper band sees the deep target and not the spinous one.
  CoronalConfig deep;
  deep.band_start_mm = 35.0;
  deep.band_end_mm = 45.0;
  const CoronalImage d = projectCoronal(v, deep);
  EXPECT_EQ(d.image.at(79 - 10, 100), 240);
  EXPECT_EQ(d.image.at(79 - 40, 199 - 0), 30);
  // Anterior view mirrors the columns.
  CoronalConfig ant;
  ant.posterior_view = false;
  const CoronalImage a = projectCoronal(v, ant);
  EXPECT_EQ(a.image.at(40, 199), 250);  // b = 0: line at a = 40
  EXPECT_TRUE(a.column_direction.isApprox(Eigen::Vector3d::UnitX()));
}

TEST(Coronal, MeanProjectionAveragesTheBand) {
  const Volume v = phantom();
  CoronalConfig cfg;
  cfg.projection = Projection::Mean;
  const CoronalImage cor = projectCoronal(v, cfg);
  // 41 voxels in the band (5..25 mm at 0.5 mm), one of them 250: (40 * 30 + 250) / 41 = 35.4.
  const int line0 = 40;  // b = 0
  EXPECT_EQ(cor.image.at(79 - line0, 199), 35);
  EXPECT_EQ(cor.image.at(79 - 70, 199), 30);
}

TEST(Coronal, EmptyColumnsStayBlackAndPngIsWritten) {
  Volume v = phantom();
  for (int c = 0; c < v.size[2]; ++c)
    for (int a = 0; a < v.size[0]; ++a) v.at(a, 150, c) = 0;  // a missed row (no frames)
  const CoronalImage cor = projectCoronal(v);
  EXPECT_EQ(cor.pixels_with_data, 80u * 199u);
  for (int c = 0; c < 80; ++c) EXPECT_EQ(cor.image.at(c, 199 - 150), 0);
  EXPECT_TRUE(std::isnan(cor.skin_depth_mm[static_cast<std::size_t>((199 - 150) * 80)]));
  const auto png = std::filesystem::temp_directory_path() / "sonospine_coronal_test.png";
  writeCoronalPng(png, cor);
  const cv::Mat back = cv::imread(png.string(), cv::IMREAD_GRAYSCALE);
  std::filesystem::remove(png);
  ASSERT_FALSE(back.empty());
  EXPECT_EQ(back.cols, 80 * 5);  // auto upscale to >= 400 px
  EXPECT_EQ(back.rows, 200 * 5);
  // The scale bar: a white run in the bottom-left corner, 10 mm = 100 px at 10 px/mm
  // (the longest of 5/10/20/50/100 mm that fits a third of the width).
  int white = 0;
  for (int x = 0; x < back.cols; ++x) white += back.at<std::uint8_t>(back.rows - 12, x) == 255;
  EXPECT_NEAR(white, 101, 3);
  EXPECT_THROW(writeCoronalPng("/nonexistent-dir/x.png", cor), std::runtime_error);
}

TEST(Coronal, RejectsBadConfigurations) {
  const Volume v = phantom();
  CoronalConfig bad;
  bad.band_end_mm = 1.0;  // end before start
  EXPECT_THROW(projectCoronal(v, bad), std::invalid_argument);
  CoronalConfig axis;
  axis.depth_axis = 3;
  EXPECT_THROW(projectCoronal(v, axis), std::invalid_argument);
  EXPECT_THROW(projectCoronal(Volume{}), std::invalid_argument);
}
