#pragma once
// Point clouds from files (PCD or PLY, e.g. recorded with a RealSense) as the
// input of the scan planner instead of the twin's simulated depth camera.
//
//   file   x, y, z in metres in the camera frame (optical axis z forward,
//          image x right, image y down); points that are not finite or at
//          z <= 0 (the holes of a depth image) are dropped. Read with PCL's
//          pcl::io::loadPCDFile / loadPLYFile.
//   pose   the camera in the robot base frame I: p_I = R * p_cam + t, where
//          the columns of R are the camera axes in I and t is the optical
//          centre (docs/hardware.md, "Camera pose").
#include <Eigen/Core>
#include <Eigen/Geometry>
#include <filesystem>
#include <string>
#include <vector>

#include "sonospine/io/file_error.hpp"
#include "sonospine/scan/scan_path.hpp"
#include "sonospine/sim/anatomy.hpp"
#include "sonospine/sim/twin.hpp"

namespace sonospine::scan {

struct CameraPose {
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();  ///< camera axes in I (columns)
  Eigen::Vector3d t = Eigen::Vector3d::Zero();      ///< optical centre in I (m)
};

/// Parses a camera pose: "x,y,z,qw,qx,qy,qz" (m; unit quaternion, normalised
/// if within 1 % of unit length), or the name of a file holding either a 4x4
/// row-major homogeneous matrix (16 numbers, whitespace or commas) or JSON
/// {"position": [x,y,z], "quaternion_wxyz": [w,x,y,z]} or {"matrix": [[...],x4]}.
/// Throws std::invalid_argument (or io::FileError for a file) saying what was expected.
CameraPose parseCameraPose(const std::string& spec);

/// Loads a .pcd or .ply cloud (camera frame, metres). Throws io::FileError
/// naming the file and what was expected (missing file, other extension,
/// unreadable by PCL, no finite points, coordinates that look like mm).
std::vector<Eigen::Vector3d> loadCloud(const std::filesystem::path& file);
/// Writes points (camera frame, metres) as binary PCD or PLY by the extension; throws io::FileError.
void saveCloud(const std::filesystem::path& file, const std::vector<Eigen::Vector3d>& points_cam);

/// Points from the camera frame to I.
std::vector<Eigen::Vector3d> toBase(const std::vector<Eigen::Vector3d>& points_cam, const CameraPose& pose);
/// Points from I to the camera frame.
std::vector<Eigen::Vector3d> toCamera(const std::vector<Eigen::Vector3d>& points_base, const CameraPose& pose);

/// The planner's perception from a cloud in I: the filtered back surface
/// (normals towards `viewpoint`, the camera centre) and the midline path.
ScanPath planPathFromCloud(const std::vector<Eigen::Vector3d>& points_base, const Eigen::Vector3d& viewpoint,
                           const ScanPathConfig& cfg);

/// The sweep range on a simulated subject: from the skin midway between the
/// L5 and S1 spinous processes to above the T1 process, starting the midline
/// search there (what planPathOnTwin uses). It starts below L5 because a
/// lumbar curve often ends at L5, whose tilt needs the whole vertebra (its
/// body lies caudal of its process); not lower, because the sacrum's crest
/// can lie well beside L5's process, which the steering would have to chase.
ScanPathConfig pathRangeFromAnatomy(const sim::Anatomy& anatomy);
/// The twin's planning camera (a 424 x 240 RealSense mode, as planPathOnTwin
/// uses) and its pose in I.
sim::DepthCameraConfig planningCamera(const sim::Twin& twin);
CameraPose cameraPoseOf(const sim::DepthCameraConfig& camera);

}  // namespace sonospine::scan
