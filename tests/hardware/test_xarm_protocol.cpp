// xArm frame layouts against the byte examples in UFACTORY's protocol documentation.
#include <gtest/gtest.h>

#include <bit>
#include <cmath>
#include <numbers>
#include <vector>

#include "sonospine/robot/xarm_protocol.hpp"

namespace x = sonospine::robot::xarm;
using Bytes = std::vector<std::uint8_t>;

namespace {

// Little-endian fp32 / big-endian integers written at explicit offsets, as a third,
// hand-written reading of the documented report tables.
void f32(Bytes& b, std::size_t at, float v) {
  const auto u = std::bit_cast<std::uint32_t>(v);
  for (int i = 0; i < 4; ++i) b[at + static_cast<std::size_t>(i)] = static_cast<std::uint8_t>(u >> (8 * i));
}
void u32be(Bytes& b, std::size_t at, std::uint32_t v) {
  for (int i = 0; i < 4; ++i) b[at + static_cast<std::size_t>(i)] = static_cast<std::uint8_t>(v >> (24 - 8 * i));
}

}  // namespace

TEST(XArmProtocol, RequestsMatchTheDocumentedBytes) {
  // "Enable/Disable servo", register 11: 00 01 00 02 00 03 0B 08 01
  const std::uint8_t enable[] = {8, 1};
  EXPECT_EQ(x::encodeRequest(1, x::reg::kMotionEnable, enable), (Bytes{0x00, 0x01, 0x00, 0x02, 0x00, 0x03, 0x0B, 0x08, 0x01}));
  // "Motion state setting", register 12: 00 01 00 02 00 02 0C 00
  const std::uint8_t start[] = {0};
  EXPECT_EQ(x::encodeRequest(1, x::reg::kSetState, start), (Bytes{0x00, 0x01, 0x00, 0x02, 0x00, 0x02, 0x0C, 0x00}));
  // "Get the motion state", register 13: 00 01 00 02 00 01 0D
  EXPECT_EQ(x::encodeRequest(1, x::reg::kGetState, {}), (Bytes{0x00, 0x01, 0x00, 0x02, 0x00, 0x01, 0x0D}));
  // Transaction ids are big-endian.
  EXPECT_EQ(x::encodeRequest(0x1234, x::reg::kGetError, {})[0], 0x12);
  EXPECT_EQ(x::encodeRequest(0x1234, x::reg::kGetError, {})[1], 0x34);
}

TEST(XArmProtocol, JointVelocityMatchesTheDocumentedExample) {
  // Register 81 example: J1 pi/6, J2 -0.1 rad/s, sync 1, duration 0.2 s. The documented
  // fp32 bytes are one unit in the last place below the nearest floats (91 vs 92 ...),
  // so the floats are compared by value and everything else byte for byte.
  const Bytes doc = {0x00, 0x01, 0x00, 0x02, 0x00, 0x22, 0x51, 0x91, 0x0A, 0x06, 0x3F, 0xCC, 0xCC, 0xCC, 0xBD,
                     0,    0,    0,    0,    0,    0,    0,    0,    0,    0,    0,    0,    0,    0,    0,
                     0,    0,    0,    0,    0,    0x01, 0xCC, 0xCC, 0x4C, 0x3E};
  std::array<float, 7> v{static_cast<float>(std::numbers::pi / 6), -0.1f, 0, 0, 0, 0, 0};
  const Bytes ours = x::encodeRequest(1, x::reg::kJointVelocity, x::jointVelocityParams(v, true, 0.2f));
  ASSERT_EQ(ours.size(), doc.size());
  for (std::size_t i = 0; i < 7; ++i) EXPECT_EQ(ours[i], doc[i]) << "header byte " << i;
  for (std::size_t j = 0; j < 7; ++j)
    EXPECT_NEAR(x::getF32LE(ours.data() + 7 + 4 * j), x::getF32LE(doc.data() + 7 + 4 * j), 1e-6) << "joint " << j + 1;
  EXPECT_EQ(ours[35], doc[35]);  // sync flag
  EXPECT_NEAR(x::getF32LE(ours.data() + 36), x::getF32LE(doc.data() + 36), 1e-6);
  EXPECT_NEAR(x::getF32LE(doc.data() + 36), 0.2, 1e-6);
}

TEST(XArmProtocol, RepliesDecodeAsDocumented) {
  x::Reply r;
  std::string why;
  // "Get the motion state" reply: 00 01 00 02 00 03 0D 00 02 (sleeping).
  ASSERT_TRUE(x::decodeReply(Bytes{0x00, 0x01, 0x00, 0x02, 0x00, 0x03, 0x0D, 0x00, 0x02}, r, why)) << why;
  EXPECT_EQ(r.tid, 1);
  EXPECT_EQ(r.protocol, x::kProtocolPrivate);
  EXPECT_EQ(r.reg, x::reg::kGetState);
  EXPECT_EQ(r.status, 0);
  ASSERT_EQ(r.params.size(), 1u);
  EXPECT_EQ(r.params[0], x::arm_state::kSleeping);
  // "Enable" reply: 00 01 00 02 00 02 0B 10 (status bit 4: cannot move yet).
  ASSERT_TRUE(x::decodeReply(Bytes{0x00, 0x01, 0x00, 0x02, 0x00, 0x02, 0x0B, 0x10}, r, why));
  EXPECT_EQ(r.status & x::status::kNotReady, x::status::kNotReady);
  EXPECT_TRUE(r.params.empty());
  // A length field that disagrees with the bytes, and a frame without a status byte.
  EXPECT_FALSE(x::decodeReply(Bytes{0x00, 0x01, 0x00, 0x02, 0x00, 0x04, 0x0F, 0x00, 0x00}, r, why));
  EXPECT_NE(why.find("length field 4"), std::string::npos) << why;
  EXPECT_FALSE(x::decodeReply(Bytes{0x00, 0x01, 0x00, 0x02, 0x00, 0x01, 0x0F}, r, why));
}

TEST(XArmProtocol, RealtimeReportOffsetsAndUnits) {
  // Port 30000 table (1-based bytes): timestamp 5-12, state/mode 13, target joints 33-60,
  // actual joints 117-144, velocities 145-172, torques 229-256, actual TCP pose 473-496.
  Bytes f(784, 0);
  u32be(f, 0, 784);
  f[4] = 0x00, f[5] = 0x00, f[6] = 0x00, f[7] = 0x01, f[8] = 0x00, f[9] = 0x00, f[10] = 0x00, f[11] = 0x02;
  f[12] = 0x41;  // mode 4, state 1
  f[14] = 3;     // 3 cached commands
  for (int j = 0; j < 7; ++j) {
    f32(f, 32 + 4 * j, 0.5f + j);
    f32(f, 116 + 4 * j, 0.1f * static_cast<float>(j + 1));
    f32(f, 144 + 4 * j, -0.01f * static_cast<float>(j + 1));
    f32(f, 200 + 4 * j, 1.5f);
    f32(f, 228 + 4 * j, 2.0f * static_cast<float>(j + 1));
  }
  const float pose[6] = {300.0f, -20.0f, 150.0f, 3.0f, 0.1f, -0.2f};
  for (int k = 0; k < 6; ++k) f32(f, 472 + 4 * k, pose[k]);
  const float speed[6] = {10.0f, 0, 0, 0.5f, 0, 0};
  for (int k = 0; k < 6; ++k) f32(f, 496 + 4 * k, speed[k]);
  for (int k = 0; k < 6; ++k) f32(f, 712 + 4 * k, 1.0f + k);
  x::Report r;
  std::string why;
  ASSERT_TRUE(x::decodeReport(x::ReportKind::Realtime, f, r, why)) << why;
  EXPECT_EQ(r.controller_time_us, (1ull << 32) + 2);
  EXPECT_EQ(r.state, 1);
  EXPECT_EQ(r.mode, 4);
  EXPECT_EQ(r.cmd_count, 3);
  for (int j = 0; j < 6; ++j) {
    EXPECT_NEAR(r.q_rad[j], 0.1 * (j + 1), 1e-6);
    EXPECT_NEAR(r.qd_rad_per_s[j], -0.01 * (j + 1), 1e-7);
    EXPECT_NEAR(r.tau_Nm[j], 2.0 * (j + 1), 1e-6);
    EXPECT_NEAR(r.q_target_rad[j], 0.5 + j, 1e-6);
    EXPECT_NEAR(r.currents_A[j], 1.5, 1e-6);
    EXPECT_NEAR(r.ft_filtered[j], 1.0 + j, 1e-6);
  }
  EXPECT_TRUE(r.has_velocity);
  EXPECT_TRUE(r.has_ft);
  EXPECT_NEAR(r.tcp_position_m.x(), 0.300, 1e-7);  // mm -> m
  EXPECT_NEAR(r.tcp_position_m.y(), -0.020, 1e-7);
  EXPECT_NEAR(r.tcp_position_m.z(), 0.150, 1e-7);
  EXPECT_NEAR(r.tcp_rpy_rad.x(), 3.0, 1e-6);
  EXPECT_NEAR(r.tcp_speed[0], 0.010, 1e-7);  // mm/s -> m/s
  EXPECT_NEAR(r.tcp_speed[3], 0.5, 1e-7);    // rad/s unchanged

  // Shorter than the fields used, or a length field that disagrees.
  Bytes shorter(400, 0);
  u32be(shorter, 0, 400);
  EXPECT_FALSE(x::decodeReport(x::ReportKind::Realtime, shorter, r, why));
  u32be(f, 0, 700);
  EXPECT_FALSE(x::decodeReport(x::ReportKind::Realtime, f, r, why));
}

TEST(XArmProtocol, DevelopReportWithAndWithoutFtFields) {
  // Port 30003: state/mode 5, commands 6-7, joints 8-35, TCP pose 36-59, torques 60-87, FT 88-135.
  for (const std::size_t n : {std::size_t{87}, std::size_t{135}}) {
    Bytes f(n, 0);
    u32be(f, 0, static_cast<std::uint32_t>(n));
    f[4] = 0x42;
    for (int j = 0; j < 7; ++j) {
      f32(f, 7 + 4 * j, -0.2f * static_cast<float>(j));
      f32(f, 59 + 4 * j, 0.3f * static_cast<float>(j));
    }
    for (int k = 0; k < 6; ++k) f32(f, 35 + 4 * k, k < 3 ? 100.0f * static_cast<float>(k + 1) : 0.25f);
    if (n == 135)
      for (int k = 0; k < 6; ++k) f32(f, 87 + 4 * k, 5.0f);
    x::Report r;
    std::string why;
    ASSERT_TRUE(x::decodeReport(x::ReportKind::Develop, f, r, why)) << why;
    EXPECT_EQ(r.state, 2);
    EXPECT_EQ(r.mode, 4);
    EXPECT_FALSE(r.has_velocity);
    EXPECT_EQ(r.has_ft, n == 135);
    for (int j = 0; j < 6; ++j) {
      EXPECT_NEAR(r.q_rad[j], -0.2 * j, 1e-6);
      EXPECT_NEAR(r.tau_Nm[j], 0.3 * j, 1e-6);
    }
    EXPECT_NEAR(r.tcp_position_m.z(), 0.3, 1e-7);
    if (n == 135) {
      EXPECT_NEAR(r.ft_filtered[2], 5.0, 1e-6);
    }
  }
}

TEST(XArmProtocol, ImplausibleReportsAndTheOtherLayoutAreRefused) {
  // A 30003 frame whose joint angle is 1e30 rad, or not a number: refused with the joint named.
  Bytes f(87, 0);
  u32be(f, 0, 87);
  f[4] = 0x42;
  x::Report r;
  std::string why;
  ASSERT_TRUE(x::decodeReport(x::ReportKind::Develop, f, r, why)) << why;
  f32(f, 7 + 4 * 2, 1e30f);
  EXPECT_FALSE(x::decodeReport(x::ReportKind::Develop, f, r, why));
  EXPECT_NE(why.find("joint angle 3 is 1e+30 rad, not within +-12.5664"), std::string::npos) << why;
  f32(f, 7 + 4 * 2, std::nanf(""));
  EXPECT_FALSE(x::decodeReport(x::ReportKind::Develop, f, r, why));
  EXPECT_NE(why.find("joint angle 3 is nan"), std::string::npos) << why;
  // Two turns is still a joint angle (joints turn +-360 deg); a TCP 25 m away is not a position.
  f32(f, 7 + 4 * 2, 12.5f);
  EXPECT_TRUE(x::decodeReport(x::ReportKind::Develop, f, r, why)) << why;
  f32(f, 35, 25000.0f);  // mm
  EXPECT_FALSE(x::decodeReport(x::ReportKind::Develop, f, r, why));
  EXPECT_NE(why.find("TCP pose 1 is 25 m or rad"), std::string::npos) << why;

  // A 30000 frame (784 bytes) read with the 30003 layout: too long for it.
  Bytes rt(784, 0);
  u32be(rt, 0, 784);
  EXPECT_FALSE(x::decodeReport(x::ReportKind::Develop, rt, r, why));
  EXPECT_NE(why.find("longer than 495 (a stream of the 30000 layout?)"), std::string::npos) << why;
  // And a 30003 frame read with the 30000 layout: too short.
  EXPECT_FALSE(x::decodeReport(x::ReportKind::Realtime, f, r, why));
  EXPECT_NE(why.find("shorter than 496 (a stream of the 30003 layout?)"), std::string::npos) << why;
  // A 30000 torque of 1e6 N m.
  f32(rt, 228 + 4 * 5, 1e6f);
  EXPECT_FALSE(x::decodeReport(x::ReportKind::Realtime, rt, r, why));
  EXPECT_NE(why.find("joint torque 6 is 1e+06 N m"), std::string::npos) << why;
}

TEST(XArmProtocol, RollPitchYawIsFixedXyz) {
  // R = Rz(yaw) Ry(pitch) Rx(roll): roll pi flips y and z (the documented "probe down" pose).
  const Eigen::Matrix3d R = x::rpyToRotation({std::numbers::pi, 0, 0});
  EXPECT_TRUE(R.isApprox(Eigen::Vector3d(1, -1, -1).asDiagonal().toDenseMatrix(), 1e-12));
  const Eigen::Matrix3d Rz = x::rpyToRotation({0, 0, std::numbers::pi / 2});
  EXPECT_TRUE((Rz * Eigen::Vector3d::UnitX()).isApprox(Eigen::Vector3d::UnitY(), 1e-12));
  // Order: roll first about the fixed X, then pitch about the fixed Y.
  const Eigen::Matrix3d Rxy = x::rpyToRotation({std::numbers::pi / 2, std::numbers::pi / 2, 0});
  EXPECT_TRUE((Rxy * Eigen::Vector3d::UnitY()).isApprox(Eigen::Vector3d::UnitX(), 1e-12));
}
