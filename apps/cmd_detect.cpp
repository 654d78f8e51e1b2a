// sonospine detect PATH: the spinous process in one B-mode frame as JSON, or,
// for a synth-us folder, every frame's detection (DIR/detections.csv) and the
// accuracy figures (DIR/detect_metrics.json, printed), docs/ultrasound.md.
#include <opencv2/core/utility.hpp>
#include <opencv2/imgcodecs.hpp>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <vector>

#include "cli_checks.hpp"
#include "commands.hpp"
#include "sonospine/io/input_file.hpp"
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

/// Largest frame side detect decodes (pixels); the frames are 640 x 480.
constexpr std::uint32_t kMaxFrameSide_px = 4096;

/// Reads DIR/labels.csv (columns found by header name); throws with FILE:LINE: reason.
std::vector<Label> readLabels(const std::filesystem::path& dir) {
  const std::filesystem::path file = dir / "labels.csv";
  std::ifstream in;
  try {
    in = io::openInputFile(file, io::kMaxTextInputBytes);
  } catch (const io::FileError& e) {
    throw std::runtime_error(std::string(e.what()) + " (not a synth-us folder?)");
  }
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

/// Width and height from a PNG's IHDR chunk (the first 24 bytes), before
/// anything is decoded: a 30000 x 30000 PNG of a few kB must not be decoded to 900 MB.
void checkPngSize(const std::filesystem::path& file) {
  std::ifstream in = io::openInputFile(file);
  unsigned char h[24] = {};
  in.read(reinterpret_cast<char*>(h), sizeof h);
  static const unsigned char kSignature[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  if (in.gcount() != sizeof h || std::memcmp(h, kSignature, 8) != 0 || std::memcmp(h + 12, "IHDR", 4) != 0)
    throw std::runtime_error(file.string() + ": not a PNG file (expected a grey PNG frame)");
  const auto be32 = [](const unsigned char* p) {
    return (std::uint32_t{p[0]} << 24) | (std::uint32_t{p[1]} << 16) | (std::uint32_t{p[2]} << 8) | std::uint32_t{p[3]};
  };
  const std::uint32_t w = be32(h + 16), hgt = be32(h + 20);
  if (w == 0 || hgt == 0 || w > kMaxFrameSide_px || hgt > kMaxFrameSide_px)
    throw std::runtime_error(file.string() + ": the PNG is " + std::to_string(w) + " x " + std::to_string(hgt) +
                             " pixels, expected 1 to " + std::to_string(kMaxFrameSide_px) + " pixels a side (frames are 640 x 480)");
}

cv::Mat readGrey(const std::filesystem::path& file) {
  checkPngSize(file);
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

/// DIR/detect_metrics.json: the figures of one detector over a folder.
nlohmann::json metricsJson(const DetectionStats& s) {
  auto num = [](double x) { return std::isfinite(x) ? nlohmann::json(x) : nlohmann::json(nullptr); };
  return {{"detector", s.detector},
          {"frames", s.frames},
          {"visible_frames", s.visible},
          {"invisible_frames", s.invisible},
          {"median_error_mm", num(s.median_error_mm)},
          {"p95_error_mm", num(s.p95_error_mm)},
          {"median_lateral_error_mm", num(s.median_lateral_error_mm)},
          {"p95_lateral_error_mm", num(s.p95_lateral_error_mm)},
          {"detection_rate", s.detection_rate},
          {"false_positive_rate", s.false_positive_rate},
          {"ms_per_frame", s.mean_ms}};
}

/// One detection and its time (ms); errors name the frame.
SpinousDetection timedDetect(perception::SpinousDetector& det, const std::filesystem::path& file, double& ms) {
  const cv::Mat img = readGrey(file);
  const auto t0 = std::chrono::steady_clock::now();
  try {
    const SpinousDetection d = det.detect(img);
    ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    return d;
  } catch (const std::exception& e) {
    throw std::runtime_error(file.string() + ": " + e.what());
  }
}

std::string csvNum(double x) {
  if (!std::isfinite(x)) return "";
  std::ostringstream o;
  o.precision(6);
  o << x;
  return o.str();
}

/// Runs `det` on every frame of the folder, writing one row per frame to `csv`.
DetectionStats evaluate(perception::SpinousDetector& det, const std::filesystem::path& dir,
                        const std::vector<Label>& labels, std::ostream& csv) {
  csv << "image,visible,true_u,true_v,detected,u,v,lateral_offset_mm,confidence,error_mm,ms\n";
  perception::DetectionEvaluator ev(det.geometry());
  for (const Label& l : labels) {
    double ms = 0.0;
    const SpinousDetection d = timedDetect(det, dir / l.image, ms);
    const double error_mm = ev.add(l.visible, l.u, l.v, d, ms);
    csv << l.image << ',' << (l.visible ? 1 : 0) << ',' << (l.visible ? csvNum(l.u) : "") << ','
        << (l.visible ? csvNum(l.v) : "") << ',' << (d.detected ? 1 : 0) << ',' << csvNum(d.u) << ',' << csvNum(d.v)
        << ',' << csvNum(d.lateral_offset_mm) << ',' << csvNum(d.confidence) << ',' << csvNum(error_mm) << ','
        << csvNum(ms) << '\n';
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
    std::string path;
    std::string model = perception::defaultDetectorModelPath().string();
    std::string detector = "network";
    int threads = 1;
  };
  auto opts = std::make_shared<Opts>();
  CLI::App* cmd = app.add_subcommand(
      "detect",
      "Spinous process in a B-mode frame (JSON), or in every frame of a synth-us folder: "
      "DIR/detections.csv and DIR/detect_metrics.json");
  cmd->add_option("path", opts->path, "Grey PNG frame (640x480, at most 4096 pixels a side), or a synth-us folder (labels.csv)")
      ->required();
  cmd->add_option("--model", opts->model, "ONNX heatmap model (settings: the .json beside it)")->capture_default_str();
  cmd->add_option("--detector", opts->detector, "network (the heatmap model) or classical (bone echo and shadow)")
      ->capture_default_str()
      ->check(CLI::IsMember({"network", "classical"}));
  cmd->add_option("--threads", opts->threads, "OpenCV threads (timings are per frame on this many)")
      ->capture_default_str()
      ->check(CLI::Range(1, 256));
  cmd->callback([opts, cmd, &ctx] {
    cv::setNumThreads(opts->threads);
    try {
      const bool network = opts->detector == "network";
      if (!network && cmd->count("--model") > 0)
        throw std::runtime_error("--model " + opts->model + ": the classical detector has no model (use --detector network)");
      std::unique_ptr<perception::SpinousDetector> det;
      if (network) det = std::make_unique<perception::HeatmapDetector>(opts->model);
      else det = std::make_unique<perception::ClassicalDetector>();
      const std::filesystem::path path = opts->path;
      if (!std::filesystem::exists(path)) throw std::runtime_error(path.string() + ": no such frame or folder");
      if (!std::filesystem::is_directory(path)) {
        double ms = 0.0;
        const SpinousDetection d = timedDetect(*det, path, ms);
        nlohmann::json j = detectionJson(d);
        j["image"] = opts->path;
        j["detector"] = det->name();
        if (network) j["model"] = opts->model;
        j["ms"] = ms;
        std::cout << j.dump(2) << "\n";
        return;
      }
      const std::vector<Label> labels = readLabels(path);
      const std::filesystem::path csv_file = path / "detections.csv", json_file = path / "detect_metrics.json";
      std::filesystem::remove(json_file);  // a failed run leaves no figures of an earlier one
      std::ofstream csv(csv_file);
      if (!csv) throw std::runtime_error(csv_file.string() + ": cannot write");
      const DetectionStats s = evaluate(*det, path, labels, csv);
      csv.close();
      if (!csv) throw std::runtime_error(csv_file.string() + ": write failed");
      nlohmann::json j = metricsJson(s);
      j["folder"] = path.string();
      if (network) j["model"] = opts->model;
      std::ofstream out(json_file);
      if (!out) throw std::runtime_error(json_file.string() + ": cannot write");
      out << j.dump(2) << "\n";
      out.close();
      if (!out) throw std::runtime_error(json_file.string() + ": write failed");

      std::printf("detect %s (%s): %d frames, %d with a visible spinous process\n", path.string().c_str(),
                  s.detector.c_str(), s.frames, s.visible);
      std::printf("  median_error_mm     %s\n", fmtNum(s.median_error_mm).c_str());
      std::printf("  p95_error_mm        %s\n", fmtNum(s.p95_error_mm).c_str());
      std::printf("  detection_rate      %s\n", fmtNum(s.detection_rate, "%.3f").c_str());
      std::printf("  false_positive_rate %s\n", fmtNum(s.false_positive_rate, "%.3f").c_str());
      std::printf("  ms_per_frame        %s\n", fmtNum(s.mean_ms).c_str());
      std::printf("wrote %s, %s\n", csv_file.string().c_str(), json_file.string().c_str());
    } catch (const std::exception& e) {
      printError(e.what());
      ctx.exit_code = kExitFailure;
    }
  });
}

}  // namespace sonospine::app
