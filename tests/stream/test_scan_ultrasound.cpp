// sonospine scan --ultrasound igtl://127.0.0.1:PORT end to end: a sender
// written with OpenIGTLink's server API (igtl_test_server.hpp) serves frames
// with known pixels and probe poses; scan.seq.mha holds exactly those frames
// with those poses. When the sender stops mid-sweep, the safety supervisor's
// image watchdog ends the scan. Also: frames of another geometry are resampled
// onto the scanner's grid.
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>

#include "igtl_test_server.hpp"
#include "sonospine/io/sequence_file.hpp"
#include "sonospine/scan/received_ultrasound.hpp"

using namespace std::chrono_literals;

namespace {

using igtl_test::kH;
using igtl_test::kW;
using igtl_test::Sender;
using igtl_test::servedPixels;
using igtl_test::servedPose;
using igtl_test::servedTime;

int frameNumber(const sonospine::imaging::Image8& im) { return igtl_test::frameNumber(im.pixels); }

int runScan(int port, const std::filesystem::path& out) {
  const pid_t child = ::fork();
  if (child < 0) return -1;
  if (child == 0) {
    const std::string url = "igtl://127.0.0.1:" + std::to_string(port), o = out.string();
    ::execl(SONOSPINE_BIN, SONOSPINE_BIN, "scan", "--subject", "phantom", "--sweep-seconds", "2", "--detector", "classical",
            "--ultrasound", url.c_str(), "--out", o.c_str(), static_cast<char*>(nullptr));
    ::_exit(127);
  }
  int status = 0;
  ::waitpid(child, &status, 0);
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

nlohmann::json readJson(const std::filesystem::path& p) {
  std::ifstream f(p);
  return nlohmann::json::parse(f);
}

std::filesystem::path outDir(const std::string& name) {
  return std::filesystem::temp_directory_path() / ("sonospine_us_" + name + "_" + std::to_string(::getpid()));
}

}  // namespace

TEST(ScanUltrasound, RecordsTheServedFramesWithTheServedPoses) {
  const std::filesystem::path out = outDir("served");
  Sender sender;
  ASSERT_EQ(runScan(sender.port(), out), 0) << "sonospine scan failed";
  const sonospine::io::SequenceReadResult seq = sonospine::io::readSequenceFile(out / "scan.seq.mha");
  const nlohmann::json summary = readJson(out / "summary.json");
  ASSERT_GE(seq.frames.size(), 15u) << "a 2 s sweep at 10 fps";
  EXPECT_EQ(seq.skipped(), 0u);
  EXPECT_EQ(summary["frames"].get<int>(), static_cast<int>(seq.frames.size()));
  EXPECT_EQ(summary["ultrasound"]["frames_recorded"].get<int>(), static_cast<int>(seq.frames.size()));
  EXPECT_EQ(summary["ultrasound"]["messages_bad"].get<int>(), 0);
  EXPECT_FALSE(summary["safety"]["aborted"].get<bool>());
  int previous = 0;
  for (std::size_t i = 0; i < seq.frames.size(); ++i) {
    SCOPED_TRACE(i);
    const sonospine::imaging::TrackedFrame& f = seq.frames[i];
    ASSERT_EQ(f.image.width, kW);
    ASSERT_EQ(f.image.height, kH);
    const int n = frameNumber(f.image);
    EXPECT_GT(n, previous) << "frames in the order served, each once";
    previous = n;
    EXPECT_TRUE(f.image.pixels == servedPixels(n)) << "pixels of served frame " << n;
    const Eigen::Matrix4d want = servedPose(n);
    EXPECT_LT((f.probe_to_tracker - want).cwiseAbs().maxCoeff(), 1e-3) << "ProbeToTracker (mm) of frame " << n << "\n"
                                                                        << f.probe_to_tracker;
    ASSERT_TRUE(f.fields.count("PoseSource"));
    EXPECT_EQ(f.fields.at("PoseSource"), "ProbeToReference");
    ASSERT_TRUE(f.fields.count("SourceTimestamp"));
    EXPECT_NEAR(std::stod(f.fields.at("SourceTimestamp")), servedTime(n), 1e-5);
  }
  // The volume was reconstructed from them.
  EXPECT_TRUE(std::filesystem::exists(out / "volume.nrrd"));
  std::filesystem::remove_all(out);
}

TEST(ScanUltrasound, FramesStoppingMidSweepTripTheImageWatchdog) {
  const std::filesystem::path out = outDir("stop");
  const std::filesystem::path seq = out / "scan.seq.mha";
  // Stop serving (and drop the connection) once five frames are in the sequence file.
  Sender sender([&] {
    try {
      return std::filesystem::exists(seq) && sonospine::io::readSequenceFile(seq).frames.size() >= 5;
    } catch (const std::exception&) {
      return false;  // being written
    }
  });
  EXPECT_EQ(runScan(sender.port(), out), 3) << "the scan must end as aborted (exit code 3)";
  EXPECT_TRUE(sender.stoppedEarly());
  const nlohmann::json summary = readJson(out / "summary.json");
  EXPECT_TRUE(summary["safety"]["aborted"].get<bool>());
  bool image_fault = false;
  for (const auto& e : summary["safety"]["events"]) {
    if (e["cause"].get<std::string>().find("images: no usable frame") != std::string::npos) image_fault = true;
  }
  EXPECT_TRUE(image_fault) << summary["safety"]["events"].dump(1);
  EXPECT_GE(summary["ultrasound"]["disconnects"].get<int>(), 1);
  EXPECT_GE(summary["ultrasound"]["periods_without_frame"].get<int>(), 3);
  const int frames = summary["frames"].get<int>();
  EXPECT_GE(frames, 5);
  EXPECT_LT(frames, 15);
  std::filesystem::remove_all(out);
}

TEST(ScanUltrasound, OtherGeometryIsResampledOntoTheScannerGrid) {
  // 320 x 240 at 0.25 mm covers the same 80 x 60 mm: pixel (c, r) lands on (2c, 2r) of the scanner's grid.
  sonospine::stream::ReceivedFrame f;
  f.width = 320;
  f.height = 240;
  f.spacing_x_mm = f.spacing_y_mm = 0.25;
  f.pixels.assign(320 * 240, 0);
  for (int r = 0; r < 240; ++r)
    for (int c = 0; c < 320; ++c) f.pixels[static_cast<std::size_t>(r * 320 + c)] = static_cast<std::uint8_t>((c + r) % 200);
  EXPECT_FALSE(sonospine::scan::onScannerGrid(f));
  const sonospine::imaging::Image8 im = sonospine::scan::toScannerImage(f);
  ASSERT_EQ(im.width, 640);
  ASSERT_EQ(im.height, 480);
  for (int r = 0; r < 239; r += 17)
    for (int c = 0; c < 319; c += 13) EXPECT_EQ(im.at(2 * c, 2 * r), (c + r) % 200) << c << "," << r;
  // A narrower frame (40 mm wide) centred on the centre line: black beyond its edges.
  f.width = 160;
  f.pixels.assign(160 * 240, 99);
  const sonospine::imaging::Image8 narrow = sonospine::scan::toScannerImage(f);
  EXPECT_EQ(narrow.at(320, 100), 99);
  EXPECT_EQ(narrow.at(320 - 158, 100), 99);
  EXPECT_EQ(narrow.at(320 + 158, 100), 99);
  EXPECT_EQ(narrow.at(320 - 170, 100), 0);
  EXPECT_EQ(narrow.at(320 + 170, 100), 0);
  // Already on the grid: the pixels unchanged.
  f.width = 640;
  f.height = 480;
  f.spacing_x_mm = f.spacing_y_mm = 0.125;
  f.pixels = servedPixels(7);
  EXPECT_TRUE(sonospine::scan::toScannerImage(f).pixels == f.pixels);
}
