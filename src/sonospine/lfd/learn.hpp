#pragma once
// The learning step end to end (what `sonospine learn` runs): demonstrations ->
// joint samples [d, p_u, p_u', w_E, r] -> GMM (K by BIC or given) -> GMR along
// the scan -> impedance schedule; and the plot-ready CSV of the learned bands.
#include <filesystem>
#include <optional>
#include <random>
#include <vector>

#include "sonospine/lfd/demonstration.hpp"
#include "sonospine/lfd/gmm.hpp"
#include "sonospine/lfd/impedance_schedule.hpp"

namespace sonospine::lfd {

struct LearnOptions {
  int k = 0;                          ///< number of components; 0 = choose by BIC over 1 .. k_max
  int k_max = 8;
  std::optional<double> bic_samples;  ///< n_eff for BIC; default effectiveSampleCount(demos).total
  GmmOptions gmm;
  ScheduleOptions schedule;
};

struct LearnResult {
  ImpedanceSchedule schedule;
  EffectiveSamples effective;  ///< the estimate (also when bic_samples overrides it)
  double bic_samples = 0.0;    ///< n_eff actually used
  GmmFitReport report;         ///< fit of the chosen K
};

/// Throws std::invalid_argument for unusable demonstrations or options.
LearnResult learnImpedance(const std::vector<Demonstration>& demos, const LearnOptions& options, std::mt19937_64& rng);

/// CSV with a header: progress, then for each output (px, py, vx, vy, wx, wy, wz,
/// rx, ry, rz) its GMR mean and the mean -+ 2 sigma (`px_mean,px_lo,px_hi`, ...),
/// then the diagonal stiffness (kp_px, kp_py, kp_rx, kp_ry, kp_rz) and damping
/// (kd_px, ...). Throws std::invalid_argument for a constant schedule and
/// std::runtime_error when the file cannot be written.
void writeBandsCsv(const std::filesystem::path& file, const ImpedanceSchedule& schedule);

}  // namespace sonospine::lfd
