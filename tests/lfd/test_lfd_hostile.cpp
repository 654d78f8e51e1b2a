// Hostile inputs to the lfd readers (docs/safety.md, "Hostile inputs"):
// devices as demonstration files, raw bytes in messages, impedance files with
// gains outside the safe range, and effectiveSampleCount on very long demonstrations.
#include <gtest/gtest.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <random>

#include "sonospine/lfd/demonstration.hpp"
#include "sonospine/lfd/impedance_schedule.hpp"
#include "synthetic_demos.hpp"

using namespace sonospine::lfd;
using nlohmann::json;
namespace fs = std::filesystem;

namespace {

fs::path scratch(const std::string& name) {
  const fs::path dir = fs::temp_directory_path() / ("sonospine_lfd_hostile_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir;
}

bool printableLine(const std::string& s) {
  for (unsigned char c : s)
    if (c < 0x20 || c >= 0x7f) return false;
  return true;
}

/// The definition of effectiveSampleCount's tau, summed directly over every lag (O(n^2)).
double quadraticTau(const std::vector<Demonstration>& demos) {
  const int m = static_cast<int>(demos.size()), n = demos.front().samples();
  std::vector<Eigen::MatrixXd> e;
  for (const auto& d : demos) e.push_back(jointSamples({d}).rightCols(kJointDim - 1));
  Eigen::MatrixXd mean = Eigen::MatrixXd::Zero(n, kJointDim - 1);
  for (const auto& x : e) mean += x;
  mean /= m;
  for (auto& x : e) x -= mean;
  const int max_lag = n - 2;
  Eigen::VectorXd rho = Eigen::VectorXd::Zero(max_lag + 1);
  int used = 0;
  for (int j = 0; j < kJointDim - 1; ++j) {
    double c0 = 0.0;
    for (const auto& x : e) c0 += x.col(j).squaredNorm();
    if (!(c0 > 1e-20)) continue;
    for (int l = 0; l <= max_lag; ++l) {
      double c = 0.0;
      for (const auto& x : e) c += x.col(j).head(n - l).dot(x.col(j).tail(n - l));
      rho[l] += c / c0;
    }
    ++used;
  }
  rho /= used;
  double tau = 1.0;
  for (int l = 1; l + 1 <= max_lag; l += 2) {
    const double pair = rho[l] + rho[l + 1];
    if (pair <= 0.0) break;
    tau += 2.0 * pair;
  }
  return tau;
}

/// M demonstrations of n samples: a common path plus per-demo AR(1) deviations
/// with coefficient a and a per-demo constant offset (autocorrelation positive at every lag).
std::vector<Demonstration> arDemos(int m, int n, double a, double offset, unsigned seed) {
  std::mt19937 g(seed);
  std::normal_distribution<double> nd(0.0, 1.0);
  std::vector<Demonstration> demos(static_cast<std::size_t>(m));
  for (int k = 0; k < m; ++k) {
    Demonstration& d = demos[static_cast<std::size_t>(k)];
    d.resize(n);
    double e[10] = {0};
    const double off = offset * (k % 2 ? 1.0 : -1.0);
    for (int i = 0; i < n; ++i) {
      for (double& x : e) x = a * x + nd(g);
      d.t_s[i] = 0.05 * i;
      d.p_m.row(i) << 0.001 * i + e[0] + off, e[1];
      d.v_mps.row(i) << e[2], e[3] + off;
      d.w_radps.row(i) << e[4], e[5], e[6];
      d.r_rad.row(i) << e[7], e[8], e[9];
      d.fz_N[i] = 10.0;
    }
  }
  return demos;
}

std::string impedanceError(const json& j) {
  try {
    ImpedanceSchedule::fromJson(j, "imp.json");
  } catch (const ImpedanceFileError& e) {
    return e.what();
  }
  return "";
}

/// A constant schedule's JSON with every kp_position (or another gain list) set to value * I.
json withGain(const char* key, double value) {
  json j = ImpedanceSchedule::constant().toJson();
  const int n = std::string(key).find("position") != std::string::npos ? 2 : 3;
  for (auto& m : j["schedule"][key]) {
    Eigen::MatrixXd I = value * Eigen::MatrixXd::Identity(n, n);
    json rows = json::array();
    for (int r = 0; r < n; ++r) {
      json row = json::array();
      for (int c = 0; c < n; ++c) row.push_back(I(r, c));
      rows.push_back(row);
    }
    m = rows;
  }
  return j;
}

}  // namespace

TEST(LfdHostileInput, DevicesAndFoldersAreNotDemonstrations) {
  const fs::path dir = scratch("devices");
  const auto t0 = std::chrono::steady_clock::now();
  try {
    readDemonstration("/dev/zero");
    ADD_FAILURE() << "/dev/zero was read as a demonstration";
  } catch (const DemoError& e) {
    EXPECT_NE(std::string(e.what()).find("/dev/zero: is a character device, expected a regular file"), std::string::npos)
        << e.what();
  }
  fs::create_symlink("/dev/zero", dir / "demo_1.csv");
  EXPECT_THROW(readDemonstrations(dir), DemoError);
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), 5.0);
  fs::create_directories(dir / "f");
  fs::create_symlink("/dev/zero", dir / "f" / "imp.json");
  try {
    ImpedanceSchedule::load(dir / "f" / "imp.json");
    ADD_FAILURE() << "/dev/zero was read as an impedance file";
  } catch (const ImpedanceFileError& e) {
    EXPECT_NE(std::string(e.what()).find("character device"), std::string::npos) << e.what();
  }
  fs::remove_all(dir);
}

TEST(LfdHostileInput, RawBytesAreNotEchoed) {
  const fs::path dir = scratch("bytes");
  {
    std::ofstream out(dir / "demo_1.csv", std::ios::binary);
    out << "t,px,py,vx,vy,wx,wy,wz,rx,ry,rz,fz\n0,\x1b[2J\r\xff,0,0,0,0,0,0,0,0,0,0\n";
  }
  try {
    readDemonstration(dir / "demo_1.csv");
    ADD_FAILURE() << "accepted";
  } catch (const DemoError& e) {
    EXPECT_TRUE(printableLine(e.what())) << e.what();
    EXPECT_NE(std::string(e.what()).find("\\x1b[2J\\r\\xff"), std::string::npos) << e.what();
  }
  {
    std::ofstream out(dir / "imp.json", std::ios::binary);
    out << "{\"type\": \"\x01\n\xfe\"}";
  }
  try {
    ImpedanceSchedule::load(dir / "imp.json");
    ADD_FAILURE() << "accepted";
  } catch (const ImpedanceFileError& e) {
    EXPECT_TRUE(printableLine(e.what())) << e.what();
  }
  fs::remove_all(dir);
}

TEST(LfdHostileInput, GainsOutsideTheSafeRangeAreRefusedAtLoad) {
  const SafeGainRanges safe;
  // The finding: kp = 1e4 (positive definite, finite) pressed the probe to 268 N.
  const std::string e = impedanceError(withGain("kp_position", 1e4));
  EXPECT_NE(e.find("imp.json: key 'schedule.kp_position[0]': expected gains (eigenvalues) within the safe range 50..2000 1/s^2, got 10000"),
            std::string::npos)
      << e;
  // Both edges of every range: on the edge loads, just outside does not.
  struct Edge {
    const char* key;
    double lo, hi;
  };
  for (const Edge& g : {Edge{"kp_position", safe.position.kp_min_per_s2, safe.position.kp_max_per_s2},
                        Edge{"kd_position", safe.position.kd_min_per_s, safe.position.kd_max_per_s},
                        Edge{"kp_orientation", safe.orientation.kp_min_per_s2, safe.orientation.kp_max_per_s2},
                        Edge{"kd_orientation", safe.orientation.kd_min_per_s, safe.orientation.kd_max_per_s}}) {
    EXPECT_EQ(impedanceError(withGain(g.key, g.lo)), "") << g.key;
    EXPECT_EQ(impedanceError(withGain(g.key, g.hi)), "") << g.key;
    EXPECT_NE(impedanceError(withGain(g.key, g.lo * 0.99)).find("safe range"), std::string::npos) << g.key;
    EXPECT_NE(impedanceError(withGain(g.key, g.hi * 1.01)).find("safe range"), std::string::npos) << g.key;
  }
  // What learn produces (the default ScheduleOptions) sits inside the safe range with a margin.
  const ScheduleOptions opt;
  EXPECT_LE(safe.position.kp_min_per_s2 * 2.0, opt.position.kp_min);
  EXPECT_GE(safe.position.kp_max_per_s2, opt.position.kp_max * 4.0 / 3.0);
  EXPECT_LE(safe.orientation.kp_min_per_s2 * 2.0, opt.orientation.kp_min);
  EXPECT_GE(safe.orientation.kp_max_per_s2, opt.orientation.kp_max * 4.0 / 3.0);
  EXPECT_GE(safe.position.kd_max_per_s, 2.0 * opt.zeta_max * std::sqrt(opt.position.kp_max));
  EXPECT_LE(safe.position.kd_min_per_s, 2.0 * opt.zeta_min * std::sqrt(opt.position.kp_min));
  EXPECT_GE(safe.orientation.kd_max_per_s, 2.0 * opt.zeta_max * std::sqrt(opt.orientation.kp_max));
  EXPECT_LE(safe.orientation.kd_min_per_s, 2.0 * opt.zeta_min * std::sqrt(opt.orientation.kp_min));
}

TEST(LfdHostileInput, EffectiveSamplesMatchTheQuadraticDefinition) {
  for (double a : {0.0, 0.5, 0.9}) {
    for (double offset : {0.0, 0.3}) {
      const auto demos = arDemos(3, 300, a, offset, static_cast<unsigned>(10 * a + 100 * offset + 1));
      const EffectiveSamples fast = effectiveSampleCount(demos);
      const double tau = quadraticTau(demos);
      EXPECT_NEAR(fast.tau_samples, tau, 1e-9 * tau) << "a = " << a << ", offset = " << offset;
      EXPECT_NEAR(fast.total, 3 * std::clamp(300 / tau, 1.0, 300.0), 1e-9 * fast.total);
    }
  }
}
