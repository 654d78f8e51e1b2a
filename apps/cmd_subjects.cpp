// sonospine subjects: the built-in virtual subjects and their ground truth.
//   sonospine subjects [--json]                               list with the main parameters
//   sonospine subjects --show NAME [--json] [--ground-truth OUT.json]
//   sonospine subjects --subject-file F.yaml [--json] [--ground-truth OUT.json]
#include <cstdio>
#include <fstream>
#include <iostream>
#include <nlohmann/json.hpp>

#include "cli_checks.hpp"
#include "commands.hpp"
#include "sonospine/sim/anatomy.hpp"
#include "sonospine/sim/ground_truth.hpp"

namespace sonospine::app {

namespace {

std::string curveText(const sim::Subject& s) {
  const sim::SpineShape& sp = s.spine;
  char buf[160];
  std::snprintf(buf, sizeof buf, "%s %.0f deg at %s (%s)", sim::curveTypeName(sp.curve), sp.cobb_deg,
                sim::levelName(sp.apex_level), sim::sideName(sp.side));
  std::string out = buf;
  if (sp.curve == sim::CurveType::Double) {
    std::snprintf(buf, sizeof buf, " + %.0f deg at %s", sp.secondary_cobb_deg, sim::levelName(sp.secondary_apex_level));
    out += buf;
  }
  return out;
}

void printTable(const std::vector<sim::Subject>& subjects) {
  std::printf("%-10s %6s %5s %7s %9s  %-44s %5s %5s %9s\n", "name", "height", "BMI", "fat_mm", "k_N/mm", "curve",
              "kyph", "lord", "breathing");
  for (const sim::Subject& s : subjects) {
    char breathing[40];
    if (s.phantom) {
      std::snprintf(breathing, sizeof breathing, "phantom");
    } else {
      std::snprintf(breathing, sizeof breathing, "%.1fmm@%.2fHz", s.breathing.amplitude_mm, s.breathing.rate_hz);
    }
    std::printf("%-10s %6.2f %5.1f %7.1f %9.2f  %-44s %5.0f %5.0f %9s\n", s.name.c_str(), s.height_m, s.bmi,
                s.fat_thickness_mm, s.tissue.stiffness_N_per_mm, curveText(s).c_str(), s.spine.kyphosis_deg,
                s.spine.lordosis_deg, breathing);
  }
}

}  // namespace

void addSubjectsCommand(CLI::App& app, CommandContext& ctx) {
  struct Opts {
    bool json = false;
    std::string show, file, ground_truth;
  };
  auto opts = std::make_shared<Opts>();
  CLI::App* cmd = app.add_subcommand("subjects", "Virtual subjects of the digital twin: list, details, ground truth");
  cmd->add_flag("--json", opts->json, "Print JSON instead of a table");
  CLI::Option* show = cmd->add_option("--show", opts->show, "A built-in subject to show");
  CLI::Option* file =
      cmd->add_option("--subject-file", opts->file, "A subject YAML file to show (docs/subjects.md)")->check(inputFile());
  show->excludes(file);
  cmd->add_option("--ground-truth", opts->ground_truth, "Write the shown subject's ground truth (JSON) to this file");
  cmd->callback([opts, &ctx] {
    if (!opts->ground_truth.empty()) {
      std::vector<std::filesystem::path> inputs;
      if (!opts->file.empty()) inputs.push_back(opts->file);
      if (const std::string clash = outputReplacesInput(opts->ground_truth, inputs); !clash.empty()) {
        printError(clash);
        ctx.exit_code = kExitUsage;
        return;
      }
    }
    if (!opts->ground_truth.empty() && opts->show.empty() && opts->file.empty()) {
      printError("--ground-truth needs --show NAME or --subject-file F.yaml");
      ctx.exit_code = kExitUsage;
      return;
    }
    try {
      if (opts->show.empty() && opts->file.empty()) {
        std::vector<sim::Subject> subjects;
        for (const auto& n : sim::builtinSubjectNames()) subjects.push_back(sim::builtinSubject(n));
        if (opts->json) {
          nlohmann::json j = nlohmann::json::array();
          for (const auto& s : subjects) j.push_back(sim::subjectJson(s));
          std::cout << j.dump(2) << "\n";
        } else {
          printTable(subjects);
        }
        return;
      }
      const sim::Subject s = opts->file.empty() ? sim::builtinSubject(opts->show) : sim::loadSubject(opts->file);
      const sim::Anatomy anatomy(s);
      const nlohmann::json truth = sim::groundTruthJson(anatomy);
      if (opts->json) {
        nlohmann::json j = truth;
        j.erase("centreline_m");
        std::cout << j.dump(2) << "\n";
      } else {
        printTable({s});
        std::printf("\ntrue Cobb angle %.2f deg", truth["cobb_deg"].get<double>());
        if (truth.contains("secondary_cobb_deg")) std::printf(", secondary %.2f deg", truth["secondary_cobb_deg"].get<double>());
        std::printf("; kyphosis T4-T12 %.1f deg, lordosis L1-S1 %.1f deg\n", truth["kyphosis_T4_T12_deg"].get<double>(),
                    truth["lordosis_L1_S1_deg"].get<double>());
        std::printf("%-5s %24s %24s %8s %8s\n", "level", "spinous tip (m)", "skin above (m)", "tilt", "rot");
        for (const sim::Vertebra& v : anatomy.vertebrae()) {
          std::printf("%-5s %8.4f %7.4f %7.4f %8.4f %7.4f %7.4f %8.2f %8.2f\n", sim::levelName(v.level),
                      v.spinous_tip.x(), v.spinous_tip.y(), v.spinous_tip.z(), v.skin_above_tip.x(),
                      v.skin_above_tip.y(), v.skin_above_tip.z(), v.coronal_tilt_deg, v.axial_rotation_deg);
        }
      }
      if (!opts->ground_truth.empty()) {
        std::ofstream out(opts->ground_truth);
        if (!(out << truth.dump(2) << "\n")) {
          printError(opts->ground_truth + ": cannot write");
          ctx.exit_code = kExitFailure;
          return;
        }
        if (!opts->json) std::printf("ground truth written to %s\n", opts->ground_truth.c_str());
      }
    } catch (const sim::SubjectError& e) {
      printError(e.what());
      ctx.exit_code = kExitFailure;
    }
  });
}

}  // namespace sonospine::app
