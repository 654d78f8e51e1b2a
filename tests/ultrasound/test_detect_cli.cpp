// `sonospine synth-us` then `sonospine detect DIR` end to end: the per-frame
// file and the metrics file agree with each other and with the labels.
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <vector>

namespace fs = std::filesystem;

namespace {

struct CommandResult {
  int code;
  std::string out, err;
};

std::string slurp(const fs::path& f) {
  std::ifstream in(f);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// Runs `sonospine ARGS` with stdout and stderr captured in dir.
CommandResult run(const std::string& args, const fs::path& dir) {
  const std::string cmd = std::string("'") + SONOSPINE_APP + "' " + args + " > '" + (dir / "stdout").string() +
                          "' 2> '" + (dir / "stderr").string() + "'";
  const int status = std::system(cmd.c_str());
  return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, slurp(dir / "stdout"), slurp(dir / "stderr")};
}

std::vector<std::vector<std::string>> readCsv(const fs::path& file) {
  std::vector<std::vector<std::string>> rows;
  std::ifstream in(file);
  for (std::string line; std::getline(in, line);) {
    std::vector<std::string> cells;
    std::stringstream ss(line);
    std::string c;
    while (std::getline(ss, c, ',')) cells.push_back(c);
    if (!line.empty() && line.back() == ',') cells.emplace_back();
    rows.push_back(cells);
  }
  return rows;
}

class DetectCli : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("sonospine_detect_cli_" + std::to_string(::getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  fs::path dir_;
};

TEST_F(DetectCli, FolderGivesPerFrameDetectionsAndMetrics) {
  const fs::path frames = dir_ / "frames";
  ASSERT_EQ(run("synth-us --subject subject-4 --n 40 --seed 7101 --out '" + frames.string() + "'", dir_).code, 0);
  for (const std::string detector : {"network", "classical"}) {
    const CommandResult r = run("detect '" + frames.string() + "' --detector " + detector, dir_);
    ASSERT_EQ(r.code, 0) << r.err;
    for (const char* key : {"median_error_mm", "p95_error_mm", "detection_rate", "false_positive_rate", "ms_per_frame"}) {
      EXPECT_NE(r.out.find(key), std::string::npos) << key;
    }
    const nlohmann::json m = nlohmann::json::parse(slurp(frames / "detect_metrics.json"));
    const auto rows = readCsv(frames / "detections.csv");
    ASSERT_EQ(rows.size(), 41u);  // header + one row per frame
    const auto labels = readCsv(frames / "labels.csv");
    ASSERT_EQ(labels.size(), rows.size());
    int visible = 0, invisible = 0, hits = 0, false_pos = 0;
    std::vector<double> errors;
    for (size_t i = 1; i < rows.size(); ++i) {
      ASSERT_EQ(rows[i].size(), 11u) << i;
      EXPECT_EQ(rows[i][0], labels[i][0]);
      const bool vis = rows[i][1] == "1", det = rows[i][4] == "1";
      visible += vis;
      invisible += !vis;
      hits += vis && det;
      false_pos += !vis && det;
      if (vis && det) {
        // The error is the distance of the detected pixel to the label, in mm.
        const double e = std::hypot(std::stod(rows[i][5]) - std::stod(rows[i][2]),
                                    std::stod(rows[i][6]) - std::stod(rows[i][3])) * 0.125;
        EXPECT_NEAR(std::stod(rows[i][9]), e, 1e-4);
        errors.push_back(e);
      }
    }
    EXPECT_EQ(m.at("frames").get<int>(), 40);
    EXPECT_EQ(m.at("visible_frames").get<int>(), visible);
    ASSERT_GT(visible, 0);
    ASSERT_GT(invisible, 0);
    EXPECT_NEAR(m.at("detection_rate").get<double>(), static_cast<double>(hits) / visible, 1e-12);
    EXPECT_NEAR(m.at("false_positive_rate").get<double>(), static_cast<double>(false_pos) / invisible, 1e-12);
    // The metrics' median and 95th percentile (linear between order
    // statistics) of the per-frame errors.
    if (detector == "network") {
      ASSERT_GT(hits, 0);
    }
    std::sort(errors.begin(), errors.end());
    auto quantile = [&](double q) {
      const double pos = q * static_cast<double>(errors.size() - 1);
      const std::size_t i = static_cast<std::size_t>(pos);
      return i + 1 < errors.size() ? errors[i] + (pos - static_cast<double>(i)) * (errors[i + 1] - errors[i]) : errors[i];
    };
    if (!errors.empty()) {
      EXPECT_NEAR(m.at("median_error_mm").get<double>(), quantile(0.5), 1e-4);
      EXPECT_NEAR(m.at("p95_error_mm").get<double>(), quantile(0.95), 1e-4);
    }
    EXPECT_GT(m.at("ms_per_frame").get<double>(), 0.0);
  }
}

TEST_F(DetectCli, BadInputsGiveClearErrors) {
  CommandResult r = run("detect '" + (dir_ / "nothing.png").string() + "'", dir_);
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("nothing.png: no such frame or folder"), std::string::npos) << r.err;

  fs::create_directories(dir_ / "empty");
  r = run("detect '" + (dir_ / "empty").string() + "'", dir_);
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("labels.csv"), std::string::npos) << r.err;

  r = run("detect '" + (dir_ / "empty").string() + "' --model '" + (dir_ / "missing.onnx").string() + "'", dir_);
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("missing.onnx"), std::string::npos) << r.err;

  // A model with the classical detector would be ignored: refused instead.
  r = run("detect '" + (dir_ / "empty").string() + "' --detector classical --model '" + (dir_ / "m.onnx").string() + "'", dir_);
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("the classical detector has no model"), std::string::npos) << r.err;

  r = run("detect '" + (dir_ / "empty").string() + "' --detector neural", dir_);
  EXPECT_NE(r.code, 0);
  EXPECT_NE(r.err.find("neural"), std::string::npos) << r.err;

  // A frame of the wrong size is named in the error.
  const fs::path frames = dir_ / "frames";
  ASSERT_EQ(run("synth-us --subject subject-4 --n 2 --seed 7102 --out '" + frames.string() + "'", dir_).code, 0);
  ASSERT_EQ(run("detect '" + frames.string() + "'", dir_).code, 0);
  ASSERT_TRUE(fs::exists(frames / "detect_metrics.json"));
  std::ofstream(frames / "frame_00001.png", std::ios::trunc) << "not a png";
  r = run("detect '" + frames.string() + "'", dir_);
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("frame_00001.png"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(frames / "detect_metrics.json"));  // no figures of the earlier run left behind
}

}  // namespace
