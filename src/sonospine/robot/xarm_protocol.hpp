#pragma once
// Byte layout of the xArm controller's private TCP protocol (port 502) and of
// its report streams (ports 30000 and 30003), as UFACTORY documents them.
// Sources and the facts relied on are listed in docs/hardware.md.
//
// Command frame (request):  tid u16 | protocol u16 = 0x0002 | length u16 | register u8 | params
// Reply:                     tid u16 | protocol u16          | length u16 | register u8 | status u8 | params
// The length counts the bytes after the length field. The header's integers
// are big-endian; fp32 parameters are little-endian.
//
// Report frame: total length u32 (big-endian, counting itself) followed by the
// fields; integers big-endian, fp32 little-endian. Joint angles are rad, TCP
// positions mm (converted to m here), orientations rad.
#include <array>
#include <cstddef>
#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include <Eigen/Core>

namespace sonospine::robot::xarm {

inline constexpr std::uint16_t kProtocolPrivate = 0x0002;  ///< UFACTORY's private protocol
inline constexpr std::uint16_t kProtocolModbus = 0x0000;   ///< standard Modbus TCP on the same port
inline constexpr std::size_t kHeaderSize = 6;              ///< tid, protocol, length
inline constexpr std::size_t kMaxFrameLength = 1024;       ///< largest length field accepted (SDK buffer size)
inline constexpr int kAxes = 7;                            ///< the protocol always carries 7 joints

/// Register numbers (UFACTORY private TCP protocol; xArm SDK UxbusReg).
namespace reg {
inline constexpr std::uint8_t kGetVersion = 1;
inline constexpr std::uint8_t kMotionEnable = 11;  ///< params: joint (8 = all), enable (0/1)
inline constexpr std::uint8_t kSetState = 12;      ///< params: 0 start, 3 pause, 4 stop
inline constexpr std::uint8_t kGetState = 13;      ///< reply: state
inline constexpr std::uint8_t kGetError = 15;      ///< reply: error code, warning code
inline constexpr std::uint8_t kCleanError = 16;
inline constexpr std::uint8_t kCleanWarn = 17;
inline constexpr std::uint8_t kSetMode = 19;       ///< params: mode
inline constexpr std::uint8_t kJointVelocity = 81; ///< params: 7 x fp32 rad/s, sync u8, duration fp32 s
}  // namespace reg

/// Bits of the reply's status byte.
namespace status {
inline constexpr std::uint8_t kError = 0x40;     ///< the controller has an uncleared error
inline constexpr std::uint8_t kWarning = 0x20;   ///< the controller has an uncleared warning
inline constexpr std::uint8_t kNotReady = 0x10;  ///< the arm cannot perform motion now
inline constexpr std::uint8_t kInvalid = 0x08;   ///< the command was invalid or failed (SDK reading)
}  // namespace status

/// Values of get_state and of the report's state nibble.
namespace arm_state {
inline constexpr int kMoving = 1;
inline constexpr int kSleeping = 2;  ///< ready, not moving
inline constexpr int kSuspended = 3;
inline constexpr int kStopped = 4;
}  // namespace arm_state

// Byte helpers (header integers big-endian, fp32 little-endian).
void putU16BE(std::vector<std::uint8_t>& out, std::uint16_t v);
void putF32LE(std::vector<std::uint8_t>& out, float v);
std::uint16_t getU16BE(const std::uint8_t* p);
std::uint32_t getU32BE(const std::uint8_t* p);
std::uint64_t getU64BE(const std::uint8_t* p);
float getF32LE(const std::uint8_t* p);

/// A complete request frame.
std::vector<std::uint8_t> encodeRequest(std::uint16_t tid, std::uint8_t reg, std::span<const std::uint8_t> params);

/// Parameters of register 81 (vc_set_joint_velocity): 7 fp32 velocities (rad/s),
/// the sync flag, and the duration (s) after which the arm stops by itself.
std::vector<std::uint8_t> jointVelocityParams(const std::array<float, kAxes>& qd_rad_per_s, bool sync, float duration_s);

/// A reply as read off the command socket.
struct Reply {
  std::uint16_t tid = 0;
  std::uint16_t protocol = 0;
  std::uint8_t reg = 0;
  std::uint8_t status = 0;
  std::vector<std::uint8_t> params;  ///< bytes after the status byte
};

/// Splits a complete reply frame (header + length bytes). Returns false and an
/// explanation for a frame that cannot be a reply of the private protocol.
bool decodeReply(std::span<const std::uint8_t> frame, Reply& out, std::string& why);

/// Which report stream.
enum class ReportKind {
  Realtime,  ///< port 30000, firmware >= 2.1.0, 250 Hz (200 Hz with an FT sensor); carries velocities
  Develop,   ///< port 30003, firmware >= 1.8.0, 100 Hz; no velocities
};

/// Fixed facts of each report stream.
struct ReportSpec {
  std::size_t min_length;      ///< shortest frame that holds every field used here
  std::size_t nominal_length;  ///< length of the documented frame
  std::size_t max_length;      ///< longest frame accepted (30003 frames stay below the 30000 minimum, so the layouts cannot be mistaken)
  std::uint16_t default_port;
  double nominal_period_s;
};
ReportSpec reportSpec(ReportKind kind);

/// Largest report frame accepted before the stream is declared corrupt.
inline constexpr std::size_t kMaxReportLength = 8192;

/// One report, in SI units. Fields a stream does not carry stay zero and their flag false.
struct Report {
  ReportKind kind = ReportKind::Realtime;
  std::uint32_t length = 0;
  std::uint64_t controller_time_us = 0;  ///< 30000 only
  int state = 0;                         ///< arm_state value
  int mode = 0;
  int cmd_count = 0;                     ///< commands cached in the controller
  Eigen::Matrix<double, 6, 1> q_rad = Eigen::Matrix<double, 6, 1>::Zero();
  Eigen::Matrix<double, 6, 1> qd_rad_per_s = Eigen::Matrix<double, 6, 1>::Zero();  ///< 30000 only
  Eigen::Matrix<double, 6, 1> tau_Nm = Eigen::Matrix<double, 6, 1>::Zero();        ///< estimated
  Eigen::Matrix<double, 6, 1> q_target_rad = Eigen::Matrix<double, 6, 1>::Zero();   ///< 30000 only
  Eigen::Matrix<double, 6, 1> qd_target_rad_per_s = Eigen::Matrix<double, 6, 1>::Zero();  ///< 30000 only
  Eigen::Matrix<double, 6, 1> currents_A = Eigen::Matrix<double, 6, 1>::Zero();     ///< 30000 only
  Eigen::Vector3d tcp_position_m = Eigen::Vector3d::Zero();
  Eigen::Vector3d tcp_rpy_rad = Eigen::Vector3d::Zero();  ///< roll, pitch, yaw: R = Rz(yaw) Ry(pitch) Rx(roll)
  Eigen::Matrix<double, 6, 1> tcp_speed = Eigen::Matrix<double, 6, 1>::Zero();     ///< m/s, rad/s; 30000 only
  Eigen::Matrix<double, 6, 1> ft_filtered = Eigen::Matrix<double, 6, 1>::Zero();   ///< UFACTORY FT sensor, N and N m
  Eigen::Matrix<double, 6, 1> ft_raw = Eigen::Matrix<double, 6, 1>::Zero();
  bool has_velocity = false;
  bool has_ft = false;
};

/// Plausibility limits of a decoded report (well beyond the xArm 6's joint
/// range of +-360 deg, 180 deg/s and 0.7 m reach): a value outside them, or
/// one not finite, means the frame is of the other layout or corrupt.
inline constexpr double kMaxPlausibleJointRad = 4.0 * 3.14159265358979;  ///< two turns
inline constexpr double kMaxPlausibleJointSpeed = 4.0 * 3.14159265358979;  ///< rad/s
inline constexpr double kMaxPlausibleTorque = 1000.0;                     ///< N m
inline constexpr double kMaxPlausibleCurrent = 100.0;                     ///< A
inline constexpr double kMaxPlausiblePose = 20.0;                         ///< m (TCP position), rad, m/s, rad/s
inline constexpr double kMaxPlausibleWrench = 10000.0;                    ///< N, N m

/// Parses one complete report frame (including its 4-byte length). Returns
/// false and an explanation when the frame is too short, its length field
/// disagrees with the bytes given, or a value is not plausible (above).
bool decodeReport(ReportKind kind, std::span<const std::uint8_t> frame, Report& out, std::string& why);

/// Rotation matrix of the controller's roll/pitch/yaw (fixed X-Y-Z angles).
Eigen::Matrix3d rpyToRotation(const Eigen::Vector3d& rpy_rad);

}  // namespace sonospine::robot::xarm
