#pragma once
// The Slurm backend of `sonospine trial` (docs/trials.md "On a Slurm
// cluster"): one sbatch array job, one array task per run, each task running
// the run's `sonospine scan` command line exactly as the local backend would
// and writing the run's status.json when it exits. The array index of a run
// is its position in the plan, so a resubmitted trial (only the runs that are
// still pending) keeps the same numbering; DIR/run_list.tsv maps index to run.
#include <filesystem>
#include <string>
#include <vector>

#include "sonospine/trial/trial_plan.hpp"

namespace sonospine::trial {

struct SlurmScriptConfig {
  int jobs = 1;                          ///< tasks running at once (the %J of --array)
  std::string job_name = "sonospine-trial";
  int cpus_per_task = 1;                 ///< a scan is single-threaded
  std::filesystem::path working_dir;     ///< where each task starts (relative scan_args), absolute
};

/// Slurm's --array value for these indices: ascending runs compressed to
/// ranges ("0-3,5,7-9"), then "%jobs".
std::string arraySpec(std::vector<int> indices, int jobs);

/// The array job script for the runs at `indices` of the plan (bash; each
/// task runs its command into DIR/runs/<id>/scan.log and writes status.json).
std::string sbatchScript(const TrialPlan& plan, const std::vector<int>& indices, const std::filesystem::path& exe,
                         const SlurmScriptConfig& cfg);

/// DIR/run_list.tsv: index, id, state and the command line of every run.
void writeRunList(const std::filesystem::path& file, const TrialPlan& plan, const std::vector<std::string>& states,
                  const std::filesystem::path& exe);

/// Submits `script` with `sbatch --parsable` and returns the job id. Throws
/// std::runtime_error with sbatch's own message when it refuses.
std::string submitArrayJob(const std::filesystem::path& script);

/// Number of the job's array tasks still pending or running (squeue). Throws
/// std::runtime_error when squeue cannot be asked.
int tasksInQueue(const std::string& job_id);

}  // namespace sonospine::trial
