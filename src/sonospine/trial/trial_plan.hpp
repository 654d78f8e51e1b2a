#pragma once
// The runs of a trial: every combination of subject, mode, force, seed and
// fault in a manifest, each one `sonospine scan` process with its own output
// folder DIR/runs/<id>/. Population entries are drawn here, into
// DIR/subjects/population-n<N>-s<SEED>/.
#include <cstdint>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "sonospine/trial/manifest.hpp"

namespace sonospine::trial {

/// What the report plots the errors against, from the subject file.
struct SubjectFacts {
  double height_m = 0.0;
  double bmi = 0.0;
  double fat_thickness_mm = 0.0;
  double stiffness_N_per_mm = 0.0;
  std::string curve;  ///< thoracic, lumbar, double
  double cobb_deg = 0.0;
  double breathing_amplitude_mm = 0.0;
  double breathing_rate_hz = 0.0;
};

struct RunSpec {
  std::string id;                    ///< folder name under DIR/runs
  SubjectRef subject;
  SubjectFacts facts;
  std::string mode;
  std::optional<double> force_N;     ///< nullopt: the subject's default
  std::int64_t seed = 1;
  std::string fault;                 ///< empty: none
  std::vector<std::string> scan_args;

  /// The scan's command line: `exe scan ... --out run_dir`.
  std::vector<std::string> command(const std::filesystem::path& exe, const std::filesystem::path& run_dir) const;
};

struct TrialPlan {
  std::filesystem::path out_dir;
  std::vector<RunSpec> runs;
  std::filesystem::path runDir(const RunSpec& r) const { return out_dir / "runs" / r.id; }
  /// The run's command line as one shell-quoted string: what status.json records.
  std::string commandLine(const RunSpec& r, const std::filesystem::path& exe) const;
};

/// Expands the manifest (drawing and writing its populations under out_dir).
/// Repeated list entries count once; run ids are "<subject>-<mode>-<force>-s<seed>[-<fault>]"
/// and two different runs with one id (faults that differ only in characters
/// an id cannot hold) are a std::runtime_error.
TrialPlan planTrial(const Manifest& m, const std::filesystem::path& out_dir);

/// A command line as one shell-quoted string.
std::string shellQuoted(const std::vector<std::string>& argv);

}  // namespace sonospine::trial
