// Planning from a point cloud file: the twin's simulated depth cloud written
// to PCD and PLY in the camera frame, loaded back and planned with the same
// camera pose, gives the path planPathOnTwin finds on an identical twin; bad
// files and poses fail with messages that name the file and what was expected.
#include <gtest/gtest.h>

#include <unistd.h>

#include <filesystem>
#include <functional>
#include <fstream>
#include <memory>

#include "sonospine/scan/cloud_input.hpp"
#include "sonospine/scan/twin_scan_io.hpp"
#include "sonospine/sim/subject.hpp"

using namespace sonospine;
using namespace sonospine::scan;

namespace {

std::filesystem::path tempDir() {
  const std::filesystem::path d = std::filesystem::temp_directory_path() / ("sonospine_cloud_" + std::to_string(::getpid()));
  std::filesystem::create_directories(d);
  return d;
}

std::unique_ptr<sim::Twin> makeTwin(std::shared_ptr<const sim::Anatomy> anatomy) {
  sim::TwinConfig tc;
  tc.seed = 7;
  return std::make_unique<sim::Twin>(tc, anatomy);
}

std::string errorOf(const std::function<void()>& f) {
  try {
    f();
  } catch (const std::exception& e) {
    return e.what();
  }
  return "(no error)";
}

}  // namespace

TEST(CloudInput, PlanningFromPcdAndPlyFilesMatchesPlanningOnTheTwin) {
  auto anatomy = std::make_shared<const sim::Anatomy>(sim::builtinSubject("subject-1"));
  // Reference: the twin's own planning (its camera, its cloud).
  auto twin_a = makeTwin(anatomy);
  const ScanPath reference = planPathOnTwin(*twin_a);

  // The same capture on an identical twin, written in the camera frame.
  auto twin_b = makeTwin(anatomy);
  const sim::DepthCameraConfig camera = planningCamera(*twin_b);
  const sim::PointCloud cloud = twin_b->captureDepth(camera);
  const CameraPose pose = cameraPoseOf(camera);
  const std::vector<Eigen::Vector3d> cam_pts = toCamera(cloud.points, pose);
  for (const auto& p : cam_pts) ASSERT_GT(p.z(), 0.1);  // in front of the camera: a real camera-frame cloud

  const auto dir = tempDir();
  for (const char* name : {"back.pcd", "back.ply"}) {
    SCOPED_TRACE(name);
    const auto file = dir / name;
    saveCloud(file, cam_pts);
    const std::vector<Eigen::Vector3d> loaded = loadCloud(file);
    ASSERT_EQ(loaded.size(), cam_pts.size());
    for (std::size_t i = 0; i < loaded.size(); i += 97) EXPECT_NEAR((loaded[i] - cam_pts[i]).norm(), 0.0, 1e-6);

    // The pose as it would be typed on the command line.
    const Eigen::Quaterniond q(pose.R);
    char spec[256];
    std::snprintf(spec, sizeof spec, "%.9f,%.9f,%.9f,%.12f,%.12f,%.12f,%.12f", pose.t.x(), pose.t.y(), pose.t.z(), q.w(), q.x(),
                  q.y(), q.z());
    const CameraPose parsed = parseCameraPose(spec);
    EXPECT_LT((parsed.R - pose.R).cwiseAbs().maxCoeff(), 1e-9);

    const ScanPath path = planPathFromCloud(toBase(loaded, parsed), parsed.t, pathRangeFromAnatomy(*anatomy));
    ASSERT_EQ(path.stations().size(), reference.stations().size());
    double worst_p = 0, worst_n = 0;
    for (std::size_t i = 0; i < path.stations().size(); ++i) {
      worst_p = std::max(worst_p, (path.stations()[i].point - reference.stations()[i].point).norm());
      worst_n = std::max(worst_n, (path.stations()[i].normal_out - reference.stations()[i].normal_out).norm());
    }
    std::cerr << name << ": " << path.stations().size() << " stations, largest distance to the twin's path " << worst_p
              << " m, largest normal difference " << worst_n << "\n";
    EXPECT_LT(worst_p, 1e-4) << "largest station distance (m)";
    EXPECT_LT(worst_n, 1e-3) << "largest normal difference";
  }
  std::filesystem::remove_all(dir);
}

TEST(CloudInput, CameraPoseFromMatrixAndJsonFiles) {
  const auto dir = tempDir();
  const Eigen::Matrix3d R = Eigen::AngleAxisd(0.3, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  const Eigen::Vector3d t(0.4, -0.1, 0.9);
  {
    std::ofstream f(dir / "pose.txt");
    for (int r = 0; r < 3; ++r) f << R(r, 0) << ' ' << R(r, 1) << ' ' << R(r, 2) << ' ' << t(r) << '\n';
    f << "0 0 0 1\n";
  }
  const CameraPose a = parseCameraPose((dir / "pose.txt").string());
  EXPECT_LT((a.R - R).cwiseAbs().maxCoeff(), 1e-5);
  EXPECT_LT((a.t - t).norm(), 1e-9);
  const Eigen::Quaterniond q(R);
  {
    std::ofstream f(dir / "pose.json");
    f << "{\"position\": [" << t.x() << ", " << t.y() << ", " << t.z() << "], \"quaternion_wxyz\": [" << q.w() << ", " << q.x()
      << ", " << q.y() << ", " << q.z() << "]}";
  }
  const CameraPose b = parseCameraPose((dir / "pose.json").string());
  EXPECT_LT((b.R - R).cwiseAbs().maxCoeff(), 1e-5);
  // A point maps the same way through both.
  const Eigen::Vector3d p(0.01, 0.02, 0.6);
  EXPECT_LT((toBase({p}, b)[0] - (R * p + t)).norm(), 1e-5);
  std::filesystem::remove_all(dir);
}

TEST(CloudInput, BadFilesAndPosesGiveClearErrors) {
  const auto dir = tempDir();
  EXPECT_NE(errorOf([&] { loadCloud(dir / "missing.pcd"); }).find("no such file"), std::string::npos);
  {
    std::ofstream(dir / "back.xyz") << "1 2 3\n";
  }
  EXPECT_NE(errorOf([&] { loadCloud(dir / "back.xyz"); }).find("expected .pcd or .ply"), std::string::npos);
  {
    std::ofstream(dir / "garbage.pcd") << "this is not a point cloud\n";
  }
  const std::string garbage = errorOf([&] { loadCloud(dir / "garbage.pcd"); });
  EXPECT_NE(garbage.find("garbage.pcd"), std::string::npos) << garbage;
  EXPECT_NE(garbage.find("not a PCD point cloud"), std::string::npos) << garbage;
  {
    std::ofstream(dir / "truncated.ply") << "ply\nformat ascii 1.0\nelement vertex 5\nproperty float x\nproperty float y\n"
                                            "property float z\nend_header\n0 0 1\n";
  }
  const std::string truncated = errorOf([&] { loadCloud(dir / "truncated.ply"); });
  EXPECT_NE(truncated.find("truncated.ply: PCL cannot read it as PLY"), std::string::npos) << truncated;
  {
    std::ofstream(dir / "noz.pcd") << "VERSION .7\nFIELDS x y\nSIZE 4 4\nTYPE F F\nCOUNT 1 1\nWIDTH 1\nHEIGHT 1\n"
                                       "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 1\nDATA ascii\n0.1 0.2\n";
  }
  const std::string noz = errorOf([&] { loadCloud(dir / "noz.pcd"); });
  EXPECT_NE(noz.find("z: field missing"), std::string::npos) << noz;
  saveCloud(dir / "mm.pcd", {{10.0, 20.0, 650.0}, {11.0, 20.0, 651.0}});
  EXPECT_NE(errorOf([&] { loadCloud(dir / "mm.pcd"); }).find("looks like millimetres"), std::string::npos);
  saveCloud(dir / "behind.ply", {{0.0, 0.0, -0.5}, {0.0, 0.0, 0.0}});
  EXPECT_NE(errorOf([&] { loadCloud(dir / "behind.ply"); }).find("no finite point in front of the camera"), std::string::npos);

  EXPECT_NE(errorOf([] { parseCameraPose("0.4,0,0.9,1,0,0"); }).find("expected 7 numbers"), std::string::npos);
  EXPECT_NE(errorOf([] { parseCameraPose("0.4,0,0.9,2,0,0,0"); }).find("unit length"), std::string::npos);
  EXPECT_NE(errorOf([] { parseCameraPose("0.4,0,0.9,1,0,x,0"); }).find("not a finite number"), std::string::npos);
  EXPECT_NE(errorOf([] { parseCameraPose("nowhere.json"); }).find("neither"), std::string::npos);
  {
    std::ofstream(dir / "bad.txt") << "1 0 0 0\n0 1 0 0\n0 0 2 0\n0 0 0 1\n";
  }
  EXPECT_NE(errorOf([&] { parseCameraPose((dir / "bad.txt").string()); }).find("must be a rotation"), std::string::npos);
  std::filesystem::remove_all(dir);
}
