#pragma once
// DIR/runs/<id>/status.json: how one run's process ended, written by whoever
// ran it (the local pool or the Slurm array task) when the process exited.
// A run folder without it is unfinished and runs again when the trial is
// resumed; so is one whose recorded command differs from the planned one.
#include <filesystem>
#include <optional>
#include <string>

namespace sonospine::trial {

struct RunStatus {
  int exit_code = 0;    ///< the process's exit code (128 + signal for a signal, as a shell reports it)
  int signal = 0;       ///< the signal that ended it, 0 if it exited
  double wall_s = 0.0;  ///< from start to exit
  std::string backend;  ///< "local" or "slurm"
  std::string host;
  std::string command;  ///< shell-quoted command line
};

/// Writes DIR/status.json atomically (temporary file + rename); throws
/// std::runtime_error when it cannot.
void writeRunStatus(const std::filesystem::path& run_dir, const RunStatus& s);
/// Reads DIR/status.json; nullopt when it is missing or unreadable.
std::optional<RunStatus> readRunStatus(const std::filesystem::path& run_dir);

/// This machine's host name.
std::string hostName();

}  // namespace sonospine::trial
