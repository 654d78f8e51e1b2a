#include "sonospine/io/atomic_file.hpp"

#include <fstream>
#include <iterator>
#include <stdexcept>

namespace sonospine::io {

void writeFileAtomically(const std::filesystem::path& file, const std::string& text) {
  const std::filesystem::path tmp = file.parent_path() / ("." + file.filename().string() + ".tmp");
  std::error_code ec;
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out.write(text.data(), static_cast<std::streamsize>(text.size())) || !out.flush()) {
      out.close();
      std::filesystem::remove(tmp, ec);
      throw std::runtime_error(file.string() + ": write failed (disk full?)");
    }
  }
  std::filesystem::rename(tmp, file, ec);
  if (ec) {
    std::error_code ignored;
    std::filesystem::remove(tmp, ignored);
    throw std::runtime_error(file.string() + ": cannot be replaced (" + ec.message() + ")");
  }
}

void writeFileIfChanged(const std::filesystem::path& file, const std::string& text) {
  if (std::ifstream in(file, std::ios::binary); in) {
    const std::string old((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    if (old == text) return;
  }
  writeFileAtomically(file, text);
}

}  // namespace sonospine::io
