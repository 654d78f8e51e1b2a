// XArmClient against XArmEmulator over loopback on ephemeral ports: every message
// the client uses, malformed and short frames, faults in replies and reports, a
// connection dropped mid-stream and a stalled report stream.
#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <functional>
#include <thread>
#include <vector>

#include "emulators/xarm_emulator.hpp"
#include "sonospine/robot/xarm_client.hpp"

using namespace std::chrono_literals;
using sonospine::emulators::XArmEmulator;
using sonospine::emulators::XArmEmulatorConfig;
using sonospine::emulators::XArmFault;
using sonospine::robot::HwClock;
using sonospine::robot::LinkState;
using sonospine::robot::RobotMode;
using sonospine::robot::VecN;
using sonospine::robot::XArmClient;
using sonospine::robot::XArmConfig;
using sonospine::robot::XArmError;
using Kind = XArmError::Kind;
namespace xp = sonospine::robot::xarm;

namespace {

XArmEmulatorConfig emulatorConfig() {
  XArmEmulatorConfig c;
  c.request_timeout = 200ms;
  return c;
}

// Tests that are not about the watchdog use a wide stale threshold (40 periods), so a
// loaded CI machine that delays the emulator's thread does not trip it; the watchdog
// tests set the default 3 periods.
XArmConfig clientConfig(const XArmEmulator& emu, xp::ReportKind kind = xp::ReportKind::Realtime,
                        double stale_periods = 40.0) {
  XArmConfig c;
  c.stale_periods = stale_periods;
  c.host = "127.0.0.1";
  c.command_port = emu.commandPort();
  c.report_kind = kind;
  c.report_port = kind == xp::ReportKind::Realtime ? emu.realtimePort() : emu.developPort();
  c.connect_timeout = 1000ms;
  c.reply_timeout = 300ms;
  return c;
}

template <typename F>
bool eventually(F&& pred, std::chrono::milliseconds within) {
  const auto end = HwClock::now() + within;
  while (HwClock::now() < end) {
    if (pred()) return true;
    std::this_thread::sleep_for(1ms);
  }
  return pred();
}

Kind kindOf(const std::function<void()>& f) {
  try {
    f();
  } catch (const XArmError& e) {
    return e.kind();
  }
  ADD_FAILURE() << "no XArmError thrown";
  return Kind::Connect;
}

std::string messageOf(const std::function<void()>& f) {
  try {
    f();
  } catch (const std::exception& e) {
    return e.what();
  }
  return "(nothing thrown)";
}

// A raw TCP connection for sending hand-made frames.
class Raw {
 public:
  explicit Raw(std::uint16_t port) {
    fd_ = ::socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in sa{};
    sa.sin_family = AF_INET;
    sa.sin_port = htons(port);
    ::inet_pton(AF_INET, "127.0.0.1", &sa.sin_addr);
    EXPECT_EQ(::connect(fd_, reinterpret_cast<sockaddr*>(&sa), sizeof sa), 0);
  }
  ~Raw() { ::close(fd_); }
  void send(const std::vector<std::uint8_t>& b) { ASSERT_EQ(::send(fd_, b.data(), b.size(), MSG_NOSIGNAL), static_cast<ssize_t>(b.size())); }
  // Bytes received within `within`; *closed tells whether the peer closed the connection.
  std::vector<std::uint8_t> recv(std::size_t want, std::chrono::milliseconds within, bool* closed) {
    std::vector<std::uint8_t> out;
    *closed = false;
    const auto end = HwClock::now() + within;
    while (out.size() < want && HwClock::now() < end) {
      pollfd p{fd_, POLLIN, 0};
      if (::poll(&p, 1, 5) <= 0) continue;
      std::uint8_t b[256];
      const ssize_t r = ::recv(fd_, b, sizeof b, 0);
      if (r <= 0) {
        *closed = true;
        break;
      }
      out.insert(out.end(), b, b + r);
    }
    return out;
  }

 private:
  int fd_ = -1;
};

class XArmClientTest : public ::testing::Test {
 protected:
  void SetUp() override {
    emu_ = std::make_unique<XArmEmulator>(emulatorConfig());
    emu_->start();
    client_ = std::make_unique<XArmClient>(clientConfig(*emu_));
    client_->connect();
    ASSERT_TRUE(client_->waitForReport(0, 1000ms)) << "no report within 1 s";
  }
  void ready() {
    client_->enable(true);
    client_->setMode(RobotMode::JointVelocity);
  }
  std::unique_ptr<XArmEmulator> emu_;
  std::unique_ptr<XArmClient> client_;
};

}  // namespace

TEST_F(XArmClientTest, ReadsVersionStatusAndTheRealtimeReport) {
  EXPECT_EQ(client_->version(), "6,6,XI1304,AC1303,v2.3.0");
  const auto st = client_->status();
  EXPECT_EQ(st.state, xp::arm_state::kStopped);
  EXPECT_EQ(st.error_code, 0);
  EXPECT_EQ(st.warn_code, 0);
  const auto rep = client_->latestReport();
  ASSERT_TRUE(rep);
  const auto q0 = emulatorConfig().q0_rad;
  for (int j = 0; j < 6; ++j) {
    EXPECT_NEAR(rep->q_rad[j], q0[static_cast<std::size_t>(j)], 1e-6);
    EXPECT_EQ(rep->qd_rad_per_s[j], 0.0);
    EXPECT_NEAR(rep->tau_Nm[j], emulatorConfig().tau_Nm[static_cast<std::size_t>(j)], 1e-5);
  }
  EXPECT_NEAR(rep->tcp_position_m.x(), 0.300, 1e-7);
  EXPECT_NEAR(rep->tcp_position_m.z(), 0.150, 1e-7);
  EXPECT_NEAR(rep->tcp_rpy_rad.x(), 3.14159265, 1e-6);
  EXPECT_GT(rep->controller_time_us, 0u);
  const auto js = client_->jointState();
  ASSERT_TRUE(js);
  EXPECT_TRUE(js->qd_measured);
  EXPECT_GE(js->sequence, 1u);
  EXPECT_TRUE(client_->health().ok()) << client_->health().message;
  // The 250 Hz stream keeps flowing (about 50 reports in 0.2 s; only a few are
  // required so a loaded machine cannot fail the test, the rate is not timed here).
  const auto c0 = client_->counters().reports;
  std::this_thread::sleep_for(200ms);
  EXPECT_GE(client_->counters().reports - c0, 5u);
}

TEST(XArmClientConnect, RefusedPortGivesAClearError) {
  XArmEmulator emu(emulatorConfig());
  emu.start();
  XArmConfig c = clientConfig(emu);
  emu.stop();  // nothing listens there any more
  XArmClient client(c);
  const std::string msg = messageOf([&] { client.connect(); });
  EXPECT_NE(msg.find("xArm 127.0.0.1: command port"), std::string::npos) << msg;
  EXPECT_NE(msg.find("refused"), std::string::npos) << msg;
  EXPECT_EQ(kindOf([&] { client.connect(); }), Kind::Connect);
  EXPECT_EQ(client.health().state, LinkState::NotStarted);
}

TEST_F(XArmClientTest, EnableModeAndStateAreHonoured) {
  // Not enabled: set state 0 leaves the arm in STOP.
  EXPECT_EQ(kindOf([&] { client_->setMode(RobotMode::JointVelocity); }), Kind::Rejected);
  EXPECT_EQ(emu_->snapshot().state, 4);
  client_->enable(true);
  EXPECT_TRUE(emu_->snapshot().enabled);
  EXPECT_EQ(emu_->snapshot().state, 4);  // enabling is a system reset: STOP
  client_->setMode(RobotMode::JointVelocity);
  const auto s = emu_->snapshot();
  EXPECT_EQ(s.mode, 4);
  EXPECT_EQ(s.state, xp::arm_state::kSleeping);
  // The report stream shows the new mode and state.
  EXPECT_TRUE(eventually([&] {
    const auto r = client_->latestReport();
    return r && r->mode == 4 && r->state == 2;
  }, 500ms));
  client_->setState(4);
  EXPECT_EQ(emu_->snapshot().state, 4);
  client_->enable(false);
  EXPECT_FALSE(emu_->snapshot().enabled);
}

TEST_F(XArmClientTest, DeadmanDurationEndsASingleCommand) {
  ready();
  VecN qd = VecN::Zero();
  qd[0] = 0.5;
  qd[5] = -0.25;
  client_->sendJointVelocity(qd, 0.1);
  EXPECT_TRUE(eventually([&] { return emu_->snapshot().state == xp::arm_state::kSleeping; }, 1000ms));
  std::this_thread::sleep_for(50ms);
  const auto s = emu_->snapshot();
  const auto q0 = emulatorConfig().q0_rad;
  EXPECT_NEAR(s.q_rad[0] - q0[0], 0.05, 1e-6);    // 0.5 rad/s for exactly 0.1 s
  EXPECT_NEAR(s.q_rad[5] - q0[5], -0.025, 1e-6);
  EXPECT_NEAR(s.q_rad[1] - q0[1], 0.0, 1e-12);
  EXPECT_EQ(s.qd_rad_per_s[0], 0.0);
  // The client's report agrees (fp32 on the wire).
  EXPECT_TRUE(eventually([&] {
    const auto r = client_->latestReport();
    return r && std::abs(r->q_rad[0] - s.q_rad[0]) < 1e-6 && r->qd_rad_per_s[0] == 0.0;
  }, 500ms));
}

TEST_F(XArmClientTest, StreamingAt250HzMovesUntilTheCommandsStop) {
  ready();
  VecN qd = VecN::Zero();
  qd[1] = 0.2;
  const auto q_start = emu_->snapshot().q_rad[1];
  const auto t_first = HwClock::now();
  auto next = t_first;
  std::vector<HwClock::time_point> replied;  // the controller has the command by then
  double reported_qd = 0.0;
  while (HwClock::now() - t_first < 300ms) {
    client_->sendJointVelocity(qd, 0.1);
    replied.push_back(HwClock::now());
    if (const auto r = client_->latestReport()) reported_qd = std::max(reported_qd, r->qd_rad_per_s[1]);
    next += 4ms;
    std::this_thread::sleep_until(next);
  }
  EXPECT_TRUE(eventually([&] { return emu_->snapshot().state == xp::arm_state::kSleeping; }, 1000ms));
  const auto s = emu_->snapshot();
  EXPECT_EQ(s.velocity_commands, replied.size());
  EXPECT_NEAR(reported_qd, 0.2, 1e-6);
  // Each command moves the joint until the next one or for its 0.1 s, whichever comes first.
  double moving_s = 0.1;
  for (std::size_t i = 1; i < replied.size(); ++i)
    moving_s += std::min(0.1, std::chrono::duration<double>(replied[i] - replied[i - 1]).count());
  EXPECT_NEAR(s.q_rad[1] - q_start, 0.2 * moving_s, 0.2 * 0.01);
}

TEST_F(XArmClientTest, VelocityIsRefusedWhenTheArmCannotMove) {
  client_->enable(true);
  client_->setModeNumber(0);  // position mode
  client_->setState(0);
  VecN qd = VecN::Zero();
  qd[0] = 0.1;
  EXPECT_NE(messageOf([&] { client_->setJointVelocity(qd, 0.1); }).find("cannot perform motion"), std::string::npos);
  EXPECT_EQ(emu_->snapshot().refused_velocity, 1u);
  ready();
  client_->stop();  // STOP: refused again
  EXPECT_EQ(kindOf([&] { client_->setJointVelocity(qd, 0.1); }), Kind::Rejected);
  // A controller error refuses motion until it is cleared and the arm restarted.
  ready();
  const auto accepted_before = emu_->snapshot().velocity_commands;
  emu_->setError(22);
  EXPECT_NE(messageOf([&] { client_->sendJointVelocity(qd, 0.1); }).find("has an error"), std::string::npos);
  EXPECT_EQ(client_->status().error_code, 22);
  EXPECT_NE(messageOf([&] { client_->setMode(RobotMode::JointVelocity); }).find("controller error C22"), std::string::npos);
  client_->cleanError();
  EXPECT_EQ(client_->status().error_code, 0);
  client_->setMode(RobotMode::JointVelocity);
  client_->sendJointVelocity(qd, 0.05);
  EXPECT_EQ(emu_->snapshot().velocity_commands - accepted_before, 1u);
  emu_->setWarning(7);
  client_->sendJointVelocity(qd, 0.05);  // a warning does not refuse motion
  EXPECT_EQ(client_->status().warn_code, 7);
  client_->cleanWarning();
  EXPECT_EQ(client_->status().warn_code, 0);
}

TEST_F(XArmClientTest, StopHaltsMotionBeforeTheDuration) {
  ready();
  VecN qd = VecN::Zero();
  qd[2] = 0.5;
  const double q_start = emu_->snapshot().q_rad[2];
  const auto t0 = HwClock::now();
  client_->sendJointVelocity(qd, 1.0);
  std::this_thread::sleep_for(50ms);
  client_->stop();
  const double elapsed = std::chrono::duration<double>(HwClock::now() - t0).count();
  const auto s = emu_->snapshot();
  EXPECT_EQ(s.state, 4);
  EXPECT_EQ(s.qd_rad_per_s[2], 0.0);
  const double moved = s.q_rad[2] - q_start;
  EXPECT_GT(moved, 0.5 * 0.045);
  EXPECT_LE(moved, 0.5 * elapsed + 1e-9);  // stopped when stop() returned, not after the 1 s allowed
  ASSERT_LT(elapsed, 0.9);
  std::this_thread::sleep_for(30ms);
  EXPECT_EQ(emu_->snapshot().q_rad[2], s.q_rad[2]);
}

TEST_F(XArmClientTest, BadCommandsNeverReachTheController) {
  ready();
  VecN qd = VecN::Zero();
  qd[3] = std::nan("");
  EXPECT_THROW(client_->sendJointVelocity(qd, 0.1), std::invalid_argument);
  qd[3] = 3.5;  // above 180 deg/s
  EXPECT_THROW(client_->sendJointVelocity(qd, 0.1), std::invalid_argument);
  qd[3] = 0.1;
  EXPECT_THROW(client_->sendJointVelocity(qd, 0.0), std::invalid_argument);  // no deadman
  EXPECT_THROW(client_->sendJointVelocity(qd, 5.0), std::invalid_argument);
  EXPECT_THROW(client_->setState(2), std::invalid_argument);
  EXPECT_EQ(emu_->snapshot().velocity_commands, 0u);
}

TEST_F(XArmClientTest, EmulatorAnswersMalformedRequestsAsDocumented) {
  using B = std::vector<std::uint8_t>;
  bool closed = false;
  {
    Raw raw(emu_->commandPort());
    // Unknown register 200: reply with status bit 3 (invalid), same tid and register.
    raw.send(B{0x00, 0x07, 0x00, 0x02, 0x00, 0x01, 200});
    auto r = raw.recv(8, 500ms, &closed);
    ASSERT_EQ(r.size(), 8u);
    EXPECT_EQ(r, (B{0x00, 0x07, 0x00, 0x02, 0x00, 0x02, 200, static_cast<std::uint8_t>(r[7])}));
    EXPECT_EQ(r[7] & xp::status::kInvalid, xp::status::kInvalid);
    // Known register with the wrong parameter size (set state with two bytes).
    raw.send(B{0x00, 0x08, 0x00, 0x02, 0x00, 0x03, 12, 0, 0});
    r = raw.recv(8, 500ms, &closed);
    ASSERT_EQ(r.size(), 8u);
    EXPECT_EQ(r[7] & xp::status::kInvalid, xp::status::kInvalid);
    // Standard Modbus TCP (protocol 0): exception 0x01 in the documented format.
    raw.send(B{0x00, 0x09, 0x00, 0x00, 0x00, 0x06, 0x01, 0x03, 0x00, 0x00, 0x00, 0x01});
    r = raw.recv(9, 500ms, &closed);
    EXPECT_EQ(r, (B{0x00, 0x09, 0x00, 0x00, 0x00, 0x03, 0x01, 0x83, 0x01}));
    // The connection still works.
    raw.send(B{0x00, 0x0A, 0x00, 0x02, 0x00, 0x01, 13});
    r = raw.recv(9, 500ms, &closed);
    ASSERT_EQ(r.size(), 9u);
    EXPECT_EQ(r[8], 4);
    EXPECT_FALSE(closed);
  }
  for (const B& bad : {B{0x00, 0x01, 0x00, 0x07, 0x00, 0x01, 13},   // unknown protocol id
                       B{0x00, 0x01, 0x00, 0x02, 0x00, 0x00},       // length 0
                       B{0x00, 0x01, 0x00, 0x02, 0x07, 0xD0, 13}}) {  // length 2000
    Raw raw(emu_->commandPort());
    raw.send(bad);
    const auto r = raw.recv(1, 1000ms, &closed);
    EXPECT_TRUE(r.empty());
    EXPECT_TRUE(closed) << "connection left open after a malformed header";
  }
  {
    // A short frame: five header bytes and then silence. Closed after request_timeout (200 ms).
    Raw raw(emu_->commandPort());
    const auto t0 = HwClock::now();
    raw.send(B{0x00, 0x01, 0x00, 0x02, 0x00});
    const auto r = raw.recv(1, 2000ms, &closed);
    const double waited = std::chrono::duration<double>(HwClock::now() - t0).count();
    EXPECT_TRUE(r.empty());
    EXPECT_TRUE(closed);
    EXPECT_GT(waited, 0.15);
    EXPECT_LT(waited, 1.5);
  }
  EXPECT_GE(emu_->snapshot().closed_connections, 4u);
  EXPECT_EQ(emu_->snapshot().modbus_exceptions, 1u);
  // The client's own link was never disturbed.
  EXPECT_EQ(client_->status().state, 4);
}

TEST_F(XArmClientTest, ShortReplyTimesOutAndClosesTheCommandLink) {
  emu_->injectFault(XArmFault::TruncateNextReply);
  const auto t0 = HwClock::now();
  const std::string msg = messageOf([&] { client_->status(); });
  EXPECT_NE(msg.find("no complete reply within 300 ms"), std::string::npos) << msg;
  EXPECT_LT(std::chrono::duration<double>(HwClock::now() - t0).count(), 1.0);
  EXPECT_EQ(client_->commandHealth().state, LinkState::Lost);
  EXPECT_EQ(client_->health().state, LinkState::Lost);
  EXPECT_EQ(kindOf([&] { client_->status(); }), Kind::ConnectionLost);
  client_->reconnectCommand();
  EXPECT_EQ(client_->status().state, 4);
  EXPECT_TRUE(client_->health().ok());
}

TEST_F(XArmClientTest, WrongProtocolInAReplyIsAProtocolError) {
  emu_->injectFault(XArmFault::WrongProtocolInNextReply);
  const std::string msg = messageOf([&] { client_->version(); });
  EXPECT_NE(msg.find("protocol id 0x0003"), std::string::npos) << msg;
  EXPECT_EQ(client_->commandHealth().state, LinkState::Lost);
}

TEST_F(XArmClientTest, LateRepliesAreSkipped) {
  client_->status();
  emu_->injectFault(XArmFault::LateReplyBeforeNext);
  EXPECT_EQ(client_->status().state, 4);
  EXPECT_EQ(client_->counters().skipped_replies, 1u);
  EXPECT_TRUE(client_->health().ok());
}

TEST_F(XArmClientTest, ConnectionDroppedMidStreamIsReportedAtOnce) {
  ready();
  VecN qd = VecN::Zero();
  qd[0] = 0.1;
  client_->sendJointVelocity(qd, 0.1);
  const auto t0 = HwClock::now();
  emu_->dropConnections();
  ASSERT_TRUE(eventually([&] { return client_->health().state == LinkState::Lost; }, 1000ms));
  const double latency = std::chrono::duration<double>(HwClock::now() - t0).count();
  EXPECT_LT(latency, 0.25) << "lost link noticed after " << latency << " s";
  const auto h = client_->health();
  EXPECT_NE(h.message.find("closed by the peer"), std::string::npos) << h.message;
  EXPECT_EQ(kindOf([&] { client_->sendJointVelocity(qd, 0.1); }), Kind::ConnectionLost);
  EXPECT_FALSE(client_->waitForReport(client_->jointState()->sequence, 50ms));
  // stop() reconnects the command link to deliver the stop.
  client_->stop();
  EXPECT_EQ(emu_->snapshot().state, 4);
  // A new connect restores both links.
  client_->connect();
  ASSERT_TRUE(client_->waitForReport(0, 1000ms));
  EXPECT_TRUE(client_->health().ok()) << client_->health().message;
}

TEST_F(XArmClientTest, TruncatedOrCorruptReportFramesLoseTheStream) {
  emu_->injectFault(XArmFault::TruncateReportAndClose);
  ASSERT_TRUE(eventually([&] { return client_->reportHealth(HwClock::now()).state == LinkState::Lost; }, 1000ms));
  EXPECT_NE(client_->reportHealth(HwClock::now()).message.find("in the middle of a report frame"), std::string::npos)
      << client_->reportHealth(HwClock::now()).message;
  client_->connect();
  ASSERT_TRUE(client_->waitForReport(0, 1000ms));
  emu_->injectFault(XArmFault::CorruptReportLength);
  ASSERT_TRUE(eventually([&] { return client_->reportHealth(HwClock::now()).state == LinkState::Lost; }, 1000ms));
  EXPECT_NE(client_->reportHealth(HwClock::now()).message.find("report frame length 3 outside"), std::string::npos)
      << client_->reportHealth(HwClock::now()).message;
}

TEST_F(XArmClientTest, StaleReportStreamTripsTheWatchdog) {
  client_ = std::make_unique<XArmClient>(clientConfig(*emu_, xp::ReportKind::Realtime, 3.0));
  client_->connect();
  ASSERT_TRUE(client_->waitForReport(0, 1000ms));
  ready();
  const double threshold = client_->staleThreshold_s();
  EXPECT_NEAR(threshold, 3 * 0.005, 1e-12);
  emu_->pauseReports(true);
  ASSERT_TRUE(eventually([&] { return client_->health().state == LinkState::Stale; }, 1000ms));
  const auto observed = HwClock::now();
  const auto last = client_->jointState()->stamp;
  const double latency = std::chrono::duration<double>(observed - last).count();
  EXPECT_GE(latency, threshold);
  // Live, this measures the test thread's scheduling as much as the client: a loose bound.
  EXPECT_LT(latency, threshold + 0.25) << "stale noticed " << latency << " s after the last report";
  // The rule itself, evaluated exactly at the threshold.
  const auto thr = std::chrono::duration_cast<HwClock::duration>(std::chrono::duration<double>(threshold));
  EXPECT_EQ(client_->reportHealth(last + thr - 1ms).state, LinkState::Ok);
  EXPECT_EQ(client_->reportHealth(last + thr + 1ms).state, LinkState::Stale);
  EXPECT_NE(client_->health().message.find("no report for"), std::string::npos);
  EXPECT_TRUE(eventually([&] { return client_->counters().stale_events >= 1; }, 200ms));
  // Motion is refused on stale data; a zero command (hold still) is not.
  VecN qd = VecN::Zero();
  qd[0] = 0.1;
  EXPECT_EQ(kindOf([&] { client_->sendJointVelocity(qd, 0.1); }), Kind::Stale);
  client_->sendJointVelocity(VecN::Zero(), 0.1);
  emu_->pauseReports(false);
  EXPECT_TRUE(eventually([&] {
    try {
      client_->sendJointVelocity(qd, 0.05);
      return true;
    } catch (const XArmError&) {
      return false;
    }
  }, 1000ms)) << "motion still refused after the stream resumed";
}

TEST(XArmClientDevelop, Port30003EstimatesVelocityFromPositions) {
  XArmEmulatorConfig ec = emulatorConfig();
  ec.develop_with_ft = true;
  XArmEmulator emu(ec);
  emu.start();
  XArmClient client(clientConfig(emu, xp::ReportKind::Develop));
  client.connect();
  ASSERT_TRUE(client.waitForReport(0, 1000ms));
  EXPECT_NEAR(client.staleThreshold_s(), 40 * 0.01, 1e-12);
  const auto rep = client.latestReport();
  EXPECT_EQ(rep->length, 135u);
  EXPECT_TRUE(rep->has_ft);
  EXPECT_FALSE(rep->has_velocity);
  EXPECT_NEAR(rep->q_rad[4], ec.q0_rad[4], 1e-6);
  EXPECT_NEAR(rep->tcp_position_m.x(), 0.3, 1e-7);
  client.enable(true);
  client.setMode(RobotMode::JointVelocity);
  VecN qd = VecN::Zero();
  qd[4] = 0.3;
  std::vector<double> fd;
  std::uint64_t seq = client.jointState()->sequence;
  const auto t0 = HwClock::now();
  while (HwClock::now() - t0 < 400ms) {
    client.sendJointVelocity(qd, 0.1);
    if (const auto r = client.waitForReport(seq, 50ms)) {
      seq = r->second;
      if (HwClock::now() - t0 > 60ms) {  // after the first full period of motion
        const auto js = client.jointState();
        EXPECT_FALSE(js->qd_measured);
        fd.push_back(js->qd_rad_per_s[4]);
      }
    }
  }
  ASSERT_GT(fd.size(), 10u);
  // Median: robust to a report tick the emulator sent late on a loaded machine.
  std::nth_element(fd.begin(), fd.begin() + static_cast<std::ptrdiff_t>(fd.size() / 2), fd.end());
  EXPECT_NEAR(fd[fd.size() / 2], 0.3, 0.3 * 0.2);
}
