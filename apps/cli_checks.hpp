#pragma once
// Checks shared by the commands (docs/safety.md, "Hostile inputs: files and
// command line"): CLI11 validators that refuse NaN, infinities and values out
// of range, input paths that are not regular files, outputs that would replace
// an input, and one-line printable error messages.
#include <CLI/CLI.hpp>

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

namespace sonospine::app {

/// A finite number in [lo, hi] (CLI::Range lets NaN through: NaN < lo and NaN > hi are both false).
CLI::Validator finiteRange(double lo, double hi);
/// A finite number > 0.
CLI::Validator finitePositive();
/// A whole number in [0, max] written in decimal digits only ("-1" must not wrap to 2^64 - 1).
CLI::Validator wholeNumber(std::uint64_t max = UINT64_MAX);
/// An existing regular file (after symbolic links): not a folder, device or FIFO.
CLI::Validator inputFile();
/// An existing folder.
CLI::Validator inputFolder();

/// Empty when `output` is not one of `inputs`, else a message naming both.
/// Compares the files themselves (device and inode, via symbolic and hard
/// links) when the output exists, else the canonical paths.
std::string outputReplacesInput(const std::filesystem::path& output, const std::vector<std::filesystem::path>& inputs);

/// Writes "error: MESSAGE" to stderr, as printable ASCII on one line.
void printError(const std::string& message);

/// Exit codes of every command (README "Exit codes").
inline constexpr int kExitOk = 0;
inline constexpr int kExitFailure = 1;  ///< bad or malformed input file, runtime failure
inline constexpr int kExitUsage = 2;    ///< bad command line (CLI11 or a check of an option's value)
inline constexpr int kExitAborted = 3;  ///< a scan that stopped itself safely (a fault or the operator); its files are written

}  // namespace sonospine::app
