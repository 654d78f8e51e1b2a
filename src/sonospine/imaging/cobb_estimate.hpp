#pragma once
// Cobb estimate of the vertebral bodies from the reconstructed volume
// (DESIGN.md section 8, docs/imaging.md "Cobb estimate").
//
// The spinous-process line reads low when the vertebrae rotate axially: a
// rotation theta moves the tip of a process of length L sideways by about
// L sin(theta), opposite to the bulge of the curve. The posterior arch
// (spinous process, laminae, transverse processes) is mirror-symmetric about
// the vertebra's mid-sagittal plane, so the rotation can be read from the
// bone surface the ultrasound sees: for each stretch of the spine the plane
// through the spinous-process line whose mirror image of the surface best
// matches the surface gives theta (refined from the slopes of the laminae).
// The vertebral-body centre lies in that plane, L below the tip's depth along
// the plane's posterior axis; its line is measured as the spinous-process
// line is.
#include <string>
#include <utility>
#include <vector>

#include "sonospine/imaging/coronal_projector.hpp"
#include "sonospine/imaging/curve_measure.hpp"
#include "sonospine/imaging/volume.hpp"

namespace sonospine::imaging {

/// A projection band (mm below the skin) holding the spinous-process tips:
/// the tips are the shallowest bone of each row near the middle of the data;
/// from `above_mm` above the lower quartile of those depths (rows between
/// lumbar processes show deeper bone) to `below_mm` below it, starting at
/// least `min_start_mm` below the skin. Bone found less than `min_tip_mm`
/// below the skin is not a tip (tissue always covers the processes; with a
/// light contact force the probe's edge loses contact and the shadow under
/// it starts at the skin). Returns {start, end}; the default band {5, 25}
/// when there is too little bone.
std::pair<double, double> spinousBand(const BoneSurface& bone, const CoronalImage& coronal, double above_mm = 3.0,
                                      double below_mm = 12.0, double min_start_mm = 2.0, double min_tip_mm = 2.0);

struct CobbEstimateConfig {
  /// Distance from the spinous-process tip to the vertebral-body centre, mm
  /// (the twin's adult spine of 1.70 m: 54 mm thoracic to 63 mm lumbar; it
  /// scales with the patient's height).
  double process_length_mm = 58.0;
  /// Rotation search range and resolution.
  double max_rotation_deg = 30.0;
  double rotation_step_deg = 0.2;
  /// One rotation estimate every `step_mm` along the spine from the surface
  /// within +-window_mm of rows, within lateral_reach_mm of the plane.
  double step_mm = 2.0;
  double window_mm = 6.0;
  double lateral_reach_mm = 28.0;
  /// Surface points closer than this to the plane carry no rotation information.
  double min_distance_mm = 2.0;
  /// The plane may pass up to this far beside the spinous-process line, and
  /// its coronal tilt may differ from the line's by up to this.
  double max_offset_mm = 4.0;
  double max_tilt_change_deg = 15.0;
  /// Robust matching: squared residuals are capped at this (mm); a mirror
  /// point below the seen surface (possibly hidden by other bone) weighs this much.
  double residual_cap_mm = 2.0;
  double hidden_weight = 0.25;
  /// Smoothing along the spine of the rotation and the plane's offset
  /// (Gaussian sigma, mm) and of the sagittal profile of the tips (local
  /// linear fit, sigma mm). The body line moves by L sin(theta), so a rotation
  /// error that changes by 2 degrees between neighbouring vertebrae already
  /// tilts it by some 3 degrees: the rotation is smoothed over about a
  /// vertebra's height either way (a scoliotic rotation changes over the whole
  /// curve, 5 to 8 vertebrae). More smoothing flattens the apical rotation: at
  /// 30 mm, lumbar-right-32's L2 reads -5.9 degrees against -9.6 on the
  /// anatomy itself, -6.6 at 20 mm (test_cobb, RecoversALumbarCurve...).
  double rotation_smoothing_mm = 20.0;
  double sagittal_smoothing_mm = 20.0;
  /// Breathing moves the whole back (skin and spine) up and down while the
  /// probe sweeps, which waves the volume along the sweep. Each row's depths
  /// are corrected by its skin depth (middle of the row) minus that depth
  /// smoothed along the spine with this sigma (mm; 0: no correction).
  double motion_smoothing_mm = 10.0;
  /// Refinement from the laminae (their flat posterior faces, mirror images
  /// of each other): points lamina_inner_mm .. lamina_outer_mm beside the
  /// plane and lamina_min_depth_mm .. lamina_max_depth_mm below the tip.
  bool lamina_refine = true;
  double lamina_inner_mm = 5.0;
  double lamina_outer_mm = 13.0;
  double lamina_min_depth_mm = 8.0;
  double lamina_max_depth_mm = 40.0;
  /// Passes: the plane's coronal tilt comes from the spinous-process line in
  /// the first pass and from the previous pass's body line after that.
  int passes = 1;
  /// Analysis of the vertebral-body line (curves); its smoothing is
  /// body_smoothing_mm (the centres come from the smoothed tip line, shifted
  /// by the smoothed plane offset minus L sin(rotation)).
  CurveConfig curve;
  double body_smoothing_mm = 10.0;
};

/// `config` with its process length (given for a 1.70 m adult) scaled to a patient of `height_m`.
CobbEstimateConfig scaledToHeight(CobbEstimateConfig config, double height_m);

struct CobbEstimate {
  bool valid = false;
  std::string reason;
  /// Per coronal row: axial rotation (deg; positive turns the spinous process
  /// towards +columns), the plane's matching residual (rms, mm) and the
  /// sagittal tilt of the spine used (deg; positive: cranial end towards the skin).
  std::vector<double> rotation_deg;
  std::vector<double> residual_mm;
  std::vector<double> sagittal_deg;
  /// Coronal tilt of the fitted plane (deg, as CurveResult::tangent_deg), at the rows where it was fitted.
  std::vector<double> plane_tilt_deg;
  /// The vertebral-body line and its curves (same rows as the coronal image;
  /// `body.detected_col` holds the body centres, `body.line_col` the smoothed line).
  CurveResult body;
  double max_abs_rotation_deg = 0.0;
};

/// The Cobb estimate from the bone surface and the spinous-process line
/// (measureCurve() of the same coronal image, through keepTipDetections()). Invalid (with a reason) when
/// the spinous line is invalid or too little of the arch is seen.
CobbEstimate estimateCobb(const CoronalImage& coronal, const BoneSurface& bone, const CurveResult& spinous,
                          const CobbEstimateConfig& config = {});

}  // namespace sonospine::imaging
