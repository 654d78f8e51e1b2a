// sonospine learn: variable impedance from demonstrations (DIR/demo_*.csv) ->
// impedance JSON (GMMs, how K was chosen, gain schedule) and a plot-ready CSV of the learned
// bands next to it. docs/impedance.md describes the method and the files.
#include <Eigen/Eigenvalues>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <string>

#include "cli_checks.hpp"
#include "commands.hpp"
#include "sonospine/io/input_file.hpp"
#include "sonospine/lfd/learn.hpp"

namespace sonospine::app {

namespace {

// Smallest and largest stiffness eigenvalue over the schedule, with where they occur.
template <typename M>
std::string gainRange(const std::vector<M>& K, const Eigen::VectorXd& progress) {
  double lo = 1e300, hi = -1e300, d_lo = 0, d_hi = 0;
  for (size_t i = 0; i < K.size(); ++i) {
    const auto e = Eigen::SelfAdjointEigenSolver<M>(K[i]).eigenvalues();
    if (e.minCoeff() < lo) lo = e.minCoeff(), d_lo = progress[static_cast<Eigen::Index>(i)];
    if (e.maxCoeff() > hi) hi = e.maxCoeff(), d_hi = progress[static_cast<Eigen::Index>(i)];
  }
  char buf[160];
  std::snprintf(buf, sizeof buf, "min %.0f at d = %.2f, max %.0f at d = %.2f", lo, d_lo, hi, d_hi);
  return buf;
}

// --k: "auto" or a positive integer.
std::string checkK(const std::string& s) {
  if (s == "auto") return {};
  try {
    size_t used = 0;
    const int k = std::stoi(s, &used);
    if (used == s.size() && k >= 1 && k <= 64) return {};
  } catch (const std::exception&) {
  }
  return "--k must be auto or a number of components from 1 to 64, not '" + io::printable(s, 60) + "'";
}

// --bic-samples: "auto" (autocorrelation estimate), "all" (every sample), or a number > 1.
std::string checkBicSamples(const std::string& s) {
  if (s == "auto" || s == "all") return {};
  try {
    size_t used = 0;
    const double n = std::stod(s, &used);
    if (used == s.size() && std::isfinite(n) && n > 1.0 && n <= 1e12) return {};
  } catch (const std::exception&) {
  }
  return "--bic-samples must be auto, all or a finite number above 1 (at most 1e12), not '" + io::printable(s, 60) + "'";
}

}  // namespace

void addLearnCommand(CLI::App& app, CommandContext& ctx) {
  struct Opts {
    std::string dir;
    std::string out;
    std::string k = "auto";
    int k_max = 8;
    unsigned long long seed = 1;
    int restarts = 5;
    std::string damping = "automatic";
    std::string bic_samples = "auto";
    std::string select = "held-out";
    std::string models = "per-stiffness";
  };
  auto opts = std::make_shared<Opts>();
  CLI::App* cmd = app.add_subcommand("learn", "Learn the variable impedance (GMM/GMR) from demonstrations DIR/demo_*.csv");
  cmd->add_option("dir", opts->dir, "Folder with the demonstrations demo_*.csv")->required()->check(inputFolder());
  cmd->add_option("--out", opts->out, "Impedance JSON to write; impedance_bands.csv goes next to it")->required();
  cmd->add_option("--k", opts->k, "Number of GMM components, or auto (chosen over 1..kmax, see --select)")
      ->capture_default_str()
      ->check(CLI::Validator(checkK, "auto|N"));
  cmd->add_option("--select", opts->select,
                  "How K is chosen when --k is auto: held-out (leave one demonstration out) or bic")
      ->capture_default_str()
      ->check(CLI::IsMember({"held-out", "bic"}));
  cmd->add_option("--models", opts->models,
                  "per-stiffness (a position and an orientation mixture) or joint (one mixture, as the paper)")
      ->capture_default_str()
      ->check(CLI::IsMember({"per-stiffness", "joint"}));
  cmd->add_option("--kmax", opts->k_max, "Largest K tried")->capture_default_str()->check(CLI::Range(1, 64));
  cmd->add_option("--seed", opts->seed, "Seed of the k-means++ starts")->capture_default_str()->check(wholeNumber());
  cmd->add_option("--restarts", opts->restarts, "EM runs per K")->capture_default_str()->check(CLI::Range(1, 1000));
  cmd->add_option("--damping", opts->damping, "automatic, critical or velocity")
      ->capture_default_str()
      ->check(CLI::IsMember({"automatic", "auto", "critical", "velocity"}));
  cmd->add_option("--bic-samples", opts->bic_samples, "Samples counted by BIC: auto (effective), all, or a number")
      ->capture_default_str()
      ->check(CLI::Validator(checkBicSamples, "auto|all|N"));
  cmd->callback([opts, &ctx] {
    try {
      const auto demos = lfd::readDemonstrations(opts->dir);
      const std::filesystem::path out = opts->out;
      const std::filesystem::path bands = out.parent_path() / "impedance_bands.csv";
      std::vector<std::filesystem::path> inputs;
      for (const auto& d : demos) inputs.push_back(d.file);
      for (const std::filesystem::path& o : {out, bands}) {
        if (const std::string clash = outputReplacesInput(o, inputs); !clash.empty()) {
          printError(clash);
          ctx.exit_code = kExitUsage;
          return;
        }
      }
      lfd::LearnOptions lo;
      lo.k = opts->k == "auto" ? 0 : std::stoi(opts->k);
      lo.k_max = opts->k_max;
      lo.layout = opts->models == "joint" ? lfd::ModelLayout::Joint : lfd::ModelLayout::PerStiffness;
      lo.criterion = opts->select == "bic" ? lfd::ComponentCriterion::Bic : lfd::ComponentCriterion::HeldOut;
      lo.gmm.restarts = opts->restarts;
      lo.schedule.damping = lfd::dampingModeFromString(opts->damping);
      const double n_all = static_cast<double>(demos.size()) * demos.front().samples();
      if (opts->bic_samples == "all") lo.bic_samples = n_all;
      else if (opts->bic_samples != "auto") lo.bic_samples = std::stod(opts->bic_samples);
      std::mt19937_64 rng(opts->seed);
      const lfd::LearnResult r = lfd::learnImpedance(demos, lo, rng);

      r.schedule.save(out);
      lfd::writeBandsCsv(bands, r.schedule);

      const auto& s = r.schedule;
      std::printf("learn: %zu demonstrations x %d samples from %s\n", demos.size(), demos.front().samples(), opts->dir.c_str());
      std::printf("BIC counts n_eff = %.1f of %.0f samples (autocorrelation time %.1f samples)\n", r.bic_samples, n_all,
                  r.effective.tau_samples);
      for (size_t m = 0; m < s.models().size(); ++m) {
        const lfd::GroupModel& model = s.models()[m];
        const lfd::ModelFit& fit = r.fits[m];
        std::string groups;
        for (const auto& g : model.groups) groups += (groups.empty() ? "" : ", ") + g;
        std::printf("model of d, %s:\n", groups.c_str());
        const bool by_bic = model.choice.criterion == "bic";
        const int K = model.gmm.components();
        for (const auto& [k, b] : model.choice.bic) {
          std::printf("  K = %d  BIC %9.1f", k, b);
          if (fit.held_out && fit.held_out->score.count(k))  // (not every K fits the smaller training sets)
            std::printf("  held-out %8.3f +- %.3f", fit.held_out->score.at(k), fit.held_out->standard_error.at(k));
          std::printf("%s\n", k != K ? "" : by_bic ? "  <- chosen (lowest BIC)" : fit.held_out ? "  <- chosen (highest held-out)" : "");
        }
        if (fit.held_out)
          std::printf("  (held-out: mean log-likelihood per sample of each demonstration under the model of the others,"
                      " +- its paired standard error to the chosen K)\n");
        else if (lo.k == 0 && lo.criterion == lfd::ComponentCriterion::HeldOut)
          std::printf("  one demonstration: nothing to hold out, K chosen by BIC\n");
        std::printf("  K = %d (EM %d iterations, average log-likelihood %.3f)\n", K, fit.report.iterations,
                    fit.report.average_log_likelihood);
      }
      std::printf("position K_P (1/s^2): %s (range %g..%g), damping %s\n",
                  gainRange(s.kpPosition(), s.progress()).c_str(), lo.schedule.position.kp_min,
                  lo.schedule.position.kp_max, lfd::toString(s.dampingPosition()));
      std::printf("orientation K_P (1/s^2): %s (range %g..%g), damping %s\n",
                  gainRange(s.kpOrientation(), s.progress()).c_str(), lo.schedule.orientation.kp_min,
                  lo.schedule.orientation.kp_max, lfd::toString(s.dampingOrientation()));
      std::printf("wrote %s and %s\n", out.string().c_str(), bands.string().c_str());
    } catch (const std::exception& e) {  // DemoError (malformed demonstration) included
      printError(e.what());
      ctx.exit_code = kExitFailure;
    }
  });
}

}  // namespace sonospine::app
