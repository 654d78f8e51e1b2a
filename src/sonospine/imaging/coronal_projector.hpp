#pragma once
// Coronal image by volume projection over a depth band that follows the skin
// (volume projection imaging, VPI, as in Scolioscan; DESIGN.md section 8).
#include <array>
#include <cstdint>
#include <filesystem>
#include <string>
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

struct BoneSurfaceConfig {
  /// A bone echo is followed by an acoustic shadow: `shadow_length_mm` of
  /// voxels (all with data) whose mean grey is below `shadow_max_level`.
  double shadow_length_mm = 4.0;
  double shadow_max_level = 12.0;
  /// The surface is the brightest voxel within this distance above the shadow
  /// onset, and it must be at least `min_echo` bright.
  double echo_search_mm = 2.5;
  int min_echo = 90;
  /// Echoes closer than this to the skin are not bone (the skin line).
  double min_below_skin_mm = 0.5;
};

/// Depth of the first bone surface in every coronal pixel's voxel column,
/// mm along the coronal image's depth direction from the volume's first depth
/// layer (as CoronalImage::skin_depth_mm); NaN where the column shows no bone.
/// `echo` is the grey level of the surface voxel (0 where there is no bone).
struct BoneSurface {
  int width = 0;
  int height = 0;
  std::vector<float> depth_mm;
  std::vector<std::uint8_t> echo;
  float at(int col, int row) const { return depth_mm[static_cast<std::size_t>(row) * static_cast<std::size_t>(width) + static_cast<std::size_t>(col)]; }
  bool empty() const { return depth_mm.empty(); }
};

/// The bone surface on the coronal image's grid (`coronal` from projectCoronal() of `volume`).
/// Throws std::invalid_argument when the geometry does not match the volume.
BoneSurface boneSurface(const Volume& volume, const CoronalImage& coronal, const BoneSurfaceConfig& config = {});

/// Coronal image of the first bone within the band: where a voxel column's
/// first bone surface lies `band_start_mm` .. `band_end_mm` below the skin,
/// the pixel is that surface's echo; elsewhere it is the mean of the band
/// (tissue). Unlike a maximum over the band, neither the skin echo nor deeper
/// bone (laminae, transverse processes) can outshine the spinous processes
/// when the band starts at the skin. `config.projection` is not used; the
/// bone surface found on the way is returned through `surface` when given.
CoronalImage projectFirstBone(const Volume& volume, const CoronalConfig& config, const BoneSurfaceConfig& bone = {},
                              BoneSurface* surface = nullptr);

struct CoronalPngOptions {
  bool scale_bar = true;
  /// Integer pixel magnification; 0 = the smallest that makes the image >= 400 px wide.
  int upscale = 0;
};

/// Writes the coronal image as an 8-bit PNG with a labelled scale bar
/// (bottom left). Throws std::runtime_error when the file cannot be written.
void writeCoronalPng(const std::filesystem::path& path, const CoronalImage& coronal, const CoronalPngOptions& options = {});

/// Drawing over the coronal PNG, in coronal-image pixel coordinates
/// (x = column, y = row, continuous; pixel centres at integers). Colours RGB.
struct OverlayPolyline {
  std::vector<Eigen::Vector2d> points;  ///< a non-finite point breaks the line
  std::array<std::uint8_t, 3> rgb{255, 255, 0};
  int thickness = 2;  ///< in PNG pixels
};
struct OverlayLabel {
  Eigen::Vector2d at = Eigen::Vector2d::Zero();  ///< left end of the text's baseline
  std::string text;
  std::array<std::uint8_t, 3> rgb{255, 255, 255};
};
struct CoronalOverlay {
  std::vector<OverlayPolyline> lines;
  std::vector<OverlayLabel> labels;
  bool empty() const { return lines.empty() && labels.empty(); }
};

/// The coronal PNG with an overlay, in colour (the grey image, then the
/// lines, the labels with a dark outline, the scale bar). Non-finite points
/// and labels are skipped; anything outside the image is clipped. Throws
/// std::runtime_error when the image is empty or the file cannot be written.
void writeCoronalPng(const std::filesystem::path& path, const CoronalImage& coronal, const CoronalOverlay& overlay,
                     const CoronalPngOptions& options = {});

}  // namespace sonospine::imaging
