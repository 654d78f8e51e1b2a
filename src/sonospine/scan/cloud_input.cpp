#include "sonospine/scan/cloud_input.hpp"

#include <pcl/PCLPointCloud2.h>
#include <pcl/conversions.h>
#include <pcl/io/pcd_io.h>
#include <pcl/io/ply_io.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <stdexcept>

#include "sonospine/perception/back_surface.hpp"

namespace sonospine::scan {

namespace {

std::string lowerExtension(const std::filesystem::path& file) {
  std::string e = file.extension().string();
  std::transform(e.begin(), e.end(), e.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return e;
}

std::vector<double> numbers(std::string text) {
  std::replace(text.begin(), text.end(), ',', ' ');
  std::istringstream in(text);
  std::vector<double> v;
  std::string tok;
  while (in >> tok) {
    std::size_t used = 0;
    double x = 0;
    try {
      x = std::stod(tok, &used);
    } catch (const std::exception&) {
      used = 0;
    }
    if (used != tok.size() || !std::isfinite(x)) throw std::invalid_argument("'" + tok + "' is not a finite number");
    v.push_back(x);
  }
  return v;
}

CameraPose fromPositionQuaternion(const std::vector<double>& v, const std::string& what) {
  if (v.size() != 7) throw std::invalid_argument(what + ": expected 7 numbers x,y,z,qw,qx,qy,qz, got " + std::to_string(v.size()));
  Eigen::Quaterniond q(v[3], v[4], v[5], v[6]);
  const double n = q.norm();
  if (std::abs(n - 1.0) > 0.01) {
    throw std::invalid_argument(what + ": the quaternion (qw,qx,qy,qz) must have unit length, has " + std::to_string(n));
  }
  q.normalize();
  CameraPose p;
  p.R = q.toRotationMatrix();
  p.t = Eigen::Vector3d(v[0], v[1], v[2]);
  return p;
}

CameraPose fromMatrix(const std::vector<double>& m, const std::string& what) {
  if (m.size() != 16) throw std::invalid_argument(what + ": expected a 4x4 matrix (16 numbers), got " + std::to_string(m.size()));
  Eigen::Matrix4d T;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) T(r, c) = m[static_cast<std::size_t>(4 * r + c)];
  if (std::abs(T(3, 0)) + std::abs(T(3, 1)) + std::abs(T(3, 2)) + std::abs(T(3, 3) - 1.0) > 1e-6) {
    throw std::invalid_argument(what + ": the last row of the 4x4 matrix must be 0 0 0 1");
  }
  const Eigen::Matrix3d R = T.topLeftCorner<3, 3>();
  if ((R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() > 1e-3 || R.determinant() < 0.99) {
    throw std::invalid_argument(what + ": the upper-left 3x3 block must be a rotation (orthonormal, determinant +1)");
  }
  CameraPose p;
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(R, Eigen::ComputeFullU | Eigen::ComputeFullV);
  p.R = svd.matrixU() * svd.matrixV().transpose();  // re-orthonormalised
  p.t = T.topRightCorner<3, 1>();
  return p;
}

}  // namespace

CameraPose parseCameraPose(const std::string& spec) {
  const std::filesystem::path file(spec);
  std::error_code ec;
  if (!std::filesystem::is_regular_file(file, ec)) {
    if (spec.find(',') == std::string::npos) {
      throw std::invalid_argument("--camera-pose '" + spec + "': neither x,y,z,qw,qx,qy,qz nor an existing file");
    }
    return fromPositionQuaternion(numbers(spec), "--camera-pose '" + spec + "'");
  }
  std::ifstream in(file);
  std::stringstream buf;
  buf << in.rdbuf();
  if (!in) throw io::FileError(file, "", "cannot read the camera pose file");
  const std::string text = buf.str();
  try {
    if (lowerExtension(file) == ".json") {
      const nlohmann::json j = nlohmann::json::parse(text);
      if (j.contains("matrix")) {
        std::vector<double> m;
        for (const auto& row : j.at("matrix"))
          for (const auto& x : row) m.push_back(x.get<double>());
        return fromMatrix(m, "matrix");
      }
      if (!j.contains("position") || !j.contains("quaternion_wxyz")) {
        throw std::invalid_argument("expected {\"position\": [x,y,z], \"quaternion_wxyz\": [w,x,y,z]} or {\"matrix\": 4x4}");
      }
      std::vector<double> v = j.at("position").get<std::vector<double>>();
      if (v.size() != 3) throw std::invalid_argument("position: expected 3 numbers (m)");
      const std::vector<double> q = j.at("quaternion_wxyz").get<std::vector<double>>();
      if (q.size() != 4) throw std::invalid_argument("quaternion_wxyz: expected 4 numbers");
      v.insert(v.end(), q.begin(), q.end());
      return fromPositionQuaternion(v, "position, quaternion_wxyz");
    }
    return fromMatrix(numbers(text), "4x4 matrix");
  } catch (const nlohmann::json::exception& e) {
    throw io::FileError(file, "", std::string("not a camera pose JSON: ") + e.what());
  } catch (const std::invalid_argument& e) {
    throw io::FileError(file, "", e.what());
  }
}

std::vector<Eigen::Vector3d> loadCloud(const std::filesystem::path& file) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(file, ec)) throw io::FileError(file, "", "no such file (expected a .pcd or .ply point cloud)");
  const std::string ext = lowerExtension(file);
  if (ext != ".pcd" && ext != ".ply") {
    throw io::FileError(file, "", "unknown point cloud format '" + ext + "' (expected .pcd or .ply)");
  }
  pcl::PCLPointCloud2 blob;
  if (ext == ".pcd") {
    // Header first: PCL 1.13's reader crashes on a file whose header declares no points or fields.
    Eigen::Vector4f origin;
    Eigen::Quaternionf orientation;
    int version = 0, data_type = 0;
    unsigned int data_idx = 0;
    pcl::PCDReader reader;
    pcl::PCLPointCloud2 header;
    if (reader.readHeader(file.string(), header, origin, orientation, version, data_type, data_idx) < 0 ||
        header.fields.empty() || static_cast<std::uint64_t>(header.width) * header.height == 0) {
      throw io::FileError(file, "", "not a PCD point cloud (expected a PCD header with FIELDS x y z and POINTS > 0)");
    }
  }
  const int rc = ext == ".pcd" ? pcl::io::loadPCDFile(file.string(), blob) : pcl::io::loadPLYFile(file.string(), blob);
  if (rc < 0) {
    throw io::FileError(file, "", std::string("PCL cannot read it as ") + (ext == ".pcd" ? "PCD" : "PLY") +
                                      " (header or data malformed; expected x, y, z per point)");
  }
  for (const char* name : {"x", "y", "z"}) {
    const bool found = std::any_of(blob.fields.begin(), blob.fields.end(), [&](const pcl::PCLPointField& f) { return f.name == name; });
    if (!found) throw io::FileError(file, name, "field missing (expected x, y, z in metres, camera frame)");
  }
  pcl::PointCloud<pcl::PointXYZ> cloud;
  pcl::fromPCLPointCloud2(blob, cloud);
  std::vector<Eigen::Vector3d> pts;
  pts.reserve(cloud.size());
  for (const pcl::PointXYZ& p : cloud) {
    if (!std::isfinite(p.x) || !std::isfinite(p.y) || !std::isfinite(p.z) || p.z <= 0.0f) continue;
    pts.emplace_back(p.x, p.y, p.z);
  }
  if (pts.empty()) {
    throw io::FileError(file, "", "no finite point in front of the camera (" + std::to_string(cloud.size()) +
                                      " points; expected z > 0 in metres, camera frame)");
  }
  std::vector<double> z;
  z.reserve(pts.size());
  for (const auto& p : pts) z.push_back(p.z());
  std::nth_element(z.begin(), z.begin() + static_cast<long>(z.size() / 2), z.end());
  const double median_z = z[z.size() / 2];
  if (median_z > 10.0) {
    throw io::FileError(file, "z", "median depth " + std::to_string(median_z) +
                                       " looks like millimetres (expected metres; a depth camera sees 0.2 to 3 m)");
  }
  return pts;
}

void saveCloud(const std::filesystem::path& file, const std::vector<Eigen::Vector3d>& points_cam) {
  pcl::PointCloud<pcl::PointXYZ> cloud;
  cloud.reserve(points_cam.size());
  for (const auto& p : points_cam) cloud.push_back(pcl::PointXYZ(static_cast<float>(p.x()), static_cast<float>(p.y()), static_cast<float>(p.z())));
  const std::string ext = lowerExtension(file);
  int rc = -1;
  if (ext == ".pcd") {
    rc = pcl::io::savePCDFileBinary(file.string(), cloud);
  } else if (ext == ".ply") {
    rc = pcl::io::savePLYFileBinary(file.string(), cloud);
  } else {
    throw io::FileError(file, "", "unknown point cloud format '" + ext + "' (expected .pcd or .ply)");
  }
  if (rc < 0) throw io::FileError(file, "", "write failed");
}

std::vector<Eigen::Vector3d> toBase(const std::vector<Eigen::Vector3d>& points_cam, const CameraPose& pose) {
  std::vector<Eigen::Vector3d> out;
  out.reserve(points_cam.size());
  for (const auto& p : points_cam) out.push_back(pose.R * p + pose.t);
  return out;
}

std::vector<Eigen::Vector3d> toCamera(const std::vector<Eigen::Vector3d>& points_base, const CameraPose& pose) {
  std::vector<Eigen::Vector3d> out;
  out.reserve(points_base.size());
  for (const auto& p : points_base) out.push_back(pose.R.transpose() * (p - pose.t));
  return out;
}

ScanPath planPathFromCloud(const std::vector<Eigen::Vector3d>& points_base, const Eigen::Vector3d& viewpoint,
                           const ScanPathConfig& cfg) {
  perception::BackSurfaceConfig bc;
  bc.viewpoint = viewpoint;
  const perception::BackSurface surface = perception::BackSurface::fromCloud(points_base, bc);
  return ScanPath::fromSurface(surface, cfg);
}

ScanPathConfig pathRangeFromAnatomy(const sim::Anatomy& anatomy) {
  const Eigen::Vector3d start = anatomy.sweepStartSkin();
  ScanPathConfig pc;
  pc.start_y_m = start.y();
  pc.end_y_m = anatomy.sweepEndSkin().y();
  pc.midline_guess_x_m = start.x();
  return pc;
}

sim::DepthCameraConfig planningCamera(const sim::Twin& twin) {
  sim::DepthCameraConfig camera = twin.config().camera;
  camera.width = 424;
  camera.height = 240;
  return camera;
}

CameraPose cameraPoseOf(const sim::DepthCameraConfig& camera) {
  CameraPose p;
  p.R = camera.R;
  p.t = camera.position;
  return p;
}

}  // namespace sonospine::scan
