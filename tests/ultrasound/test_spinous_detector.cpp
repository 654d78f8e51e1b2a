// Spinous-process detectors: the ONNX model contract (clear errors for missing
// or malformed files and wrong shapes, coordinates of the heatmap) and the
// accuracy of the trained network and the classical detector on frames of
// subjects and seeds not used for training.
#include <gtest/gtest.h>

#include <cmath>

#include <opencv2/imgproc.hpp>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <random>
#include <string>

#include "onnx_writer.hpp"
#include "sonospine/perception/spinous_detector.hpp"
#include "sonospine/sim/ultrasound_simulator.hpp"

namespace {

using namespace sonospine;
using perception::DetectorError;
using perception::HeatmapDetector;

namespace fs = std::filesystem;

fs::path tempDir() {
  const fs::path d = fs::temp_directory_path() / ("sonospine_test_detector_" + std::to_string(::getpid()));
  fs::create_directories(d);
  return d;
}

/// Runs f and returns the DetectorError message (fails when nothing or something else is thrown).
template <typename F>
std::string errorOf(F&& f) {
  try {
    f();
  } catch (const DetectorError& e) {
    return e.what();
  }
  ADD_FAILURE() << "no DetectorError";
  return {};
}

TEST(HeatmapDetector, MissingModelFile) {
  const fs::path f = tempDir() / "absent.onnx";
  const std::string msg = errorOf([&] { HeatmapDetector d(f); });
  EXPECT_NE(msg.find(f.string()), std::string::npos) << msg;
  EXPECT_NE(msg.find("no such model file"), std::string::npos) << msg;
}

TEST(HeatmapDetector, MalformedModelFile) {
  const fs::path f = tempDir() / "garbage.onnx";
  {
    std::ofstream out(f, std::ios::binary);
    out << "this is not a protobuf\xff\xff\xff\xff\xff\xff\xff\xff\xff\xff\xff";
  }
  const std::string msg = errorOf([&] { HeatmapDetector d(f); });
  EXPECT_EQ(msg.rfind(f.string() + ": ", 0), 0u) << msg;
  EXPECT_NE(msg.find("not a valid ONNX model"), std::string::npos) << msg;

  const fs::path empty = tempDir() / "empty.onnx";
  std::ofstream(empty).close();
  EXPECT_NE(errorOf([&] { HeatmapDetector d(empty); }).find("empty file"), std::string::npos);
}

/// A model y = x + w whose initializer w (as a TensorProto: dims, FLOAT, name,
/// then `data`) may hold fewer values than its dims say.
void writeAddModel(const fs::path& file, const test::Proto& w_data, bool as_constant_node) {
  test::Proto w;
  for (int d : {1, 1, 8, 8}) w.varint(1, static_cast<std::uint64_t>(d));
  w.varint(2, 1).bytes(8, "w");
  const std::string tensor = w.str() + w_data.str();
  test::Proto graph;
  if (as_constant_node) {
    test::Proto attr;
    attr.bytes(1, "value").bytes(5, tensor).varint(20, 4);  // type TENSOR
    test::Proto constant;
    constant.bytes(2, "w").bytes(3, "c0").bytes(4, "Constant").message(5, attr);
    graph.message(1, constant);
  }
  test::Proto add;
  add.bytes(1, "x").bytes(1, "w").bytes(2, "y").bytes(3, "n0").bytes(4, "Add");
  graph.message(1, add).bytes(2, "g");
  if (!as_constant_node) graph.bytes(5, tensor);
  graph.message(11, test::tensorValue("x", {1, 1, 8, 8})).message(12, test::tensorValue("y", {1, 1, 8, 8}));
  test::Proto opset;
  opset.bytes(1, "").varint(2, 11);
  test::Proto model;
  model.varint(1, 7).bytes(2, "sonospine-test").message(7, graph).message(8, opset);
  std::ofstream(file, std::ios::binary) << model.str();
}

TEST(HeatmapDetector, TensorsShorterThanTheirDimsAreRefusedBeforeOpenCvReadsThem) {
  // OpenCV's importer copies dims x element size bytes from the tensor's data,
  // past its end when the data is short (found by fuzz_onnx_model).
  for (bool constant : {false, true}) {
    SCOPED_TRACE(constant ? "Constant node" : "initializer");
    const fs::path f = tempDir() / "short_tensor.onnx";
    test::Proto raw;
    raw.bytes(9, std::string(8, '\0'));  // 2 floats, the dims need 64
    writeAddModel(f, raw, constant);
    const std::string msg = errorOf([&] { HeatmapDetector d(f); });
    EXPECT_NE(msg.find("not a valid ONNX model"), std::string::npos) << msg;
    EXPECT_NE(msg.find("raw data holds 8 bytes, its dims need 256"), std::string::npos) << msg;

    test::Proto floats;
    floats.bytes(4, std::string(12, '\0'));  // packed float_data: 3 values
    writeAddModel(f, floats, constant);
    EXPECT_NE(errorOf([&] { HeatmapDetector d(f); }).find("holds 3 values, its dims need 64"), std::string::npos);

    test::Proto whole;
    whole.bytes(9, std::string(256, '\0'));
    writeAddModel(f, whole, constant);
    try {  // the tensor check passes; the model may still fail the output contract
      HeatmapDetector d(f);
    } catch (const DetectorError& e) {
      EXPECT_EQ(std::string(e.what()).find("tensor"), std::string::npos) << e.what();
    }
  }
}

TEST(HeatmapDetector, WrongInputShape) {
  const fs::path f = tempDir() / "rgb.onnx";
  test::writeOnnx(f, "Identity", {1, 3, 96, 128}, {1, 3, 96, 128});
  const std::string msg = errorOf([&] { HeatmapDetector d(f); });
  EXPECT_NE(msg.find(f.string()), std::string::npos) << msg;
  EXPECT_NE(msg.find("must be 1x1xHxW"), std::string::npos) << msg;
  EXPECT_NE(msg.find("1x3x96x128"), std::string::npos) << msg;

  const fs::path g = tempDir() / "flat_input.onnx";
  test::writeOnnx(g, "Identity", {1, 12288}, {1, 12288});
  EXPECT_NE(errorOf([&] { HeatmapDetector d(g); }).find("must be 1x1xHxW"), std::string::npos);
}

TEST(HeatmapDetector, WrongOutputShape) {
  const fs::path f = tempDir() / "flatten.onnx";
  test::writeOnnx(f, "Flatten", {1, 1, 96, 128}, {1, 12288}, {{"axis", 1}});
  const std::string msg = errorOf([&] { HeatmapDetector d(f); });
  EXPECT_NE(msg.find("output must be a 1x1xhxw heatmap"), std::string::npos) << msg;
}

TEST(HeatmapDetector, SettingsThatDisagreeWithTheModel) {
  const fs::path dir = tempDir() / "settings";
  fs::create_directories(dir);
  const fs::path f = dir / "identity.onnx";
  test::writeOnnx(f, "Identity", {1, 1, 96, 128}, {1, 1, 96, 128});
  std::ofstream(dir / "identity.json") << R"({"input_width": 160, "input_height": 120})";
  const std::string msg = errorOf([&] { HeatmapDetector d(f); });
  EXPECT_NE(msg.find("128x96"), std::string::npos) << msg;
  EXPECT_NE(msg.find("160x120"), std::string::npos) << msg;

  std::ofstream(dir / "identity.json") << "{ not json";
  EXPECT_NE(errorOf([&] { HeatmapDetector d(f); }).find("malformed detector settings"), std::string::npos);

  // A model that leaves the size free takes it from the settings.
  const fs::path free = dir / "free.onnx";
  test::writeOnnx(free, "Identity", {-1, 1, -1, -1}, {-1, 1, -1, -1});
  EXPECT_NE(errorOf([&] { HeatmapDetector d(free); }).find("leaves its input size free"), std::string::npos);
  std::ofstream(dir / "free.json") << R"({"input_width": 64, "input_height": 48, "threshold": 0.25})";
  HeatmapDetector d(free);
  EXPECT_EQ(d.inputWidth(), 64);
  EXPECT_EQ(d.inputHeight(), 48);
  EXPECT_DOUBLE_EQ(d.threshold(), 0.25);
}

TEST(HeatmapDetector, HeatmapCoordinatesMapToTheFrame) {
  // An identity "network": the heatmap is the resized frame, so the detection
  // is the brightest spot, sub-cell refined.
  const fs::path f = tempDir() / "identity_map.onnx";
  test::writeOnnx(f, "Identity", {1, 1, 96, 128}, {1, 1, 96, 128});
  HeatmapDetector d(f);
  EXPECT_EQ(d.heatmapWidth(), 128);
  EXPECT_EQ(d.heatmapHeight(), 96);
  for (const cv::Point2d spot : {cv::Point2d(203.0, 151.0), cv::Point2d(452.5, 47.0), cv::Point2d(320.0, 400.0)}) {
    cv::Mat img = cv::Mat::zeros(480, 640, CV_8UC1);
    cv::circle(img, cv::Point(cvRound(spot.x), cvRound(spot.y)), 12, cv::Scalar(255), cv::FILLED);
    cv::GaussianBlur(img, img, cv::Size(0, 0), 8.0);
    const perception::SpinousDetection det = d.detect(img);
    EXPECT_NEAR(det.u, spot.x, 2.5);
    EXPECT_NEAR(det.v, spot.y, 2.5);
    EXPECT_NEAR(det.lateral_offset_mm, (det.u - 320.0) * 0.125, 1e-12);
    EXPECT_NEAR(det.depth_mm, det.v * 0.125, 1e-12);
    EXPECT_GT(det.confidence, 0.5);
  }
  // Frames of another size or type are refused.
  EXPECT_NE(errorOf([&] { d.detect(cv::Mat::zeros(240, 320, CV_8UC1)); }).find("expected 640x480"), std::string::npos);
  EXPECT_NE(errorOf([&] { d.detect(cv::Mat::zeros(480, 640, CV_8UC3)); }).find("CV_8UC1"), std::string::npos);
  perception::ClassicalDetector classical;
  EXPECT_THROW(classical.detect(cv::Mat::zeros(480, 641, CV_8UC1)), DetectorError);
}

TEST(HeatmapDetector, CommittedModelFollowsTheContract) {
  HeatmapDetector d(perception::defaultDetectorModelPath());
  EXPECT_EQ(d.inputWidth(), 128);
  EXPECT_EQ(d.inputHeight(), 96);
  EXPECT_GT(d.threshold(), 0.0);
  EXPECT_LT(d.threshold(), 1.0);
  EXPECT_LT(fs::file_size(perception::defaultDetectorModelPath()), 5u << 20);
  const perception::SpinousDetection blank = d.detect(cv::Mat::zeros(480, 640, CV_8UC1));
  EXPECT_FALSE(blank.detected) << "an uncoupled (black) frame shows no spinous process";
}

// Accuracy on subjects and seeds the network was not trained on
// (training/train_detector.sh trains on phantom, subject-1, -2, -3, -5).
TEST(SpinousDetectors, AccuracyOnHeldOutSubjects) {
  const sim::UltrasoundSimulator us;
  HeatmapDetector net(perception::defaultDetectorModelPath());
  perception::ClassicalDetector classical;
  perception::DetectionEvaluator ev_net, ev_classical;
  const int per_subject = 150;
  for (const auto& [name, seed] : {std::pair<std::string, unsigned>{"subject-4", 7001u}, {"subject-6", 7002u}}) {
    const sim::Anatomy anatomy(sim::builtinSubject(name));
    std::mt19937_64 rng(seed);
    sim::UltrasoundWorkspace ws(seed + 100);
    for (int i = 0; i < per_subject; ++i) {
      const sim::ScanSample s = sim::sampleScanPose(anatomy, rng);
      const cv::Mat img = us.render(anatomy, s.pose.R_E, s.pose.p_E, s.t, s.force_N, ws).image;
      const sim::SpinousGroundTruth gt = us.groundTruth(anatomy, s.pose.R_E, s.pose.p_E, s.t, s.force_N);
      for (auto* pair : {&ev_net, &ev_classical}) {
        perception::SpinousDetector& det = pair == &ev_net ? static_cast<perception::SpinousDetector&>(net)
                                                           : static_cast<perception::SpinousDetector&>(classical);
        const auto t0 = std::chrono::steady_clock::now();
        const perception::SpinousDetection d = det.detect(img);
        const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
        pair->add(gt.visible, gt.u, gt.v, d, ms);
      }
    }
  }
  const perception::DetectionStats a = ev_net.stats("heatmap"), b = ev_classical.stats("classical");
  std::printf("held-out subject-4 + subject-6, %d frames (%d visible)\n", a.frames, a.visible);
  std::printf("%-10s %8s %8s %8s %10s %8s %8s\n", "detector", "median", "p95", "lat.med", "detection", "false+", "ms");
  for (const auto& s : {a, b}) {
    std::printf("%-10s %6.2fmm %6.2fmm %6.2fmm %9.1f%% %7.1f%% %8.2f\n", s.detector.c_str(), s.median_error_mm,
                s.p95_error_mm, s.median_lateral_error_mm, 100 * s.detection_rate, 100 * s.false_positive_rate,
                s.mean_ms);
  }
  ASSERT_GT(a.visible, 60);
  ASSERT_GT(a.invisible, 40);
  // Targets for the network: median < 1 mm, p95 < 3 mm, detection > 95 %,
  // false positives < 5 %; the bounds here leave room for sampling noise.
  EXPECT_LT(a.median_error_mm, 1.2);
  EXPECT_LT(a.p95_error_mm, 4.0);
  EXPECT_GT(a.detection_rate, 0.88);
  EXPECT_LT(a.false_positive_rate, 0.10);
  // The classical baseline.
  EXPECT_LT(b.median_error_mm, 1.5);
  EXPECT_GT(b.detection_rate, 0.6);
  EXPECT_LT(b.false_positive_rate, 0.25);
}

}  // namespace

TEST(DetectionEvaluator, CountsFramesAndReturnsEachFramesError) {
  perception::DetectionEvaluator ev;  // 0.125 mm per pixel
  perception::SpinousDetection hit;
  hit.detected = true;
  hit.u = 323.0;
  hit.v = 104.0;
  EXPECT_DOUBLE_EQ(ev.add(true, 320.0, 100.0, hit, 1.0), 5.0 * 0.125);  // 3-4-5 pixels
  perception::SpinousDetection miss = hit;
  miss.detected = false;
  EXPECT_TRUE(std::isnan(ev.add(true, 320.0, 100.0, miss, 3.0)));   // visible, not detected
  EXPECT_TRUE(std::isnan(ev.add(false, 0.0, 0.0, hit, 2.0)));       // a false positive
  EXPECT_TRUE(std::isnan(ev.add(false, 0.0, 0.0, miss, 2.0)));
  const perception::DetectionStats s = ev.stats("x");
  EXPECT_EQ(s.frames, 4);
  EXPECT_DOUBLE_EQ(s.detection_rate, 0.5);
  EXPECT_DOUBLE_EQ(s.false_positive_rate, 0.5);
  EXPECT_DOUBLE_EQ(s.median_error_mm, 0.625);
  EXPECT_DOUBLE_EQ(s.median_lateral_error_mm, 3.0 * 0.125);
  EXPECT_DOUBLE_EQ(s.mean_ms, 2.0);
}
