// Reconstruction with PLUS's semantics on cases whose answer is known by hand:
// the output grid from the clipped frame corners, nearest-neighbour and
// trilinear pasting with mean, maximum and latest compounding, the
// accumulation buffer, and hole filling.
#include <gtest/gtest.h>

#include <cmath>

#include "sonospine/imaging/plus_reconstruction.hpp"
#include "sonospine/imaging/volume_reconstructor.hpp"

using namespace sonospine::imaging;

namespace {

// Pixel (i, j) -> (origin + s i, origin_y + s j, z) in the Reference frame.
Eigen::Matrix4d planeAt(double z, double s = 1.0, Eigen::Vector2d offset = Eigen::Vector2d::Zero()) {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m(0, 0) = s;
  m(1, 1) = s;
  m(2, 2) = s;
  m(0, 3) = offset.x();
  m(1, 3) = offset.y();
  m(2, 3) = z;
  return m;
}

Image8 ramp(int w, int h, int base = 10) {
  Image8 im(w, h);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) im.at(x, y) = static_cast<std::uint8_t>(base + x + 10 * y);
  return im;
}

}  // namespace

TEST(PlusReconstruction, GridFromTheClippedCornersSnappedToTheSpacing) {
  const Image8 im = ramp(8, 6);
  PlusStyleConfig c;
  c.spacing_mm = Eigen::Vector3d(0.5, 0.5, 0.5);
  // Corners (0,0)..(7,5) at 1 mm per pixel, offset by (0.3, -0.2); planes at z = 1.1 and 2.9.
  const ReferencedImage frames[] = {{&im, planeAt(1.1, 1.0, {0.3, -0.2})}, {&im, planeAt(2.9, 1.0, {0.3, -0.2})}};
  const PlusStyleResult r = reconstructAsPlus(frames, c);
  // origin = floor(min / s) s; size = ceil((max - origin) / s) + 1.
  EXPECT_DOUBLE_EQ(r.volume.origin_mm.x(), 0.0);   // floor(0.3 / 0.5) * 0.5
  EXPECT_DOUBLE_EQ(r.volume.origin_mm.y(), -0.5);  // floor(-0.2 / 0.5) * 0.5
  EXPECT_DOUBLE_EQ(r.volume.origin_mm.z(), 1.0);
  EXPECT_EQ(r.volume.size[0], static_cast<int>(std::ceil((7.3 - 0.0) / 0.5)) + 1);
  EXPECT_EQ(r.volume.size[1], static_cast<int>(std::ceil((4.8 + 0.5) / 0.5)) + 1);
  EXPECT_EQ(r.volume.size[2], static_cast<int>(std::ceil((2.9 - 1.0) / 0.5)) + 1);
  EXPECT_EQ(r.frames_used, 2u);
  // A clip rectangle: pixels origin .. origin + size inclusive.
  c.clip_origin = {2, 1};
  c.clip_size = std::array<int, 2>{3, 2};  // columns 2..5, rows 1..3
  const PlusStyleResult clipped = reconstructAsPlus(frames, c);
  EXPECT_DOUBLE_EQ(clipped.volume.origin_mm.x(), 2.0);  // floor(2.3 / 0.5) * 0.5
  EXPECT_EQ(clipped.volume.size[0], static_cast<int>(std::ceil((5.3 - 2.0) / 0.5)) + 1);
  EXPECT_EQ(clipped.volume.size[1], static_cast<int>(std::ceil((2.8 - 0.5) / 0.5)) + 1);
  // Given origin and extent win.
  c.origin_mm = Eigen::Vector3d(-1, -1, -1);
  c.extent = std::array<int, 6>{2, 11, 0, 4, 0, 0};
  const PlusStyleResult given = reconstructAsPlus(frames, c);
  EXPECT_EQ(given.volume.size, (std::array<int, 3>{10, 5, 1}));
  EXPECT_DOUBLE_EQ(given.volume.origin_mm.x(), 0.0);  // -1 + 2 * 0.5
}

TEST(PlusReconstruction, NearestNeighbourPastesEachPixelIntoItsVoxel) {
  const Image8 im = ramp(6, 4);
  PlusStyleConfig c;  // 1 mm voxels, nearest neighbour, mean
  const ReferencedImage frames[] = {{&im, planeAt(0.0)}, {&im, planeAt(2.0)}};
  const PlusStyleResult r = reconstructAsPlus(frames, c);
  ASSERT_EQ(r.volume.size, (std::array<int, 3>{6, 4, 3}));
  for (int y = 0; y < 4; ++y)
    for (int x = 0; x < 6; ++x) {
      EXPECT_EQ(r.volume.at(x, y, 0), im.at(x, y));
      EXPECT_EQ(r.volume.at(x, y, 1), 0);  // between the planes: no pixel, no hole filling
      EXPECT_EQ(r.accumulation[r.volume.index(x, y, 0)], 256);
      EXPECT_EQ(r.accumulation[r.volume.index(x, y, 1)], 0);
    }
  EXPECT_EQ(r.voxels_filled, 48u);
  // Mean of two frames in the same plane, integer: (256 b + 256 a) / 512, truncated.
  Image8 other = ramp(6, 4, 13);
  const ReferencedImage twice[] = {{&im, planeAt(0.0)}, {&other, planeAt(0.0)}};
  const PlusStyleResult m = reconstructAsPlus(twice, c);
  EXPECT_EQ(m.volume.at(2, 1, 0), (im.at(2, 1) + other.at(2, 1)) / 2);
  EXPECT_EQ(m.accumulation[m.volume.index(2, 1, 0)], 512);
  c.compounding = PasteCompounding::Max;
  EXPECT_EQ(reconstructAsPlus(twice, c).volume.at(2, 1, 0), other.at(2, 1));
  const ReferencedImage reversed[] = {{&other, planeAt(0.0)}, {&im, planeAt(0.0)}};
  c.compounding = PasteCompounding::Latest;
  EXPECT_EQ(reconstructAsPlus(reversed, c).volume.at(2, 1, 0), im.at(2, 1));
}

TEST(PlusReconstruction, LinearSplatsAPixelOverItsEightVoxelsByTrilinearWeights) {
  // A grid of 4 x 4 x 4 voxels of 1 mm at the origin (given), one pixel of 200
  // at (1.25, 1.5, 0.5) mm: weights 0.75 / 0.25 in x, 0.5 / 0.5 in y and z.
  PlusStyleConfig c;
  c.interpolation = PasteInterpolation::Linear;
  c.origin_mm = Eigen::Vector3d::Zero();
  c.extent = std::array<int, 6>{0, 3, 0, 3, 0, 3};
  const Image8 bright(1, 1, 200), dim(1, 1, 100);
  const Eigen::Matrix4d at = planeAt(0.5, 1.0, {1.25, 1.5});
  const ReferencedImage one[] = {{&bright, at}};
  const PlusStyleResult r = reconstructAsPlus(one, c);
  const Volume& v = r.volume;
  auto acc = [&](const PlusStyleResult& x, int i, int j, int k) { return x.accumulation[x.volume.index(i, j, k)]; };
  EXPECT_EQ(r.voxels_filled, 8u);
  for (int k : {0, 1})
    for (int j : {1, 2}) {
      EXPECT_EQ(v.at(1, j, k), 200);
      EXPECT_EQ(v.at(2, j, k), 200);
      EXPECT_EQ(acc(r, 1, j, k), 48);  // round(256 * 0.75 * 0.5 * 0.5)
      EXPECT_EQ(acc(r, 2, j, k), 16);  // round(256 * 0.25 * 0.5 * 0.5)
    }
  // A second pixel of 100 at the same point: the weighted mean, (w 100 + r 200) / (w + r).
  const ReferencedImage two[] = {{&bright, at}, {&dim, at}};
  const PlusStyleResult m = reconstructAsPlus(two, c);
  EXPECT_EQ(m.volume.at(1, 1, 0), 150);
  EXPECT_EQ(acc(m, 1, 1, 0), 96);
  // Latest: only the voxels with a weight of at least 1/8 take the new pixel.
  c.compounding = PasteCompounding::Latest;
  const PlusStyleResult l = reconstructAsPlus(two, c);
  EXPECT_EQ(l.volume.at(1, 1, 0), 100);
  EXPECT_EQ(l.volume.at(2, 1, 0), 0);  // 1/16 from either pixel: never written
  // A pixel whose upper voxels fall outside the grid is dropped whole.
  const ReferencedImage edge[] = {{&bright, planeAt(1.0, 1.0, {3.5, 1.0})}};
  c.compounding = PasteCompounding::Mean;
  EXPECT_EQ(reconstructAsPlus(edge, c).voxels_filled, 0u);
  // On the grid exactly: the weight is all on one voxel.
  const ReferencedImage exact[] = {{&bright, planeAt(2.0, 1.0, {1.0, 3.0})}};
  const PlusStyleResult e = reconstructAsPlus(exact, c);
  EXPECT_EQ(e.voxels_filled, 1u);
  EXPECT_EQ(acc(e, 1, 3, 2), 256);
}

TEST(PlusReconstruction, HoleFillingBridgesGapsFromTheKnownVoxelsOnly) {
  // Two planes 4 mm apart, values 40 and 80: the voxels between are holes.
  const Image8 a(5, 5, 40), b(5, 5, 80);
  const ReferencedImage frames[] = {{&a, planeAt(0.0)}, {&b, planeAt(4.0)}};
  PlusStyleConfig c;
  EXPECT_EQ(reconstructAsPlus(frames, c).holes_filled, 0u);  // FillHoles off
  HoleFillingKernel stick;
  stick.type = HoleFillingKernel::Type::Stick;
  stick.stick_length_limit = 9;
  stick.number_of_sticks = 1;
  c.hole_filling = {stick};
  const PlusStyleResult s = reconstructAsPlus(frames, c);
  EXPECT_EQ(s.holes_filled, 3u * 25u);
  // Along z the stick is 4 voxels long: linear from 40 to 80.
  EXPECT_EQ(s.volume.at(2, 2, 1), 50);
  EXPECT_EQ(s.volume.at(2, 2, 2), 60);
  EXPECT_EQ(s.volume.at(2, 2, 3), 70);
  EXPECT_EQ(s.accumulation[s.volume.index(2, 2, 2)], 0);  // the accumulation stays the pasted one
  // A stick longer than the limit does not bridge.
  c.hole_filling[0].stick_length_limit = 3;
  EXPECT_EQ(reconstructAsPlus(frames, c).holes_filled, 0u);
  // Gaussian, 3 voxels wide: only the holes next to a plane have known voxels (9 of 27 > ratio 0.3).
  HoleFillingKernel g;
  g.type = HoleFillingKernel::Type::Gaussian;
  g.size = 3;
  g.stdev_vox = 1.0;
  g.minimum_known_ratio = 0.3;
  c.hole_filling = {g};
  const PlusStyleResult gs = reconstructAsPlus(frames, c);
  EXPECT_EQ(gs.volume.at(2, 2, 1), 40);
  EXPECT_EQ(gs.volume.at(2, 2, 2), 0);  // no known voxel within one voxel
  EXPECT_EQ(gs.volume.at(2, 2, 3), 80);
  EXPECT_EQ(gs.volume.at(0, 0, 1), 0);  // a corner sees 4 of 27 known: under the ratio
}

TEST(PlusReconstruction, RefusesNoFramesAndOversizedGrids) {
  PlusStyleConfig c;
  EXPECT_THROW(reconstructAsPlus({}, c), ReconstructionError);
  const Image8 im(4, 4, 1);
  const ReferencedImage far[] = {{&im, planeAt(0.0)}, {&im, planeAt(5000.0)}};
  c.spacing_mm = Eigen::Vector3d::Constant(0.01);
  EXPECT_THROW(reconstructAsPlus(far, c), ReconstructionError);
  Eigen::Matrix4d bad = planeAt(0.0);
  bad(0, 3) = std::nan("");
  const ReferencedImage nan[] = {{&im, bad}};
  EXPECT_THROW(reconstructAsPlus(nan, PlusStyleConfig{}), ReconstructionError);
  // With the grid given (OutputOrigin, OutputExtent), a frame far outside it, even at 1e300 mm,
  // pastes nothing (no cast of a huge coordinate) in either interpolation.
  PlusStyleConfig given;
  given.origin_mm = Eigen::Vector3d::Zero();
  given.extent = std::array<int, 6>{0, 9, 0, 9, 0, 9};
  const ReferencedImage huge[] = {{&im, planeAt(1e300)}, {&im, planeAt(0.0, 1e300)}};
  for (PasteInterpolation interp : {PasteInterpolation::NearestNeighbor, PasteInterpolation::Linear}) {
    given.interpolation = interp;
    EXPECT_EQ(reconstructAsPlus(huge, given).voxels_filled, 1u);  // only pixel (0, 0) of the second frame, at the origin
  }
}
