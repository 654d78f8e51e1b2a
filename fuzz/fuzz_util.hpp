#pragma once
// The file-based parsers read a path: each input is written to a scratch file
// unique to the fuzzing process (one process per target, one at a time).
#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <string>

namespace fuzz {

inline std::filesystem::path scratchFile(const std::string& name) {
  const char* dir = std::getenv("TMPDIR");
  std::filesystem::path d = dir && *dir ? dir : "/tmp";
  return d / ("sonospine-fuzz-" + std::to_string(::getpid()) + "-" + name);
}

inline const std::filesystem::path& writeScratch(const std::filesystem::path& file, const std::uint8_t* data,
                                                 std::size_t size) {
  std::FILE* f = std::fopen(file.c_str(), "wb");
  if (!f) std::abort();
  if (size && std::fwrite(data, 1, size, f) != size) std::abort();
  std::fclose(f);
  return file;
}

}  // namespace fuzz
