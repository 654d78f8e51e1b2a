// `sonospine learn` end to end: files in, files out, exit codes.
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <sstream>
#include <vector>

#include "sonospine/lfd/impedance_schedule.hpp"
#include "synthetic_demos.hpp"

using namespace sonospine::lfd;
namespace fs = std::filesystem;

namespace {

fs::path tempDir(const std::string& name) {
  const fs::path dir = fs::temp_directory_path() / ("sonospine_cli_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir;
}

struct CommandResult {
  int code;
  std::string out, err;
};

// Runs `sonospine learn ARGS...` (each argument quoted), output captured in dir.
CommandResult learn(const std::vector<std::string>& args, const fs::path& dir) {
  std::string cmd = "'";
  cmd += SONOSPINE_APP;
  cmd += "' learn";
  for (const auto& a : args) {
    cmd += " '";
    cmd += a;
    cmd += "'";
  }
  cmd += " > '";
  cmd += (dir / "stdout").string();
  cmd += "' 2> '";
  cmd += (dir / "stderr").string();
  cmd += "'";
  const int status = std::system(cmd.c_str());
  auto slurp = [](const fs::path& f) {
    std::ifstream in(f);
    std::stringstream ss;
    ss << in.rdbuf();
    return ss.str();
  };
  return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, slurp(dir / "stdout"), slurp(dir / "stderr")};
}

void writeDemos(const fs::path& dir) {
  const auto demos = lfdtest::syntheticDemos(5, 200, 7);
  for (size_t i = 0; i < demos.size(); ++i) writeDemonstration(dir / ("demo_" + std::to_string(i + 1) + ".csv"), demos[i]);
}

}  // namespace

TEST(LearnCommand, WritesImpedanceAndBands) {
  const fs::path dir = tempDir("ok");
  fs::create_directories(dir / "demos");
  fs::create_directories(dir / "out");
  writeDemos(dir / "demos");
  const CommandResult r = learn({(dir / "demos").string(), "--out", (dir / "out" / "impedance.json").string(), "--seed", "3"}, dir);
  ASSERT_EQ(r.code, 0) << r.err;
  // Per model: the criterion's values for every K, the chosen K, and the stiffness range.
  for (const char* text : {"model of d, p_u, p_u_dot:", "model of d, w_E, r:", "  K = 8  BIC", "held-out",
                           "<- chosen (highest held-out)", "position K_P (1/s^2): min ", "orientation K_P (1/s^2): min "})
    EXPECT_NE(r.out.find(text), std::string::npos) << text << "\n" << r.out;
  EXPECT_TRUE(fs::exists(dir / "out" / "impedance_bands.csv"));
  const ImpedanceSchedule s = ImpedanceSchedule::load(dir / "out" / "impedance.json");
  ASSERT_EQ(s.models().size(), 2u);
  for (const GroupModel& m : s.models()) {
    EXPECT_EQ(m.choice.criterion, "held_out");
    EXPECT_EQ(m.choice.bic.size(), 8u);
    EXPECT_EQ(m.choice.held_out_score.size(), 8u);
  }
  EXPECT_LT(s.at(0.5).kp_orientation.trace(), s.at(0.15).kp_orientation.trace());

  const CommandResult bic = learn({(dir / "demos").string(), "--out", (dir / "out" / "bic.json").string(), "--select", "bic",
                                   "--models", "joint"}, dir);
  ASSERT_EQ(bic.code, 0) << bic.err;
  const ImpedanceSchedule sb = ImpedanceSchedule::load(dir / "out" / "bic.json");
  ASSERT_EQ(sb.models().size(), 1u);
  EXPECT_EQ(sb.models()[0].choice.criterion, "bic");
  EXPECT_TRUE(sb.models()[0].choice.held_out_score.empty());
  EXPECT_NE(bic.out.find("<- chosen (lowest BIC)"), std::string::npos) << bic.out;

  const CommandResult fixed = learn({(dir / "demos").string(), "--out", (dir / "out" / "k3.json").string(), "--k", "3"}, dir);
  ASSERT_EQ(fixed.code, 0) << fixed.err;
  for (const GroupModel& m : ImpedanceSchedule::load(dir / "out" / "k3.json").models()) {
    EXPECT_EQ(m.gmm.components(), 3);
    EXPECT_EQ(m.choice.criterion, "given");
  }
  fs::remove_all(dir);
}

TEST(LearnCommand, BadInputFileExitsWithOneBadCommandLineWithTwo) {
  const fs::path dir = tempDir("bad");
  fs::create_directories(dir / "demos");
  writeDemos(dir / "demos");
  // Corrupt one value of demo_3.csv (data row 10 is line 11).
  std::ifstream in(dir / "demos" / "demo_3.csv");
  std::vector<std::string> lines;
  for (std::string l; std::getline(in, l);) lines.push_back(l);
  in.close();
  {
    // Replace the second field (px) of line 11 by NaN.
    const std::string& l = lines[10];
    const size_t c1 = l.find(','), c2 = l.find(',', c1 + 1);
    std::string changed = l.substr(0, c1 + 1);
    changed += "NaN";
    changed += l.substr(c2);
    lines[10] = changed;
  }
  {
    std::ofstream out(dir / "demos" / "demo_3.csv");
    for (const auto& l : lines) out << l << "\n";
  }
  const std::string out = (dir / "impedance.json").string();
  CommandResult r = learn({(dir / "demos").string(), "--out", out}, dir);
  EXPECT_EQ(r.code, 1);  // a malformed input file: 1, as for every parser (README, "Exit codes")
  EXPECT_NE(r.err.find("demo_3.csv: line 11 (data row 10)"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("'px'"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(dir / "impedance.json"));

  r = learn({(dir / "missing").string(), "--out", out}, dir);
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.err.find("not a folder"), std::string::npos) << r.err;

  r = learn({(dir / "demos").string(), "--out", out, "--k", "many"}, dir);
  EXPECT_EQ(r.code, 2);
  fs::remove_all(dir);
}

TEST(LearnCommand, UnwritableOutputExitsWithOne) {
  const fs::path dir = tempDir("unwritable");
  writeDemos(dir);
  const CommandResult r = learn({dir.string(), "--out", (dir / "no" / "such" / "impedance.json").string(), "--k", "2", "--restarts", "1"}, dir);
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("cannot write"), std::string::npos) << r.err;
  fs::remove_all(dir);
}
