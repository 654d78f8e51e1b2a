// io::writeFileAtomically: the old file or the new one, never half; no temporary left.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <iterator>

#include "sonospine/io/atomic_file.hpp"

namespace {

std::string readAll(const std::filesystem::path& f) {
  std::ifstream in(f, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

TEST(AtomicFile, ReplacesWholeAndLeavesNoTemporary) {
  const auto dir = std::filesystem::path(::testing::TempDir()) / "atomic_file";
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  const auto file = dir / "a.json";
  sonospine::io::writeFileAtomically(file, "first\n");
  sonospine::io::writeFileAtomically(file, "second\n");
  EXPECT_EQ(readAll(file), "second\n");
  EXPECT_FALSE(std::filesystem::exists(dir / ".a.json.tmp"));
  // Unchanged content: the file is not rewritten (its time stays).
  const auto t = std::filesystem::last_write_time(file);
  sonospine::io::writeFileIfChanged(file, "second\n");
  EXPECT_EQ(std::filesystem::last_write_time(file), t);
  sonospine::io::writeFileIfChanged(file, "third\n");
  EXPECT_EQ(readAll(file), "third\n");
  // A folder that does not exist: an error naming the file, nothing created.
  EXPECT_THROW(sonospine::io::writeFileAtomically(dir / "missing" / "b.json", "x"), std::runtime_error);
  EXPECT_FALSE(std::filesystem::exists(dir / "missing"));
  // A target that is a folder: the rename fails, the temporary is removed.
  std::filesystem::create_directories(dir / "c.json" / "inside");
  EXPECT_THROW(sonospine::io::writeFileAtomically(dir / "c.json", "x"), std::runtime_error);
  EXPECT_FALSE(std::filesystem::exists(dir / ".c.json.tmp"));
}

}  // namespace
