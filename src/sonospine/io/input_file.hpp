#pragma once
// Opening an input file that may be hostile: every reader of the project goes
// through openInputFile() (or readInputText()), so a character device
// (/dev/zero), a FIFO, a folder or a file too large for its format is refused
// with one clear message before anything is read (docs/safety.md, "Hostile
// inputs").
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <limits>
#include <string>
#include <string_view>

#include "sonospine/io/file_error.hpp"

namespace sonospine::io {

/// No size limit (binary formats whose size the reader checks against their header).
inline constexpr std::uint64_t kAnySize = std::numeric_limits<std::uint64_t>::max();
/// Default limit of a text input (YAML, JSON, CSV): 256 MiB.
inline constexpr std::uint64_t kMaxTextInputBytes = std::uint64_t{256} << 20;

/// "a folder", "a character device", "a FIFO", ... for a message.
std::string fileTypeName(std::filesystem::file_type type);

/// Size of `path` in bytes. Throws FileError unless it names (after symbolic
/// links) an existing regular file of at most `max_bytes` bytes.
std::uint64_t checkInputFile(const std::filesystem::path& path, std::uint64_t max_bytes = kAnySize);

/// checkInputFile(), then the file opened for reading (binary).
std::ifstream openInputFile(const std::filesystem::path& path, std::uint64_t max_bytes = kAnySize);

/// The whole file as text, at most `max_bytes` (checkInputFile()).
std::string readInputText(const std::filesystem::path& path, std::uint64_t max_bytes = kMaxTextInputBytes);

}  // namespace sonospine::io
