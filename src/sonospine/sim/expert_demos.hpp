#pragma once
// Scripted "expert" demonstrations on a subject's anatomy (DESIGN.md section 5):
// an operator sweeps the probe along the spinous-process line from the waist
// to the neck in a fixed time, sampled like the paper's kinesthetic demos
// (10 s at 0.05 s, N = 200). Trial-to-trial variability (lateral position,
// tilt, pace and force) is larger over the bony bumps of the spinous
// processes and smaller over thick adipose tissue, as the paper describes.
// The probe follows the twin's analytic skin (pose normal to the skin);
// demonstrations are kinematic recordings, written in the demo_*.csv format.
#include <cstdint>
#include <vector>

#include "sonospine/lfd/demonstration.hpp"
#include "sonospine/sim/anatomy.hpp"

namespace sonospine::sim {

struct ExpertDemoConfig {
  double duration_s = 10.0;
  double sample_period_s = 0.05;
  double lateral_std_mm = 1.5;      ///< base lateral variability (over soft tissue, 10 mm of fat)
  double tilt_std_deg = 1.5;        ///< base tilt variability
  double force_mean_N = 10.0;
  double force_std_N = 0.6;
  double pace_std = 0.02;           ///< relative variability of the sweep pace
  double bump_gain = 2.0;           ///< variability multiplier at a spinous-process bump
  double bump_sigma_mm = 10.0;      ///< extent of a bump along the spine
  double reference_fat_mm = 10.0;   ///< fat thickness at which the fat factor is 1
  double correlation_s = 0.6;       ///< time scale of the operator's deviations
};

/// The variability multiplier along the spine at height y (>= 0): bumps raise
/// it, thick fat lowers it. Exposed for tests and documentation.
double expertVariability(const Anatomy& anatomy, double y_m, const ExpertDemoConfig& cfg);

/// n demonstrations over the sweep range (Anatomy::sweepStartSkin() to
/// sweepEndSkin(), as the twin's scans), deterministic for a seed.
std::vector<lfd::Demonstration> expertDemonstrations(const Anatomy& anatomy, int n, std::uint64_t seed,
                                                     const ExpertDemoConfig& cfg = {});

}  // namespace sonospine::sim
