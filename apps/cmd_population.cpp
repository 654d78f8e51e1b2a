// sonospine population: random virtual patients for in-silico trials.
//   sonospine population --n N --seed S --out DIR
// writes DIR/patient-0001.yaml ... and DIR/population.json (docs/subjects.md "Populations").
#include <cstdio>
#include <iostream>

#include "cli_checks.hpp"
#include "commands.hpp"
#include "sonospine/trial/population.hpp"

namespace sonospine::app {

void addPopulationCommand(CLI::App& app, CommandContext& ctx) {
  struct Opts {
    int n = 20;
    std::uint64_t seed = 1;
    std::string out;
  };
  auto o = std::make_shared<Opts>();
  CLI::App* cmd = app.add_subcommand("population", "Draw random virtual patients (subject files) for a trial");
  cmd->add_option("--n", o->n, "Number of patients")->check(CLI::Range(1, 100000))->capture_default_str();
  cmd->add_option("--seed", o->seed, "Seed: the same seed draws the same patients")->check(wholeNumber())->capture_default_str();
  cmd->add_option("--out", o->out, "Output folder (patient-0001.yaml ..., population.json)")->required();
  cmd->callback([o, &ctx] {
    try {
      const trial::Population p = trial::drawPopulation(o->n, o->seed);
      trial::writePopulation(p, o->out);
      std::printf("%d patients (seed %llu) in %s; %zu draws rejected by the subject schema", o->n,
                  static_cast<unsigned long long>(o->seed), o->out.c_str(), p.rejections.size());
      const auto by_key = p.rejectionsByKey();
      if (!by_key.empty()) {
        std::printf(" (");
        bool first = true;
        for (const auto& [key, count] : by_key) {
          std::printf("%s%s: %d", first ? "" : ", ", key.c_str(), count);
          first = false;
        }
        std::printf(")");
      }
      std::printf("\n");
    } catch (const std::exception& e) {
      printError(e.what());
      ctx.exit_code = kExitFailure;
    }
  });
}

}  // namespace sonospine::app
