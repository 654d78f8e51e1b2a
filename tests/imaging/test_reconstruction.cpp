// Volume reconstruction: a known synthetic object, compounding, hole filling,
// the incremental insertion against the naive per-pixel product, bad input.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <random>

#include <Eigen/Geometry>

#include "sonospine/imaging/volume_reconstructor.hpp"

using namespace sonospine::imaging;

namespace {

/// Probe pose in the tracker frame: rotation q, probe origin at q * (0, y, 0) + t.
Eigen::Matrix4d pose(const Eigen::Matrix3d& q, const Eigen::Vector3d& t, double y) {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.block<3, 3>(0, 0) = q;
  m.block<3, 1>(0, 3) = q * Eigen::Vector3d(0, y, 0) + t;
  return m;
}

/// A sweep of straight parallel slices through a sphere of radius r centred at
/// probe-frame point c (at y = 0 of the sweep): 200 inside, 50 outside.
std::vector<TrackedFrame> sphereSweep(const Eigen::Matrix3d& q, const Eigen::Vector3d& t, const Eigen::Vector3d& c,
                                      double r, double y0, double y1, double dy) {
  std::vector<TrackedFrame> frames;
  for (double y = y0; y <= y1 + 1e-9; y += dy) {
    TrackedFrame f;
    f.image = Image8(kImageWidth, kImageHeight);
    for (int j = 0; j < kImageHeight; ++j)
      for (int i = 0; i < kImageWidth; ++i) {
        const Eigen::Vector3d p((i - kCentreColumn) * kPixelSpacing_mm, y, j * kPixelSpacing_mm);
        f.image.at(i, j) = (p - c).norm() <= r ? 200 : 50;
      }
    f.probe_to_tracker = pose(q, t, y);
    f.timestamp_s = y;
    frames.push_back(std::move(f));
  }
  return frames;
}

struct Blob {
  Eigen::Vector3d centroid = Eigen::Vector3d::Zero();  // tracker frame, mm
  Eigen::Vector3d lo = Eigen::Vector3d::Constant(1e9), hi = Eigen::Vector3d::Constant(-1e9);  // volume axes, mm
  std::size_t count = 0;
};

Blob bright(const Volume& v, int threshold) {
  Blob b;
  for (int c = 0; c < v.size[2]; ++c)
    for (int bb = 0; bb < v.size[1]; ++bb)
      for (int a = 0; a < v.size[0]; ++a)
        if (v.at(a, bb, c) >= threshold) {
          const Eigen::Vector3d idx(a, bb, c);
          b.centroid += v.indexToPoint(idx);
          b.lo = b.lo.cwiseMin(idx * v.spacing_mm[0]);
          b.hi = b.hi.cwiseMax(idx * v.spacing_mm[0]);
          ++b.count;
        }
  b.centroid /= static_cast<double>(b.count);
  return b;
}

void checkSphere(const Eigen::Matrix3d& q, const Eigen::Vector3d& t, VolumeAxes axes) {
  const Eigen::Vector3d c(3.0, 20.0, 30.0);
  const double r = 10.0;
  const std::vector<TrackedFrame> frames = sphereSweep(q, t, c, r, 5.0, 35.0, 0.25);
  ReconstructionConfig cfg;
  cfg.axes = axes;
  const ReconstructionResult res = reconstructVolume(frames, cfg);
  EXPECT_EQ(res.frames_used, frames.size());
  EXPECT_EQ(res.frames_skipped, 0u);
  const Volume& v = res.volume;
  const double s = 0.5;
  const Blob b = bright(v, 125);
  const Eigen::Vector3d want = q * c + t;
  EXPECT_LT((b.centroid - want).norm(), s) << b.centroid.transpose() << " vs " << want.transpose();
  const double vol_mm3 = static_cast<double>(b.count) * s * s * s;
  EXPECT_NEAR(vol_mm3, 4.0 / 3.0 * std::numbers::pi * r * r * r, 0.05 * 4.0 / 3.0 * std::numbers::pi * r * r * r);
  if (axes == VolumeAxes::ScanAligned || q.isIdentity()) {
    // Box-aligned with the sweep: the diameter along each axis within a voxel.
    for (int k = 0; k < 3; ++k) EXPECT_NEAR(b.hi[k] - b.lo[k] + s, 2 * r, s + 1e-9) << "axis " << k;
  }
}

}  // namespace

TEST(Reconstruction, SphereHasTheRightSizeAndPosition) {
  checkSphere(Eigen::Matrix3d::Identity(), Eigen::Vector3d(100, -50, 20), VolumeAxes::ScanAligned);
}

TEST(Reconstruction, SphereFromATiltedSweep) {
  const Eigen::Matrix3d q = Eigen::AngleAxisd(0.5, Eigen::Vector3d(1, -2, 0.5).normalized()).toRotationMatrix();
  checkSphere(q, Eigen::Vector3d(-300, 120, 40), VolumeAxes::ScanAligned);
  checkSphere(q, Eigen::Vector3d(-300, 120, 40), VolumeAxes::Tracker);
}

TEST(Reconstruction, GeometryFromFramesCoversTheImagePlane) {
  TrackedFrame f;
  f.image = Image8(kImageWidth, kImageHeight, 77);
  f.probe_to_tracker = pose(Eigen::Matrix3d::Identity(), Eigen::Vector3d(1, 2, 3), 0.0);
  const std::vector<TrackedFrame> frames{f};
  const VolumeGeometry g = volumeGeometryFromFrames(frames, {});
  EXPECT_EQ(g.size, (std::array<int, 3>{161, 1, 121}));  // 79.875 mm / 0.5 + 1, 59.875 mm / 0.5 + 1
  EXPECT_TRUE(g.origin_mm.isApprox(Eigen::Vector3d(1 - 40, 2, 3)));
  const ReconstructionResult r = reconstructVolume(frames, {});
  EXPECT_EQ(r.pixels_inserted, static_cast<std::size_t>(kImageWidth) * kImageHeight);
  EXPECT_EQ(r.voxels_empty, 0u);
  for (std::uint8_t v : r.volume.voxels) ASSERT_EQ(v, 77);
}

TEST(Reconstruction, MeanAndMaxCompoundingDiffer) {
  // Three frames at the same pose with constant 10, 20 and 31; a fourth
  // shifted by one voxel only overlaps part of the volume.
  std::vector<TrackedFrame> frames;
  for (std::uint8_t value : {10, 20, 31}) {
    TrackedFrame f;
    f.image = Image8(64, 48, value);
    f.probe_to_tracker = pose(Eigen::Matrix3d::Identity(), Eigen::Vector3d::Zero(), 0.0);
    frames.push_back(f);
  }
  ReconstructionConfig cfg;
  cfg.hole_filling.enabled = false;
  cfg.compounding = Compounding::Mean;
  const Volume mean = reconstructVolume(frames, cfg).volume;
  cfg.compounding = Compounding::Max;
  const Volume max = reconstructVolume(frames, cfg).volume;
  ASSERT_EQ(mean.size, max.size);
  for (std::size_t i = 0; i < mean.voxels.size(); ++i) {
    ASSERT_EQ(mean.voxels[i], 20);  // (10 + 20 + 31) / 3 = 20.3, rounded
    ASSERT_EQ(max.voxels[i], 31);
  }
  // Partial overlap: a dark frame 2 mm to the side lowers the mean only where it overlaps.
  TrackedFrame dark;
  dark.image = Image8(64, 48, 1);
  dark.probe_to_tracker = pose(Eigen::Matrix3d::Identity(), Eigen::Vector3d(2.0, 0, 0), 0.0);
  frames.push_back(dark);
  cfg.compounding = Compounding::Mean;
  const Volume mean2 = reconstructVolume(frames, cfg).volume;
  cfg.compounding = Compounding::Max;
  const Volume max2 = reconstructVolume(frames, cfg).volume;
  // Voxel columns: x in [-40, -32.125] mm for the bright frames, [-38, -30.125] for the dark one.
  const auto at = [](const Volume& v, double x_mm, double z_mm) {
    const Eigen::Vector3d idx = v.pointToIndex(Eigen::Vector3d(x_mm, 0, z_mm));
    return v.at(static_cast<int>(std::lround(idx[0])), 0, static_cast<int>(std::lround(idx[2])));
  };
  EXPECT_EQ(at(mean2, -39.5, 2.0), 20);  // bright only
  EXPECT_EQ(at(max2, -39.5, 2.0), 31);
  EXPECT_EQ(at(mean2, -35.0, 2.0), 16);  // (3 * 16 * 20.3 + 16 * 1) / 64 pixels: 15.5 -> 16
  EXPECT_EQ(at(max2, -35.0, 2.0), 31);
  EXPECT_EQ(at(mean2, -31.0, 2.0), 1);  // dark only
  EXPECT_EQ(at(max2, -31.0, 2.0), 1);
}

TEST(Reconstruction, HoleFillingClosesGapsBetweenSparseSlices) {
  // Slices every 2 mm (4 voxels) leave 3 empty voxel layers between them.
  std::vector<TrackedFrame> frames;
  for (int k = 0; k <= 10; ++k) {
    TrackedFrame f;
    f.image = Image8(160, 120, static_cast<std::uint8_t>(100 + 10 * (k % 2)));
    f.probe_to_tracker = pose(Eigen::Matrix3d::Identity(), Eigen::Vector3d::Zero(), 2.0 * k);
    frames.push_back(f);
  }
  ReconstructionConfig cfg;
  cfg.hole_filling.enabled = false;
  const ReconstructionResult raw = reconstructVolume(frames, cfg);
  EXPECT_EQ(raw.volume.size[1], 41);
  EXPECT_EQ(raw.voxels_empty, raw.volume.voxelCount() * 30 / 41);  // 30 of 41 layers empty
  cfg.hole_filling.enabled = true;
  cfg.hole_filling.max_radius_vox = 3;  // a 3-layer gap needs a bracket within 3 on both sides
  const ReconstructionResult filled = reconstructVolume(frames, cfg);
  EXPECT_EQ(filled.voxels_empty, 0u);
  EXPECT_EQ(filled.holes_filled, raw.voxels_empty);
  // Nearest neighbour: the layer next to a slice takes its value, the middle one the mean.
  const Volume& v = filled.volume;
  EXPECT_EQ(v.at(10, 1, 10), 100);
  EXPECT_EQ(v.at(10, 2, 10), 105);
  EXPECT_EQ(v.at(10, 3, 10), 110);
  cfg.hole_filling.max_radius_vox = 2;  // too small a kernel: gaps stay open
  EXPECT_GT(reconstructVolume(frames, cfg).voxels_empty, 0u);
}

TEST(Reconstruction, HoleFillingDoesNotGrowOutwards) {
  const std::array<int, 3> size{20, 20, 20};
  std::vector<std::uint8_t> values(8000, 0), known(8000, 0);
  const auto idx = [](int a, int b, int c) { return static_cast<std::size_t>(a + 20 * (b + 20 * c)); };
  for (int a = 0; a < 20; ++a)
    for (int c = 0; c < 20; ++c) {
      values[idx(a, 5, c)] = 10;
      values[idx(a, 9, c)] = 50;
      known[idx(a, 5, c)] = known[idx(a, 9, c)] = 1;
    }
  std::vector<std::uint8_t> v = values;
  EXPECT_EQ(fillHoles(v, known, size, 3), 3u * 400u);
  for (int a = 0; a < 20; ++a)
    for (int c = 0; c < 20; ++c) {
      EXPECT_EQ(v[idx(a, 6, c)], 10);
      EXPECT_EQ(v[idx(a, 7, c)], 30);
      EXPECT_EQ(v[idx(a, 8, c)], 50);
      for (int b : {0, 1, 2, 3, 4, 10, 11, 12, 19}) EXPECT_EQ(v[idx(a, b, c)], 0) << b;
    }
  std::vector<std::uint8_t> v1 = values;
  EXPECT_EQ(fillHoles(v1, known, size, 1), 0u);
}

TEST(Reconstruction, IncrementalInsertionMatchesTheNaiveProduct) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::vector<TrackedFrame> frames;
  for (int k = 0; k < 12; ++k) {
    TrackedFrame f;
    f.image = Image8(kImageWidth, kImageHeight);
    for (auto& p : f.image.pixels) p = static_cast<std::uint8_t>(1 + rng() % 255);
    const Eigen::Matrix3d q =
        Eigen::AngleAxisd(0.6 * u(rng), Eigen::Vector3d(u(rng), u(rng), u(rng)).normalized()).toRotationMatrix();
    f.probe_to_tracker = pose(q, Eigen::Vector3d(10 * u(rng), 10 * u(rng), 10 * u(rng)), 0.0);
    frames.push_back(f);
  }
  ReconstructionConfig cfg;
  cfg.axes = VolumeAxes::Tracker;
  VolumeGeometry g = volumeGeometryFromFrames(frames, cfg);
  // Crop the grid so that rows leave and re-enter it: exercises the clipping.
  for (int k = 0; k < 3; ++k) g.size[k] = g.size[k] * 2 / 3;
  VolumeReconstructor fast(cfg, g), naive(cfg, g);
  std::size_t nf = 0, nn = 0;
  for (const auto& f : frames) {
    nf += fast.addFrame(f.image, f.probe_to_tracker);
    nn += naive.addFrameNaive(f.image, f.probe_to_tracker);
  }
  EXPECT_GT(nn, 0u);
  EXPECT_LT(nn, frames.size() * kImageWidth * kImageHeight);
  // Identical up to exact rounding ties (.5 voxel), which random poses practically never hit.
  EXPECT_LE(std::max(nf, nn) - std::min(nf, nn), nn / 100000);
  const auto& cf = fast.hitCounts();
  const auto& cn = naive.hitCounts();
  std::size_t diff = 0;
  for (std::size_t i = 0; i < cf.size(); ++i) diff += cf[i] != cn[i];
  EXPECT_LE(diff, cf.size() / 100000);
  EXPECT_EQ(fast.finish().voxels.size(), g.size[0] * static_cast<std::size_t>(g.size[1]) * g.size[2]);
}

TEST(Reconstruction, ClipRectangleLimitsThePixelsUsed) {
  TrackedFrame f;
  f.image = Image8(kImageWidth, kImageHeight, 9);
  std::vector<TrackedFrame> frames{f};
  ReconstructionConfig cfg;
  cfg.clip = {100, 40, 200, 100};
  const ReconstructionResult r = reconstructVolume(frames, cfg);
  EXPECT_EQ(r.pixels_inserted, 200u * 100u);
  EXPECT_EQ(r.volume.size, (std::array<int, 3>{51, 1, 26}));  // 24.875 mm, 12.375 mm
  EXPECT_TRUE(r.volume.origin_mm.isApprox(Eigen::Vector3d((100 - 320) * 0.125, 0, 40 * 0.125)));
}

TEST(Reconstruction, BadInputIsReportedOrSkipped) {
  TrackedFrame ok;
  ok.image = Image8(32, 16, 5);
  TrackedFrame nan = ok;
  nan.probe_to_tracker(0, 3) = std::nan("");
  TrackedFrame invalid = ok;
  invalid.transform_ok = false;
  invalid.probe_to_tracker(0, 3) = 1e9;  // would blow up the box if it were used
  TrackedFrame noimage = ok;
  noimage.image = Image8();
  std::vector<TrackedFrame> frames{ok, nan, invalid, noimage};
  const ReconstructionResult r = reconstructVolume(frames, {});
  EXPECT_EQ(r.frames_used, 1u);
  EXPECT_EQ(r.frames_skipped, 3u);
  std::vector<TrackedFrame> none{nan, invalid};
  EXPECT_THROW(reconstructVolume(none, {}), ReconstructionError);
  TrackedFrame far = ok;
  far.probe_to_tracker(1, 3) = 1e9;
  std::vector<TrackedFrame> huge{ok, far};
  EXPECT_THROW(reconstructVolume(huge, {}), ReconstructionError);
  ReconstructionConfig zero;
  zero.spacing_mm = 0.0;
  EXPECT_THROW(reconstructVolume(frames, zero), ReconstructionError);
  VolumeReconstructor rec({}, volumeGeometryFromFrames(frames, {}));
  EXPECT_THROW(rec.addFrame(ok.image, nan.probe_to_tracker), ReconstructionError);
}
