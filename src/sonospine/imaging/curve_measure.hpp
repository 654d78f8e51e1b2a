#pragma once
// Curvature from the coronal image: the spinous-process line and the
// spinous-process angle (SPA), a Cobb-like angle between the most tilted
// tangents of the smoothed line (DESIGN.md section 8).
#include <string>
#include <vector>

#include "sonospine/imaging/coronal_projector.hpp"

namespace sonospine::imaging {

struct CurveConfig {
  /// Lateral smoothing of each row's profile before its peak is taken, mm (Gaussian sigma).
  double lateral_sigma_mm = 1.5;
  /// Rows whose peak is below this are "no detection" (between vertebrae, no data).
  int min_peak = 20;
  /// Outlier rejection: detections farther than this from the running median line are dropped.
  double median_window_mm = 20.0;
  double max_deviation_mm = 6.0;
  /// Smoothing of the line along the spine, mm (Gaussian sigma); also the margin
  /// left out at both ends when searching the most tilted tangents.
  double smoothing_mm = 10.0;
  /// Minimum fraction of rows with an accepted detection.
  double min_detected_fraction = 0.3;
};

struct CurveResult {
  bool valid = false;
  std::string reason;  ///< why not valid
  /// Per image row: smoothed lateral position (column, pixels; NaN where undefined)
  /// and tangent angle from the image's vertical (degrees, positive towards +columns going down).
  std::vector<double> line_col;
  std::vector<double> tangent_deg;
  std::vector<double> detected_col;  ///< raw accepted peak per row (NaN: none)
  double detected_fraction = 0.0;
  /// The spinous-process angle (degrees) and the rows of its two tangents.
  double spa_deg = 0.0;
  int row_max_tilt = -1;
  int row_min_tilt = -1;
};

CurveResult measureCurve(const CoronalImage& coronal, const CurveConfig& config = {});

}  // namespace sonospine::imaging
