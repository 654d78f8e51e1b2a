#pragma once
// Coronal image by volume projection over a depth band that follows the skin
// (volume projection imaging, VPI, as in Scolioscan; DESIGN.md section 8).
#include <filesystem>
#include <vector>

#include <Eigen/Core>

#include "sonospine/imaging/tracked_frame.hpp"
#include "sonospine/imaging/volume.hpp"

namespace sonospine::imaging {

enum class Projection { Max, Mean };

struct CoronalConfig {
  /// Band below the skin, mm. Spinous-process tips lie about 5-25 mm deep.
  double band_start_mm = 5.0;
  double band_end_mm = 25.0;
  Projection projection = Projection::Max;
  /// Volume axis along the depth (the beam) and whether depth grows with the
  /// index. Scan-aligned reconstructions have depth = axis 2, increasing.
  int depth_axis = 2;
  bool depth_increasing = true;
  /// The remaining axis with the larger index is the sweep; its positive
  /// direction points to the neck when true (y_E does, DESIGN.md section 3).
  bool neck_towards_positive = true;
  /// The skin is the first voxel along depth with at least this value
  /// (reconstructions store covered voxels as >= 1, so 1 = "first voxel with data").
  std::uint8_t skin_threshold = 1;
  /// Seen from behind the patient (the probe's side), neck up; false mirrors it.
  bool posterior_view = true;
};

/// Coronal image: rows from the neck (row 0) down the sweep, columns lateral.
/// Pixel (c, r) is the projection of the voxel column at tracker position
/// `origin_mm + c * column_spacing_mm * column_direction + r * row_spacing_mm * row_direction`
/// (at the volume's first depth layer) along `depth_direction`.
struct CoronalImage {
  Image8 image;
  double column_spacing_mm = 0.0;
  double row_spacing_mm = 0.0;
  Eigen::Vector3d origin_mm = Eigen::Vector3d::Zero();
  Eigen::Vector3d column_direction = Eigen::Vector3d::UnitX();
  Eigen::Vector3d row_direction = Eigen::Vector3d::UnitY();
  Eigen::Vector3d depth_direction = Eigen::Vector3d::UnitZ();
  /// Skin depth below the volume's first depth layer per pixel, mm (NaN: no data).
  std::vector<float> skin_depth_mm;
  double band_start_mm = 0.0;
  double band_end_mm = 0.0;
  std::size_t pixels_with_data = 0;

  Eigen::Vector3d pixelToPoint(double col, double row, double depth_mm = 0.0) const {
    return origin_mm + col * column_spacing_mm * column_direction + row * row_spacing_mm * row_direction +
           depth_mm * depth_direction;
  }
};

/// Throws std::invalid_argument on a bad configuration (band, axis).
CoronalImage projectCoronal(const Volume& volume, const CoronalConfig& config = {});

struct CoronalPngOptions {
  bool scale_bar = true;
  /// Integer pixel magnification; 0 = the smallest that makes the image >= 400 px wide.
  int upscale = 0;
};

/// Writes the coronal image as an 8-bit PNG with a labelled scale bar
/// (bottom left). Throws std::runtime_error when the file cannot be written.
void writeCoronalPng(const std::filesystem::path& path, const CoronalImage& coronal, const CoronalPngOptions& options = {});

}  // namespace sonospine::imaging
