#pragma once
// The results of a trial: each run's state and figures read back from its
// folder (status.json and the scan's summary.json, nothing recomputed), the
// population statistics over them, and DIR/trial.csv and DIR/trial.json.
#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "sonospine/trial/trial_plan.hpp"

namespace sonospine::trial {

enum class RunState {
  Completed,  ///< the scan finished (exit 0)
  Aborted,    ///< the scan stopped itself on a fault (summary safety.aborted)
  Crashed,    ///< killed by a signal
  Failed,     ///< exited with an error and no usable summary.json
  Pending,    ///< not run yet (or interrupted): runs when the trial resumes
};
const char* runStateName(RunState s);

/// The figures of one run, copied from its summary.json (null there: nullopt here).
struct RunFigures {
  std::optional<double> force_N;  ///< the reference used (settings.force_N)
  std::optional<double> force_rms_error_N, force_max_abs_error_N;
  std::optional<double> lateral_rms_mm, orientation_rms_deg, centering_offset_rms_mm;
  std::optional<double> cobb_estimated_deg, cobb_true_deg;
  std::optional<double> secondary_cobb_estimated_deg, secondary_cobb_true_deg;
  std::string curve_type_estimated;  ///< "single", "double", or empty (no estimate)
  std::optional<double> real_time_factor;
  bool aborted = false;
  std::string abort_reason;
  bool imaged = false;  ///< the scan recorded images (summary imaging block): it could measure curves
};

struct RunResult {
  const RunSpec* spec = nullptr;
  RunState state = RunState::Pending;
  std::optional<int> exit_code;
  int signal = 0;
  std::optional<double> wall_s;
  RunFigures figures;
  std::string problem;  ///< why a run failed or crashed, from its log's last line
};

/// One curve measured by a run: its estimate and the twin's truth.
struct CobbPair {
  const RunResult* run;
  double estimate, truth;
  bool secondary;  ///< the lumbar curve of a double curve
};
/// Every curve measured, run by run (primary, then secondary).
std::vector<CobbPair> cobbPairs(const std::vector<RunResult>& runs);

/// "single" for a thoracic or lumbar subject, "double" for a double curve.
std::string curveClass(const std::string& subject_curve);

/// Reads one run's folder; `command` is the planned command line (a status
/// recorded for another command counts as pending).
RunResult collectRun(const TrialPlan& plan, const RunSpec& spec, const std::string& command);
/// Every run of the plan, in plan order, as run by the sonospine binary `exe`.
std::vector<RunResult> collectTrial(const TrialPlan& plan, const std::filesystem::path& exe);

/// Aggregates (docs/trials.md "Figures"): counts by state and abort reason;
/// per mode the median and max of the force rms/max error and the lateral
/// rms over runs that swept; the Cobb agreement of estimate and truth over
/// every curve measured (mean difference, MAE, SD, 95 % limits of agreement,
/// share within 2 and 5 deg), the curves of a subject a scan with images gave
/// no estimate for, and the curve-type accuracy.
nlohmann::json aggregateJson(const std::vector<RunResult>& runs);

/// One run as in trial.json and a row of trial.csv.
nlohmann::json runJson(const RunResult& r);

/// Column names of trial.csv, in order (keys of runJson).
const std::vector<std::string>& trialCsvColumns();
void writeTrialCsv(const std::filesystem::path& file, const std::vector<RunResult>& runs);
/// trial.json: {manifest, out_dir, runs, aggregate}.
nlohmann::json trialJson(const TrialPlan& plan, const std::filesystem::path& manifest,
                         const std::vector<RunResult>& runs);

/// Median and max of the finite values (nullopt when none).
struct Spread {
  int n = 0;
  std::optional<double> median, max;
};
Spread spreadOf(std::vector<double> v);

/// Bland-Altman agreement of paired estimates and truths.
struct Agreement {
  int n = 0;
  double mean_difference = 0.0;  ///< mean(estimate - truth)
  double mean_absolute_error = 0.0;
  double sd_difference = 0.0;  ///< sample SD (n - 1)
  double lower_limit = 0.0, upper_limit = 0.0;  ///< mean -/+ 1.96 SD
  double within_2_share = 0.0, within_5_share = 0.0;
};
Agreement agreementOf(const std::vector<double>& estimate, const std::vector<double>& truth);

}  // namespace sonospine::trial
