#pragma once
// Curvature from the coronal image: the spinous-process line, its curves and
// the spinous-process angle (SPA), a Cobb-like angle between the most tilted
// tangents of each curve of the smoothed line (DESIGN.md section 8,
// docs/imaging.md "Curvature").
#include <string>
#include <vector>

#include "sonospine/imaging/coronal_projector.hpp"

namespace sonospine::imaging {

struct CurveConfig {
  // --- Tracking the spinous-process line in the coronal image.
  /// Smoothing of the image before tracking, mm (Gaussian sigma, both axes).
  double lateral_sigma_mm = 1.5;
  /// Local background of a pixel: mean of its row over +-this (mm), so the
  /// tracker follows what is brighter than its surroundings, not the brightest column.
  double background_halfwidth_mm = 12.0;
  /// A row's point on the tracked path counts as a detection when it is this
  /// many grey levels above the local background.
  double min_contrast = 20.0;
  /// Tracked path: at most this lateral step per row (mm per mm of rows) and
  /// this cost per mm of lateral step (grey levels), so it runs straight through gaps.
  double max_slope = 1.0;
  double step_cost_per_mm = 6.0;
  /// Prior: the scanner keeps the spinous process in the middle of the probe,
  /// so the line lies near the middle of each row's data. Beyond +-free_mm
  /// from it each mm costs centre_cost_per_mm grey levels.
  double centre_free_mm = 12.0;
  double centre_cost_per_mm = 3.0;
  /// Outlier rejection: detections farther than this from the running median line are dropped.
  double median_window_mm = 30.0;
  double max_deviation_mm = 4.0;
  /// Runs of detections along the rows shorter than this are dropped (specks).
  double min_run_mm = 2.0;
  /// After a first fit, detections farther than this from the smoothed line
  /// are dropped and the line is fitted again (0: no second pass).
  double refit_deviation_mm = 2.0;
  /// Smoothing along the spine, mm: local quadratic regression with Gaussian
  /// weights of this sigma (a quadratic line is reproduced exactly, so the
  /// steepest tangents are not flattened as a plain average would); local
  /// linear near the ends of the line, where the support is one-sided.
  double smoothing_mm = 10.0;
  /// Minimum fraction of rows (with data) holding an accepted detection.
  double min_detected_fraction = 0.1;
  /// Minimum line contrast (mean contrast of the accepted detections, grey
  /// levels): below it the tracked line follows no clear bone ridge (it
  /// wanders between the processes and the laminae) and nothing is measured.
  /// The scans of the twin read 57 to 65, the phantom at 7 N some 30.
  double min_line_contrast = 40.0;

  // --- Curves of the line (as a Cobb measurement on end vertebrae).
  /// Turning points of the tangent profile: a reversal larger than this ends a curve.
  double hysteresis_deg = 6.0;
  /// Two adjacent curves form a double curve when the smaller is at least this
  /// share of the larger and at least min_structural_deg; otherwise the
  /// largest curve is the (single) primary curve and its neighbours are compensatory.
  double double_curve_ratio = 0.65;
  double min_structural_deg = 10.0;
  /// Curves spanning less than this along the spine (mm; a Cobb curve spans
  /// at least three vertebrae) are not reported: at the ends of the line they
  /// are where the tracking leaves the spine (sacrum, neck).
  double min_curve_mm = 60.0;
  /// With the vertebrae's axial rotation (analyseLine's `rotation_deg`): a
  /// structural curve rotates its vertebrae towards its convexity, a
  /// compensatory curve is flexible and barely rotated. Two curves are a
  /// double only when the less rotated one's rotation per degree of curve
  /// (mean over the middle half of its span, towards its convexity) is at
  /// least this share of the other's; otherwise the curve is single with the
  /// larger as primary (0: no rotation test).
  double structural_rotation_ratio = 0.6;
};

/// One curve of the line: the span between two turning points of its tangent
/// profile (the "end vertebrae"), neck end first.
struct CurveSegment {
  int upper_row = -1;  ///< row of the cranial end (most tilted tangent)
  int lower_row = -1;  ///< row of the caudal end
  int apex_row = -1;   ///< row farthest from the chord between the ends
  double upper_tangent_deg = 0.0;
  double lower_tangent_deg = 0.0;
  double angle_deg = 0.0;  ///< |lower - upper| tangent
  /// True when the curve bulges towards +columns (its tangent falls going down).
  bool convex_to_positive_columns = true;
};

struct CurveResult {
  bool valid = false;
  std::string reason;  ///< why not valid
  /// Per image row: smoothed lateral position (column, pixels; NaN where undefined)
  /// and tangent angle from the image's vertical (degrees, positive towards +columns going down).
  std::vector<double> line_col;
  std::vector<double> tangent_deg;
  std::vector<double> detected_col;  ///< raw accepted point per row (NaN: none)
  double detected_fraction = 0.0;
  /// Mean grey level of the image on the detected line minus its local background.
  double line_contrast = 0.0;
  /// Curves between turning points of the tangent profile, neck first.
  std::vector<CurveSegment> curves;
  /// Indices into `curves`: the primary curve (the upper one of a double
  /// curve, else the largest) and, for a double curve, the lower one; -1: none.
  int primary = -1;
  int secondary = -1;
  bool double_curve() const { return secondary >= 0; }
  /// The primary curve's angle (for the spinous-process line: the SPA) and
  /// the rows of its two end tangents.
  double spa_deg = 0.0;
  int row_max_tilt = -1;
  int row_min_tilt = -1;
};

/// Tracks the spinous-process line through the coronal image (a path of
/// locally bright pixels with a bounded slope, near the middle of the data),
/// smooths it and measures its curves.
CurveResult measureCurve(const CoronalImage& coronal, const CurveConfig& config = {});

/// The smoothing, tangents, curves and their classification for a line given
/// by points per row (`detected_col[r]`, NaN where there is none), as
/// measureCurve() does after tracking. Pixel spacings in mm. Keeps
/// `detected_col`; `reason` tells why the result is not valid. With
/// `rotation_deg` (per row, the vertebrae's axial rotation, positive turning
/// the spinous process towards +columns; NaN unknown) a double curve also
/// needs the rotation of a structural curve (CurveConfig::structural_rotation_ratio).
CurveResult analyseLine(const std::vector<double>& detected_col, double column_spacing_mm, double row_spacing_mm,
                        const CurveConfig& config = {}, const std::vector<double>* rotation_deg = nullptr);

/// The spinous-process line without the detections that are not on a tip:
/// rows whose bone, at the detected column, lies more than `margin_mm` below
/// the coronal image's projection band (the band holds the tips; a deeper
/// echo on the line is a lamina, a transverse process or the sacrum, seen
/// where the tracked line has left the processes, as at the lower end of the
/// sweep). The kept detections are fitted again as measureCurve() fits them
/// (smoothing, refit without outliers); the line's contrast is kept and its
/// detected fraction scaled by the share kept. Returns `spinous` unchanged
/// when the band is unknown, nothing is dropped, or too little is left.
CurveResult keepTipDetections(const CurveResult& spinous, const BoneSurface& bone, const CoronalImage& coronal,
                              const CurveConfig& config, double margin_mm = 3.0);

/// Rotation towards the convexity of curve `c` (deg; mean over the middle
/// half of its span of `rotation_deg`, sign such that a vertebra turning its
/// body towards the bulge counts positive); NaN without rotation there.
double curveRotation(const CurveSegment& c, const std::vector<double>& rotation_deg);

/// Index of the curve of `result` whose span holds `row` (-1: none).
int curveContaining(const CurveResult& result, int row);

/// Overlay for the coronal PNG: the spinous-process line, the end tangents
/// and angle labels of the reported curves; with `body` (the vertebral-body
/// line of the Cobb estimate, same image) also that line, its end tangents
/// and the estimated angles. Invalid or empty results draw nothing of theirs.
CoronalOverlay curveOverlay(const CoronalImage& coronal, const CurveResult& spinous, const CurveResult* body = nullptr);

}  // namespace sonospine::imaging
