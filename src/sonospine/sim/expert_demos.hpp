#pragma once
// Scripted "expert" demonstrations on a subject's anatomy (DESIGN.md section 5):
// an operator sweeps the probe along the spinous-process line from the waist
// to the neck in a fixed time, sampled like the paper's kinesthetic demos
// (10 s at 0.05 s, N = 200). Trial-to-trial variability (lateral position,
// tilt, pace and force) is larger over the bony bumps of the spinous
// processes and smaller over thick adipose tissue, as the paper describes;
// the lateral position also varies more over the lumbar spine, and most at the
// thoracolumbar junction, where the spinous processes are deep and short and
// operators disagree most about where the midline is.
// The probe follows the twin's analytic skin (pose normal to the skin);
// demonstrations are kinematic recordings, written in the demo_*.csv format,
// with one set of axes for all of them: the probe frame on the skin at the
// start of the sweep, on the midline (where the scans start). The operator's
// tilt at the first sample is a deviation, not the axes: axes tilted by it
// would turn the back's sagittal curve into lateral spread that grows along
// the sweep (3.5 degrees over 50 mm of height is 3 mm). Positions are relative
// to each demonstration's own first sample, as the file format says.
#include <cstdint>
#include <vector>

#include "sonospine/lfd/demonstration.hpp"
#include "sonospine/sim/anatomy.hpp"

namespace sonospine::sim {

struct ExpertDemoConfig {
  double duration_s = 10.0;
  double sample_period_s = 0.05;
  double lateral_std_mm = 1.0;      ///< base lateral variability (thoracic, over soft tissue, 10 mm of fat)
  double tilt_std_deg = 1.5;        ///< base tilt variability
  double force_mean_N = 10.0;
  double force_std_N = 0.6;
  double pace_std = 0.02;          ///< relative variability of the sweep pace
  double bump_gain = 1.0;           ///< variability multiplier at a spinous-process bump
  double bump_sigma_mm = 10.0;      ///< extent of a bump along the spine
  double reference_fat_mm = 10.0;   ///< fat thickness at which the fat factor is 1
  double correlation_s = 0.6;       ///< time scale of the operator's deviations
  double lumbar_lateral_gain = 2.0;    ///< lateral variability multiplier over L1..S1 (thoracic: 1)
  double junction_lateral_gain = 3.0;  ///< peak multiplier at the T12/L1 junction
  double junction_sigma_mm = 25.0;     ///< extent of the junction's peak along the spine
  double region_transition_mm = 15.0;  ///< width of the thoracic-lumbar step
};

/// The variability multiplier along the spine at height y (>= 0): bumps raise
/// it, thick fat lowers it. Exposed for tests and documentation.
double expertVariability(const Anatomy& anatomy, double y_m, const ExpertDemoConfig& cfg);

/// The lateral variability multiplier of the spine's region at height y: 1 over
/// the thoracic spine, `lumbar_lateral_gain` over the lumbar spine (a smooth
/// step at T12/L1), rising to `junction_lateral_gain` at the junction.
double expertRegionalLateralSpread(const Anatomy& anatomy, double y_m, const ExpertDemoConfig& cfg);

/// n demonstrations over the sweep range (Anatomy::sweepStartSkin() to
/// sweepEndSkin(), as the twin's scans), deterministic for a seed.
std::vector<lfd::Demonstration> expertDemonstrations(const Anatomy& anatomy, int n, std::uint64_t seed,
                                                     const ExpertDemoConfig& cfg = {});

}  // namespace sonospine::sim
