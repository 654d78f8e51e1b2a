#pragma once
// The one exception type of the io stage: which file, which field, what was expected.
#include <filesystem>
#include <stdexcept>
#include <string>

namespace sonospine::io {

/// what() reads "FILE: FIELD: message" (or "FILE: message" without a field).
class FileError : public std::runtime_error {
 public:
  FileError(const std::filesystem::path& file, const std::string& field, const std::string& message)
      : std::runtime_error(file.string() + ": " + (field.empty() ? "" : field + ": ") + message),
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
