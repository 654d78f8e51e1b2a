#pragma once
// References for every control step of the sweep: y_E advances along the
// path at the sweep speed, x_E follows the lateral correction (the
// spinous-process offset when the detector provides one, else the surface
// midline), the orientation aligns z_E with the inward skin normal (the R_d
// of eq. 8), and the force reference comes from the subject.
#include "sonospine/control/tasks.hpp"
#include "sonospine/scan/scan_path.hpp"

namespace sonospine::scan {

struct SweepConfig {
  double speed_m_per_s = 0.003;
  double force_N = 10.0;
};

/// Default contact force: 15 N for a phantom; for people by BMI (7 N when
/// underweight, 15 N when obese, else 10 N), so thicker tissue gets the force
/// it needs for acoustic coupling.
double defaultForceN(double bmi, bool phantom);

class ScanPlanner {
 public:
  ScanPlanner(ScanPath path, const SweepConfig& cfg);

  const ScanPath& path() const { return path_; }
  const SweepConfig& config() const { return cfg_; }
  double sweepDuration_s() const { return path_.length_m() / cfg_.speed_m_per_s; }
  /// Scan progress in [0, 1] at sweep time t.
  double progress(double t_s) const;
  /// Task references at sweep time t with a lateral offset (m, along x_E).
  control::TaskReferences sweepReference(double t_s, double lateral_offset_m) const;
  /// The pose above the start, hover_m out along the normal, for the approach.
  control::TaskReferences approachReference(double hover_m) const;

 private:
  ScanPath path_;
  SweepConfig cfg_;
};

}  // namespace sonospine::scan
