// End to end on a synthetic spine: record a sweep as a sequence metafile, read
// it back, reconstruct, write and read the volume, project the coronal image
// and measure the spinous-process angle of a known curve.
// Set SONOSPINE_TEST_OUTPUT_DIR to keep the files (e.g. to try the CLI on them).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <numbers>
#include <random>

#include <Eigen/Geometry>

#include "sonospine/imaging/coronal_projector.hpp"
#include "sonospine/imaging/curve_measure.hpp"
#include "sonospine/imaging/volume_reconstructor.hpp"
#include "sonospine/io/sequence_file.hpp"
#include "sonospine/io/volume_file.hpp"
#include "test_util.hpp"

using namespace sonospine;
using imaging::Image8;
using imaging::TrackedFrame;

namespace {

constexpr double kAmp_mm = 10.0, kPeriod_mm = 200.0, kDepth_mm = 15.0;

double spineX(double y) { return kAmp_mm * std::sin(2 * std::numbers::pi * (y - 50.0) / kPeriod_mm); }

/// B-mode-like frame at sweep position y: skin line, speckle, a bright
/// spinous-process tip 15 mm deep at lateral x = spineX(y), shadow below it.
TrackedFrame spineFrame(double y, std::mt19937& rng) {
  TrackedFrame f;
  f.image = Image8(imaging::kImageWidth, imaging::kImageHeight);
  const double xs = spineX(y);
  for (int j = 0; j < imaging::kImageHeight; ++j) {
    const double z = j * imaging::kPixelSpacing_mm;
    for (int i = 0; i < imaging::kImageWidth; ++i) {
      const double x = (i - imaging::kCentreColumn) * imaging::kPixelSpacing_mm;
      int v = 40 + static_cast<int>(rng() % 40);
      if (z < 0.5) v = 180;
      const double dx = x - xs, dz = z - kDepth_mm;
      if (dx * dx + dz * dz < 1.5 * 1.5) v = 230;
      else if (std::abs(dx) < 1.5 && dz > 0) v = 5;
      f.image.at(i, j) = static_cast<std::uint8_t>(v);
    }
  }
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.block<3, 3>(0, 0) = Eigen::AngleAxisd(0.02 * std::sin(y / 15.0), Eigen::Vector3d::UnitY()).toRotationMatrix();
  m.block<3, 1>(0, 3) = Eigen::Vector3d(200.0, 100.0 + y, 50.0);
  f.probe_to_tracker = m;
  f.timestamp_s = y / 10.0;
  f.fields["ContactForce"] = "10";
  return f;
}

}  // namespace

TEST(Pipeline, SweepToSpinousProcessAngle) {
  io::testing::ScratchDir scratch;
  const char* keep = std::getenv("SONOSPINE_TEST_OUTPUT_DIR");
  const std::filesystem::path dir = keep ? std::filesystem::path(keep) : scratch.path();
  std::filesystem::create_directories(dir);
  std::mt19937 rng(42);
  {
    io::SequenceFileWriter w(dir / "scan.seq.mha");
    for (int k = 0; k <= 200; ++k) w.append(spineFrame(k, rng));
  }
  const io::SequenceReadResult seq = io::readSequenceFile(dir / "scan.seq.mha");
  ASSERT_EQ(seq.frames.size(), 201u);
  ASSERT_TRUE(seq.image_to_probe.has_value());

  imaging::ReconstructionConfig cfg;
  cfg.image_to_probe = *seq.image_to_probe;
  const imaging::ReconstructionResult rec = imaging::reconstructVolume(seq.frames, cfg);
  EXPECT_EQ(rec.frames_used, 201u);
  io::writeVolume(dir / "vol.nrrd", rec.volume);
  const imaging::Volume vol = io::readVolume(dir / "vol.nrrd");
  EXPECT_EQ(vol.voxels, rec.volume.voxels);

  const imaging::CoronalImage cor = imaging::projectCoronal(vol);
  imaging::writeCoronalPng(dir / "coronal.png", cor);
  EXPECT_GT(cor.pixels_with_data, cor.image.pixels.size() * 9 / 10);
  const imaging::CurveResult curve = imaging::measureCurve(cor);
  ASSERT_TRUE(curve.valid) << curve.reason;
  const double want = 2 * std::atan(2 * std::numbers::pi * kAmp_mm / kPeriod_mm) * 180 / std::numbers::pi;
  EXPECT_NEAR(curve.spa_deg, want, 3.0);
  // The line sits where the tips are: check a few rows in tracker coordinates.
  for (int r = 60; r < cor.image.height - 60; r += 40) {
    const double c = curve.line_col[static_cast<std::size_t>(r)];
    ASSERT_FALSE(std::isnan(c));
    const Eigen::Vector3d p = cor.pixelToPoint(c, r);
    const double y = p.y() - 100.0;
    EXPECT_NEAR(p.x() - 200.0, spineX(y), 1.0) << "row " << r;
  }
}
