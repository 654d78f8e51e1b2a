#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <unistd.h>

#include "sonospine/lfd/learn.hpp"
#include "synthetic_demos.hpp"

using namespace sonospine::lfd;
namespace fs = std::filesystem;

namespace {

fs::path tempDir(const std::string& name) {
  const fs::path dir = fs::temp_directory_path() / ("sonospine_learn_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir;
}

// Demonstrations written to files and read back, as `sonospine learn` sees them.
std::vector<Demonstration> demosOnDisk(const fs::path& dir) {
  const auto demos = lfdtest::syntheticDemos(5, 200, 7);
  for (size_t i = 0; i < demos.size(); ++i) writeDemonstration(dir / ("demo_" + std::to_string(i + 1) + ".csv"), demos[i]);
  return readDemonstrations(dir);
}

}  // namespace

TEST(Learn, StiffnessIsLowerWhereDemonstrationsVaryMore) {
  const fs::path dir = tempDir("e2e");
  const auto demos = demosOnDisk(dir);
  ASSERT_EQ(demos.size(), 5u);
  std::mt19937_64 rng(3);
  const LearnResult r = learnImpedance(demos, {}, rng);
  const ImpedanceSchedule& s = r.schedule;

  // Two models (position, orientation), K of each by held-out demonstrations
  // over 1..8; BIC with n_eff from the autocorrelation recorded for every K.
  ASSERT_EQ(s.models().size(), 2u);
  ASSERT_EQ(r.fits.size(), 2u);
  for (size_t m = 0; m < 2; ++m) {
    const GroupModel& model = s.models()[m];
    ASSERT_TRUE(r.fits[m].held_out.has_value());
    EXPECT_EQ(model.choice.criterion, "held_out");
    EXPECT_EQ(model.choice.bic.size(), 8u);
    const auto& score = r.fits[m].held_out->score;
    ASSERT_EQ(score.size(), 8u);
    for (const auto& [k, v] : score) EXPECT_LE(v, score.at(model.gmm.components())) << k;
  }
  EXPECT_EQ(s.models()[0].groups, (std::vector<std::string>{"p_u", "p_u_dot"}));
  EXPECT_EQ(s.models()[1].groups, (std::vector<std::string>{"w_E", "r"}));
  EXPECT_EQ(s.models()[0].gmm.dimension(), 5);
  EXPECT_EQ(s.models()[1].gmm.dimension(), 7);
  EXPECT_GT(r.effective.tau_samples, 2.0);
  EXPECT_LT(r.bic_samples, 1000.0);
  EXPECT_GT(s.models()[1].gmm.components(), 1);

  // The spread between demonstrations peaks at d = 0.5 (synthetic_demos.hpp):
  // the learned covariance is larger there and the stiffness lower.
  const auto& px = s.outputs()[0];
  const auto& r_band = s.outputs()[3];
  EXPECT_GT(px.cov[100](0, 0), 1.2 * px.cov[30](0, 0));
  EXPECT_GT(px.cov[100](0, 0), 1.2 * px.cov[170](0, 0));
  EXPECT_GT(r_band.cov[100].trace(), 1.2 * r_band.cov[30].trace());
  const ImpedanceGains a = s.at(0.15), mid = s.at(0.5), b = s.at(0.85);
  EXPECT_LT(mid.kp_position(0, 0), 0.9 * std::min(a.kp_position(0, 0), b.kp_position(0, 0)));
  EXPECT_LT(mid.kp_orientation.trace(), 0.6 * std::min(a.kp_orientation.trace(), b.kp_orientation.trace()));
  EXPECT_LT(mid.kd_orientation.trace(), std::min(a.kd_orientation.trace(), b.kd_orientation.trace()));

  // The +-2 sigma band holds most of the demonstrated samples.
  int inside = 0, total = 0;
  for (const auto& d : demos)
    for (int i = 0; i < d.samples(); ++i) {
      const int q = static_cast<int>(std::lround(d.progress()[i] * 200));
      const double sd = std::sqrt(px.cov[q](0, 0));
      inside += std::abs(d.p_m(i, 0) - px.mean(q, 0)) <= 2.0 * sd;
      ++total;
    }
  EXPECT_GT(inside, 0.9 * total);

  // Files: JSON round trip and the bands CSV.
  s.save(dir / "impedance.json");
  writeBandsCsv(dir / "impedance_bands.csv", s);
  const ImpedanceSchedule back = ImpedanceSchedule::load(dir / "impedance.json");
  ASSERT_EQ(back.models().size(), 2u);
  EXPECT_EQ(back.models()[1].gmm.components(), s.models()[1].gmm.components());
  EXPECT_EQ(back.models()[0].choice.held_out_score, s.models()[0].choice.held_out_score);
  EXPECT_EQ(back.at(0.37).kp_position, s.at(0.37).kp_position);
  std::ifstream csv(dir / "impedance_bands.csv");
  std::string line;
  std::getline(csv, line);
  EXPECT_EQ(std::count(line.begin(), line.end(), ','), 40);
  EXPECT_EQ(line.rfind("progress,px_mean,px_lo,px_hi,py_mean", 0), 0u);
  int rows = 0;
  while (std::getline(csv, line)) ++rows;
  EXPECT_EQ(rows, 201);

  // Same seed, same result.
  std::mt19937_64 rng2(3);
  EXPECT_EQ(learnImpedance(demos, {}, rng2).schedule.toJson().dump(), s.toJson().dump());
  fs::remove_all(dir);
}

TEST(Learn, FixedNumberOfComponents) {
  const auto demos = lfdtest::syntheticDemos(5, 200, 9);
  LearnOptions opt;
  opt.k = 4;
  opt.gmm.restarts = 2;
  std::mt19937_64 rng(1);
  const LearnResult r = learnImpedance(demos, opt, rng);
  for (const GroupModel& m : r.schedule.models()) {
    EXPECT_EQ(m.gmm.components(), 4);
    EXPECT_EQ(m.choice.criterion, "given");
    ASSERT_EQ(m.choice.bic.size(), 1u);
    EXPECT_TRUE(m.choice.bic.count(4));
  }
  opt.layout = ModelLayout::Joint;
  const LearnResult joint = learnImpedance(demos, opt, rng);
  ASSERT_EQ(joint.schedule.models().size(), 1u);
  EXPECT_EQ(joint.schedule.models()[0].gmm.dimension(), kJointDim);
  EXPECT_THROW(learnImpedance({}, opt, rng), std::invalid_argument);
  EXPECT_THROW(writeBandsCsv("unused.csv", ImpedanceSchedule::constant()), std::invalid_argument);
}

namespace {
double mean(const std::vector<double>& v, size_t a, size_t b) {
  double s = 0;
  for (size_t i = a; i < b; ++i) s += v[i];
  return s / static_cast<double>(b - a);
}
double correlation(const std::vector<double>& x, const std::vector<double>& y) {
  const double mx = mean(x, 0, x.size()), my = mean(y, 0, y.size());
  double sxy = 0, sxx = 0, syy = 0;
  for (size_t i = 0; i < x.size(); ++i) {
    sxy += (x[i] - mx) * (y[i] - my);
    sxx += (x[i] - mx) * (x[i] - mx);
    syy += (y[i] - my) * (y[i] - my);
  }
  return sxy / std::sqrt(sxx * syy);
}
}  // namespace

TEST(Learn, DefaultPositionStiffnessFollowsASixFoldStepInTheLateralSpread) {
  // Demonstrations whose lateral spread is six times larger over the second
  // half of the sweep than over the first, orientation spread constant
  // (synthetic_demos.hpp). With the default options (K by held-out
  // demonstrations, one model per stiffness) the position stiffness over the
  // first 40 % is more than twice that over the last 40 %, the learned
  // compliance follows the true variance along the sweep, and every gain stays
  // within the documented bounds.
  const ScheduleOptions bounds;
  for (unsigned seed : {1u, 2u, 3u, 4u}) {
    SCOPED_TRACE(seed);
    std::mt19937_64 rng(seed);
    const ImpedanceSchedule s = learnImpedance(lfdtest::stepSpreadDemos(5, seed), {}, rng).schedule;
    std::vector<double> kp, compliance, variance;
    for (Eigen::Index i = 0; i < s.progress().size(); ++i) {
      const double d = s.progress()[i];
      kp.push_back(s.kpPosition()[static_cast<size_t>(i)](0, 0));
      compliance.push_back(1.0 / kp.back());
      variance.push_back(std::pow(lfdtest::stepSpread(d), 2));
      const auto e = Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d>(s.kpPosition()[static_cast<size_t>(i)]).eigenvalues();
      EXPECT_GE(e.minCoeff(), bounds.position.kp_min - 1e-9);
      EXPECT_LE(e.maxCoeff(), bounds.position.kp_max + 1e-9);
    }
    const size_t P = kp.size(), a = P * 4 / 10;
    EXPECT_GT(mean(kp, 0, a), 2.0 * mean(kp, P - a, P));
    EXPECT_GT(correlation(compliance, variance), 0.7);
    EXPECT_GT(s.models()[0].gmm.components(), 1);
  }
}
