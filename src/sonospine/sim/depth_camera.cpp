#include "sonospine/sim/depth_camera.hpp"

#include <Eigen/Geometry>
#include <cmath>

namespace sonospine::sim {

double depthNoiseStd_m(const DepthCameraConfig& cam, double z_m) {
  return z_m * z_m * cam.subpixel / (cam.native_focal_px * cam.baseline_m);
}

PointCloud captureDepth(const DepthCameraConfig& cam, const TissueSurface& surface, double t, std::mt19937_64& rng) {
  PointCloud pc;
  pc.time = t;
  pc.width = cam.width;
  pc.height = cam.height;
  pc.fx = 0.5 * cam.width / std::tan(0.5 * cam.hfov_deg * 3.14159265358979323846 / 180.0);
  pc.fy = pc.fx;
  pc.cx = 0.5 * (cam.width - 1);
  pc.cy = 0.5 * (cam.height - 1);
  pc.camera_position = cam.position;
  pc.camera_R = cam.R;
  pc.depth_image_m.assign(static_cast<size_t>(cam.width) * static_cast<size_t>(cam.height), 0.0f);
  std::normal_distribution<double> unit(0.0, 1.0);
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  const Eigen::Vector3d axis = cam.R.col(2);
  for (int r = 0; r < cam.height; ++r) {
    for (int c = 0; c < cam.width; ++c) {
      // Draw both random numbers for every pixel so the noise of one pixel
      // does not depend on whether others were holes.
      const double hole = uniform(rng);
      const double noise = unit(rng);
      const Eigen::Vector3d ray_cam((c - pc.cx) / pc.fx, (r - pc.cy) / pc.fy, 1.0);
      const Eigen::Vector3d dir = (cam.R * ray_cam).normalized();
      const double cos_axis = dir.dot(axis);
      const auto s = raycastSurface(surface, cam.position, dir, cam.max_range_m / cos_axis, t);
      if (!s) continue;
      const double z = *s * cos_axis;  // depth along the optical axis
      if (z < cam.min_range_m || z > cam.max_range_m || hole < cam.hole_probability) continue;
      const Eigen::Vector3d p = cam.position + *s * dir;
      const Eigen::Vector3d n = surface.skin(p.x(), p.y(), t).normal();
      if (-n.dot(dir) < cam.min_incidence_cos) continue;
      const double sigma = depthNoiseStd_m(cam, z);
      const double z_noisy = z + sigma * noise;
      const Eigen::Vector3d q = cam.position + (z_noisy / cos_axis) * dir;
      const int idx = r * cam.width + c;
      pc.depth_image_m[static_cast<size_t>(idx)] = static_cast<float>(z_noisy);
      pc.points.push_back(q);
      pc.depth_std_m.push_back(sigma);
      pc.pixel.push_back(idx);
    }
  }
  return pc;
}

}  // namespace sonospine::sim
