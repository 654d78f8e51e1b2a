#pragma once
// Freehand reconstruction with the semantics of PLUS's VolumeReconstructor
// (vtkPlusVolumeReconstructor, vtkPlusPasteSliceIntoVolume, hole filling as
// vtkIGSIOFillHolesInVolume), for recordings that come with a PLUS
// configuration (`sonospine reconstruct --plus-config`): the same output grid
// and, up to PLUS's fixed-point arithmetic, the same voxels. Written from
// PLUS's documented behaviour (docs/imaging.md, "Reconstruction as PLUS does it").
//
// Geometry: the four corners of each frame's clip rectangle (pixel centres,
// PLUS's image coordinates) through ImageToReference; origin = floor(min / s) s
// per axis, size = ceil((max - origin) / s) + 1; axes of the Reference frame.
// Pixels used: clip origin .. origin + size inclusive, within the image.
// Pasting keeps an accumulation buffer (256 = one full pixel); a voxel is
// filled when its accumulation is not 0, and holds 0 otherwise.
//   nearest neighbour: voxel round(p); mean out = (256 in + acc out) / (acc + 256)
//     (integer), acc += 256 (after 255 pixels out = in / 256 + 255 out / 256);
//     latest out = in; maximum out = max(out, in); both set acc = 256.
//   linear: the 8 voxels around p with trilinear weights w (a pixel whose 8
//     voxels are not all inside is dropped); mean r = acc / 256,
//     out = round((w in + r out) / (w + r)), acc = round(256 (w + r)) (at most
//     65535); latest (w >= 1/8): out = in, acc = round(256 w); maximum the same when in > out.
#include <array>
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "sonospine/imaging/tracked_frame.hpp"
#include "sonospine/imaging/volume.hpp"
#include "sonospine/imaging/volume_reconstructor.hpp"  // ReconstructionError

namespace sonospine::imaging {

enum class PasteInterpolation { NearestNeighbor, Linear };
enum class PasteCompounding { Mean, Max, Latest };

/// One hole-filling kernel, tried in order on every voxel no pixel reached.
struct HoleFillingKernel {
  enum class Type { Stick, Gaussian, GaussianAccumulation, NearestNeighbor, DistanceWeightInverse };
  Type type = Type::Gaussian;
  int size = 3;                      ///< window edge (voxels), odd; radius (size - 1) / 2
  double stdev_vox = 1.0;            ///< Gaussian kernels
  double minimum_known_ratio = 0.0;  ///< the share of known voxels in the window must exceed it
  int stick_length_limit = 9;        ///< Stick: longest gap bridged (voxels)
  int number_of_sticks = 1;          ///< Stick: the best this many sticks are averaged
};

struct PlusStyleConfig {
  Eigen::Vector3d spacing_mm = Eigen::Vector3d::Ones();
  std::array<int, 2> clip_origin{0, 0};
  std::optional<std::array<int, 2>> clip_size;  ///< none: the whole image
  PasteInterpolation interpolation = PasteInterpolation::NearestNeighbor;
  PasteCompounding compounding = PasteCompounding::Mean;
  std::vector<HoleFillingKernel> hole_filling;  ///< empty: no hole filling (PLUS FillHoles="Off")
  /// Output grid given instead of computed from the frames (PLUS OutputOrigin, OutputExtent).
  std::optional<Eigen::Vector3d> origin_mm;
  std::optional<std::array<int, 6>> extent;  ///< i0 i1 j0 j1 k0 k1, inclusive
  std::uint64_t max_memory_bytes = std::uint64_t{2} << 30;  ///< 3 bytes per voxel (value, accumulation) + hole filling's copy
};

/// An image and its ImageToReference: pixel (column, row, 0, 1) -> Reference, mm.
struct ReferencedImage {
  const Image8* image = nullptr;
  Eigen::Matrix4d image_to_reference = Eigen::Matrix4d::Identity();
};

struct PlusStyleResult {
  Volume volume;                            ///< in the Reference frame (directions identity)
  std::vector<std::uint16_t> accumulation;  ///< per voxel, before hole filling
  std::size_t frames_used = 0;
  std::size_t voxels_filled = 0;            ///< accumulation not 0
  std::size_t holes_filled = 0;
};

/// Throws ReconstructionError (volume_reconstructor.hpp) for no frame, a
/// non-finite transform or a grid over `max_memory_bytes`.
PlusStyleResult reconstructAsPlus(std::span<const ReferencedImage> frames, const PlusStyleConfig& config);

}  // namespace sonospine::imaging
