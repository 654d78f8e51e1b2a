#pragma once
// Anatomy generated from a Subject (immutable): the spine T1..L5 and S1 with
// vertebra poses, bone solids, the skin as an analytic height function with
// breathing, and the tissue stiffness profile. World layout: world.hpp;
// formulas: docs/subjects.md.
#include <Eigen/Core>
#include <stdexcept>
#include <vector>

#include "sonospine/sim/bone.hpp"
#include "sonospine/sim/cobb.hpp"
#include "sonospine/sim/curve1d.hpp"
#include "sonospine/sim/subject.hpp"
#include "sonospine/sim/surface.hpp"

namespace sonospine::sim {

/// A subject whose geometry cannot be built: the skin at fat_thickness over
/// the spinous processes would fold (its points are not ordered along y) or
/// the construction does not converge. parseSubject() turns this into a
/// SubjectError naming the key to change.
class AnatomyError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct Vertebra {
  int level = 0;                                       ///< index, levelName() gives "T1".."S1"
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();    ///< vertebral body centre, on the centreline (m)
  /// Columns: x lateral (patient's right), y cranial (centreline tangent),
  /// z posterior (towards the spinous process), after axial rotation.
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  Eigen::Vector3d spinous_tip = Eigen::Vector3d::Zero();  ///< posterior end of the spinous process (bone surface)
  Eigen::Vector3d skin_above_tip = Eigen::Vector3d::Zero();  ///< skin point fat_thickness from the tip along the skin normal
  /// The skin passes at fat_thickness over this tip (always for T1..L5; for
  /// the sacral crest unless the sacrum is too steep, then skin_above_tip is
  /// the skin point vertically above it).
  bool skin_knot = true;
  double coronal_tilt_deg = 0.0;   ///< angle of the cranial axis from +y towards +x in the coronal (x-y) plane
  double sagittal_tilt_deg = 0.0;  ///< angle of the cranial axis from +y towards +z in the sagittal (y-z) plane
  double axial_rotation_deg = 0.0; ///< rotation about the cranial axis (positive: spinous process towards +x)
  double segment_length_m = 0.0;   ///< body + disc height
  int first_solid = 0, solid_count = 0;  ///< range in Anatomy::solids()
};

class Anatomy final : public TissueSurface {
 public:
  /// Builds the geometry; throws AnatomyError (see above).
  explicit Anatomy(const Subject& subject);

  const Subject& subject() const { return subject_; }
  const std::vector<Vertebra>& vertebrae() const { return vertebrae_; }  ///< kNumLevels entries, T1 first
  const std::vector<Solid>& solids() const { return solids_; }

  // Skin and tissue (TissueSurface).
  SkinSample skin(double x, double y, double t) const override;
  double stiffness_N_per_m(double x, double y) const override;
  double damping_s() const override { return subject_.tissue.damping_s; }
  double maxSlope() const override { return max_slope_; }
  double maxHeight() const override { return max_height_; }
  void sampleTissue(const Eigen::Vector3d* points, int n, double t, TissuePoint* out) const override;
  /// Vertical displacement of the back by breathing at height y (m); 0 when exhaled.
  double breathingOffset_m(double y, double t) const;
  /// Skin height on the spinous-process line at y: (x on the line, z).
  Eigen::Vector2d midline(double y) const;
  double tableHeight_m() const { return z_table_; }
  /// Where a sweep of the back starts and ends, on the skin: midway between the
  /// L5 and S1 processes (so that L5, whose body lies caudal of its process, is
  /// imaged whole) and over T1's process. The twin's scans and the expert
  /// demonstrations both cover this range, so sweep progress means the same.
  Eigen::Vector3d sweepStartSkin() const;
  Eigen::Vector3d sweepEndSkin() const;

  /// Bone queries at time t (the spine moves with the back while breathing).
  RayHit raycastBone(const Eigen::Vector3d& origin, const Eigen::Vector3d& dir, double t_max, double t = 0.0) const;
  SurfaceDistance boneDistance(const Eigen::Vector3d& p, double t = 0.0) const;

  /// Vertebral body centreline sampled every ~`spacing_m` from T1 to S1.
  std::vector<Eigen::Vector3d> centreline(double spacing_m = 0.005) const;
  /// Coronal curves measured from the vertebra tilts (T1..S1).
  std::vector<CobbCurve> coronalCurves() const;
  /// Cobb angle of the curve containing the subject's (primary) apex.
  double trueCobb_deg() const;
  /// Cobb angle of the curve containing the secondary apex (double curves), else 0.
  double trueSecondaryCobb_deg() const;
  /// Sagittal angles measured from the vertebra tilts: T4-T12 and L1-S1.
  double measuredKyphosis_deg() const;
  double measuredLordosis_deg() const;

 private:
  void buildSpine();
  void buildSolids();
  void buildSkin();
  /// Breathing phase (1 - cos(w t)) / 2 and its time derivative.
  void breathingPhase(double t, double& phase, double& rate) const;
  SkinSample skinAtPhase(double x, double y, double phase, double phase_rate) const;
  double levelShift(int level, double t) const { return breathingOffset_m(vertebrae_[static_cast<size_t>(level)].centre.y(), t); }

  Subject subject_;
  std::vector<Vertebra> vertebrae_;
  std::vector<Solid> solids_;
  std::vector<Eigen::Vector3d> dense_centreline_;
  std::vector<Eigen::Vector4d> level_bounds_;  ///< per level: bounding sphere (centre, radius)

  // Skin model (see skin()).
  struct Knot {
    double x, y;
  };
  std::vector<Knot> bumps_;  ///< skin points above the tips
  CubicSpline line_x_;  ///< x of the spinous-process line (skin) as a function of y
  CubicSpline line_m_;  ///< midline base height: skin on the line minus the bumps
  double z_table_ = 0.0, half_width_ = 0.16, y_lo_ = 0.0, y_hi_ = 0.0, y_t12_ = 0.0, y_s1_ = 0.0;
  double groove_depth_ = 0.004, groove_sigma_ = 0.012, bump_height_ = 0.002, bump_sigma_ = 0.008;
  double stiff_sigma_ = 0.01, stiff_gain_ = 1.0, k_base_ = 1500.0;
  double max_slope_ = 3.0, max_height_ = 0.0;
};

}  // namespace sonospine::sim
