#pragma once
// ScanIo on the real arm: the xArm controller through XArmClient (joint state
// from the report stream, joint velocities in mode 4 with a short deadman
// duration) and the FT300 (or any robot::ForceSensor) for the contact force.
//
//   start()   clears errors and warnings, enables the servos, mode 4, state 0,
//             and waits for a fresh report. Throws robot::HardwareError.
//   step()    waits for the next report (the control period is the report
//             period, 4 ms on port 30000); the ScanIo clock is the host time
//             at which that report arrived.
//   jointState()  the report's q and qd; all NaN when no fresh report came
//             within the wait or the link is not ok, so the session's
//             supervisor sees a broken stream (hold, then JointStream fault).
//   commandVelocity()  register 81 with duration command_duration_s (the
//             deadman: the arm stops by itself when commands stop). A command
//             that cannot be delivered makes this back-end stop the arm once
//             and report NaN joint states from then on (the session then
//             faults and ends); no exception reaches the session.
//   finish()  stops the arm (also in the destructor).
//
// The contact force: the wrench is gravity-compensated with the tool load at
// the flange orientation from the model (the sensor axes are parallel to
// frame E, as on the twin) and projected on -z_E; the session tares the
// remaining bias in free space before contact.
#include <atomic>
#include <cstdint>
#include <memory>
#include <mutex>
#include <string>

#include "sonospine/robot/hardware_interfaces.hpp"
#include "sonospine/robot/robot_model.hpp"
#include "sonospine/robot/tool_load.hpp"
#include "sonospine/robot/xarm_client.hpp"
#include "sonospine/scan/scan_io.hpp"

namespace sonospine::scan {

struct HardwareScanIoConfig {
  double control_period_s = 0.004;     ///< the report period (30000: 4 ms at 250 Hz)
  double command_duration_s = 0.05;    ///< deadman of each velocity command
  double report_wait_s = 0.05;         ///< step() waits this long at most for a fresh report
  robot::ToolLoad tool{};                ///< what hangs below the sensor (probe and holder)
  /// Hand the report's estimated joint torques to the session (its
  /// joint-torque force estimate: the fast overload channel and the F/T
  /// consistency check). Off by default: UFACTORY calls the estimate rough,
  /// for protection and not for control; turn it on once the estimate has
  /// been checked against the F/T on the arm (docs/safety.md).
  bool use_reported_torques = false;
};

struct HardwareScanIoCounters {
  std::uint64_t steps = 0;
  std::uint64_t fresh_reports = 0;     ///< steps that got a new report
  std::uint64_t missed_reports = 0;    ///< steps that did not (NaN joint state)
  std::uint64_t commands_sent = 0;
  std::uint64_t skipped_commands = 0;  ///< refused while the report stream was stale (not sent)
  std::uint64_t force_samples = 0;
};

class HardwareScanIo final : public ScanIo {
 public:
  HardwareScanIo(const robot::RobotModel& model, robot::XArmClient& arm, robot::ForceSensor& ft,
                 const HardwareScanIoConfig& cfg = {});
  ~HardwareScanIo() override;
  HardwareScanIo(const HardwareScanIo&) = delete;
  HardwareScanIo& operator=(const HardwareScanIo&) = delete;

  void start();
  void finish() noexcept;

  double time() const override { return t_; }
  double controlPeriod_s() const override { return cfg_.control_period_s; }
  robot::RobotState jointState() const override;
  /// The report's estimated joint torques ("rough", from the motor currents),
  /// when use_reported_torques is set.
  std::optional<robot::VecN> jointTorque() const override;
  std::optional<ForceSample> takeForceSample() override;
  /// Velocity only; torque mode throws std::invalid_argument (the xArm has no torque streaming here).
  /// The arm is in mode 4 since start(); this waits for a fresh report, so the session's loop starts on a current clock.
  void setMode(control::ActuationMode mode) override;
  void commandTorque(const robot::VecN& tau) override;
  void commandVelocity(const robot::VecN& qd) override;
  void step() override;

  /// Why the back-end gave up (empty while healthy).
  std::string failure() const;
  HardwareScanIoCounters counters() const { return counters_; }

 private:
  void fail(const std::string& why) noexcept;
  double since0(robot::HwClock::time_point tp) const;

  const robot::RobotModel& model_;
  std::unique_ptr<robot::RobotWorkspace> ws_;
  robot::XArmClient& arm_;
  robot::ForceSensor& ft_;
  HardwareScanIoConfig cfg_;
  robot::HwClock::time_point t0_{};
  double t_ = 0.0;
  bool fresh_ = false;
  robot::RobotState state_;
  robot::VecN tau_ = robot::VecN::Zero();
  std::uint64_t report_seq_ = 0;
  std::uint64_t ft_seq_ = 0;
  bool started_ = false;
  mutable std::mutex mutex_;
  std::string failure_;
  HardwareScanIoCounters counters_;
};

}  // namespace sonospine::scan
