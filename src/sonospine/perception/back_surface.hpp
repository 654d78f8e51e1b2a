#pragma once
// The patient's back from a depth camera's point cloud: filtered (voxel grid,
// statistical outlier removal), normals estimated by PCL and oriented towards
// the camera, and nearest-point / normal queries for the scan planner.
// Immutable once built; PCL stays inside the .cpp.
#include <Eigen/Core>
#include <memory>
#include <vector>

namespace sonospine::perception {

struct BackSurfaceConfig {
  double voxel_size_m = 0.003;           ///< voxel-grid leaf size
  int outlier_neighbours = 16;           ///< statistical outlier removal: neighbours considered
  double outlier_std_ratio = 2.5;        ///< ... and the distance threshold in standard deviations
  double normal_radius_m = 0.015;        ///< neighbourhood radius of the normal estimate
  Eigen::Vector3d viewpoint = Eigen::Vector3d(0.4, 0.0, 0.8);  ///< camera position (I): normals point towards it
};

struct SurfaceSample {
  Eigen::Vector3d point = Eigen::Vector3d::Zero();
  Eigen::Vector3d normal_out = Eigen::Vector3d::UnitZ();  ///< unit, out of the body (towards the camera)
  double distance_m = 0.0;  ///< from the query to the point
};

/// A cloud the surface cannot be built from (too few finite points, too large an extent, too few after filtering).
class SurfaceError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

class BackSurface {
 public:
  /// Filters the cloud and estimates normals; throws SurfaceError.
  static BackSurface fromCloud(const std::vector<Eigen::Vector3d>& points, const BackSurfaceConfig& cfg = {});

  std::size_t size() const;
  std::size_t inputSize() const { return input_size_; }
  const std::vector<Eigen::Vector3d>& points() const;
  const std::vector<Eigen::Vector3d>& normals() const;

  /// The filtered point nearest to p, with its normal.
  SurfaceSample nearest(const Eigen::Vector3d& p) const;
  /// A smoothed estimate under p: the mean point and mean normal of the
  /// filtered points within radius_m of p (falls back to the nearest point).
  SurfaceSample smoothed(const Eigen::Vector3d& p, double radius_m) const;
  /// The surface point below (x, y): searches a vertical column of the cloud.
  SurfaceSample below(double x, double y, double radius_m) const;

 private:
  struct Impl;
  std::shared_ptr<const Impl> impl_;
  std::size_t input_size_ = 0;
};

}  // namespace sonospine::perception
