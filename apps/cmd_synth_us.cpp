// sonospine synth-us: labelled B-mode frames of a subject for training and
// evaluating spinous-process detectors. Writes DIR/frame_NNNNN.png,
// DIR/labels.csv and DIR/synth.json (docs/ultrasound.md, "Labelled frames").
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <Eigen/Geometry>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <nlohmann/json.hpp>
#include <random>
#include <string>

#include "cli_checks.hpp"
#include "commands.hpp"
#include "sonospine/sim/ultrasound_simulator.hpp"

namespace sonospine::app {

namespace {

constexpr double kPi = 3.14159265358979323846;

// --resize WxH
std::string checkSize(const std::string& s) {
  int w = 0, h = 0;
  char x = 0;
  if (std::sscanf(s.c_str(), "%d%c%d", &w, &x, &h) == 3 && (x == 'x' || x == 'X') && w >= 8 && h >= 8 && w <= 640 &&
      h <= 480) {
    return {};
  }
  return "--resize must be WxH with 8 <= W <= 640 and 8 <= H <= 480, not '" + s + "'";
}

}  // namespace

void addSynthUsCommand(CLI::App& app, CommandContext& ctx) {
  struct Opts {
    std::string subject;
    std::string subject_file;
    int n = 100;
    unsigned long long seed = 1;
    std::string out;
    std::string resize;
  };
  auto opts = std::make_shared<Opts>();
  CLI::App* cmd = app.add_subcommand(
      "synth-us", "Labelled B-mode frames over a subject's spine (PNG + labels.csv with the true spinous-process pixel)");
  auto* by_name = cmd->add_option("--subject", opts->subject, "Built-in subject (see models/subjects)");
  auto* by_file = cmd->add_option("--subject-file", opts->subject_file, "Subject YAML file")->check(inputFile());
  by_name->excludes(by_file);
  cmd->add_option("--n", opts->n, "Number of frames")->capture_default_str()->check(CLI::Range(1, 1000000));
  cmd->add_option("--seed", opts->seed, "Seed of the pose sampling and the speckle")
      ->capture_default_str()
      ->check(wholeNumber(UINT64_MAX / 2 - 1));  // the speckle seed is 2 seed + 1
  cmd->add_option("--out", opts->out, "Output folder (created)")->required();
  cmd->add_option("--resize", opts->resize,
                  "Store the images resized to WxH (area interpolation, as the detectors do); labels stay in "
                  "640x480 pixels")
      ->check(CLI::Validator(checkSize, "WxH"));
  cmd->callback([opts, &ctx] {
    if (opts->subject.empty() == opts->subject_file.empty()) {
      printError("synth-us needs one of --subject NAME or --subject-file FILE");
      ctx.exit_code = kExitUsage;
      return;
    }
    try {
      const sim::Subject subject =
          opts->subject.empty() ? sim::loadSubject(opts->subject_file) : sim::builtinSubject(opts->subject);
      const sim::Anatomy anatomy(subject);
      const sim::UltrasoundSimulator us;
      const sim::UltrasoundConfig& cfg = us.config();
      sim::UltrasoundWorkspace ws(opts->seed * 2 + 1);
      std::mt19937_64 rng(opts->seed);

      int out_w = cfg.geometry.width_px, out_h = cfg.geometry.height_px;
      if (!opts->resize.empty()) std::sscanf(opts->resize.c_str(), "%d%*c%d", &out_w, &out_h);

      const std::filesystem::path dir = opts->out;
      std::filesystem::create_directories(dir);
      std::ofstream csv(dir / "labels.csv");
      if (!csv) throw std::runtime_error((dir / "labels.csv").string() + ": cannot write");
      csv << "image,subject,visible,u,v,lateral_mm,depth_mm,level,tip_u,tip_v,tip_elevation_mm,tip_in_slice,"
             "force_N,t_s,offset_mm,roll_deg,pitch_deg,coupling,incidence_cos,prominence_mm,p_x,p_y,p_z,q_w,q_x,q_y,q_z\n";

      const sim::ScanSampling ranges;
      int visible = 0;
      const auto start = std::chrono::steady_clock::now();
      for (int i = 0; i < opts->n; ++i) {
        const sim::ScanSample smp = sim::sampleScanPose(anatomy, rng, ranges);
        const sim::ProbePose& pose = smp.pose;
        const double force = smp.force_N, t = smp.t;
        const sim::UltrasoundFrame f = us.render(anatomy, pose.R_E, pose.p_E, t, force, ws);
        const sim::SpinousGroundTruth gt = us.groundTruth(anatomy, pose.R_E, pose.p_E, t, force);
        char name[32];
        std::snprintf(name, sizeof name, "frame_%05d.png", i);
        cv::Mat img = f.image;
        if (out_w != cfg.geometry.width_px || out_h != cfg.geometry.height_px)
          cv::resize(f.image, img, cv::Size(out_w, out_h), 0, 0, cv::INTER_AREA);
        if (!cv::imwrite((dir / name).string(), img)) throw std::runtime_error((dir / name).string() + ": cannot write");
        const Eigen::Quaterniond q(pose.R_E);
        visible += gt.visible ? 1 : 0;
        char row[640];
        std::snprintf(row, sizeof row,
                      "%s,%s,%d,%.3f,%.3f,%.4f,%.4f,%d,%.3f,%.3f,%.4f,%d,%.3f,%.4f,%.3f,%.3f,%.3f,%.4f,%.4f,%.3f,%.6f,%.6f,%.6f,"
                      "%.6f,%.6f,%.6f,%.6f\n",
                      name, subject.name.c_str(), gt.visible ? 1 : 0, gt.u, gt.v, gt.lateral_mm, gt.depth_mm, gt.level,
                      gt.tip_u, gt.tip_v, gt.tip_elevation_mm, gt.tip_in_slice ? 1 : 0, force, t, 1e3 * smp.offset_m,
                      smp.roll_rad * 180.0 / kPi, smp.pitch_rad * 180.0 / kPi, gt.coupling, gt.incidence_cos,
                      std::isfinite(gt.prominence_mm) ? gt.prominence_mm : 99.0, pose.p_E.x(), pose.p_E.y(), pose.p_E.z(),
                      q.w(), q.x(), q.y(), q.z());
        csv << row;
      }
      csv.close();
      const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();

      nlohmann::json meta;
      meta["subject"] = subject.name;
      meta["subject_source"] = subject.source;
      meta["frames"] = opts->n;
      meta["seed"] = opts->seed;
      meta["visible_frames"] = visible;
      meta["image_width"] = out_w;
      meta["image_height"] = out_h;
      meta["label_width"] = cfg.geometry.width_px;
      meta["label_height"] = cfg.geometry.height_px;
      meta["pixel_mm"] = cfg.geometry.pixel_mm;
      meta["centre_column"] = cfg.geometry.centre_column;
      meta["sampling"] = {{"below_l5_m", ranges.below_l5_m},     {"above_t1_m", ranges.above_t1_m},
                          {"max_offset_m", ranges.max_offset_m}, {"max_tilt_deg", ranges.max_tilt_deg},
                          {"force_N", {ranges.min_force_N, ranges.max_force_N}}};
      std::ofstream(dir / "synth.json") << meta.dump(2) << "\n";
      std::printf("synth-us: %d frames of %s (%d with a visible spinous process) in %s, %.1f s\n", opts->n,
                  subject.name.c_str(), visible, dir.string().c_str(), secs);
    } catch (const std::exception& e) {  // sim::SubjectError included
      printError(e.what());
      ctx.exit_code = kExitFailure;
    }
  });
}

}  // namespace sonospine::app
