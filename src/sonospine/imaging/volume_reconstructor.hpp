#pragma once
// Freehand 3D reconstruction of tracked frames (DESIGN.md section 8): pixel
// nearest neighbour insertion with mean or maximum compounding, then bounded
// nearest-neighbour hole filling.
#include <array>
#include <cstdint>
#include <span>
#include <stdexcept>
#include <vector>

#include <Eigen/Core>

#include "sonospine/imaging/tracked_frame.hpp"
#include "sonospine/imaging/volume.hpp"

namespace sonospine::imaging {

enum class Compounding { Mean, Max };

/// How the volume axes are chosen.
enum class VolumeAxes {
  Tracker,     ///< axis-aligned in the tracker frame (as PLUS does)
  ScanAligned  ///< x, y, z along the mean probe axes x_E, y_E, z_E of the sweep: tight box, depth = +z
};

struct HoleFillingConfig {
  bool enabled = true;
  /// Half-width of the search kernel in voxels: a hole is filled only if known
  /// voxels lie within this many voxels on both sides of it along one of the
  /// 13 lines through it (axes, face and body diagonals), so gaps up to
  /// max_radius_vox voxels wide close and the volume never grows outwards
  /// (no growth above the skin or past the sweep ends).
  int max_radius_vox = 4;
};

/// Pixel rectangle of the image used for reconstruction (PLUS's clip rectangle).
/// A width or height <= 0 means "to the image edge".
struct ClipRect {
  int x = 0, y = 0, width = 0, height = 0;
};

struct ReconstructionConfig {
  double spacing_mm = 0.5;
  Compounding compounding = Compounding::Mean;
  /// PLUS `ImageToProbe`: pixel (column, row, 0, 1) -> probe frame E, mm.
  Eigen::Matrix4d image_to_probe = defaultImageToProbe();
  ClipRect clip;
  VolumeAxes axes = VolumeAxes::ScanAligned;
  HoleFillingConfig hole_filling;
  /// Covered voxels are stored as at least 1, so that 0 means exactly "no data"
  /// in the written volume (the coronal projector finds the skin from it).
  bool mark_covered = true;
  /// Cap on the memory of the reconstruction (accumulators, output, hole
  /// filling: reconstructionBytesPerVoxel() per voxel). A larger box is refused
  /// before anything is allocated: two frames 500 mm apart must not take 10 GB.
  /// 2 GiB: about 250 million voxels with Mean compounding and hole filling,
  /// e.g. 500 x 250 x 125 mm at 0.25 mm (docs/safety.md, "Hostile inputs").
  std::uint64_t max_memory_bytes = std::uint64_t{2} << 30;
};

/// Bytes per voxel a reconstruction with `config` uses at its peak: 6 (Mean:
/// 32-bit sum, 16-bit count) or 3 (Max), plus the output and its known mask
/// (2), plus the two masks of hole filling (2) when enabled.
std::uint64_t reconstructionBytesPerVoxel(const ReconstructionConfig& config);

/// Thrown for invalid configurations and volumes that would be too large.
class ReconstructionError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// Output grid: voxel centres at origin + directions * (spacing * index).
struct VolumeGeometry {
  std::array<int, 3> size{0, 0, 0};
  double spacing_mm = 0.5;
  Eigen::Vector3d origin_mm = Eigen::Vector3d::Zero();
  Eigen::Matrix3d directions = Eigen::Matrix3d::Identity();
};

/// The box that holds every usable frame's (clipped) image plane, with the
/// axes chosen by `config.axes` (from each frame's pose, status and image size:
/// the pixels may be absent). Throws ReconstructionError when no frame is
/// usable or the box needs more than `config.max_memory_bytes`; the message
/// gives the size asked for, the cap and how to change them.
VolumeGeometry volumeGeometryFromFrames(std::span<const TrackedFrame> frames, const ReconstructionConfig& config);

/// Incremental reconstructor: construct with the output grid, add frames one
/// by one (e.g. while scanning), then `finish()`. Memory: 6 bytes per voxel
/// (mean) or 3 bytes per voxel (max) plus the output.
class VolumeReconstructor {
 public:
  VolumeReconstructor(const ReconstructionConfig& config, const VolumeGeometry& geometry);

  /// Inserts one image at a probe pose, stepping the voxel position
  /// incrementally along rows and columns. Returns the number of pixels that
  /// fell inside the volume. Throws ReconstructionError on a non-finite pose.
  std::size_t addFrame(const Image8& image, const Eigen::Matrix4d& probe_to_tracker);

  /// Reference implementation of addFrame: one 4x4 matrix product and a bounds
  /// check per pixel (the benchmark's baseline; same result up to rounding ties).
  std::size_t addFrameNaive(const Image8& image, const Eigen::Matrix4d& probe_to_tracker);

  /// Compounds, fills holes and returns the volume. Can be called more than
  /// once; frames may be added after it.
  Volume finish() const;

  const VolumeGeometry& geometry() const { return geometry_; }
  /// Number of pixels compounded into each voxel (saturates at 65535; further
  /// pixels into a saturated voxel are ignored, keeping the mean unbiased).
  const std::vector<std::uint16_t>& hitCounts() const { return count_; }
  std::size_t holesFilled() const { return holes_filled_; }

 private:
  /// The 3x4 map from homogeneous pixel (i, j, 0, 1) to continuous voxel index.
  Eigen::Matrix<double, 3, 4> pixelToVoxel(const Eigen::Matrix4d& probe_to_tracker) const;
  void clipFor(const Image8& image, int& x0, int& y0, int& x1, int& y1) const;
  inline void insert(std::size_t idx, std::uint8_t v);

  ReconstructionConfig config_;
  VolumeGeometry geometry_;
  std::vector<std::uint32_t> sum_;   // mean compounding
  std::vector<std::uint8_t> max_;    // max compounding
  std::vector<std::uint16_t> count_;
  mutable std::size_t holes_filled_ = 0;
};

/// Fills empty voxels (known[i] == 0) of `values` in place with the value
/// of the nearest known voxel along the 13 lines through each hole, when known
/// voxels bracket the hole within `max_radius_vox` (see HoleFillingConfig).
/// Only originally known voxels are used as sources (one pass, order
/// independent). Returns the number of voxels filled.
std::size_t fillHoles(std::vector<std::uint8_t>& values, const std::vector<std::uint8_t>& known,
                      const std::array<int, 3>& size, int max_radius_vox);

struct ReconstructionResult {
  Volume volume;
  std::size_t frames_used = 0;
  std::size_t frames_skipped = 0;  ///< status not OK or non-finite pose
  std::size_t pixels_inserted = 0;
  std::size_t holes_filled = 0;
  std::size_t voxels_empty = 0;  ///< after hole filling
};

/// Geometry from the frames, insertion of every usable frame, finish().
ReconstructionResult reconstructVolume(std::span<const TrackedFrame> frames, const ReconstructionConfig& config);

}  // namespace sonospine::imaging
