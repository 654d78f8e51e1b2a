#pragma once
// Tracked ultrasound frames (DESIGN.md section 3 and 8): a B-mode image, the
// pose of the probe in the tracker frame, a timestamp and status flags.
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "sonospine/imaging/bmode_geometry.hpp"

namespace sonospine::imaging {

/// The scanner's frame geometry (kScannerGeometry) as single numbers.
inline constexpr int kImageWidth = kScannerGeometry.width_px;            ///< pixels, lateral (probe x_E)
inline constexpr int kImageHeight = kScannerGeometry.height_px;          ///< pixels, depth (probe z_E)
inline constexpr double kPixelSpacing_mm = kScannerGeometry.pixel_mm;    ///< 80 mm x 60 mm
inline constexpr double kCentreColumn = kScannerGeometry.centre_column;  ///< probe centre line; row 0 is the skin line

/// 8-bit grey image, row-major, `pixels[row * width + col]`.
struct Image8 {
  int width = 0;
  int height = 0;
  std::vector<std::uint8_t> pixels;

  Image8() = default;
  Image8(int w, int h, std::uint8_t fill = 0)
      : width(w), height(h), pixels(static_cast<std::size_t>(w) * static_cast<std::size_t>(h), fill) {}
  std::uint8_t& at(int col, int row) { return pixels[static_cast<std::size_t>(row) * width + col]; }
  std::uint8_t at(int col, int row) const { return pixels[static_cast<std::size_t>(row) * width + col]; }
  bool empty() const { return pixels.empty(); }
  friend bool operator==(const Image8&, const Image8&) = default;
};

/// One tracked frame. `probe_to_tracker` maps probe-frame (E) points in mm to
/// tracker-frame points in mm. Status flags follow PLUS: a frame whose
/// transform or image is not OK is recorded but not reconstructed.
struct TrackedFrame {
  Image8 image;
  Eigen::Matrix4d probe_to_tracker = Eigen::Matrix4d::Identity();
  double timestamp_s = 0.0;
  bool transform_ok = true;  ///< `..._ProbeToTrackerTransformStatus = OK`
  bool image_ok = true;      ///< `..._ImageStatus = OK`
  /// Extra per-frame fields (e.g. "ContactForce" -> "10.02"), written as
  /// `Seq_FrameNNNN_<key> = <value>`.
  std::map<std::string, std::string> fields;

  bool usable() const { return transform_ok && image_ok; }
};

/// The image-to-probe calibration (PLUS `ImageToProbe`) of frames of geometry
/// g: pixel (i, j) (column, row) maps to x = (i - centre_column) * pixel_mm,
/// z = j * pixel_mm, y = 0 in frame E. The image's third axis (PLUS image
/// frame z = x cross y) maps to -y_E so the matrix is a proper similarity
/// (positive determinant). Default: the scanner's, (i - 320) * 0.125 mm.
inline Eigen::Matrix4d defaultImageToProbe(const BModeGeometry& g = kScannerGeometry) {
  Eigen::Matrix4d m = Eigen::Matrix4d::Zero();
  m(0, 0) = g.pixel_mm;
  m(0, 3) = -g.centre_column * g.pixel_mm;
  m(1, 2) = -g.pixel_mm;
  m(2, 1) = g.pixel_mm;
  m(3, 3) = 1.0;
  return m;
}

}  // namespace sonospine::imaging
