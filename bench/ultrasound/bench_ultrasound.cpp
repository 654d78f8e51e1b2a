// B-mode frame time and spinous-process detection time, on one core
// (cv::setNumThreads(1)). Baselines in the same run: a frame without the PSF
// blur, one bone ray per two columns, and a naive renderer that casts one ray
// per pixel to decide the shadow (what the analytic row fill avoids).
#include <benchmark/benchmark.h>

#include <opencv2/core/utility.hpp>

#include <cmath>
#include <memory>
#include <random>

#include "sonospine/perception/spinous_detector.hpp"
#include "sonospine/sim/ultrasound_simulator.hpp"

namespace {

using namespace sonospine;

struct Scene {
  sim::Anatomy anatomy{sim::builtinSubject("subject-1")};
  sim::ProbePose pose;
  Scene() {
    // Over the T9 spinous process, 10 N, slightly tilted.
    const double y = anatomy.vertebrae()[8].spinous_tip.y();
    pose = sim::probePoseOnBack(anatomy, y, 0.004, 0.03, -0.02, 10.0, 0.0);
  }
};

const Scene& scene() {
  static const Scene s;
  return s;
}

void renderWith(benchmark::State& state, const sim::UltrasoundConfig& cfg) {
  cv::setNumThreads(1);
  const Scene& s = scene();
  const sim::UltrasoundSimulator us(cfg);
  sim::UltrasoundWorkspace ws(7);
  for (auto _ : state) {
    sim::UltrasoundFrame f = us.render(s.anatomy, s.pose.R_E, s.pose.p_E, 0.0, 10.0, ws);
    benchmark::DoNotOptimize(f.image.data);
  }
}

void BM_RenderFrame(benchmark::State& state) { renderWith(state, {}); }
BENCHMARK(BM_RenderFrame)->Unit(benchmark::kMillisecond);

void BM_RenderFrame_NoBlur(benchmark::State& state) {
  sim::UltrasoundConfig cfg;
  cfg.psf_blur = false;
  renderWith(state, cfg);
}
BENCHMARK(BM_RenderFrame_NoBlur)->Unit(benchmark::kMillisecond);

void BM_RenderFrame_RayPer2Columns(benchmark::State& state) {
  sim::UltrasoundConfig cfg;
  cfg.columns_per_ray = 2;
  renderWith(state, cfg);
}
BENCHMARK(BM_RenderFrame_RayPer2Columns)->Unit(benchmark::kMillisecond);

// Baseline: the shadow decided per pixel by its own ray (first bone between
// the face and the pixel), random Rayleigh speckle drawn per pixel, no blur.
void BM_RenderFrame_NaiveRayPerPixel(benchmark::State& state) {
  const Scene& s = scene();
  const sim::UltrasoundConfig cfg;
  std::mt19937_64 rng(7);
  std::normal_distribution<float> normal(0.0f, 1.0f);
  cv::Mat img(cfg.geometry.height_px, cfg.geometry.width_px, CV_8UC1);
  const Eigen::Vector3d dir = s.pose.R_E.col(2);
  const double px = 1e-3 * cfg.geometry.pixel_mm;
  for (auto _ : state) {
    for (int c = 0; c < cfg.geometry.width_px; ++c) {
      const Eigen::Vector3d o = s.pose.p_E + s.pose.R_E.col(0) * ((c - cfg.geometry.centre_column) * px);
      for (int r = 0; r < cfg.geometry.height_px; ++r) {
        const bool shadow = s.anatomy.raycastBone(o, dir, (r + 0.5) * px, 0.0).hit;
        const float a = normal(rng), b = normal(rng);
        const float speckle = std::sqrt(a * a + b * b);
        img.at<std::uint8_t>(r, c) = shadow ? 0 : static_cast<std::uint8_t>(std::min(255.0f, 60.0f * speckle));
      }
    }
    benchmark::DoNotOptimize(img.data);
  }
}
BENCHMARK(BM_RenderFrame_NaiveRayPerPixel)->Unit(benchmark::kMillisecond)->Iterations(3);

void BM_GroundTruth(benchmark::State& state) {
  const Scene& s = scene();
  const sim::UltrasoundSimulator us;
  for (auto _ : state) {
    sim::SpinousGroundTruth gt = us.groundTruth(s.anatomy, s.pose.R_E, s.pose.p_E, 0.0, 10.0);
    benchmark::DoNotOptimize(gt.u);
  }
}
BENCHMARK(BM_GroundTruth)->Unit(benchmark::kMillisecond);

cv::Mat frame() {
  const Scene& s = scene();
  const sim::UltrasoundSimulator us;
  sim::UltrasoundWorkspace ws(3);
  return us.render(s.anatomy, s.pose.R_E, s.pose.p_E, 0.0, 10.0, ws).image;
}

void BM_DetectHeatmap(benchmark::State& state) {
  cv::setNumThreads(1);
  const cv::Mat img = frame();
  std::unique_ptr<perception::HeatmapDetector> det;
  try {
    det = std::make_unique<perception::HeatmapDetector>(perception::defaultDetectorModelPath());
  } catch (const perception::DetectorError& e) {
    state.SkipWithError(e.what());
    return;
  }
  for (auto _ : state) {
    perception::SpinousDetection d = det->detect(img);
    benchmark::DoNotOptimize(d.u);
  }
}
BENCHMARK(BM_DetectHeatmap)->Unit(benchmark::kMillisecond);

void BM_DetectClassical(benchmark::State& state) {
  cv::setNumThreads(1);
  const cv::Mat img = frame();
  perception::ClassicalDetector det;
  for (auto _ : state) {
    perception::SpinousDetection d = det.detect(img);
    benchmark::DoNotOptimize(d.u);
  }
}
BENCHMARK(BM_DetectClassical)->Unit(benchmark::kMillisecond);

}  // namespace
