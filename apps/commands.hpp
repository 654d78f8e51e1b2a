#pragma once
// Each sonospine command registers itself on the CLI app; main() calls these.
// A command's callback returns its exit code through the shared int.
#include <CLI/CLI.hpp>

namespace sonospine::app {

/// Exit codes (cli_checks.hpp, README "Exit codes"): 0 success; 1 a bad or
/// malformed input file, or a runtime failure (unwritable output, solver error);
/// 2 a bad command line (unknown option, a value out of range, an output that
/// would replace an input); 3 a scan that stopped itself safely (its files are written).
struct CommandContext {
  int exit_code = 0;
};

void addModelCommand(CLI::App& app, CommandContext& ctx);
void addLearnCommand(CLI::App& app, CommandContext& ctx);
void addQpCommand(CLI::App& app, CommandContext& ctx);
void addReconstructCommand(CLI::App& app, CommandContext& ctx);
void addMeasureCommand(CLI::App& app, CommandContext& ctx);
void addScanCommand(CLI::App& app, CommandContext& ctx);
void addDemosCommand(CLI::App& app, CommandContext& ctx);
void addFt300Command(CLI::App& app, CommandContext& ctx);
void addXArmCommand(CLI::App& app, CommandContext& ctx);
void addSynthUsCommand(CLI::App& app, CommandContext& ctx);
void addDetectCommand(CLI::App& app, CommandContext& ctx);
void addSubjectsCommand(CLI::App& app, CommandContext& ctx);
void addBenchCommand(CLI::App& app, CommandContext& ctx);
void addPopulationCommand(CLI::App& app, CommandContext& ctx);
void addTrialCommand(CLI::App& app, CommandContext& ctx);

}  // namespace sonospine::app
