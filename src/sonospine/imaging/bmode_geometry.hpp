#pragma once
// The geometry of the scanner's B-mode frames (DESIGN.md section 3): one
// definition that the simulator renders, the spinous-process detectors read,
// tracked frames carry and the OpenIGTLink server announces. Header only and
// without dependencies (target sonospine::bmode_geometry), so every stage can
// use it.

namespace sonospine::imaging {

/// Size and pixel spacing of a transverse B-mode frame, and where the probe
/// lies in it: pixel (u, v) (column, row) is the point
/// x_E = (u - centre_column) * pixel_mm, z_E = v * pixel_mm of the image plane
/// y_E = 0; row 0 is the skin contact line.
struct BModeGeometry {
  int width_px = 640;            ///< columns, lateral (along x_E)
  int height_px = 480;           ///< rows, depth (along z_E)
  double pixel_mm = 0.125;       ///< both axes (640 x 480 pixels cover 80 mm x 60 mm)
  double centre_column = 320.0;  ///< column of the probe centre line x_E = 0

  /// x_E (mm) of column u, positive towards +x_E.
  constexpr double lateral_mm(double u) const { return (u - centre_column) * pixel_mm; }
  /// z_E (mm) of row v below the skin contact line.
  constexpr double depth_mm(double v) const { return v * pixel_mm; }
  friend constexpr bool operator==(const BModeGeometry&, const BModeGeometry&) = default;
};

/// The scanner's frames: 640 x 480 pixels at 0.125 mm, column 320 on the probe centre line.
inline constexpr BModeGeometry kScannerGeometry{};

}  // namespace sonospine::imaging
