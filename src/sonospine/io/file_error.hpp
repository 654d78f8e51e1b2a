#pragma once
// The one exception type of the io stage: which file, which field, what was expected.
#include <cstdio>
#include <filesystem>
#include <stdexcept>
#include <string>
#include <string_view>

namespace sonospine::io {

/// `text` as printable ASCII for a one-line error message: control characters
/// and bytes >= 0x7f become \n, \r, \t or \xHH, and the result is cut after
/// `max_chars` input characters with "..." appended.
inline std::string printable(std::string_view text, std::size_t max_chars = 80) {
  std::string out;
  const std::size_t n = text.size() < max_chars ? text.size() : max_chars;
  for (std::size_t i = 0; i < n; ++i) {
    const auto c = static_cast<unsigned char>(text[i]);
    if (c == '\n') {
      out += "\\n";
    } else if (c == '\r') {
      out += "\\r";
    } else if (c == '\t') {
      out += "\\t";
    } else if (c < 0x20 || c >= 0x7f) {
      char hex[8];
      std::snprintf(hex, sizeof hex, "\\x%02x", c);
      out += hex;
    } else {
      out += static_cast<char>(c);
    }
  }
  if (text.size() > max_chars) out += "...";
  return out;
}

/// what() reads "FILE: FIELD: message" (or "FILE: message" without a field),
/// printable ASCII on one line (printable()): text quoted from a hostile file
/// cannot break the message.
class FileError : public std::runtime_error {
 public:
  FileError(const std::filesystem::path& file, const std::string& field, const std::string& message)
      : std::runtime_error(printable(file.string(), 300) + ": " + (field.empty() ? "" : printable(field, 120) + ": ") +
                           printable(message, 600)),
        file_(file),
        field_(field),
        message_(message) {}
  const std::filesystem::path& file() const { return file_; }
  const std::string& field() const { return field_; }
  const std::string& message() const { return message_; }

 private:
  std::filesystem::path file_;
  std::string field_;
  std::string message_;
};

}  // namespace sonospine::io
