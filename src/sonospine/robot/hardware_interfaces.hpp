#pragma once
// The two device interfaces the scan loop talks to, whatever is behind them:
// the MuJoCo twin or the real xArm 6 + Robotiq FT300 (xarm_client.hpp, ft300.hpp).
//
//   RobotInterface  joint state in, joint-velocity commands out (with a deadman
//                   duration), enable, mode, stop.
//   ForceSensor     the latest wrench sample with its arrival time.
//
// Both report the health of their data link (LinkHealth): a stream that has
// delivered nothing for longer than its stale threshold is Stale, a link that
// is gone (peer closed, read error, device unplugged) is Lost. A controller
// must treat anything but Ok as a fault and stop.
//
// Units are SI: rad, rad/s, N m for joints; N and N m for wrenches. Time stamps
// are host steady_clock times at which the sample arrived.
#include <Eigen/Core>
#include <chrono>
#include <cstdint>
#include <optional>
#include <stdexcept>
#include <string>

#include "sonospine/robot/robot_model.hpp"

namespace sonospine::robot {

using HwClock = std::chrono::steady_clock;

/// A device failed: could not connect, timed out, broke the protocol or rejected a command.
/// what() is one line that names the device and the reason.
class HardwareError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

enum class LinkState {
  NotStarted,  ///< not connected yet, or connected and no sample has arrived yet
  Ok,          ///< samples arrive within the stale threshold
  Stale,       ///< connected, but no valid sample for longer than the stale threshold
  Lost,        ///< the link is gone (closed by the peer, read error, protocol error)
};

inline const char* toString(LinkState s) {
  switch (s) {
    case LinkState::NotStarted: return "not-started";
    case LinkState::Ok: return "ok";
    case LinkState::Stale: return "stale";
    case LinkState::Lost: return "lost";
  }
  return "?";
}

struct LinkHealth {
  LinkState state = LinkState::NotStarted;
  std::string message;  ///< why it is not ok (empty when ok)
  bool ok() const { return state == LinkState::Ok; }
};

/// One joint-state sample of the arm.
struct JointStateSample {
  VecN q_rad = VecN::Zero();
  VecN qd_rad_per_s = VecN::Zero();
  VecN tau_Nm = VecN::Zero();      ///< joint torques (estimated from motor currents on the xArm)
  bool qd_measured = true;         ///< false when qd is a finite difference of q
  HwClock::time_point stamp{};     ///< host time at which the sample arrived
  std::uint64_t sequence = 0;      ///< 1, 2, 3, ... per sample since connect
};

/// Control modes a scan uses. The values are the xArm's mode numbers.
enum class RobotMode : int {
  Position = 0,       ///< the controller's own planner (the mode every error falls back to)
  JointVelocity = 4,  ///< streamed joint velocities with a deadman duration
};

/// The arm. Implementations are thread-safe: a control thread may command while
/// another reads the state.
class RobotInterface {
 public:
  virtual ~RobotInterface() = default;

  /// Latest joint state; nullopt until the first sample has arrived.
  virtual std::optional<JointStateSample> jointState() const = 0;
  /// Health of the state stream and of the command link (the worse of the two).
  virtual LinkHealth health() const = 0;

  /// Powers the joint servos on (true) or off (false). Throws HardwareError.
  virtual void enable(bool on) = 0;
  /// Switches the control mode and leaves the arm ready to accept commands of
  /// that mode (on the xArm: set mode, then set state 0). Throws HardwareError
  /// if the arm is not ready afterwards (disabled, in error).
  virtual void setMode(RobotMode mode) = 0;
  /// Joint-velocity command (mode JointVelocity). The arm holds it for at most
  /// duration_s and then stops by itself unless a newer command arrives: a
  /// deadman, so a control loop that dies leaves the arm still. duration_s must
  /// be > 0. Throws std::invalid_argument for a non-finite or too-fast command
  /// and HardwareError when the command cannot be delivered or is refused;
  /// non-zero commands are also refused while health() is not ok.
  virtual void sendJointVelocity(const VecN& qd_rad_per_s, double duration_s) = 0;
  /// Stops all motion now. Throws HardwareError if the stop could not be delivered
  /// (the deadman of the last command still stops the arm).
  virtual void stop() = 0;
};

/// One wrench sample in the sensor frame: [Fx Fy Fz] in N, [Mx My Mz] in N m.
struct WrenchSample {
  Eigen::Matrix<double, 6, 1> wrench = Eigen::Matrix<double, 6, 1>::Zero();
  HwClock::time_point stamp{};  ///< host time at which the sample arrived
  std::uint64_t sequence = 0;   ///< 1, 2, 3, ... per valid sample since the stream started
};

/// A six-axis force/torque sensor. Implementations are thread-safe.
class ForceSensor {
 public:
  virtual ~ForceSensor() = default;
  /// Latest valid sample; nullopt until the first one has arrived.
  virtual std::optional<WrenchSample> latest() const = 0;
  /// Stale once no valid sample has arrived for longer than the stale threshold.
  virtual LinkHealth health() const = 0;
  /// Nominal time between samples (s), the unit of the stale threshold.
  virtual double samplePeriod_s() const = 0;
};

}  // namespace sonospine::robot
