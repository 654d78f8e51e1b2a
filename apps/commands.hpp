#pragma once
// Each sonospine command registers itself on the CLI app; main() calls these.
// A command's callback returns its exit code through the shared int.
#include <CLI/CLI.hpp>

namespace sonospine::app {

/// Exit codes: 0 success, 1 runtime failure (bad file, solver error), 2 bad usage or input format.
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

}  // namespace sonospine::app
