#pragma once
// Tracked ultrasound frames (DESIGN.md section 3 and 8): a B-mode image, the
// pose of the probe in the tracker frame, a timestamp and status flags.
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include <Eigen/Core>

namespace sonospine::imaging {

/// Image geometry of the scanner's B-mode frames.
inline constexpr int kImageWidth = 640;            ///< pixels, lateral (probe x_E)
inline constexpr int kImageHeight = 480;           ///< pixels, depth (probe z_E)
inline constexpr double kPixelSpacing_mm = 0.125;  ///< 80 mm x 60 mm
inline constexpr double kCentreColumn = 320.0;     ///< column of the probe centre line; row 0 is the skin contact line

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

/// The default image-to-probe calibration (PLUS `ImageToProbe`): pixel (i, j)
/// (column, row) maps to x = (i - 320) * 0.125 mm, z = j * 0.125 mm, y = 0 in
/// frame E. The image's third axis (PLUS image frame z = x cross y) maps to
/// -y_E so the matrix is a proper similarity (positive determinant).
inline Eigen::Matrix4d defaultImageToProbe() {
  Eigen::Matrix4d m = Eigen::Matrix4d::Zero();
  m(0, 0) = kPixelSpacing_mm;
  m(0, 3) = -kCentreColumn * kPixelSpacing_mm;
  m(1, 2) = -kPixelSpacing_mm;
  m(2, 1) = kPixelSpacing_mm;
  m(3, 3) = 1.0;
  return m;
}

}  // namespace sonospine::imaging
