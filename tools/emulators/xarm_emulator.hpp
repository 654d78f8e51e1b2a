#pragma once
// XArmEmulator: a small TCP server that speaks the xArm controller's documented
// protocol for the registers a scan uses (command port, private protocol 0x0002)
// and serves the real-time (30000 layout) and develop (30003 layout) report
// streams. Written from UFACTORY's documentation, independently of the client
// in src/sonospine/robot, so that tests check one against the other.
//
// Behaviour (docs/hardware.md, "xArm emulator"):
//   - registers 1, 11, 12, 13, 15, 16, 17, 19 and 81; enable / mode / state as
//     UFACTORY documents them (enable, set mode and clean error put the arm in STOP;
//     set state 0 makes an enabled, error-free arm ready);
//   - joint velocities (mode 4) are integrated exactly in time and end at the
//     command's duration (the deadman); refused with status bit 0x10 when the arm
//     cannot move (not enabled, other mode, STOP, error);
//   - malformed requests: unknown register or wrong parameter size -> reply with
//     status bit 0x08 (the SDKs' "invalid"); protocol id 0x0000 -> standard
//     Modbus TCP exception 0x01; any other protocol id, a length field of 0 or
//     above 1024, or a request left incomplete for request_timeout -> the
//     connection is closed.
#include <array>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

namespace sonospine::emulators {

struct XArmEmulatorConfig {
  std::string bind_address = "127.0.0.1";
  std::uint16_t command_port = 0;   ///< 0: an ephemeral port (see commandPort())
  std::uint16_t realtime_port = 0;  ///< 30000 layout
  std::uint16_t develop_port = 0;   ///< 30003 layout
  double realtime_period_s = 0.004;  ///< 250 Hz
  double develop_period_s = 0.01;    ///< 100 Hz
  bool develop_with_ft = false;      ///< 135-byte 30003 frames (with FT fields) instead of 87
  std::chrono::milliseconds request_timeout{1000};  ///< an incomplete request older than this closes the connection
  std::array<double, 6> q0_rad{0.0, -0.5, -0.7, 0.0, 1.2, 0.0};
  std::array<double, 6> tcp_pose_mm_rad{300.0, 0.0, 150.0, 3.14159265358979, 0.0, 0.0};  ///< reported as is
  std::array<double, 6> tau_Nm{0.5, 12.0, 8.0, 0.2, 1.5, 0.05};                          ///< reported as is
  std::string version = "6,6,XI1304,AC1303,v2.3.0";
};

/// One-shot faults, consumed by the next reply or report frame.
enum class XArmFault {
  None,
  TruncateNextReply,         ///< send only the first half of the next reply, then nothing
  WrongProtocolInNextReply,  ///< next reply carries protocol id 0x0003
  LateReplyBeforeNext,       ///< send a reply with the previous transaction id before the next reply
  CorruptReportLength,       ///< next report frame has the length field 3
  TruncateReportAndClose,    ///< send half a report frame, then close every report connection
};

class XArmEmulator {
 public:
  explicit XArmEmulator(XArmEmulatorConfig config = {});
  ~XArmEmulator();
  XArmEmulator(const XArmEmulator&) = delete;
  XArmEmulator& operator=(const XArmEmulator&) = delete;

  /// Binds the three ports and starts the server thread. Throws std::runtime_error.
  void start();
  void stop();
  std::uint16_t commandPort() const { return ports_[0]; }
  std::uint16_t realtimePort() const { return ports_[1]; }
  std::uint16_t developPort() const { return ports_[2]; }

  struct Snapshot {
    bool enabled = false;
    int mode = 0;
    int state = 4;
    int error = 0;
    int warn = 0;
    std::array<double, 6> q_rad{};
    std::array<double, 6> qd_rad_per_s{};  ///< velocity being executed now
    std::uint64_t requests = 0;            ///< well-formed private-protocol requests handled
    std::uint64_t velocity_commands = 0;   ///< accepted register-81 commands
    std::uint64_t refused_velocity = 0;    ///< refused register-81 commands
    std::uint64_t invalid_replies = 0;     ///< replies sent with status bit 0x08
    std::uint64_t modbus_exceptions = 0;   ///< standard Modbus TCP exceptions sent
    std::uint64_t closed_connections = 0;  ///< connections the emulator closed for a malformed request
    int command_clients = 0;
    int report_clients = 0;
  };
  Snapshot snapshot();

  void setError(int code);    ///< raises a controller error: motion stops, state STOP
  void setWarning(int code);
  void pauseReports(bool paused);  ///< keeps the report connections open but sends nothing
  void dropConnections();          ///< closes every client connection now (returns when done)
  void injectFault(XArmFault fault);

 private:
  struct Client {
    int fd = -1;
    int kind = 0;  // 0 command, 1 realtime, 2 develop
    std::vector<std::uint8_t> rx;
    std::chrono::steady_clock::time_point partial_since{};
  };
  void loop();
  void advance(std::chrono::steady_clock::time_point now);
  bool handleCommandBytes(Client& c);  // false: close the connection
  std::vector<std::uint8_t> handlePrivate(std::uint16_t tid, const std::uint8_t* body, std::size_t n);
  std::uint8_t statusByte() const;
  std::vector<std::uint8_t> reportFrame(int kind, std::chrono::steady_clock::time_point now);
  void wake();

  XArmEmulatorConfig config_;
  int listeners_[3] = {-1, -1, -1};
  std::uint16_t ports_[3] = {0, 0, 0};
  int wake_pipe_[2] = {-1, -1};
  std::thread thread_;
  std::atomic<bool> running_{false};
  std::vector<Client> clients_;  // server thread only

  std::mutex mutex_;  // guards everything below
  std::condition_variable cv_;
  bool enabled_ = false;
  int mode_ = 0;
  int state_ = 4;
  int error_ = 0;
  int warn_ = 0;
  std::array<double, 7> q_{};
  std::array<double, 7> qd_{};
  std::chrono::steady_clock::time_point t_last_{};
  std::chrono::steady_clock::time_point deadline_{};
  bool has_deadline_ = false;
  bool paused_ = false;
  bool drop_requested_ = false;
  XArmFault fault_ = XArmFault::None;
  std::chrono::steady_clock::time_point t0_{};
  Snapshot counters_;
};

}  // namespace sonospine::emulators
