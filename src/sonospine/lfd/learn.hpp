#pragma once
// The learning step end to end (what `sonospine learn` runs): demonstrations ->
// joint samples [d, p_u, p_u', w_E, r] -> one GMM per stiffness (position over
// [d, p_u, p_u'], orientation over [d, w_E, r]; or the paper's single joint
// model), K by held-out demonstrations, by BIC, or given -> GMR along the scan ->
// impedance schedule; and the plot-ready CSV of the learned bands.
#include <filesystem>
#include <optional>
#include <random>
#include <string>
#include <vector>

#include "sonospine/lfd/demonstration.hpp"
#include "sonospine/lfd/gmm.hpp"
#include "sonospine/lfd/impedance_schedule.hpp"
#include "sonospine/lfd/model_selection.hpp"

namespace sonospine::lfd {

/// How K is chosen when it is not given.
enum class ComponentCriterion {
  HeldOut,  ///< leave-one-demonstration-out cross-validation (model_selection.hpp); the default
  Bic,      ///< BIC with an effective sample count
};

/// Which mixtures are learned.
enum class ModelLayout {
  PerStiffness,  ///< position [d, p_u, p_u'] and orientation [d, w_E, r], each with its own K; the default
  Joint,         ///< one mixture over all 11 dimensions (paper eq. 14)
};

struct LearnOptions {
  int k = 0;                          ///< number of components of every model; 0 = choose over 1 .. k_max
  int k_max = 8;
  ComponentCriterion criterion = ComponentCriterion::HeldOut;
  ModelLayout layout = ModelLayout::PerStiffness;
  std::optional<double> bic_samples;  ///< n_eff for BIC; default effectiveSampleCount(demos).total
  GmmOptions gmm;
  ScheduleOptions schedule;
};

/// What was fitted for one model, in the order of ImpedanceSchedule::models().
struct ModelFit {
  GmmFitReport report;                       ///< fit of the chosen K
  std::optional<HeldOutSelection> held_out;  ///< the cross-validation, when it chose K
};

struct LearnResult {
  ImpedanceSchedule schedule;
  EffectiveSamples effective;  ///< the estimate (also when bic_samples overrides it)
  double bic_samples = 0.0;    ///< n_eff actually used
  std::vector<ModelFit> fits;
};

/// BIC is evaluated for every K in any case (and kept in the schedule); with
/// one demonstration, held-out selection is impossible and BIC chooses.
/// Throws std::invalid_argument for unusable demonstrations or options.
LearnResult learnImpedance(const std::vector<Demonstration>& demos, const LearnOptions& options, std::mt19937_64& rng);

/// CSV with a header: progress, then for each output (px, py, vx, vy, wx, wy, wz,
/// rx, ry, rz) its GMR mean and the mean -+ 2 sigma (`px_mean,px_lo,px_hi`, ...),
/// then the diagonal stiffness (kp_px, kp_py, kp_rx, kp_ry, kp_rz) and damping
/// (kd_px, ...). Throws std::invalid_argument for a constant schedule and
/// std::runtime_error when the file cannot be written.
void writeBandsCsv(const std::filesystem::path& file, const ImpedanceSchedule& schedule);

}  // namespace sonospine::lfd
