// sonospine detect: the spinous process in a B-mode frame as JSON, or, with
// --eval DIR (a synth-us folder), the accuracy table of the heatmap network
// and the classical detector (docs/ultrasound.md, "Evaluation").
#include <opencv2/core/utility.hpp>
#include <opencv2/imgcodecs.hpp>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <vector>

#include "commands.hpp"
#include "sonospine/perception/spinous_detector.hpp"

namespace sonospine::app {

namespace {

using perception::DetectionStats;
using perception::SpinousDetection;

/// A frame of a synth-us folder.
struct Label {
  std::string image;
  bool visible = false;
  double u = 0.0, v = 0.0;
};

/// Reads DIR/labels.csv (columns found by header name); throws with FILE:LINE: reason.
std::vector<Label> readLabels(const std::filesystem::path& dir) {
  const std::filesystem::path file = dir / "labels.csv";
  std::ifstream in(file);
  if (!in) throw std::runtime_error(file.string() + ": cannot be read (not a synth-us folder?)");
  std::string line;
  if (!std::getline(in, line)) throw std::runtime_error(file.string() + ": empty");
  std::map<std::string, size_t> col;
  {
    std::stringstream ss(line);
    std::string name;
    for (size_t i = 0; std::getline(ss, name, ','); ++i) col[name] = i;
  }
  for (const char* need : {"image", "visible", "u", "v"}) {
    if (!col.count(need)) throw std::runtime_error(file.string() + ":1: missing column '" + need + "'");
  }
  std::vector<Label> out;
  for (int n = 2; std::getline(in, line); ++n) {
    if (line.empty()) continue;
    std::vector<std::string> f;
    std::stringstream ss(line);
    std::string cell;
    while (std::getline(ss, cell, ',')) f.push_back(cell);
    auto at = [&](const char* name) -> const std::string& {
      const size_t i = col.at(name);
      if (i >= f.size()) throw std::runtime_error(file.string() + ":" + std::to_string(n) + ": too few columns");
      return f[i];
    };
    Label l;
    l.image = at("image");
    l.visible = at("visible") == "1";
    try {
      l.u = std::stod(at("u"));
      l.v = std::stod(at("v"));
    } catch (const std::exception&) {
      throw std::runtime_error(file.string() + ":" + std::to_string(n) + ": u, v are not numbers");
    }
    if (l.visible && !(std::isfinite(l.u) && std::isfinite(l.v))) {
      throw std::runtime_error(file.string() + ":" + std::to_string(n) + ": a visible frame needs a finite u, v");
    }
    out.push_back(l);
  }
  if (out.empty()) throw std::runtime_error(file.string() + ": no frames");
  return out;
}

cv::Mat readGrey(const std::filesystem::path& file) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(file, ec)) throw std::runtime_error(file.string() + ": no such image file");
  cv::Mat img = cv::imread(file.string(), cv::IMREAD_GRAYSCALE);
  if (img.empty()) throw std::runtime_error(file.string() + ": cannot be read as an image");
  return img;
}

nlohmann::json detectionJson(const SpinousDetection& d) {
  auto num = [](double x) { return std::isfinite(x) ? nlohmann::json(x) : nlohmann::json(nullptr); };
  return {{"detected", d.detected},
          {"u", num(d.u)},
          {"v", num(d.v)},
          {"lateral_offset_mm", num(d.lateral_offset_mm)},
          {"depth_mm", num(d.depth_mm)},
          {"confidence", d.confidence}};
}

nlohmann::json statsJson(const DetectionStats& s) {
  auto num = [](double x) { return std::isfinite(x) ? nlohmann::json(x) : nlohmann::json(nullptr); };
  return {{"detector", s.detector},
          {"frames", s.frames},
          {"visible", s.visible},
          {"invisible", s.invisible},
          {"median_error_mm", num(s.median_error_mm)},
          {"p95_error_mm", num(s.p95_error_mm)},
          {"median_lateral_error_mm", num(s.median_lateral_error_mm)},
          {"p95_lateral_error_mm", num(s.p95_lateral_error_mm)},
          {"detection_rate", s.detection_rate},
          {"false_positive_rate", s.false_positive_rate},
          {"mean_ms", s.mean_ms}};
}

DetectionStats evaluate(perception::SpinousDetector& det, const std::filesystem::path& dir,
                        const std::vector<Label>& labels) {
  perception::DetectionEvaluator ev(det.geometry());
  for (const Label& l : labels) {
    const cv::Mat img = readGrey(dir / l.image);
    const auto t0 = std::chrono::steady_clock::now();
    const SpinousDetection d = det.detect(img);
    const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    ev.add(l.visible, l.u, l.v, d, ms);
  }
  return ev.stats(det.name());
}

std::string fmtNum(double x, const char* f = "%.2f") {
  if (!std::isfinite(x)) return "-";
  char b[32];
  std::snprintf(b, sizeof b, f, x);
  return b;
}

}  // namespace

void addDetectCommand(CLI::App& app, CommandContext& ctx) {
  struct Opts {
    std::string image;
    std::string model = perception::defaultDetectorModelPath().string();
    bool classical = false;
    std::string eval;
    std::string json_out;
    int threads = 1;
  };
  auto opts = std::make_shared<Opts>();
  CLI::App* cmd = app.add_subcommand(
      "detect", "Spinous process in a B-mode frame (JSON), or --eval DIR: accuracy of both detectors on a synth-us folder");
  cmd->add_option("image", opts->image, "Grey PNG frame, 640x480");
  cmd->add_option("--model", opts->model, "ONNX heatmap model (settings: the .json beside it)")->capture_default_str();
  cmd->add_flag("--classical", opts->classical, "Use the classical bone-echo-and-shadow detector");
  cmd->add_option("--eval", opts->eval, "synth-us folder: print the accuracy table of both detectors");
  cmd->add_option("--json", opts->json_out, "With --eval: also write the table as JSON to this file");
  cmd->add_option("--threads", opts->threads, "OpenCV threads (timings are per frame on this many)")
      ->capture_default_str()
      ->check(CLI::Range(1, 256));
  cmd->callback([opts, &ctx] {
    if (opts->eval.empty() == opts->image.empty()) {
      std::cerr << "error: detect needs either an IMAGE or --eval DIR\n";
      ctx.exit_code = 2;
      return;
    }
    cv::setNumThreads(opts->threads);
    try {
      if (!opts->image.empty()) {
        std::unique_ptr<perception::SpinousDetector> det;
        if (opts->classical) det = std::make_unique<perception::ClassicalDetector>();
        else det = std::make_unique<perception::HeatmapDetector>(opts->model);
        const cv::Mat img = readGrey(opts->image);
        const auto t0 = std::chrono::steady_clock::now();
        const SpinousDetection d = det->detect(img);
        const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
        nlohmann::json j = detectionJson(d);
        j["image"] = opts->image;
        j["detector"] = det->name();
        if (!opts->classical) j["model"] = opts->model;
        j["ms"] = ms;
        std::cout << j.dump(2) << "\n";
        return;
      }
      const std::filesystem::path dir = opts->eval;
      const std::vector<Label> labels = readLabels(dir);
      std::vector<DetectionStats> rows;
      if (!opts->classical) {
        perception::HeatmapDetector net(opts->model);
        rows.push_back(evaluate(net, dir, labels));
      }
      perception::ClassicalDetector classical;
      rows.push_back(evaluate(classical, dir, labels));

      std::printf("detect --eval %s: %zu frames, %d with a visible spinous process\n", dir.string().c_str(),
                  labels.size(), rows.front().visible);
      std::printf("%-10s %12s %10s %14s %14s %12s %10s\n", "detector", "median (mm)", "p95 (mm)", "lateral med.",
                  "detection (%)", "false pos. (%)", "ms/frame");
      for (const DetectionStats& s : rows) {
        std::printf("%-10s %12s %10s %14s %14s %12s %10s\n", s.detector.c_str(), fmtNum(s.median_error_mm).c_str(),
                    fmtNum(s.p95_error_mm).c_str(), fmtNum(s.median_lateral_error_mm).c_str(),
                    fmtNum(100.0 * s.detection_rate, "%.1f").c_str(),
                    fmtNum(100.0 * s.false_positive_rate, "%.1f").c_str(), fmtNum(s.mean_ms).c_str());
      }
      if (!opts->json_out.empty()) {
        nlohmann::json j;
        j["folder"] = dir.string();
        j["frames"] = labels.size();
        if (!opts->classical) j["model"] = opts->model;
        for (const DetectionStats& s : rows) j["detectors"].push_back(statsJson(s));
        std::ofstream out(opts->json_out);
        if (!out) throw std::runtime_error(opts->json_out + ": cannot write");
        out << j.dump(2) << "\n";
      }
    } catch (const std::exception& e) {
      std::cerr << "error: " << e.what() << "\n";
      ctx.exit_code = 1;
    }
  });
}

}  // namespace sonospine::app
