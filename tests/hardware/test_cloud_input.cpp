// Planning from a point cloud file: the twin's simulated depth cloud written
// to PCD and PLY in the camera frame, loaded back and planned with the same
// camera pose, gives the path planPathOnTwin finds on an identical twin; bad
// files and poses fail with messages that name the file and what was expected.
#include <gtest/gtest.h>
#include <pcl/io/pcd_io.h>
#include <pcl/io/ply_io.h>
#include <pcl/point_types.h>

#include <unistd.h>

#include <cstring>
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
  EXPECT_NE(truncated.find("truncated.ply: line 3: element vertex 5: the elements up to the vertices need at least 30 bytes"),
            std::string::npos)
      << truncated;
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
  EXPECT_NE(errorOf([] { parseCameraPose("1e308,0,0.75,0,0.7071068,0.7071068,0"); }).find("is not within 10 m of the robot base"),
            std::string::npos);
  {
    std::ofstream(dir / "bad.txt") << "1 0 0 0\n0 1 0 0\n0 0 2 0\n0 0 0 1\n";
  }
  EXPECT_NE(errorOf([&] { parseCameraPose((dir / "bad.txt").string()); }).find("must be a rotation"), std::string::npos);
  {
    std::ofstream(dir / "far.txt") << "1 0 0 0\n0 1 0 0\n0 0 1 -25\n0 0 0 1\n";
  }
  EXPECT_NE(errorOf([&] { parseCameraPose((dir / "far.txt").string()); }).find("position 0,0,-25 m is not within 10 m"),
            std::string::npos);
  {
    // Entries whose products overflow: R^T R would hold inf - inf = NaN.
    std::ofstream(dir / "huge.txt") << "1e200 1e200 0 0\n-1e200 1e200 0 0\n0 0 1 0\n0 0 0 1\n";
  }
  EXPECT_NE(errorOf([&] { parseCameraPose((dir / "huge.txt").string()); }).find("must be a rotation"), std::string::npos);
  std::filesystem::remove_all(dir);
}

namespace {

std::string bytesOf(const std::vector<float>& v) {
  std::string b(v.size() * sizeof(float), '\0');
  std::memcpy(b.data(), v.data(), b.size());
  return b;
}

template <typename T>
void appendLittle(std::string& out, T v) {
  char b[sizeof v];
  std::memcpy(b, &v, sizeof v);
  out.append(b, sizeof v);
}

template <typename T>
void appendBig(std::string& out, T v) {
  char b[sizeof v];
  std::memcpy(b, &v, sizeof v);
  for (std::size_t i = sizeof v; i-- > 0;) out.push_back(b[i]);
}

const std::vector<Eigen::Vector3d> kPoints = {{0.01, -0.02, 0.61}, {0.03, 0.04, 0.62}, {-0.05, 0.06, 0.63}};

void expectPoints(const std::vector<Eigen::Vector3d>& got, double tol) {
  ASSERT_EQ(got.size(), kPoints.size());
  for (std::size_t i = 0; i < got.size(); ++i) EXPECT_LT((got[i] - kPoints[i]).norm(), tol) << "point " << i;
}

}  // namespace

TEST(CloudInput, ReadsEveryPcdEncodingWithFloatDoubleAndIntegerFields) {
  const std::string head = "VERSION 0.7\nFIELDS x y z intensity\nSIZE 8 8 8 1\nTYPE F F F U\nCOUNT 1 1 1 1\nWIDTH 3\nHEIGHT 1\n"
                           "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 3\n";
  // binary: doubles and a uint8 per point.
  std::string binary = head + "DATA binary\n";
  for (const auto& p : kPoints) {
    for (int k = 0; k < 3; ++k) appendLittle(binary, p[k]);
    binary.push_back('\x07');
  }
  expectPoints(parseCloud(binary, CloudFormat::Pcd, "double.pcd"), 1e-15);
  // ascii, with a CRLF line end and a blank line.
  std::string ascii = head + "DATA ascii\r\n";
  for (const auto& p : kPoints) ascii += std::to_string(p.x()) + " " + std::to_string(p.y()) + " " + std::to_string(p.z()) + " 7\r\n\n";
  expectPoints(parseCloud(ascii, CloudFormat::Pcd, "ascii.pcd"), 1e-6);
  // binary_compressed: the fields one after the other (x x x y y y z z z i i i), as LZF literal runs.
  std::string raw;
  for (int k = 0; k < 3; ++k)
    for (const auto& p : kPoints) appendLittle(raw, p[k]);
  raw += "\x07\x07\x07";
  std::string lzf;
  for (std::size_t at = 0; at < raw.size(); at += 32) {
    const std::string run = raw.substr(at, 32);
    lzf.push_back(static_cast<char>(run.size() - 1));
    lzf += run;
  }
  std::string compressed = head + "DATA binary_compressed\n";
  appendLittle(compressed, static_cast<std::uint32_t>(lzf.size()));
  appendLittle(compressed, static_cast<std::uint32_t>(raw.size()));
  expectPoints(parseCloud(compressed + lzf, CloudFormat::Pcd, "compressed.pcd"), 1e-15);
  // A back-reference: x, y, z, then "abc" and its repetition "abcabcabc" in a 12-byte field.
  const std::string rep_head = "VERSION 0.7\nFIELDS x y z pad\nSIZE 4 4 4 1\nTYPE F F F U\nCOUNT 1 1 1 12\nWIDTH 1\nHEIGHT 1\n"
                               "POINTS 1\nDATA binary_compressed\n";
  std::string body = std::string(1, '\x0e') + bytesOf({0.1f, 0.2f, 0.7f}) + "abc";  // 15 literal bytes
  body += std::string("\xe0\x00\x02", 3);  // a back-reference of 7 + 0 + 2 = 9 bytes from 2 + 1 bytes back: 24 in all
  std::string rep = rep_head;
  appendLittle(rep, static_cast<std::uint32_t>(body.size()));
  appendLittle(rep, static_cast<std::uint32_t>(24));
  const auto one = parseCloud(rep + body, CloudFormat::Pcd, "rep.pcd");
  ASSERT_EQ(one.size(), 1u);
  EXPECT_LT((one[0] - Eigen::Vector3d(0.1, 0.2, 0.7)).norm(), 1e-6);
}

TEST(CloudInput, ReadsPlyInBothByteOrdersSkippingOtherElements) {
  // A face element before the vertices (with a list) and an extra uchar property.
  const std::string props = "element face 1\nproperty list uchar int vertex_indices\nelement vertex 3\nproperty double x\n"
                            "property float y\nproperty uchar red\nproperty float z\nend_header\n";
  for (bool big : {false, true}) {
    SCOPED_TRACE(big ? "big endian" : "little endian");
    std::string ply = std::string("ply\nformat ") + (big ? "binary_big_endian" : "binary_little_endian") + " 1.0\ncomment test\n" + props;
    auto put = [&](auto v) { big ? appendBig(ply, v) : appendLittle(ply, v); };
    put(static_cast<std::uint8_t>(3));
    for (int i = 0; i < 3; ++i) put(static_cast<std::int32_t>(i));
    for (const auto& p : kPoints) {
      put(p.x());
      put(static_cast<float>(p.y()));
      put(static_cast<std::uint8_t>(200));
      put(static_cast<float>(p.z()));
    }
    expectPoints(parseCloud(ply, CloudFormat::Ply, "cloud.ply"), 1e-6);
  }
  std::string ascii = "ply\nformat ascii 1.0\n" + props + "3 0 1 2\n";
  for (const auto& p : kPoints) ascii += std::to_string(p.x()) + " " + std::to_string(p.y()) + " 200 " + std::to_string(p.z()) + "\n";
  expectPoints(parseCloud(ascii, CloudFormat::Ply, "ascii.ply"), 1e-6);
}

TEST(CloudInput, ReadsWhatPclWritesInEveryEncoding) {
  // Clouds with more fields than x, y, z (colour as a packed uint32; normals and curvature), as PCL writes them.
  pcl::PointCloud<pcl::PointXYZRGB> rgb;
  pcl::PointCloud<pcl::PointNormal> normals;
  std::vector<Eigen::Vector3d> want;
  for (int i = 0; i < 3000; ++i) {
    const Eigen::Vector3f p(0.001f * static_cast<float>(i % 60) - 0.03f, 0.0013f * static_cast<float>(i / 60), 0.55f + 1e-5f * static_cast<float>(i));
    pcl::PointXYZRGB a;
    a.x = p.x(), a.y = p.y(), a.z = p.z(), a.r = static_cast<std::uint8_t>(i % 256), a.g = 7, a.b = 200;
    rgb.push_back(a);
    pcl::PointNormal b;
    b.x = p.x(), b.y = p.y(), b.z = p.z(), b.normal_x = 0.f, b.normal_y = 0.6f, b.normal_z = 0.8f, b.curvature = 0.01f;
    normals.push_back(b);
    want.emplace_back(p.cast<double>());
  }
  const auto dir = tempDir();
  ASSERT_EQ(pcl::io::savePCDFileASCII((dir / "rgb_ascii.pcd").string(), rgb), 0);
  ASSERT_EQ(pcl::io::savePCDFileBinary((dir / "rgb_binary.pcd").string(), rgb), 0);
  ASSERT_EQ(pcl::io::savePCDFileBinaryCompressed((dir / "rgb_compressed.pcd").string(), rgb), 0);
  ASSERT_EQ(pcl::io::savePCDFileBinaryCompressed((dir / "normals_compressed.pcd").string(), normals), 0);
  ASSERT_EQ(pcl::io::savePLYFileASCII((dir / "rgb_ascii.ply").string(), rgb), 0);
  ASSERT_EQ(pcl::io::savePLYFileBinary((dir / "normals_binary.ply").string(), normals), 0);
  for (const char* name : {"rgb_ascii.pcd", "rgb_binary.pcd", "rgb_compressed.pcd", "normals_compressed.pcd", "rgb_ascii.ply",
                           "normals_binary.ply"}) {
    SCOPED_TRACE(name);
    const std::vector<Eigen::Vector3d> got = loadCloud(dir / name);
    ASSERT_EQ(got.size(), want.size());
    double worst = 0;
    for (std::size_t i = 0; i < got.size(); ++i) worst = std::max(worst, (got[i] - want[i]).norm());
    EXPECT_LT(worst, 1e-6) << "largest difference (m); ascii files hold PCL's printed digits";
  }
  std::filesystem::remove_all(dir);
}
