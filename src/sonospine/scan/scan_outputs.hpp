#pragma once
// Files a scan leaves behind: summary.json (DESIGN.md section 10 keys) and log.csv.
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>

#include "sonospine/scan/scan_session.hpp"

namespace sonospine::scan {

/// Settings of the run, echoed in the summary.
struct ScanMetadata {
  std::string subject;
  std::string mode;
  double force_N = 0;
  control::TaskWeights weights{};
  std::string impedance;
  std::uint64_t seed = 0;
};

nlohmann::json summaryJson(const ScanResult& result, const ScanMetadata& meta);
/// log.csv: time, phase, q, q', probe pose, reference pose, forces, gains.
void writeLogCsv(const std::filesystem::path& file, const std::vector<LogRow>& log);

}  // namespace sonospine::scan
