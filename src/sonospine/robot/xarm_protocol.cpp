#include "sonospine/robot/xarm_protocol.hpp"

#include <Eigen/Geometry>
#include <bit>
#include <cmath>
#include <cstdio>
#include <cstring>

namespace sonospine::robot::xarm {

void putU16BE(std::vector<std::uint8_t>& out, std::uint16_t v) {
  out.push_back(static_cast<std::uint8_t>(v >> 8));
  out.push_back(static_cast<std::uint8_t>(v & 0xFF));
}

void putF32LE(std::vector<std::uint8_t>& out, float v) {
  const auto u = std::bit_cast<std::uint32_t>(v);
  for (int i = 0; i < 4; ++i) out.push_back(static_cast<std::uint8_t>((u >> (8 * i)) & 0xFF));
}

std::uint16_t getU16BE(const std::uint8_t* p) { return static_cast<std::uint16_t>((p[0] << 8) | p[1]); }

std::uint32_t getU32BE(const std::uint8_t* p) {
  return (static_cast<std::uint32_t>(p[0]) << 24) | (static_cast<std::uint32_t>(p[1]) << 16) |
         (static_cast<std::uint32_t>(p[2]) << 8) | static_cast<std::uint32_t>(p[3]);
}

std::uint64_t getU64BE(const std::uint8_t* p) {
  return (static_cast<std::uint64_t>(getU32BE(p)) << 32) | getU32BE(p + 4);
}

float getF32LE(const std::uint8_t* p) {
  std::uint32_t u = 0;
  for (int i = 0; i < 4; ++i) u |= static_cast<std::uint32_t>(p[i]) << (8 * i);
  return std::bit_cast<float>(u);
}

std::vector<std::uint8_t> encodeRequest(std::uint16_t tid, std::uint8_t reg, std::span<const std::uint8_t> params) {
  std::vector<std::uint8_t> f;
  f.reserve(kHeaderSize + 1 + params.size());
  putU16BE(f, tid);
  putU16BE(f, kProtocolPrivate);
  putU16BE(f, static_cast<std::uint16_t>(1 + params.size()));
  f.push_back(reg);
  f.insert(f.end(), params.begin(), params.end());
  return f;
}

std::vector<std::uint8_t> jointVelocityParams(const std::array<float, kAxes>& qd, bool sync, float duration_s) {
  std::vector<std::uint8_t> p;
  p.reserve(4 * kAxes + 5);
  for (float v : qd) putF32LE(p, v);
  p.push_back(sync ? 1 : 0);
  putF32LE(p, duration_s);
  return p;
}

bool decodeReply(std::span<const std::uint8_t> frame, Reply& out, std::string& why) {
  if (frame.size() < kHeaderSize + 2) {
    why = "reply of " + std::to_string(frame.size()) + " bytes is shorter than a header, register and status";
    return false;
  }
  const std::size_t length = getU16BE(frame.data() + 4);
  if (length + kHeaderSize != frame.size()) {
    why = "reply length field " + std::to_string(length) + " disagrees with " + std::to_string(frame.size() - kHeaderSize) +
          " bytes after the header";
    return false;
  }
  out.tid = getU16BE(frame.data());
  out.protocol = getU16BE(frame.data() + 2);
  out.reg = frame[6];
  out.status = frame[7];
  out.params.assign(frame.begin() + 8, frame.end());
  return true;
}

ReportSpec reportSpec(ReportKind kind) {
  // 30000 runs at 250 Hz, or 200 Hz with an FT sensor: the slower rate is the nominal period.
  if (kind == ReportKind::Realtime) return {496, 784, kMaxReportLength, 30000, 1.0 / 200.0};
  return {87, 87, 495, 30003, 1.0 / 100.0};
}

namespace {

Eigen::Matrix<double, 6, 1> f32x6(const std::uint8_t* p) {
  Eigen::Matrix<double, 6, 1> v;
  for (int i = 0; i < 6; ++i) v[i] = getF32LE(p + 4 * i);
  return v;
}

// Byte offsets (0-based) in the port 30000 frame (UFACTORY "Data Description of TCP port").
namespace rt {
constexpr std::size_t kTimestamp = 4, kStateMode = 12, kCmdNum = 13, kTargetQ = 32, kTargetQd = 60, kQ = 116,
                      kQd = 144, kCurrents = 200, kTorques = 228, kTcpPose = 472, kTcpSpeed = 496, kFtRaw = 688,
                      kFtFiltered = 712;
}
// Byte offsets in the port 30003 frame.
namespace dev {
constexpr std::size_t kStateMode = 4, kCmdNum = 5, kQ = 7, kTcpPose = 35, kTorques = 59, kFtFiltered = 87,
                      kFtRaw = 111, kFtEnd = 135;
}

void setPose(const std::uint8_t* p, Report& r) {
  const auto pose = f32x6(p);
  r.tcp_position_m = pose.head<3>() * 1e-3;
  r.tcp_rpy_rad = pose.tail<3>();
}

/// The first component of v outside [-limit, limit] (or not finite), or -1.
int firstImplausible(const Eigen::Matrix<double, 6, 1>& v, double limit) {
  for (int i = 0; i < 6; ++i) {
    if (!(std::abs(v[i]) <= limit)) return i;
  }
  return -1;
}

std::string number(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.6g", v);
  return buf;
}

/// Values no xArm reports: a frame of the other layout, or a corrupt stream
/// whose length field happens to fit. The limits are well beyond the arm's
/// (joints +-360 deg, 180 deg/s; reach 0.7 m) so that only nonsense is refused.
bool plausible(const Report& r, std::string& why) {
  struct Check {
    const char* what;
    const Eigen::Matrix<double, 6, 1>* v;
    double limit;
    const char* unit;
  };
  Eigen::Matrix<double, 6, 1> pose;
  pose << r.tcp_position_m, r.tcp_rpy_rad;
  const Check checks[] = {{"joint angle", &r.q_rad, kMaxPlausibleJointRad, "rad"},
                          {"target joint angle", &r.q_target_rad, kMaxPlausibleJointRad, "rad"},
                          {"joint speed", &r.qd_rad_per_s, kMaxPlausibleJointSpeed, "rad/s"},
                          {"target joint speed", &r.qd_target_rad_per_s, kMaxPlausibleJointSpeed, "rad/s"},
                          {"joint torque", &r.tau_Nm, kMaxPlausibleTorque, "N m"},
                          {"joint current", &r.currents_A, kMaxPlausibleCurrent, "A"},
                          {"TCP pose", &pose, kMaxPlausiblePose, "m or rad"},
                          {"TCP speed", &r.tcp_speed, kMaxPlausiblePose, "m/s or rad/s"},
                          {"FT reading", &r.ft_filtered, kMaxPlausibleWrench, "N or N m"},
                          {"raw FT reading", &r.ft_raw, kMaxPlausibleWrench, "N or N m"}};
  for (const Check& c : checks) {
    const int i = firstImplausible(*c.v, c.limit);
    if (i < 0) continue;
    why = std::string("report of ") + std::to_string(r.length) + " bytes: " + c.what + " " + std::to_string(i + 1) + " is " +
          number((*c.v)[i]) + " " + c.unit + ", not within +-" + number(c.limit) + " (a stream of the other report layout? " +
          (r.kind == ReportKind::Realtime ? "this client reads the 30000 layout" : "this client reads the 30003 layout") + ")";
    return false;
  }
  return true;
}

}  // namespace

bool decodeReport(ReportKind kind, std::span<const std::uint8_t> frame, Report& r, std::string& why) {
  const ReportSpec spec = reportSpec(kind);
  if (frame.size() < 4) {
    why = "report frame shorter than its length field";
    return false;
  }
  const std::uint32_t length = getU32BE(frame.data());
  if (length != frame.size()) {
    why = "report length field " + std::to_string(length) + " disagrees with " + std::to_string(frame.size()) + " bytes";
    return false;
  }
  if (length > spec.max_length) {
    why = "report of " + std::to_string(length) + " bytes is longer than " + std::to_string(spec.max_length) +
          (kind == ReportKind::Develop ? " (a stream of the 30000 layout?)" : "");
    return false;
  }
  if (length < spec.min_length) {
    why = "report of " + std::to_string(length) + " bytes is shorter than " + std::to_string(spec.min_length) +
          (kind == ReportKind::Realtime ? " (a stream of the 30003 layout?)" : "");
    return false;
  }
  const std::uint8_t* d = frame.data();
  r = Report{};
  r.kind = kind;
  r.length = length;
  if (kind == ReportKind::Realtime) {
    r.controller_time_us = getU64BE(d + rt::kTimestamp);
    r.state = d[rt::kStateMode] & 0x0F;
    r.mode = d[rt::kStateMode] >> 4;
    r.cmd_count = getU16BE(d + rt::kCmdNum);
    r.q_target_rad = f32x6(d + rt::kTargetQ);
    r.qd_target_rad_per_s = f32x6(d + rt::kTargetQd);
    r.q_rad = f32x6(d + rt::kQ);
    r.qd_rad_per_s = f32x6(d + rt::kQd);
    r.currents_A = f32x6(d + rt::kCurrents);
    r.tau_Nm = f32x6(d + rt::kTorques);
    setPose(d + rt::kTcpPose, r);
    r.has_velocity = true;
    if (length >= rt::kTcpSpeed + 24) {
      r.tcp_speed = f32x6(d + rt::kTcpSpeed);
      r.tcp_speed.head<3>() *= 1e-3;
    }
    if (length >= rt::kFtFiltered + 24) {
      r.ft_raw = f32x6(d + rt::kFtRaw);
      r.ft_filtered = f32x6(d + rt::kFtFiltered);
      r.has_ft = true;
    }
  } else {
    r.state = d[dev::kStateMode] & 0x0F;
    r.mode = d[dev::kStateMode] >> 4;
    r.cmd_count = getU16BE(d + dev::kCmdNum);
    r.q_rad = f32x6(d + dev::kQ);
    setPose(d + dev::kTcpPose, r);
    r.tau_Nm = f32x6(d + dev::kTorques);
    if (length >= dev::kFtEnd) {
      r.ft_filtered = f32x6(d + dev::kFtFiltered);
      r.ft_raw = f32x6(d + dev::kFtRaw);
      r.has_ft = true;
    }
  }
  return plausible(r, why);
}

Eigen::Matrix3d rpyToRotation(const Eigen::Vector3d& rpy) {
  return (Eigen::AngleAxisd(rpy[2], Eigen::Vector3d::UnitZ()) * Eigen::AngleAxisd(rpy[1], Eigen::Vector3d::UnitY()) *
          Eigen::AngleAxisd(rpy[0], Eigen::Vector3d::UnitX()))
      .toRotationMatrix();
}

}  // namespace sonospine::robot::xarm
