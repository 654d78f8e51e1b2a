#include <gtest/gtest.h>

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

  // K by BIC over 1..8, with n_eff from the autocorrelation of the deviations.
  ASSERT_EQ(s.bic().size(), 8u);
  for (const auto& [k, b] : s.bic()) EXPECT_GE(b, s.bic().at(s.k())) << k;
  EXPECT_GT(r.effective.tau_samples, 2.0);
  EXPECT_LT(r.bic_samples, 1000.0);
  EXPECT_GT(s.k(), 1);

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
  EXPECT_EQ(back.k(), s.k());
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
  EXPECT_EQ(r.schedule.k(), 4);
  ASSERT_EQ(r.schedule.bic().size(), 1u);
  EXPECT_TRUE(r.schedule.bic().count(4));
  EXPECT_THROW(learnImpedance({}, opt, rng), std::invalid_argument);
  EXPECT_THROW(writeBandsCsv("unused.csv", ImpedanceSchedule::constant()), std::invalid_argument);
}
