#pragma once
// Files a scan leaves behind: summary.json (DESIGN.md section 10 keys) and log.csv.
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>

#include "sonospine/scan/scan_io.hpp"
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
/// A ScanIo pass-through that records the twin's true contact force after
/// every control step (the truth the safety figures are computed from; the
/// 10 ms log.csv rows are too coarse for "time above the reference").
class TruthRecorder final : public ScanIo {
 public:
  explicit TruthRecorder(ScanIo& inner) : inner_(inner) {}
  double time() const override { return inner_.time(); }
  double controlPeriod_s() const override { return inner_.controlPeriod_s(); }
  robot::RobotState jointState() const override { return inner_.jointState(); }
  std::optional<robot::VecN> jointTorque() const override { return inner_.jointTorque(); }
  std::optional<ForceSample> takeForceSample() override { return inner_.takeForceSample(); }
  void setMode(control::ActuationMode m) override { inner_.setMode(m); }
  void commandTorque(const robot::VecN& tau) override { inner_.commandTorque(tau); }
  void commandVelocity(const robot::VecN& qd) override { inner_.commandVelocity(qd); }
  void step() override;
  std::optional<TruthSample> truth() const override { return inner_.truth(); }
  /// (time on the ScanIo clock, true contact force) after every step.
  const std::vector<std::pair<double, double>>& trueForce() const { return true_force_; }

 private:
  ScanIo& inner_;
  std::vector<std::pair<double, double>> true_force_;
};

/// summary.json "safety.truth": figures on the twin's true contact force.
///   force_max_N                        whole scan
///   force_limit_N, reference_N         the hard limit and the sweep's force reference
///   above_reference_plus_5N_s          time with true force > reference + 5 N (whole scan)
/// and, when a fault was injected (fault_start_s on the ScanIo clock, not NaN):
///   after_fault.force_max_N            max true force from the fault start on
///   after_fault.over_reference_max_N   that minus the reference
///   after_fault.above_reference_plus_5N_s
///   detection_s                        first supervisor fault (not a notice) - fault start
///   safe_state_s                       aborted scans: from the fault start until the probe is
///                                      off the skin (true force 0) for the rest of the scan
/// Times of `result` events are on the scan clock; the recorder's on the
/// ScanIo clock (the scan clock + the time at the scan start).
nlohmann::json truthSafetyJson(const ScanResult& result, const TruthRecorder& recorder, double reference_N,
                               double force_limit_N, double fault_start_s);

/// log.csv: time, phase, q, q', probe pose, reference pose, forces, gains.
void writeLogCsv(const std::filesystem::path& file, const std::vector<LogRow>& log);

/// log.csv written while the scan runs (SessionHooks::on_log_row), flushed
/// every `flush_rows` rows (100: one second at the 10 ms log period), so a
/// killed process leaves the rows up to about a second before the kill.
/// Throws std::runtime_error naming the file when it cannot be written.
class LogCsvWriter {
 public:
  explicit LogCsvWriter(const std::filesystem::path& file, int flush_rows = 100);
  void add(const LogRow& row);
  void flush();
  const std::filesystem::path& file() const { return file_; }

 private:
  std::filesystem::path file_;
  std::ofstream out_;
  int flush_rows_;
  int pending_ = 0;
};

}  // namespace sonospine::scan
