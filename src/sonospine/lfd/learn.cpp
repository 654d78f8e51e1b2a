#include "sonospine/lfd/learn.hpp"

#include <charconv>
#include <cmath>
#include <fstream>

namespace sonospine::lfd {

LearnResult learnImpedance(const std::vector<Demonstration>& demos, const LearnOptions& opt, std::mt19937_64& rng) {
  if (demos.empty()) throw std::invalid_argument("learn: no demonstration");
  if (opt.k < 0 || opt.k_max < 1) throw std::invalid_argument("learn: k must be >= 0 (0 = by BIC) and k_max >= 1");
  const Eigen::MatrixXd X = jointSamples(demos);
  if (!X.allFinite()) throw std::invalid_argument("learn: demonstrations hold non-finite values");

  LearnResult res{ImpedanceSchedule::constant(), effectiveSampleCount(demos), 0.0, {}};
  res.bic_samples = opt.bic_samples ? *opt.bic_samples : res.effective.total;
  if (!(res.bic_samples > 1.0)) throw std::invalid_argument("learn: BIC sample count must be above 1");

  const int k_min = opt.k > 0 ? opt.k : 1;
  const int k_max = opt.k > 0 ? opt.k : opt.k_max;
  if (k_min > X.rows()) throw std::invalid_argument("learn: more components than samples");
  const BicSelection sel = selectGmmByBic(X, k_min, k_max, res.bic_samples, rng, opt.gmm);
  for (size_t i = 0; i < sel.models.size(); ++i)
    if (sel.models[i].components() == sel.best_k) res.report = sel.reports[i];
  res.schedule = ImpedanceSchedule::fromGmm(sel.best(), opt.schedule, sel.bic, res.bic_samples);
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
