#include "sonospine/sim/tissue.hpp"

#include <algorithm>
#include <Eigen/Geometry>
#include <cmath>
#include <stdexcept>

namespace sonospine::sim {

using Eigen::Vector3d;

TissueContactModel::TissueContactModel(const TissueContactConfig& config) : config_(config) {
  if (config_.points_across < 1 || config_.points_along < 1) {
    throw std::invalid_argument("tissue contact: the probe face needs at least one sample point per direction");
  }
  auto coord = [](int i, int n, double size) { return n == 1 ? 0.0 : size * (static_cast<double>(i) / (n - 1) - 0.5); };
  for (int i = 0; i < config_.points_across; ++i) {
    for (int j = 0; j < config_.points_along; ++j) {
      points_.emplace_back(coord(i, config_.points_across, config_.face_width_m),
                           coord(j, config_.points_along, config_.face_thickness_m), 0.0);
    }
  }
  world_.resize(points_.size());
  tissue_.resize(points_.size());
}

void TissueContactModel::compute(const TissueSurface& surface, double t, const Eigen::Matrix3d& R_E,
                                 const Vector3d& p_E, const Vector3d& v_E, const Vector3d& w,
                                 ContactState& out) const {
  out = ContactState{};
  out.time = t;
  const double inv_n = 1.0 / static_cast<double>(points_.size());
  const double c_gel = config_.gel_viscosity_N_s_per_m * inv_n;
  const double damping = surface.damping_s();
  Vector3d weighted_point = Vector3d::Zero(), weighted_normal = Vector3d::Zero();
  double weighted_depth = 0.0;
  const int n = static_cast<int>(points_.size());
  for (int i = 0; i < n; ++i) world_[static_cast<size_t>(i)] = p_E + R_E * points_[static_cast<size_t>(i)];
  surface.sampleTissue(world_.data(), n, t, tissue_.data());
  for (int i = 0; i < n; ++i) {
    const Vector3d& p = world_[static_cast<size_t>(i)];
    const Vector3d r = p - p_E;
    const SkinSample& sk = tissue_[static_cast<size_t>(i)].skin;
    const double nz = 1.0 / std::sqrt(1.0 + sk.dz_dx * sk.dz_dx + sk.dz_dy * sk.dz_dy);
    const double depth = (sk.z - p.z()) * nz;  // distance below the local tangent plane
    if (depth <= 0.0) continue;
    const Vector3d n(-sk.dz_dx * nz, -sk.dz_dy * nz, nz);
    const Vector3d v = v_E + w.cross(r);
    const Vector3d v_rel = v - Vector3d(0.0, 0.0, sk.dz_dt);  // the skin moves vertically while breathing
    const double depth_rate = -n.dot(v_rel);
    const double k = tissue_[static_cast<size_t>(i)].stiffness_N_per_m * inv_n;
    const double fn = std::max(0.0, k * depth + damping * k * depth_rate);
    out.penetration_m = std::max(out.penetration_m, depth);
    if (fn <= 0.0) continue;
    const Vector3d vt = v_rel - v_rel.dot(n) * n;
    const Vector3d f = fn * n - c_gel * vt;
    out.force_N += f;
    out.torque_Nm += r.cross(f);
    out.normal_force_N += fn;
    ++out.points_in_contact;
    weighted_point += fn * Vector3d(p.x(), p.y(), sk.z);
    weighted_normal += fn * n;
    weighted_depth += fn * depth;
  }
  out.in_contact = out.points_in_contact > 0;
  out.force_along_minus_zE_N = -out.force_N.dot(R_E.col(2));
  if (out.in_contact) {
    out.point = weighted_point / out.normal_force_N;
    out.normal = weighted_normal.normalized();
    out.mean_penetration_m = weighted_depth / out.normal_force_N;
  } else {
    out.point = p_E;
  }
}

}  // namespace sonospine::sim
