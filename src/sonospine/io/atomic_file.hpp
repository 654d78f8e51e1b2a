#pragma once
// Files a reader (a resumed trial, a Slurm task, a browser, a crash) may meet
// half-written: written to a hidden .NAME.tmp beside them and renamed over
// them, so a reader sees the old file or the new one, never half of one; a
// failed write leaves the old file and no temporary behind.
#include <filesystem>
#include <string>

namespace sonospine::io {

/// Writes `text` to `file` atomically; throws std::runtime_error naming the file when it cannot.
void writeFileAtomically(const std::filesystem::path& file, const std::string& text);

/// As writeFileAtomically, but leaves a file that already holds exactly `text` untouched.
void writeFileIfChanged(const std::filesystem::path& file, const std::string& text);

}  // namespace sonospine::io
