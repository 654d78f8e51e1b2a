#pragma once
// Point clouds from files (PCD or PLY, e.g. recorded with a RealSense) as the
// input of the scan planner instead of the twin's simulated depth camera.
//
//   file   x, y, z in metres in the camera frame (optical axis z forward,
//          image x right, image y down); points that are not finite or at
//          z <= 0 (the holes of a depth image) are dropped. Read by our own
//          PCD and PLY readers (PCL's crash on hostile files): every count,
//          size and type is checked against the format and the bytes the file
//          holds before anything is allocated (docs/safety.md, "Hostile inputs").
//   pose   the camera in the robot base frame I: p_I = R * p_cam + t, where
//          the columns of R are the camera axes in I and t is the optical
//          centre (docs/hardware.md, "Camera pose").
#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <string>
#include <string_view>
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

/// A camera further than this from the robot base (m, each coordinate) is refused.
inline constexpr double kMaxCameraDistanceM = 10.0;
/// Clouds larger than these are refused before they are read (a 1280 x 720
/// depth frame has 0.92 M points).
inline constexpr std::size_t kMaxCloudPoints = 10'000'000;
inline constexpr std::uintmax_t kMaxCloudFileBytes = std::uintmax_t{1} << 30;

/// Parses a camera pose: "x,y,z,qw,qx,qy,qz" (m; unit quaternion, normalised
/// if within 1 % of unit length), or the name of a file holding either a 4x4
/// row-major homogeneous matrix (16 numbers, whitespace or commas) or JSON
/// {"position": [x,y,z], "quaternion_wxyz": [w,x,y,z]} or {"matrix": [[...],x4]}.
/// The position must lie within kMaxCameraDistanceM of the base.
/// Throws std::invalid_argument (or io::FileError for a file) saying what was expected.
CameraPose parseCameraPose(const std::string& spec);

enum class CloudFormat { Pcd, Ply };
/// Decodes a PCD (ascii, binary, binary_compressed) or PLY (ascii, binary
/// little or big endian) cloud held in memory; `file` names it in errors.
/// x, y, z must be scalar float or double fields; other fields are skipped.
/// Returns every point as read (non-finite ones included). Throws io::FileError
/// naming the file (and the header line) and what was expected.
std::vector<Eigen::Vector3d> parseCloud(std::string_view data, CloudFormat format, const std::filesystem::path& file);

/// Loads a .pcd or .ply cloud (camera frame, metres) with parseCloud and drops
/// non-finite points and points at z <= 0. Throws io::FileError naming the
/// file and what was expected (missing file, other extension, a malformed or
/// oversized file, no finite points, coordinates that look like mm).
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
