#pragma once
// A fresh, empty folder under the test's temporary directory.
#include <gtest/gtest.h>

#include <filesystem>
#include <string>

namespace sonospine::trial {

inline std::filesystem::path tempDir(const std::string& name) {
  const std::filesystem::path d = std::filesystem::path(testing::TempDir()) / name;
  std::filesystem::remove_all(d);
  std::filesystem::create_directories(d);
  return d;
}

}  // namespace sonospine::trial
