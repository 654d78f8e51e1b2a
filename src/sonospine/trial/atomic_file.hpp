#pragma once
// Files a reader (a resumed trial, a Slurm task, a browser) may open while
// they are written: written to FILE.tmp and renamed over FILE, so a reader
// sees the old file or the new one, never half of one.
#include <filesystem>
#include <string>

namespace sonospine::trial {

/// Writes `text` to `file` atomically; throws std::runtime_error naming the file when it cannot.
void writeFileAtomically(const std::filesystem::path& file, const std::string& text);

/// As writeFileAtomically, but leaves a file that already holds exactly `text` untouched.
void writeFileIfChanged(const std::filesystem::path& file, const std::string& text);

}  // namespace sonospine::trial
