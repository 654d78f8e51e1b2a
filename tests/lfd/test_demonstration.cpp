#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <random>
#include <unistd.h>

#include "sonospine/lfd/demonstration.hpp"
#include "synthetic_demos.hpp"

using namespace sonospine::lfd;
namespace fs = std::filesystem;

namespace {

// A fresh temporary folder per test.
fs::path tempDir(const std::string& name) {
  const fs::path dir = fs::temp_directory_path() / ("sonospine_lfd_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir;
}

void writeText(const fs::path& file, const std::string& text) {
  std::ofstream out(file, std::ios::binary);
  out << text;
}

const std::string kHeader = "t,px,py,vx,vy,wx,wy,wz,rx,ry,rz,fz\n";

std::string rows(int n, double dt = 0.05) {
  std::string s;
  for (int i = 0; i < n; ++i)
    s += std::to_string(i * dt) + ",0.001,0.002,0.01,0.02,0.1,0.2,0.3,0.01,0.02,0.03,10\n";
  return s;
}

// Runs f, expects a DemoError, returns it.
template <typename F>
DemoError expectDemoError(F&& f) {
  try {
    f();
  } catch (const DemoError& e) {
    return e;
  }
  ADD_FAILURE() << "no DemoError thrown";
  return DemoError("", 0, 0, "");
}

}  // namespace

TEST(Demonstration, WriteReadRoundTripIsExact) {
  const fs::path dir = tempDir("roundtrip");
  const auto demos = lfdtest::syntheticDemos(2, 50, 3);
  writeDemonstration(dir / "demo_1.csv", demos[0]);
  const Demonstration back = readDemonstration(dir / "demo_1.csv");
  ASSERT_EQ(back.samples(), 50);
  EXPECT_EQ(back.t_s, demos[0].t_s);
  EXPECT_EQ(back.p_m, demos[0].p_m);
  EXPECT_EQ(back.v_mps, demos[0].v_mps);
  EXPECT_EQ(back.w_radps, demos[0].w_radps);
  EXPECT_EQ(back.r_rad, demos[0].r_rad);
  EXPECT_EQ(back.fz_N, demos[0].fz_N);
  std::ifstream in(dir / "demo_1.csv");
  std::string header;
  std::getline(in, header);
  EXPECT_EQ(header, "t,px,py,vx,vy,wx,wy,wz,rx,ry,rz,fz");
}

TEST(Demonstration, ReadsFilesWrittenByOtherTools) {
  // CRLF, a byte-order mark, spaces, '+' signs, exponents, blank lines, columns
  // in another order and an extra column.
  const fs::path dir = tempDir("foreign");
  writeText(dir / "demo_a.csv",
            "\xEF\xBB\xBF" "fz, t ,px,py,vx,vy,wx,wy,wz,rx,ry,rz,note\r\n"
            "10.5, 0.0, 0, 0, 1e-2, +2E-2, 0.1, 0.2, 0.3, 0, 0, 0, start\r\n"
            "\r\n"
            "11, 0.05, 5e-4, 1.0e-3, 0.01, 0.02, 0.1, 0.2, 0.3, 1e-3, 2e-3, -3e-3, x\r\n");
  const Demonstration d = readDemonstration(dir / "demo_a.csv");
  ASSERT_EQ(d.samples(), 2);
  EXPECT_DOUBLE_EQ(d.t_s[1], 0.05);
  EXPECT_DOUBLE_EQ(d.fz_N[0], 10.5);
  EXPECT_DOUBLE_EQ(d.v_mps(0, 1), 0.02);
  EXPECT_DOUBLE_EQ(d.p_m(1, 1), 1e-3);
  EXPECT_DOUBLE_EQ(d.r_rad(1, 2), -3e-3);
  const Eigen::VectorXd prog = d.progress();
  EXPECT_DOUBLE_EQ(prog[0], 0.0);
  EXPECT_DOUBLE_EQ(prog[1], 1.0);
}

TEST(Demonstration, ProgressRescalesTimeToUnitInterval) {
  Demonstration d;
  d.resize(3);
  d.t_s << 100.0, 101.0, 104.0;
  const Eigen::VectorXd p = d.progress();
  EXPECT_DOUBLE_EQ(p[0], 0.0);
  EXPECT_DOUBLE_EQ(p[1], 0.25);
  EXPECT_DOUBLE_EQ(p[2], 1.0);
}

TEST(Demonstration, MissingColumnNamesFileAndColumn) {
  const fs::path dir = tempDir("missing");
  writeText(dir / "demo_1.csv", "t,px,py,vx,vy,wx,wy,wz,rx,ry,rz\n0,0,0,0,0,0,0,0,0,0,0\n0.05,0,0,0,0,0,0,0,0,0,0\n");
  const DemoError e = expectDemoError([&] { readDemonstration(dir / "demo_1.csv"); });
  const std::string what = e.what();
  EXPECT_NE(what.find("demo_1.csv"), std::string::npos) << what;
  EXPECT_NE(what.find("'fz'"), std::string::npos) << what;
  EXPECT_EQ(e.line(), 1);
  EXPECT_EQ(what.find('\n'), std::string::npos);
}

TEST(Demonstration, NanValueNamesFileRowAndColumn) {
  const fs::path dir = tempDir("nan");
  writeText(dir / "demo_1.csv", kHeader + rows(3) + "0.15,0.001,nan,0,0,0,0,0,0,0,0,10\n" + rows(0));
  const DemoError e = expectDemoError([&] { readDemonstration(dir / "demo_1.csv"); });
  const std::string what = e.what();
  EXPECT_EQ(e.row(), 4);
  EXPECT_EQ(e.line(), 5);
  EXPECT_NE(what.find("demo_1.csv: line 5 (data row 4)"), std::string::npos) << what;
  EXPECT_NE(what.find("'py'"), std::string::npos) << what;
  EXPECT_NE(what.find("not finite"), std::string::npos) << what;
}

TEST(Demonstration, InfinityNonNumericAndShortRowsAreRejected) {
  const fs::path dir = tempDir("bad");
  writeText(dir / "demo_inf.csv", kHeader + rows(2) + "0.1,0,0,0,0,0,0,0,0,0,0,inf\n");
  DemoError e = expectDemoError([&] { readDemonstration(dir / "demo_inf.csv"); });
  EXPECT_EQ(e.row(), 3);
  EXPECT_NE(std::string(e.what()).find("'fz'"), std::string::npos);

  writeText(dir / "demo_txt.csv", kHeader + rows(1) + "0.05,0,0,abc,0,0,0,0,0,0,0,10\n");
  e = expectDemoError([&] { readDemonstration(dir / "demo_txt.csv"); });
  EXPECT_EQ(e.row(), 2);
  EXPECT_NE(std::string(e.what()).find("not a number: \"abc\""), std::string::npos) << e.what();

  writeText(dir / "demo_trail.csv", kHeader + rows(1) + "0.05,0,0,1.5x,0,0,0,0,0,0,0,10\n");
  e = expectDemoError([&] { readDemonstration(dir / "demo_trail.csv"); });
  EXPECT_NE(std::string(e.what()).find("'vx'"), std::string::npos) << e.what();

  writeText(dir / "demo_short.csv", kHeader + rows(2) + "0.1,0,0,0\n");
  e = expectDemoError([&] { readDemonstration(dir / "demo_short.csv"); });
  EXPECT_EQ(e.row(), 3);
  EXPECT_NE(std::string(e.what()).find("4 fields"), std::string::npos) << e.what();

  writeText(dir / "demo_empty.csv", kHeader + rows(1) + "0.05,0,0,,0,0,0,0,0,0,0,10\n");
  e = expectDemoError([&] { readDemonstration(dir / "demo_empty.csv"); });
  EXPECT_NE(std::string(e.what()).find("'vx' is empty"), std::string::npos) << e.what();
}

TEST(Demonstration, NonIncreasingTimeNamesRow) {
  const fs::path dir = tempDir("time");
  writeText(dir / "demo_1.csv", kHeader + rows(5) + "0.2,0,0,0,0,0,0,0,0,0,0,10\n");
  const DemoError e = expectDemoError([&] { readDemonstration(dir / "demo_1.csv"); });
  EXPECT_EQ(e.row(), 6);
  EXPECT_NE(std::string(e.what()).find("time is not increasing"), std::string::npos) << e.what();
}

TEST(Demonstration, TooFewRowsAndMissingFilesAreRejected) {
  const fs::path dir = tempDir("few");
  writeText(dir / "demo_1.csv", kHeader + rows(1));
  EXPECT_THROW(readDemonstration(dir / "demo_1.csv"), DemoError);
  writeText(dir / "demo_2.csv", "");
  EXPECT_THROW(readDemonstration(dir / "demo_2.csv"), DemoError);
  EXPECT_THROW(readDemonstration(dir / "no_such.csv"), DemoError);
  const fs::path empty = tempDir("emptydir");
  writeText(empty / "other.csv", kHeader + rows(3));
  const DemoError e = expectDemoError([&] { readDemonstrations(empty); });
  EXPECT_NE(std::string(e.what()).find("no demo_*.csv"), std::string::npos);
  EXPECT_THROW(readDemonstrations(empty / "missing"), DemoError);
}

TEST(Demonstration, DifferentLengthsAcrossDemosNameFileAndRow) {
  const fs::path dir = tempDir("lengths");
  writeText(dir / "demo_1.csv", kHeader + rows(10));
  writeText(dir / "demo_2.csv", kHeader + rows(10));
  writeText(dir / "demo_3.csv", kHeader + rows(8));
  writeText(dir / "notes.txt", "not a demo");
  const DemoError e = expectDemoError([&] { readDemonstrations(dir); });
  const std::string what = e.what();
  EXPECT_NE(what.find("demo_3.csv"), std::string::npos) << what;
  EXPECT_NE(what.find("8 data rows"), std::string::npos) << what;
  EXPECT_NE(what.find("demo_1.csv has 10"), std::string::npos) << what;
  EXPECT_EQ(e.row(), 9);
}

TEST(Demonstration, FolderIsReadInNameOrder) {
  const fs::path dir = tempDir("folder");
  const auto demos = lfdtest::syntheticDemos(3, 20, 5);
  writeDemonstration(dir / "demo_c.csv", demos[2]);
  writeDemonstration(dir / "demo_a.csv", demos[0]);
  writeDemonstration(dir / "demo_b.csv", demos[1]);
  const auto back = readDemonstrations(dir);
  ASSERT_EQ(back.size(), 3u);
  EXPECT_EQ(back[0].file.filename(), "demo_a.csv");
  EXPECT_EQ(back[1].p_m, demos[1].p_m);
  const Eigen::MatrixXd X = jointSamples(back);
  ASSERT_EQ(X.rows(), 60);
  ASSERT_EQ(X.cols(), kJointDim);
  EXPECT_DOUBLE_EQ(X(19, 0), 1.0);
  EXPECT_DOUBLE_EQ(X(20, 0), 0.0);
  EXPECT_EQ(X.block(20, 8, 20, 3), demos[1].r_rad);
}

TEST(Demonstration, EffectiveSamplesFollowAutocorrelation) {
  // Deviations that are white noise: tau ~ 1, n_eff ~ N per demo. AR(1) with
  // coefficient a: tau = (1 + a) / (1 - a).
  auto make = [](double a, unsigned seed) {
    std::mt19937 g(seed);
    std::normal_distribution<double> nd(0.0, 1.0);
    std::vector<Demonstration> demos(8);
    for (auto& d : demos) {
      d.resize(2000);
      double e[10] = {0};
      for (int i = 0; i < 2000; ++i) {
        for (double& x : e) x = a * x + nd(g);
        d.t_s[i] = 0.05 * i;
        d.p_m.row(i) << e[0], e[1];
        d.v_mps.row(i) << e[2], e[3];
        d.w_radps.row(i) << e[4], e[5], e[6];
        d.r_rad.row(i) << e[7], e[8], e[9];
        d.fz_N[i] = 10.0;
      }
    }
    return effectiveSampleCount(demos);
  };
  const EffectiveSamples white = make(0.0, 1);
  EXPECT_NEAR(white.tau_samples, 1.0, 0.15);
  EXPECT_GT(white.per_demo, 1700.0);
  const EffectiveSamples ar = make(0.8, 2);
  EXPECT_NEAR(ar.tau_samples, 9.0, 1.5);
  EXPECT_NEAR(ar.total, 8 * 2000 / ar.tau_samples, 1e-9);

  // Identical demonstrations: nothing to estimate, all samples count.
  auto same = lfdtest::syntheticDemos(1, 100, 1);
  same.push_back(same[0]);
  EXPECT_DOUBLE_EQ(effectiveSampleCount(same).total, 200.0);
}
