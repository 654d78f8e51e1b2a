#include <exception>
#include <iostream>

#include "cli_checks.hpp"
#include "commands.hpp"

int main(int argc, char** argv) {
  CLI::App app{"sonospine: autonomous robotic ultrasound scanning for scoliosis assessment"};
  app.require_subcommand(1);
  sonospine::app::CommandContext ctx;
  sonospine::app::addModelCommand(app, ctx);
  sonospine::app::addLearnCommand(app, ctx);
  sonospine::app::addQpCommand(app, ctx);
  sonospine::app::addReconstructCommand(app, ctx);
  sonospine::app::addMeasureCommand(app, ctx);
  sonospine::app::addScanCommand(app, ctx);
  sonospine::app::addDemosCommand(app, ctx);
  sonospine::app::addFt300Command(app, ctx);
  sonospine::app::addXArmCommand(app, ctx);
  sonospine::app::addSynthUsCommand(app, ctx);
  sonospine::app::addDetectCommand(app, ctx);
  sonospine::app::addSubjectsCommand(app, ctx);
  sonospine::app::addBenchCommand(app, ctx);
  sonospine::app::addPopulationCommand(app, ctx);
  sonospine::app::addTrialCommand(app, ctx);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? sonospine::app::kExitOk : sonospine::app::kExitUsage;
  } catch (const std::exception& e) {
    sonospine::app::printError(e.what());
    return sonospine::app::kExitFailure;
  }
  return ctx.exit_code;
}
