// Frames compounded per second at 0.5 mm (640 x 480 frames): the incremental
// row/column stepping against the naive per-pixel 4x4 product, in one run; plus
// finishing (compounding + hole filling), the coronal projection and recording.
#include <benchmark/benchmark.h>

#include <filesystem>
#include <optional>
#include <random>
#include <unistd.h>

#include <Eigen/Geometry>

#include "sonospine/imaging/coronal_projector.hpp"
#include "sonospine/imaging/volume_reconstructor.hpp"
#include "sonospine/io/sequence_file.hpp"

using namespace sonospine::imaging;

namespace {

/// A 100 mm sweep, one frame per mm, the probe rocking by a few degrees.
const std::vector<TrackedFrame>& sweep() {
  static const std::vector<TrackedFrame> frames = [] {
    std::vector<TrackedFrame> out;
    std::mt19937 rng(1);
    for (int k = 0; k < 100; ++k) {
      TrackedFrame f;
      f.image = Image8(kImageWidth, kImageHeight);
      for (auto& p : f.image.pixels) p = static_cast<std::uint8_t>(rng() >> 24);
      Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
      m.block<3, 3>(0, 0) = (Eigen::AngleAxisd(0.05 * std::sin(k * 0.2), Eigen::Vector3d::UnitX()) *
                             Eigen::AngleAxisd(0.03 * std::cos(k * 0.3), Eigen::Vector3d::UnitY()))
                                .toRotationMatrix();
      m.block<3, 1>(0, 3) = Eigen::Vector3d(2.0 * std::sin(k * 0.1), 1.0 * k, 0.0);
      f.probe_to_tracker = m;
      out.push_back(std::move(f));
    }
    return out;
  }();
  return frames;
}

void insertFrames(benchmark::State& state, bool naive, Compounding comp) {
  const auto& frames = sweep();
  ReconstructionConfig cfg;
  cfg.compounding = comp;
  VolumeReconstructor rec(cfg, volumeGeometryFromFrames(frames, cfg));
  std::size_t k = 0;
  for (auto _ : state) {
    const TrackedFrame& f = frames[k++ % frames.size()];
    benchmark::DoNotOptimize(naive ? rec.addFrameNaive(f.image, f.probe_to_tracker)
                                   : rec.addFrame(f.image, f.probe_to_tracker));
  }
  state.SetItemsProcessed(static_cast<std::int64_t>(state.iterations()));  // frames/s
  state.counters["pixels_per_s"] =
      benchmark::Counter(static_cast<double>(state.iterations()) * kImageWidth * kImageHeight, benchmark::Counter::kIsRate);
}

void BM_InsertNaive4x4(benchmark::State& s) { insertFrames(s, true, Compounding::Mean); }
void BM_InsertIncrementalMean(benchmark::State& s) { insertFrames(s, false, Compounding::Mean); }
void BM_InsertIncrementalMax(benchmark::State& s) { insertFrames(s, false, Compounding::Max); }

void BM_FinishWithHoleFilling(benchmark::State& state) {
  const auto& frames = sweep();
  ReconstructionConfig cfg;
  VolumeReconstructor rec(cfg, volumeGeometryFromFrames(frames, cfg));
  for (const auto& f : frames) rec.addFrame(f.image, f.probe_to_tracker);
  std::size_t voxels = 0;
  for (auto _ : state) {
    const Volume v = rec.finish();
    voxels = v.voxelCount();
    benchmark::DoNotOptimize(v.voxels.data());
  }
  state.counters["voxels"] = static_cast<double>(voxels);
  state.counters["holes_filled"] = static_cast<double>(rec.holesFilled());
}

void BM_CoronalProjection(benchmark::State& state) {
  const auto& frames = sweep();
  const Volume v = reconstructVolume(frames, {}).volume;
  for (auto _ : state) benchmark::DoNotOptimize(projectCoronal(v).image.pixels.data());
  state.counters["voxels"] = static_cast<double>(v.voxelCount());
}

void BM_SequenceAppend(benchmark::State& state) {
  const auto path = std::filesystem::temp_directory_path() / ("sonospine_bench_" + std::to_string(::getpid()) + ".seq.mha");
  const auto& frames = sweep();
  {
    std::optional<sonospine::io::SequenceFileWriter> w;
    w.emplace(path);
    std::size_t k = 0;
    for (auto _ : state) {
      if (w->frameCount() >= 2000) {  // keep the file size bounded
        state.PauseTiming();
        w.reset();
        w.emplace(path);
        state.ResumeTiming();
      }
      w->append(frames[k++ % frames.size()]);
    }
  }
  std::filesystem::remove(path);
  state.SetItemsProcessed(static_cast<std::int64_t>(state.iterations()));
}

}  // namespace

BENCHMARK(BM_InsertNaive4x4)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_InsertIncrementalMean)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_InsertIncrementalMax)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_FinishWithHoleFilling)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_CoronalProjection)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_SequenceAppend)->Unit(benchmark::kMillisecond);
