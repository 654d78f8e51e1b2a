#pragma once
// Explicit tissue contact model of the probe face against a soft surface
// (DESIGN section 7): the face is sampled on a grid; each point below the
// skin carries f = max(0, (k/N) depth + (c/N) depth_rate) along the skin
// normal and a small viscous tangential (gel) friction.
#include <Eigen/Core>
#include <vector>

#include "sonospine/sim/surface.hpp"

namespace sonospine::sim {

struct TissueContactConfig {
  int points_across = 5;          ///< along x_E (face width)
  int points_along = 9;           ///< along y_E (face thickness, the sweep direction)
  double face_width_m = 0.080;    ///< along x_E
  double face_thickness_m = 0.015;  ///< along y_E
  double gel_viscosity_N_s_per_m = 5.0;  ///< tangential viscous coefficient with the whole face in contact
};

/// The true contact between probe and patient at one instant (world frame).
struct ContactState {
  double time = 0.0;
  bool in_contact = false;
  int points_in_contact = 0;
  double normal_force_N = 0.0;           ///< sum of the per-point normal forces (>= 0)
  double force_along_minus_zE_N = 0.0;   ///< f_c of DESIGN section 3: -F . z_E
  Eigen::Vector3d force_N = Eigen::Vector3d::Zero();    ///< resultant force the patient exerts on the probe
  Eigen::Vector3d torque_Nm = Eigen::Vector3d::Zero();  ///< resultant torque about the origin of frame E
  Eigen::Vector3d point = Eigen::Vector3d::Zero();      ///< normal-force-weighted centre of the contact (frame E origin if none)
  Eigen::Vector3d normal = Eigen::Vector3d::UnitZ();    ///< normal-force-weighted skin normal (outward)
  double penetration_m = 0.0;       ///< deepest sample point below the skin
  double mean_penetration_m = 0.0;  ///< normal-force-weighted depth
};

class TissueContactModel {
 public:
  explicit TissueContactModel(const TissueContactConfig& config = {});
  const TissueContactConfig& config() const { return config_; }
  /// Sample points in frame E (z_E = 0 plane), row-major along x_E.
  const std::vector<Eigen::Vector3d>& samplePoints() const { return points_; }

  /// Contact for the probe face at pose (R_E, p_E) moving with linear velocity
  /// v_E (of the point p_E) and angular velocity w, against `surface` at time
  /// t. Uses scratch memory of this object: one model per thread.
  void compute(const TissueSurface& surface, double t, const Eigen::Matrix3d& R_E, const Eigen::Vector3d& p_E,
               const Eigen::Vector3d& v_E, const Eigen::Vector3d& w, ContactState& out) const;

 private:
  TissueContactConfig config_;
  std::vector<Eigen::Vector3d> points_;
  mutable std::vector<Eigen::Vector3d> world_;  // scratch: sample points in the world
  mutable std::vector<TissuePoint> tissue_;     // scratch: skin and stiffness under them
};

}  // namespace sonospine::sim
