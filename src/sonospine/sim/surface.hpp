#pragma once
// A soft surface the probe presses on: a height function z = skin(x, y, t) in
// the world frame with its local stiffness. The subject's back (Anatomy) and a
// flat calibration patch (FlatPatch) are the two kinds.
#include <Eigen/Core>
#include <optional>

namespace sonospine::sim {

/// Height and derivatives of the surface at one point and time.
struct SkinSample {
  double z = 0.0;      ///< height (m, world z)
  double dz_dx = 0.0;  ///< slope along x
  double dz_dy = 0.0;  ///< slope along y
  double dz_dt = 0.0;  ///< vertical speed (m/s), from breathing
  /// Outward unit normal (pointing away from the body, +z side).
  Eigen::Vector3d normal() const { return Eigen::Vector3d(-dz_dx, -dz_dy, 1.0).normalized(); }
};

/// Skin and stiffness at one point.
struct TissuePoint {
  SkinSample skin;
  double stiffness_N_per_m = 0.0;
};

class TissueSurface {
 public:
  virtual ~TissueSurface() = default;
  virtual SkinSample skin(double x, double y, double t) const = 0;
  /// Normal stiffness of the tissue under the surface point (N/m, for the whole probe face).
  virtual double stiffness_N_per_m(double x, double y) const = 0;
  /// Viscous coefficient per unit stiffness: c = damping_s * k (s).
  virtual double damping_s() const = 0;
  /// An upper bound of |grad z| over the surface (used by ray casting).
  virtual double maxSlope() const = 0;
  /// An upper bound of z over the surface at any time (used by ray casting).
  virtual double maxHeight() const = 0;
  /// skin() and stiffness_N_per_m() at n points (x, y of each) at one time:
  /// the tissue model's inner loop. The default calls the two per point.
  virtual void sampleTissue(const Eigen::Vector3d* points, int n, double t, TissuePoint* out) const {
    for (int i = 0; i < n; ++i) {
      out[i].skin = skin(points[i].x(), points[i].y(), t);
      out[i].stiffness_N_per_m = stiffness_N_per_m(points[i].x(), points[i].y());
    }
  }
};

/// A horizontal patch z = height_m with uniform stiffness (test fixture, "rigid table").
class FlatPatch final : public TissueSurface {
 public:
  FlatPatch(double height_m, double stiffness_N_per_mm, double damping_s = 0.01)
      : z_(height_m), k_(stiffness_N_per_mm * 1000.0), c_(damping_s) {}
  SkinSample skin(double, double, double) const override { return SkinSample{z_, 0.0, 0.0, 0.0}; }
  double stiffness_N_per_m(double, double) const override { return k_; }
  double damping_s() const override { return c_; }
  double maxSlope() const override { return 0.0; }
  double maxHeight() const override { return z_; }

 private:
  double z_, k_, c_;
};

/// First intersection of the ray origin + s dir (dir unit, 0 <= s <= s_max)
/// with the surface at time t, by conservative stepping (the vertical gap
/// divided by the surface's slope bound) refined by bisection. Empty when the
/// ray starts below the surface or misses within s_max.
std::optional<double> raycastSurface(const TissueSurface& surface, const Eigen::Vector3d& origin,
                                     const Eigen::Vector3d& dir, double s_max, double t);

}  // namespace sonospine::sim
