#pragma once
// ScanIo on the digital twin: 1 kHz physics steps, the simulated FT300 turned
// into a gravity-compensated normal force, and the twin's ground truth.
#include "sonospine/scan/scan_io.hpp"
#include "sonospine/scan/scan_path.hpp"
#include "sonospine/sim/twin.hpp"

namespace sonospine::scan {

class TwinScanIo final : public ScanIo {
 public:
  explicit TwinScanIo(sim::Twin& twin) : twin_(twin) {}
  double time() const override { return twin_.time(); }
  double controlPeriod_s() const override { return twin_.timestep(); }
  robot::RobotState jointState() const override { return twin_.jointState(); }
  std::optional<robot::VecN> jointTorque() const override { return twin_.appliedTorque(); }
  std::optional<ForceSample> takeForceSample() override;
  void setMode(control::ActuationMode mode) override;
  void commandTorque(const robot::VecN& tau) override { twin_.setTorque(tau); }
  void commandVelocity(const robot::VecN& qd) override { twin_.setJointVelocityCommand(qd); }
  void step() override { twin_.step(); }
  std::optional<TruthSample> truth() const override;
  sim::Twin& twin() { return twin_; }
  /// Displaces the patient rigidly (fault injection: a shift, a cough; see
  /// sim::Twin::setSurfaceOffset). The ground truth follows the displaced back.
  void setPatientOffset(const Eigen::Vector3d& offset_m, const Eigen::Vector3d& rate_m_per_s) {
    twin_.setSurfaceOffset(offset_m, rate_m_per_s);
  }

 private:
  sim::Twin& twin_;
};

/// Perception on the twin: one depth image of the back (a 424 x 240
/// RealSense mode), the filtered surface, and the midline path over the
/// range of pathRangeFromAnatomy() (from between L5 and S1 to T1).
ScanPath planPathOnTwin(sim::Twin& twin);
/// The same over a given sweep range.
ScanPath planPathOnTwin(sim::Twin& twin, const ScanPathConfig& range);

/// Resets the twin with frame E `height_m` above the start of the path,
/// normal to the skin; throws when the arm cannot reach it.
void placeProbeAboveStart(sim::Twin& twin, const ScanPath& path, double height_m = 0.08);

}  // namespace sonospine::scan
