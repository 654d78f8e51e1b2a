#include "sonospine/lfd/learn.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <fstream>

namespace sonospine::lfd {

namespace {

// Fits one model over the joint-layout columns of `groups` of the joint samples
// `all` (jointSamples(demos)); K given, by BIC, or by held-out demonstrations
// scored on each of `groups`.
GroupModel fitGroupModel(const std::vector<Demonstration>& demos, const Eigen::MatrixXd& all,
                         const std::vector<std::string>& groups, const LearnOptions& opt, double n_eff,
                         std::mt19937_64& rng, ModelFit& fit) {
  const std::vector<int> cols = jointColumns(groups);
  const Eigen::MatrixXd X = all(Eigen::all, cols);
  const int k_min = opt.k > 0 ? opt.k : 1;
  const int k_max = opt.k > 0 ? opt.k : opt.k_max;
  if (k_min > X.rows()) throw std::invalid_argument("learn: more components than samples");
  const BicSelection sel = selectGmmByBic(X, k_min, k_max, n_eff, rng, opt.gmm);
  ComponentChoice choice{opt.k > 0 ? "given" : "bic", sel.bic, n_eff, {}};
  int chosen = sel.best_k;
  if (opt.k == 0 && opt.criterion == ComponentCriterion::HeldOut && demos.size() >= 2) {
    std::vector<Eigen::MatrixXd> per_demo;  // the rows of each demonstration (jointSamples stacks them in order)
    Eigen::Index row = 0;
    for (const Demonstration& d : demos) {
      per_demo.push_back(X.middleRows(row, d.samples()));
      row += d.samples();
    }
    std::vector<ScoredColumns> scored;
    int at = 1;
    for (const OutputGroup& g : kOutputGroups) {
      if (std::find(groups.begin(), groups.end(), g.name) == groups.end()) continue;
      scored.push_back({at, g.size});
      at += g.size;
    }
    fit.held_out = selectKByHeldOutDemonstrations(per_demo, scored, k_min, k_max, rng, opt.gmm);
    chosen = fit.held_out->best_k;
    choice.criterion = "held_out";
    choice.held_out_score = fit.held_out->score;
  }
  for (size_t i = 0; i < sel.models.size(); ++i)
    if (sel.models[i].components() == chosen) {
      fit.report = sel.reports[i];
      return GroupModel{groups, sel.models[i], std::move(choice)};
    }
  throw std::logic_error("learn: no model fitted for the chosen K");
}

}  // namespace

LearnResult learnImpedance(const std::vector<Demonstration>& demos, const LearnOptions& opt, std::mt19937_64& rng) {
  if (demos.empty()) throw std::invalid_argument("learn: no demonstration");
  if (opt.k < 0 || opt.k_max < 1) throw std::invalid_argument("learn: k must be >= 0 (0 = chosen) and k_max >= 1");
  const Eigen::MatrixXd all = jointSamples(demos);
  if (!all.allFinite()) throw std::invalid_argument("learn: demonstrations hold non-finite values");

  LearnResult res{ImpedanceSchedule::constant(), effectiveSampleCount(demos), 0.0, {}};
  res.bic_samples = opt.bic_samples ? *opt.bic_samples : res.effective.total;
  if (!(res.bic_samples > 1.0)) throw std::invalid_argument("learn: BIC sample count must be above 1");

  const std::vector<std::vector<std::string>> layout =
      opt.layout == ModelLayout::Joint ? std::vector<std::vector<std::string>>{{"p_u", "p_u_dot", "w_E", "r"}}
                                       : std::vector<std::vector<std::string>>{{"p_u", "p_u_dot"}, {"w_E", "r"}};
  std::vector<GroupModel> models;
  for (const auto& groups : layout) {
    res.fits.emplace_back();
    models.push_back(fitGroupModel(demos, all, groups, opt, res.bic_samples, rng, res.fits.back()));
  }
  res.schedule = ImpedanceSchedule::fromModels(std::move(models), opt.schedule);
  return res;
}

void writeBandsCsv(const std::filesystem::path& file, const ImpedanceSchedule& s) {
  if (s.isConstant()) throw std::invalid_argument("bands: a constant schedule has no learned distribution");
  std::ofstream out(file, std::ios::binary);
  if (!out) throw std::runtime_error(file.string() + ": cannot write file");
  out << "progress";
  for (const auto& grp : kOutputGroups)
    for (int a = 0; a < grp.size; ++a) {
      const std::string n(kJointNames[static_cast<size_t>(grp.first + a)]);
      out << ',' << n << "_mean," << n << "_lo," << n << "_hi";
    }
  for (const char* g : {"kp", "kd"}) out << ',' << g << "_px," << g << "_py," << g << "_rx," << g << "_ry," << g << "_rz";
  out << "\n";
  char buf[64];
  auto put = [&](double v) {
    out << ',';
    const auto r = std::to_chars(buf, buf + sizeof buf, v);
    out.write(buf, r.ptr - buf);
  };
  for (Eigen::Index i = 0; i < s.progress().size(); ++i) {
    const auto r0 = std::to_chars(buf, buf + sizeof buf, s.progress()[i]);
    out.write(buf, r0.ptr - buf);
    for (const auto& b : s.outputs())
      for (Eigen::Index a = 0; a < b.mean.cols(); ++a) {
        const double m = b.mean(i, a), sd = std::sqrt(std::max(0.0, b.cov[static_cast<size_t>(i)](a, a)));
        put(m);
        put(m - 2.0 * sd);
        put(m + 2.0 * sd);
      }
    const size_t k = static_cast<size_t>(i);
    put(s.kpPosition()[k](0, 0));
    put(s.kpPosition()[k](1, 1));
    for (int a = 0; a < 3; ++a) put(s.kpOrientation()[k](a, a));
    put(s.kdPosition()[k](0, 0));
    put(s.kdPosition()[k](1, 1));
    for (int a = 0; a < 3; ++a) put(s.kdOrientation()[k](a, a));
    out << "\n";
  }
  out.flush();
  if (!out) throw std::runtime_error(file.string() + ": write failed");
}

}  // namespace sonospine::lfd
