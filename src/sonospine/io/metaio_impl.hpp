#pragma once
// Template part of metaio.hpp.
#include <system_error>

namespace sonospine::io {

template <typename Fn>
void writeFileAtomically(const std::filesystem::path& path, Fn&& write) {
  std::filesystem::path tmp = path;
  tmp += ".tmp";
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) throw FileError(path, "", "cannot create " + tmp.string());
    try {
      write(out);
    } catch (...) {
      out.close();
      std::error_code ec;
      std::filesystem::remove(tmp, ec);
      throw;
    }
    out.flush();
    if (!out) {
      out.close();
      std::error_code ec;
      std::filesystem::remove(tmp, ec);
      throw FileError(path, "", "write failed (disk full?)");
    }
  }
  std::error_code ec;
  std::filesystem::rename(tmp, path, ec);
  if (ec) {
    std::error_code ignored;
    std::filesystem::remove(tmp, ignored);
    throw FileError(path, "", "cannot replace the file: " + ec.message());
  }
}

}  // namespace sonospine::io
