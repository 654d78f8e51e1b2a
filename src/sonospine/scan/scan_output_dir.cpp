#include "sonospine/scan/scan_output_dir.hpp"

#include "sonospine/io/atomic_file.hpp"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <fstream>
#include <stdexcept>
#include <string>

namespace sonospine::scan {

namespace {

std::runtime_error dirError(const std::filesystem::path& dir, const std::string& what) {
  return std::runtime_error("--out " + dir.string() + ": " + what);
}

}  // namespace

ScanOutputDir::ScanOutputDir(const std::filesystem::path& dir) : dir_(dir) {
  std::error_code ec;
  std::filesystem::create_directories(dir_, ec);
  if (ec) throw dirError(dir_, "cannot be created (" + ec.message() + ")");
  if (!std::filesystem::is_directory(dir_)) throw dirError(dir_, "is not a directory");
  if (::access(dir_.c_str(), W_OK | X_OK) != 0) throw dirError(dir_, std::string("cannot be written (") + std::strerror(errno) + ")");
  const std::filesystem::path lock = dir_ / ".scan.lock";
  lock_fd_ = ::open(lock.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (lock_fd_ < 0) throw dirError(dir_, std::string("cannot be written (") + std::strerror(errno) + ")");
  if (::flock(lock_fd_, LOCK_EX | LOCK_NB) != 0) {
    ::close(lock_fd_);
    lock_fd_ = -1;
    throw dirError(dir_, "another scan is writing into this folder (its lock " + lock.string() + " is held)");
  }
  for (const char* name : {"summary.json", "log.csv", "path.csv", "scan.seq.mha", "volume.nrrd", "report.html"}) {
    const std::filesystem::path f = dir_ / name;
    if (std::filesystem::exists(f) && ::access(f.c_str(), W_OK) != 0) {
      ::close(lock_fd_);
      lock_fd_ = -1;
      throw dirError(dir_, f.filename().string() + " cannot be replaced (not writable)");
    }
  }
}

ScanOutputDir::~ScanOutputDir() {
  if (lock_fd_ >= 0) ::close(lock_fd_);  // the file stays: unlinking it would let two scans lock two files
}

void ScanOutputDir::writeSummary(const nlohmann::json& summary) const {
  io::writeFileAtomically(dir_ / "summary.json", summary.dump(2) + "\n");
}

}  // namespace sonospine::scan
