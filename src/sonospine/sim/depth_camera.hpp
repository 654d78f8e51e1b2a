#pragma once
// Simulated RealSense-like depth camera: a pinhole ray cast of the skin with
// depth-dependent noise (sigma_Z = Z^2 * subpixel / (f_native * baseline),
// along each ray), random holes and dropout at grazing incidence or out of
// range. Points come back in the world frame.
#include <Eigen/Core>
#include <cstdint>
#include <random>
#include <vector>

#include "sonospine/sim/surface.hpp"
#include "sonospine/sim/world.hpp"

namespace sonospine::sim {

struct DepthCameraConfig {
  /// Optical centre in the world; default 0.65 m above the top of the back.
  Eigen::Vector3d position{kMidlineX_m, kSpineCentreY_m, kSkinTopZ_m + 0.65};
  /// Camera axes in the world (columns: image x right, image y down, optical
  /// axis z forward). Default: looking straight down, image x along +y (the spine).
  Eigen::Matrix3d R = (Eigen::Matrix3d() << 0, 1, 0, 1, 0, 0, 0, 0, -1).finished();
  int width = 424;   ///< a RealSense D435 depth mode (424 x 240)
  int height = 240;
  double hfov_deg = 87.0;   ///< horizontal field of view (vertical from the aspect ratio)
  double min_range_m = 0.2;
  double max_range_m = 3.0;
  /// Noise model of a stereo camera at its native resolution.
  double subpixel = 0.08;
  double baseline_m = 0.050;
  double native_focal_px = 425.0;  ///< focal length at the native 848 x 480 resolution
  double hole_probability = 0.02;  ///< random missing pixels
  double min_incidence_cos = 0.15; ///< rays flatter than this against the skin return nothing
};

struct PointCloud {
  double time = 0.0;
  std::vector<Eigen::Vector3d> points;   ///< world frame
  std::vector<double> depth_std_m;       ///< the noise model's sigma along the ray, per point
  std::vector<int> pixel;                ///< row * width + column of each point
  std::vector<float> depth_image_m;      ///< width x height, row-major, Z along the optical axis; 0 = hole
  int width = 0, height = 0;
  double fx = 0, fy = 0, cx = 0, cy = 0;
  Eigen::Vector3d camera_position = Eigen::Vector3d::Zero();
  Eigen::Matrix3d camera_R = Eigen::Matrix3d::Identity();
};

/// sigma of the depth noise (m) at depth z (m) for the camera's noise model.
double depthNoiseStd_m(const DepthCameraConfig& cam, double z_m);

/// Captures the surface at time t.
PointCloud captureDepth(const DepthCameraConfig& cam, const TissueSurface& surface, double t, std::mt19937_64& rng);

}  // namespace sonospine::sim
