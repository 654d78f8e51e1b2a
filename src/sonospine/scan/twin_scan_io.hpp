#pragma once
// ScanIo on the digital twin: 1 kHz physics steps, the simulated FT300 turned
// into a gravity-compensated normal force, and the twin's ground truth.
#include "sonospine/scan/scan_io.hpp"
#include "sonospine/sim/twin.hpp"

namespace sonospine::scan {

class TwinScanIo final : public ScanIo {
 public:
  explicit TwinScanIo(sim::Twin& twin) : twin_(twin) {}
  double time() const override { return twin_.time(); }
  double controlPeriod_s() const override { return twin_.timestep(); }
  robot::RobotState jointState() const override { return twin_.jointState(); }
  std::optional<ForceSample> takeForceSample() override;
  void setMode(control::ActuationMode mode) override;
  void commandTorque(const robot::VecN& tau) override { twin_.setTorque(tau); }
  void commandVelocity(const robot::VecN& qd) override { twin_.setJointVelocityCommand(qd); }
  void step() override { twin_.step(); }
  std::optional<TruthSample> truth() const override;
  sim::Twin& twin() { return twin_; }

 private:
  sim::Twin& twin_;
};

}  // namespace sonospine::scan
