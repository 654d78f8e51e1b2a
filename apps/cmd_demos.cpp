// sonospine demos: scripted expert demonstrations on a subject, demo_*.csv.
#include <filesystem>
#include <iostream>
#include <memory>

#include "cli_checks.hpp"
#include "commands.hpp"
#include "sonospine/sim/expert_demos.hpp"

namespace sonospine::app {

void addDemosCommand(CLI::App& app, CommandContext& ctx) {
  struct Opts {
    std::string subject = "phantom";
    std::string subject_file;
    int n = 5;
    std::uint64_t seed = 1;
    std::string out;
  };
  auto o = std::make_shared<Opts>();
  CLI::App* cmd = app.add_subcommand("demos", "Scripted expert demonstrations (10 s, 0.05 s) on a subject: DIR/demo_*.csv");
  auto* subj = cmd->add_option("--subject", o->subject, "Built-in subject")->capture_default_str();
  cmd->add_option("--subject-file", o->subject_file, "Subject YAML file")->excludes(subj)->check(inputFile());
  cmd->add_option("--n", o->n, "Number of demonstrations")->check(CLI::Range(1, 100))->capture_default_str();
  cmd->add_option("--seed", o->seed, "Random seed")->capture_default_str()->check(wholeNumber());
  cmd->add_option("--out", o->out, "Output folder")->required();
  cmd->callback([o, &ctx] {
    for (int i = 1; i <= o->n && !o->subject_file.empty(); ++i) {
      const auto file = std::filesystem::path(o->out) / ("demo_" + std::to_string(i) + ".csv");
      if (const std::string clash = outputReplacesInput(file, {o->subject_file}); !clash.empty()) {
        printError(clash);
        ctx.exit_code = kExitUsage;
        return;
      }
    }
    try {
      const sim::Subject s = o->subject_file.empty() ? sim::builtinSubject(o->subject) : sim::loadSubject(o->subject_file);
      const sim::Anatomy anatomy(s);
      const auto demos = sim::expertDemonstrations(anatomy, o->n, o->seed);
      std::filesystem::create_directories(o->out);
      for (std::size_t i = 0; i < demos.size(); ++i) {
        const auto file = std::filesystem::path(o->out) / ("demo_" + std::to_string(i + 1) + ".csv");
        lfd::writeDemonstration(file, demos[i]);
      }
      std::cout << "wrote " << demos.size() << " demonstrations of " << s.name << " (" << demos.front().samples()
                << " samples each) to " << o->out << "\n";
    } catch (const std::exception& e) {
      printError(e.what());
      ctx.exit_code = kExitFailure;
    }
  });
}

}  // namespace sonospine::app
