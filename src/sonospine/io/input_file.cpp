#include "sonospine/io/input_file.hpp"

#include <iterator>
#include <system_error>

namespace sonospine::io {

std::string fileTypeName(std::filesystem::file_type type) {
  using T = std::filesystem::file_type;
  switch (type) {
    case T::regular: return "a regular file";
    case T::directory: return "a folder";
    case T::symlink: return "a symbolic link";
    case T::block: return "a block device";
    case T::character: return "a character device";
    case T::fifo: return "a FIFO (named pipe)";
    case T::socket: return "a socket";
    case T::not_found: return "missing";
    default: return "of an unknown type";
  }
}

std::uint64_t checkInputFile(const std::filesystem::path& path, std::uint64_t max_bytes) {
  std::error_code ec;
  const std::filesystem::file_status st = std::filesystem::status(path, ec);  // follows symbolic links
  if (st.type() == std::filesystem::file_type::not_found) throw FileError(path, "", "no such file");
  if (ec) throw FileError(path, "", "cannot be read: " + ec.message());
  if (st.type() != std::filesystem::file_type::regular)
    throw FileError(path, "", "is " + fileTypeName(st.type()) + ", expected a regular file");
  const std::uint64_t size = std::filesystem::file_size(path, ec);
  if (ec) throw FileError(path, "", "cannot get the file size: " + ec.message());
  if (size > max_bytes)
    throw FileError(path, "", "is " + std::to_string(size) + " bytes, more than the " + std::to_string(max_bytes) +
                                  " bytes accepted for this kind of file");
  return size;
}

std::ifstream openInputFile(const std::filesystem::path& path, std::uint64_t max_bytes) {
  checkInputFile(path, max_bytes);
  std::ifstream in(path, std::ios::binary);
  if (!in) throw FileError(path, "", "cannot open for reading");
  return in;
}

std::string readInputText(const std::filesystem::path& path, std::uint64_t max_bytes) {
  const std::uint64_t size = checkInputFile(path, max_bytes);
  std::ifstream in(path, std::ios::binary);
  if (!in) throw FileError(path, "", "cannot open for reading");
  std::string text;
  text.reserve(static_cast<std::size_t>(size));
  // At most max_bytes even if the file grows while it is read.
  char buf[1 << 16];
  while (in.read(buf, sizeof buf) || in.gcount() > 0) {
    text.append(buf, static_cast<std::size_t>(in.gcount()));
    if (text.size() > max_bytes) throw FileError(path, "", "grew past " + std::to_string(max_bytes) + " bytes while being read");
  }
  if (in.bad()) throw FileError(path, "", "read error");
  return text;
}

}  // namespace sonospine::io
