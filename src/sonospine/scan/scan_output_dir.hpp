#pragma once
// The output folder of one scan (`scan --out DIR`): created, checked for
// writing and locked before anything moves, so a second scan cannot write
// into it at the same time and an unwritable folder is found before the arm
// moves, not after the whole scan. summary.json is replaced atomically.
#include <filesystem>
#include <nlohmann/json.hpp>

namespace sonospine::scan {

class ScanOutputDir {
 public:
  /// Creates DIR if needed and takes its lock (DIR/.scan.lock, flock);
  /// throws std::runtime_error naming DIR when it cannot be created or
  /// written, or when another scan holds the lock.
  explicit ScanOutputDir(const std::filesystem::path& dir);
  ~ScanOutputDir();
  ScanOutputDir(const ScanOutputDir&) = delete;
  ScanOutputDir& operator=(const ScanOutputDir&) = delete;

  const std::filesystem::path& path() const { return dir_; }
  /// DIR/summary.json through a temporary file and a rename: a reader (or a
  /// kill) sees the old summary or the new one, never half of one.
  void writeSummary(const nlohmann::json& summary) const;

 private:
  std::filesystem::path dir_;
  int lock_fd_ = -1;
};

}  // namespace sonospine::scan
