#pragma once
// The local backend of `sonospine trial`: each run is its own `sonospine scan`
// process (so one crashing run cannot take the trial down), `jobs` at a time.
// A child runs in its own process group with its output in
// DIR/runs/<id>/scan.log, holds DIR/runs/<id>.lock until it exits (a resumed
// trial waits for it) and is told to stop when the trial dies (PR_SET_PDEATHSIG). When the
// run ends the pool writes its status.json; runs still going when the trial
// is interrupted are stopped and get none, so a resumed trial runs them again.
#include <csignal>
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include "sonospine/trial/run_status.hpp"
#include "sonospine/trial/trial_plan.hpp"

namespace sonospine::trial {

struct LocalPoolConfig {
  int jobs = 1;
  double poll_s = 0.05;          ///< how often finished children are looked for
  double stop_grace_s = 10.0;    ///< after SIGTERM on interrupt, before SIGKILL
  double earlier_scan_timeout_s = 60.0;  ///< for a scan of a killed trial still running in a run folder
};

struct PoolEvents {
  std::function<void(const RunSpec&)> on_start;
  std::function<void(const RunSpec&, const RunStatus&)> on_finish;
  std::function<void()> on_tick;  ///< every poll (for a progress line)
};

struct PoolOutcome {
  int finished = 0;
  bool interrupted = false;
};

/// Runs `to_run` (runs of `plan`) with `exe` as the sonospine binary. Returns
/// early, with its children stopped, once `*stop` becomes non-zero (set by a
/// signal handler). Throws std::runtime_error when a process cannot be started.
PoolOutcome runLocalPool(const TrialPlan& plan, const std::vector<const RunSpec*>& to_run, const std::filesystem::path& exe,
                         const LocalPoolConfig& cfg, const PoolEvents& events, const volatile std::sig_atomic_t* stop);

/// The running binary (/proc/self/exe).
std::filesystem::path currentExecutable();

}  // namespace sonospine::trial
