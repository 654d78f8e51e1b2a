#include "cli_checks.hpp"

#include <sys/stat.h>

#include <charconv>
#include <cmath>
#include <iostream>
#include <sstream>
#include <system_error>

#include "sonospine/io/input_file.hpp"

namespace sonospine::app {

namespace {

std::string shown(const std::string& s) { return "'" + io::printable(s, 60) + "'"; }

std::string numberText(double v) {
  std::ostringstream os;
  os << v;
  return os.str();
}

/// The whole of `s` as a double (from_chars: no locale, no leading spaces).
bool parseDouble(const std::string& s, double& v) {
  const char* first = s.data();
  if (!s.empty() && s.front() == '+') ++first;
  const auto [end, ec] = std::from_chars(first, s.data() + s.size(), v);
  return ec == std::errc() && end == s.data() + s.size() && first != s.data() + s.size();
}

}  // namespace

CLI::Validator finiteRange(double lo, double hi) {
  const std::string desc = "FINITE in [" + numberText(lo) + ", " + numberText(hi) + "]";
  return CLI::Validator(
      [lo, hi](std::string& s) -> std::string {
        double v = 0.0;
        if (!parseDouble(s, v) || !std::isfinite(v) || v < lo || v > hi)
          return "expected a finite number from " + numberText(lo) + " to " + numberText(hi) + ", got " + shown(s);
        return {};
      },
      desc);
}

CLI::Validator finitePositive() {
  return CLI::Validator(
      [](std::string& s) -> std::string {
        double v = 0.0;
        if (!parseDouble(s, v) || !std::isfinite(v) || !(v > 0.0)) return "expected a finite number > 0, got " + shown(s);
        return {};
      },
      "FINITE > 0");
}

CLI::Validator wholeNumber(std::uint64_t max) {
  return CLI::Validator(
      [max](std::string& s) -> std::string {
        std::uint64_t v = 0;
        const auto [end, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
        if (s.empty() || ec != std::errc() || end != s.data() + s.size() || v > max)
          return "expected a whole number from 0 to " + std::to_string(max) + ", got " + shown(s);
        return {};
      },
      "UINT");
}

CLI::Validator inputFile() {
  return CLI::Validator(
      [](std::string& s) -> std::string {
        try {
          io::checkInputFile(s);
        } catch (const io::FileError& e) {
          return e.what();
        }
        return {};
      },
      "FILE");
}

CLI::Validator inputFolder() {
  return CLI::Validator(
      [](std::string& s) -> std::string {
        std::error_code ec;
        const auto st = std::filesystem::status(s, ec);
        if (st.type() != std::filesystem::file_type::directory)
          return io::printable(s, 300) + ": not a folder (it is " + io::fileTypeName(st.type()) + ")";
        return {};
      },
      "DIR");
}

std::string outputReplacesInput(const std::filesystem::path& output, const std::vector<std::filesystem::path>& inputs) {
  std::error_code ec;
  struct stat out_st {};
  const bool out_exists = ::stat(output.c_str(), &out_st) == 0;
  const std::filesystem::path out_canon = std::filesystem::weakly_canonical(output, ec);
  for (const auto& in : inputs) {
    if (in.empty()) continue;
    bool same = false;
    struct stat in_st {};
    if (out_exists && ::stat(in.c_str(), &in_st) == 0) {
      same = in_st.st_dev == out_st.st_dev && in_st.st_ino == out_st.st_ino;
    } else {
      std::error_code ec2;
      const std::filesystem::path in_canon = std::filesystem::weakly_canonical(in, ec2);
      same = !ec && !ec2 && in_canon == out_canon;
    }
    if (same)
      return io::printable(output.string(), 300) + ": the output would replace the input " +
             io::printable(in.string(), 300) + " (choose another output file)";
  }
  return {};
}

void printError(const std::string& message) { std::cerr << "error: " << io::printable(message, 1000) << "\n"; }

}  // namespace sonospine::app
