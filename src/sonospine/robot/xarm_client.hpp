#pragma once
// XArmClient: the UFACTORY xArm controller over TCP, as far as a scan needs it.
//
//   command link  port 502, private protocol: one request, one reply, serialised
//                 by a mutex (any thread may command). Every call has a reply
//                 timeout; a timeout or a broken frame closes the link (the byte
//                 stream can no longer be trusted) and the call throws.
//   report link   port 30000 (real-time, 200-250 Hz) or 30003 (100 Hz), read by
//                 one background thread into the latest Report. Stale watchdog:
//                 no complete report for stale_periods x the nominal period ->
//                 Stale; peer closed / read error / corrupt frame -> Lost at once.
//
// SI units at this API (rad, rad/s, m, N m); the protocol's mm are converted inside.
// See docs/hardware.md for the protocol facts and their sources.
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <mutex>
#include <optional>
#include <string>
#include <thread>

#include "sonospine/robot/hardware_interfaces.hpp"
#include "sonospine/robot/xarm_net.hpp"
#include "sonospine/robot/xarm_protocol.hpp"

namespace sonospine::robot {

struct XArmConfig {
  std::string host;
  std::uint16_t command_port = 502;
  std::uint16_t report_port = 30000;
  xarm::ReportKind report_kind = xarm::ReportKind::Realtime;  ///< must match report_port
  std::chrono::milliseconds connect_timeout{3000};
  std::chrono::milliseconds reply_timeout{500};
  /// Stale threshold = stale_periods x the report's nominal period (5 ms on 30000, 10 ms on 30003).
  double stale_periods = 3.0;
  /// Largest joint speed a command may ask for (the xArm 6's 180 deg/s).
  double max_joint_speed_rad_per_s = 3.14159265358979;
  /// Longest deadman duration a command may carry.
  double max_command_duration_s = 1.0;
};

class XArmError : public HardwareError {
 public:
  enum class Kind { Connect, Timeout, Protocol, ConnectionLost, Rejected, Stale };
  XArmError(Kind kind, const std::string& what) : HardwareError(what), kind_(kind) {}
  Kind kind() const { return kind_; }

 private:
  Kind kind_;
};

/// Controller state read with get_state and get_error.
struct XArmStatus {
  int state = 0;          ///< xarm::arm_state
  int error_code = 0;     ///< controller error (C<code> in UFACTORY Studio), 0 = none
  int warn_code = 0;
  std::uint8_t last_status_byte = 0;  ///< status byte of the last reply
};

struct XArmCounters {
  std::uint64_t reports = 0;          ///< complete report frames parsed
  std::uint64_t replies = 0;          ///< command replies accepted
  std::uint64_t skipped_replies = 0;  ///< replies with another transaction id (late replies), skipped
  std::uint64_t stale_events = 0;     ///< times the report stream went stale
};

class XArmClient final : public RobotInterface {
 public:
  explicit XArmClient(XArmConfig config);
  ~XArmClient() override;
  XArmClient(const XArmClient&) = delete;
  XArmClient& operator=(const XArmClient&) = delete;

  /// Opens the command and report links and starts the report thread. Throws XArmError(Connect).
  void connect();
  /// Closes both links (does not stop the arm: the deadman of the last command does).
  void disconnect();
  /// Re-opens the command link only (after a timeout or protocol error closed it).
  void reconnectCommand();
  const XArmConfig& config() const { return config_; }

  // ---- commands: one request/reply each; throw XArmError ----
  /// Register 1: "type,axes,arm version,control box version,firmware version".
  std::string version();
  XArmStatus status();  ///< registers 13 and 15
  void motionEnable(bool on);
  void setModeNumber(int mode);   ///< register 19 (the arm enters STOP, as UFACTORY documents)
  void setState(int state);       ///< register 12: 0 start, 3 pause, 4 stop
  void cleanError();              ///< register 16
  void cleanWarning();            ///< register 17
  /// Register 81 as is: velocities (rad/s), sync flag, duration (s). Throws Rejected
  /// when the controller cannot perform motion (not enabled, wrong mode or state, error).
  void setJointVelocity(const VecN& qd_rad_per_s, double duration_s, bool sync = true);

  // ---- RobotInterface ----
  std::optional<JointStateSample> jointState() const override;
  LinkHealth health() const override;
  void enable(bool on) override;
  void setMode(RobotMode mode) override;
  void sendJointVelocity(const VecN& qd_rad_per_s, double duration_s) override;
  void stop() override;

  // ---- report stream ----
  std::optional<xarm::Report> latestReport() const;
  /// Waits for a report with sequence > after; nullopt on timeout or when the link is lost.
  std::optional<std::pair<xarm::Report, std::uint64_t>> waitForReport(std::uint64_t after,
                                                                      std::chrono::milliseconds timeout) const;
  /// Health of the report stream as of `now` (the watchdog rule, evaluated exactly).
  LinkHealth reportHealth(HwClock::time_point now) const;
  /// Health of the command link.
  LinkHealth commandHealth() const;
  double staleThreshold_s() const;
  XArmCounters counters() const;

 private:
  xarm::Reply transact(std::uint8_t reg, std::span<const std::uint8_t> params);
  void markCommandLost(const std::string& why);
  void reportLoop();
  void checkVelocity(const VecN& qd, double duration_s) const;

  XArmConfig config_;

  mutable std::mutex cmd_mutex_;  // serialises transactions; guards cmd_socket_, tid_, cmd_lost_
  xarm::TcpSocket cmd_socket_;
  std::uint16_t tid_ = 1;
  std::string cmd_lost_;  // non-empty once the command link is lost
  std::uint8_t last_status_ = 0;

  xarm::TcpSocket report_socket_;
  std::thread report_thread_;
  std::atomic<bool> stop_reader_{false};

  mutable std::mutex state_mutex_;  // guards everything below
  mutable std::condition_variable state_cv_;
  std::optional<xarm::Report> report_;
  std::uint64_t report_seq_ = 0;
  HwClock::time_point report_stamp_{};
  HwClock::time_point connected_at_{};
  bool report_started_ = false;
  std::string report_lost_;
  bool stale_flagged_ = false;
  xarm::Report previous_for_fd_{};  // previous report, for the 30003 finite-difference velocity
  bool have_previous_ = false;
  Eigen::Matrix<double, 6, 1> qd_estimate_ = Eigen::Matrix<double, 6, 1>::Zero();
  XArmCounters counters_;
};

}  // namespace sonospine::robot
