#include "sonospine/trial/atomic_file.hpp"

#include <fstream>
#include <iterator>
#include <stdexcept>

namespace sonospine::trial {

void writeFileAtomically(const std::filesystem::path& file, const std::string& text) {
  const std::filesystem::path tmp = file.string() + ".tmp";
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out.write(text.data(), static_cast<std::streamsize>(text.size())) || !out.flush())
      throw std::runtime_error(file.string() + ": cannot write");
  }
  std::error_code ec;
  std::filesystem::rename(tmp, file, ec);
  if (ec) throw std::runtime_error(file.string() + ": cannot write (" + ec.message() + ")");
}

void writeFileIfChanged(const std::filesystem::path& file, const std::string& text) {
  if (std::ifstream in(file, std::ios::binary); in) {
    const std::string old((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    if (old == text) return;
  }
  writeFileAtomically(file, text);
}

}  // namespace sonospine::trial
