#pragma once
// The trial manifest (`sonospine trial MANIFEST.yaml`, docs/trials.md): which
// subjects, actuation modes, sensor seeds, contact forces and faults to
// combine, and extra `sonospine scan` arguments for every run.
//
//   subjects: [subject-1, cases/*.yaml, {population: {n: 20, seed: 3}}]
//   modes: [torque, velocity]
//   seeds: [1, 2]
//   forces: [auto]          # auto: the subject's default; or numbers in N
//   faults: []              # optional, as for scan --fault
//   scan_args: [--no-images]
//
// Everything is checked before any run starts: a bad manifest is one
// ManifestError line "FILE:LINE: KEY: reason".
#include <cstdint>
#include <filesystem>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

namespace sonospine::trial {

class ManifestError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// One subject of the trial: a built-in subject or a subject file.
struct SubjectRef {
  std::string label;               ///< unique within the trial: names its runs
  std::string builtin;             ///< built-in name, or empty
  std::filesystem::path file;      ///< subject YAML (absolute), or empty
};

/// A `{population: {n, seed}}` entry: drawn when the trial is planned.
struct PopulationRef {
  int n = 0;
  std::uint64_t seed = 1;  ///< as `sonospine population`'s default
};

/// One entry of `subjects`, in manifest order.
struct SubjectEntry {
  std::vector<SubjectRef> refs;        ///< a name, a file, or every file of a glob
  std::optional<PopulationRef> population;
};

struct Manifest {
  std::filesystem::path file;          ///< as given
  std::vector<SubjectEntry> subjects;
  std::vector<std::string> modes{"torque"};
  std::vector<std::int64_t> seeds{1};
  std::vector<std::optional<double>> forces_N{std::nullopt};  ///< nullopt: auto
  std::vector<std::string> faults;     ///< empty: no fault
  std::vector<std::string> scan_args;
};

/// Scan options the trial sets for every run itself; scan_args must not hold them.
const std::vector<std::string>& optionsSetByTheTrial();

/// Parses manifest text; relative subject paths and globs are taken from
/// `base_dir`. Checks every key, that each subject file exists and follows
/// the subject schema, each fault spec parses and each force is in range.
Manifest parseManifest(const std::string& yaml_text, const std::string& source, const std::filesystem::path& base_dir);
/// Reads and parses a manifest file (relative paths from its folder).
Manifest loadManifest(const std::filesystem::path& file);

}  // namespace sonospine::trial
