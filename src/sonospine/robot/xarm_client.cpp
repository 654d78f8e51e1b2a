#include "sonospine/robot/xarm_client.hpp"

#include <cmath>
#include <cstdio>
#include <stdexcept>
#include <vector>

namespace sonospine::robot {

using xarm::IoResult;
using Kind = XArmError::Kind;

namespace {

std::string hex2(unsigned v) {
  char b[8];
  std::snprintf(b, sizeof b, "0x%02X", v & 0xFFu);
  return b;
}

std::string hex4(unsigned v) {
  char b[8];
  std::snprintf(b, sizeof b, "0x%04X", v & 0xFFFFu);
  return b;
}

std::string ms(double s) {
  char b[32];
  std::snprintf(b, sizeof b, "%.1f ms", s * 1e3);
  return b;
}

}  // namespace

XArmClient::XArmClient(XArmConfig config) : config_(std::move(config)) {}

XArmClient::~XArmClient() { disconnect(); }

double XArmClient::staleThreshold_s() const {
  return config_.stale_periods * xarm::reportSpec(config_.report_kind).nominal_period_s;
}

void XArmClient::connect() {
  disconnect();
  const std::string who = "xArm " + config_.host;
  std::string why;
  {
    std::lock_guard lk(cmd_mutex_);
    if (!cmd_socket_.connect(config_.host, config_.command_port, config_.connect_timeout, true, why))
      throw XArmError(Kind::Connect, who + ": command port: " + why);
    cmd_lost_.clear();
  }
  if (!report_socket_.connect(config_.host, config_.report_port, config_.connect_timeout, false, why)) {
    std::lock_guard lk(cmd_mutex_);
    cmd_socket_.close();
    throw XArmError(Kind::Connect, who + ": report port: " + why);
  }
  {
    std::lock_guard lk(state_mutex_);
    report_.reset();
    report_seq_ = 0;
    report_lost_.clear();
    report_started_ = true;
    stale_flagged_ = false;
    have_previous_ = false;
    connected_at_ = HwClock::now();
    counters_ = {};
  }
  stop_reader_ = false;
  report_thread_ = std::thread([this] { reportLoop(); });
}

void XArmClient::disconnect() {
  stop_reader_ = true;
  report_socket_.shutdown();
  if (report_thread_.joinable()) report_thread_.join();
  report_socket_.close();
  {
    std::lock_guard lk(cmd_mutex_);
    cmd_socket_.close();
  }
  std::lock_guard lk(state_mutex_);
  report_started_ = false;
  state_cv_.notify_all();
}

void XArmClient::reconnectCommand() {
  std::lock_guard lk(cmd_mutex_);
  std::string why;
  if (!cmd_socket_.connect(config_.host, config_.command_port, config_.connect_timeout, true, why))
    throw XArmError(Kind::Connect, "xArm " + config_.host + ": command port: " + why);
  cmd_lost_.clear();
}

void XArmClient::markCommandLost(const std::string& why) {
  cmd_lost_ = why;
  cmd_socket_.close();
}

xarm::Reply XArmClient::transact(std::uint8_t reg, std::span<const std::uint8_t> params) {
  std::lock_guard lk(cmd_mutex_);
  const std::string who = "xArm " + config_.host + ": register " + std::to_string(reg) + ": ";
  if (!cmd_socket_.isOpen())
    throw XArmError(Kind::ConnectionLost,
                    who + "command link is down" + (cmd_lost_.empty() ? std::string(" (not connected)") : ": " + cmd_lost_));
  const std::uint16_t tid = tid_;
  tid_ = static_cast<std::uint16_t>(tid_ % 65535 + 1);
  const auto frame = xarm::encodeRequest(tid, reg, params);
  cmd_socket_.discardPending();
  std::string why;
  if (!cmd_socket_.writeAll(frame.data(), frame.size(), why)) {
    markCommandLost(why);
    throw XArmError(Kind::ConnectionLost, who + "command link lost: " + why);
  }
  const auto deadline = HwClock::now() + config_.reply_timeout;
  auto fail = [&](IoResult r, std::size_t got, std::size_t want, const char* part) {
    std::string msg;
    Kind kind = Kind::ConnectionLost;
    if (r == IoResult::Timeout) {
      kind = Kind::Timeout;
      msg = "no complete reply within " + std::to_string(config_.reply_timeout.count()) + " ms (" + std::to_string(got) +
            " of " + std::to_string(want) + " " + part + " bytes); command link closed";
    } else {
      msg = "command link lost while reading the reply " + std::string(part) + ": " + why;
    }
    markCommandLost(msg);
    throw XArmError(kind, who + msg);
  };
  for (;;) {
    std::vector<std::uint8_t> buf(xarm::kHeaderSize);
    std::size_t got = 0;
    IoResult r = cmd_socket_.readExact(buf.data(), xarm::kHeaderSize, deadline, &got, why);
    if (r != IoResult::Ok) fail(r, got, xarm::kHeaderSize, "header");
    const std::uint16_t protocol = xarm::getU16BE(buf.data() + 2);
    const std::size_t length = xarm::getU16BE(buf.data() + 4);
    if (protocol != xarm::kProtocolPrivate) {
      const std::string msg = "reply with protocol id " + hex4(protocol) + ", expected " + hex4(xarm::kProtocolPrivate) +
                              "; command link closed";
      markCommandLost(msg);
      throw XArmError(Kind::Protocol, who + msg);
    }
    if (length < 2 || length > xarm::kMaxFrameLength) {
      const std::string msg = "reply length field " + std::to_string(length) + " outside 2.." +
                              std::to_string(xarm::kMaxFrameLength) + "; command link closed";
      markCommandLost(msg);
      throw XArmError(Kind::Protocol, who + msg);
    }
    buf.resize(xarm::kHeaderSize + length);
    r = cmd_socket_.readExact(buf.data() + xarm::kHeaderSize, length, deadline, &got, why);
    if (r != IoResult::Ok) fail(r, got, length, "body");
    xarm::Reply reply;
    if (!xarm::decodeReply(buf, reply, why)) {
      markCommandLost(why);
      throw XArmError(Kind::Protocol, who + why);
    }
    if (reply.tid != tid) {
      // A late reply to an earlier request: skip it, as UFACTORY's SDKs do.
      std::lock_guard sl(state_mutex_);
      ++counters_.skipped_replies;
      continue;
    }
    if (reply.reg != reg) {
      const std::string msg = "reply carries register " + std::to_string(reply.reg) + "; command link closed";
      markCommandLost(msg);
      throw XArmError(Kind::Protocol, who + msg);
    }
    last_status_ = reply.status;
    {
      std::lock_guard sl(state_mutex_);
      ++counters_.replies;
    }
    if (reply.status & xarm::status::kInvalid)
      throw XArmError(Kind::Rejected, who + "the controller reports the command invalid (status " + hex2(reply.status) + ")");
    return reply;
  }
}

std::string XArmClient::version() {
  const auto r = transact(xarm::reg::kGetVersion, {});
  std::string s(r.params.begin(), r.params.end());
  if (const auto z = s.find('\0'); z != std::string::npos) s.resize(z);
  return s;
}

XArmStatus XArmClient::status() {
  XArmStatus st;
  auto r = transact(xarm::reg::kGetState, {});
  if (r.params.empty())
    throw XArmError(Kind::Protocol, "xArm " + config_.host + ": register 13: reply without the state byte");
  st.state = r.params[0];
  r = transact(xarm::reg::kGetError, {});
  if (r.params.size() < 2)
    throw XArmError(Kind::Protocol, "xArm " + config_.host + ": register 15: reply without error and warning codes");
  st.error_code = r.params[0];
  st.warn_code = r.params[1];
  st.last_status_byte = r.status;
  return st;
}

void XArmClient::motionEnable(bool on) {
  const std::uint8_t p[2] = {8, static_cast<std::uint8_t>(on ? 1 : 0)};
  transact(xarm::reg::kMotionEnable, p);
}

void XArmClient::setModeNumber(int mode) {
  if (mode < 0 || mode > 7) throw std::invalid_argument("xArm mode must be 0..7, not " + std::to_string(mode));
  const std::uint8_t p[1] = {static_cast<std::uint8_t>(mode)};
  transact(xarm::reg::kSetMode, p);
}

void XArmClient::setState(int state) {
  if (state != 0 && state != 3 && state != 4)
    throw std::invalid_argument("xArm set state takes 0, 3 or 4, not " + std::to_string(state));
  const std::uint8_t p[1] = {static_cast<std::uint8_t>(state)};
  transact(xarm::reg::kSetState, p);
}

void XArmClient::cleanError() { transact(xarm::reg::kCleanError, {}); }

void XArmClient::cleanWarning() { transact(xarm::reg::kCleanWarn, {}); }

void XArmClient::checkVelocity(const VecN& qd, double duration_s) const {
  for (int i = 0; i < kDof; ++i) {
    if (!std::isfinite(qd[i]))
      throw std::invalid_argument("xArm: joint " + std::to_string(i + 1) + " velocity is not finite");
    if (std::abs(qd[i]) > config_.max_joint_speed_rad_per_s)
      throw std::invalid_argument("xArm: joint " + std::to_string(i + 1) + " velocity " + std::to_string(qd[i]) +
                                  " rad/s exceeds " + std::to_string(config_.max_joint_speed_rad_per_s) + " rad/s");
  }
  if (!std::isfinite(duration_s) || duration_s <= 0.0 || duration_s > config_.max_command_duration_s)
    throw std::invalid_argument("xArm: command duration must be in (0, " + std::to_string(config_.max_command_duration_s) +
                                "] s, not " + std::to_string(duration_s));
}

void XArmClient::setJointVelocity(const VecN& qd, double duration_s, bool sync) {
  checkVelocity(qd, duration_s);
  std::array<float, xarm::kAxes> v{};
  for (int i = 0; i < kDof; ++i) v[static_cast<std::size_t>(i)] = static_cast<float>(qd[i]);
  const auto params = xarm::jointVelocityParams(v, sync, static_cast<float>(duration_s));
  const auto r = transact(xarm::reg::kJointVelocity, params);
  const std::string who = "xArm " + config_.host + ": joint velocity refused: ";
  if (r.status & xarm::status::kError)
    throw XArmError(Kind::Rejected, who + "the controller has an error (status " + hex2(r.status) + "); read status()");
  if (r.status & xarm::status::kNotReady)
    throw XArmError(Kind::Rejected, who + "the arm cannot perform motion (status " + hex2(r.status) +
                                         "): enable it, set mode 4 and state 0");
}

// ---- RobotInterface ----

std::optional<JointStateSample> XArmClient::jointState() const {
  std::lock_guard lk(state_mutex_);
  if (!report_) return std::nullopt;
  JointStateSample s;
  s.q_rad = report_->q_rad;
  s.qd_rad_per_s = report_->has_velocity ? report_->qd_rad_per_s : qd_estimate_;
  s.qd_measured = report_->has_velocity;
  s.tau_Nm = report_->tau_Nm;
  s.stamp = report_stamp_;
  s.sequence = report_seq_;
  return s;
}

LinkHealth XArmClient::commandHealth() const {
  std::lock_guard lk(cmd_mutex_);
  if (cmd_socket_.isOpen()) return {LinkState::Ok, {}};
  if (!cmd_lost_.empty()) return {LinkState::Lost, "command link: " + cmd_lost_};
  return {LinkState::NotStarted, "not connected"};
}

LinkHealth XArmClient::reportHealth(HwClock::time_point now) const {
  std::lock_guard lk(state_mutex_);
  const std::string port = "report stream (port " + std::to_string(config_.report_port) + ")";
  if (!report_lost_.empty()) return {LinkState::Lost, port + ": " + report_lost_};
  if (!report_started_) return {LinkState::NotStarted, "not connected"};
  const auto ref = report_seq_ > 0 ? report_stamp_ : connected_at_;
  const double age = std::chrono::duration<double>(now - ref).count();
  if (age > staleThreshold_s())
    return {LinkState::Stale, port + ": no report for " + ms(age) + " (threshold " + ms(staleThreshold_s()) + ")"};
  if (report_seq_ == 0) return {LinkState::NotStarted, port + ": waiting for the first report"};
  return {LinkState::Ok, {}};
}

LinkHealth XArmClient::health() const {
  LinkHealth cmd = commandHealth();
  if (cmd.state == LinkState::Lost) return cmd;
  LinkHealth rep = reportHealth(HwClock::now());
  if (!rep.ok()) return rep;
  return cmd;
}

void XArmClient::enable(bool on) { motionEnable(on); }

void XArmClient::setMode(RobotMode mode) {
  setModeNumber(static_cast<int>(mode));
  setState(0);
  // The controller may take a moment to leave STOP (UFACTORY's examples wait after set_state(0)).
  const auto deadline = HwClock::now() + std::chrono::milliseconds(1000);
  for (;;) {
    const XArmStatus st = status();
    if (st.error_code != 0)
      throw XArmError(Kind::Rejected, "xArm " + config_.host + ": controller error C" + std::to_string(st.error_code) +
                                           " after switching to mode " + std::to_string(static_cast<int>(mode)) +
                                           "; clear it and enable the arm again");
    if (st.state == xarm::arm_state::kMoving || st.state == xarm::arm_state::kSleeping) return;
    if (HwClock::now() > deadline)
      throw XArmError(Kind::Rejected, "xArm " + config_.host + ": arm still in state " + std::to_string(st.state) +
                                           " 1 s after set state 0 (is motion enabled?)");
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
}

void XArmClient::sendJointVelocity(const VecN& qd, double duration_s) {
  checkVelocity(qd, duration_s);
  if (!qd.isZero()) {
    const LinkHealth h = health();
    if (!h.ok())
      throw XArmError(h.state == LinkState::Stale ? Kind::Stale : Kind::ConnectionLost,
                      "xArm " + config_.host + ": velocity command refused: " + h.message);
  }
  setJointVelocity(qd, duration_s, true);
}

void XArmClient::stop() {
  try {
    setJointVelocity(VecN::Zero(), 0.1, true);
  } catch (const XArmError&) {
    // Not in velocity mode, or the link is down: set state 4 below decides.
  }
  std::string failure;
  try {
    setState(4);
    return;
  } catch (const XArmError& e) {
    failure = e.what();
  }
  try {
    reconnectCommand();
    setState(4);
    return;
  } catch (const XArmError& e) {
    failure += std::string("; after reconnecting: ") + e.what();
  }
  throw XArmError(Kind::ConnectionLost,
                  "stop not delivered: " + failure + " (the arm still stops when the last command's duration ends)");
}

// ---- report stream ----

std::optional<xarm::Report> XArmClient::latestReport() const {
  std::lock_guard lk(state_mutex_);
  return report_;
}

std::optional<std::pair<xarm::Report, std::uint64_t>> XArmClient::waitForReport(std::uint64_t after,
                                                                                std::chrono::milliseconds timeout) const {
  std::unique_lock lk(state_mutex_);
  const bool got = state_cv_.wait_for(lk, timeout, [&] {
    return report_seq_ > after || !report_lost_.empty() || !report_started_;
  });
  if (!got || report_seq_ <= after || !report_) return std::nullopt;
  return std::make_pair(*report_, report_seq_);
}

XArmCounters XArmClient::counters() const {
  std::lock_guard lk(state_mutex_);
  return counters_;
}

void XArmClient::reportLoop() {
  const xarm::ReportSpec spec = xarm::reportSpec(config_.report_kind);
  const auto step = std::chrono::microseconds(static_cast<long>(spec.nominal_period_s * 1e6));
  std::vector<std::uint8_t> buf;
  buf.reserve(4 * xarm::kMaxReportLength);
  std::uint8_t chunk[4096];
  std::string why;
  auto lose = [&](const std::string& msg) {
    std::lock_guard lk(state_mutex_);
    report_lost_ = msg;
    state_cv_.notify_all();
  };
  auto watchdog = [&] {
    std::lock_guard lk(state_mutex_);
    const auto ref = report_seq_ > 0 ? report_stamp_ : connected_at_;
    if (!stale_flagged_ && std::chrono::duration<double>(HwClock::now() - ref).count() > staleThreshold_s()) {
      stale_flagged_ = true;
      ++counters_.stale_events;
    }
  };
  while (!stop_reader_) {
    std::size_t got = 0;
    const IoResult r = report_socket_.readSome(chunk, sizeof chunk, HwClock::now() + step, &got, why);
    if (stop_reader_) break;
    if (r == IoResult::Timeout) {
      watchdog();
      continue;
    }
    if (r != IoResult::Ok) {
      std::string msg = why;
      if (!buf.empty()) msg += " in the middle of a report frame (" + std::to_string(buf.size()) + " bytes received)";
      lose(msg);
      return;
    }
    const auto now = HwClock::now();
    buf.insert(buf.end(), chunk, chunk + got);
    std::size_t off = 0;
    while (buf.size() - off >= 4) {
      const std::uint32_t len = xarm::getU32BE(buf.data() + off);
      if (len < spec.min_length || len > spec.max_length) {
        lose("report frame length " + std::to_string(len) + " outside " + std::to_string(spec.min_length) + ".." +
             std::to_string(spec.max_length) + " bytes: stream corrupt, or of the other report layout (" +
             (config_.report_kind == xarm::ReportKind::Realtime ? "30003" : "30000") + ")");
        return;
      }
      if (buf.size() - off < len) break;
      xarm::Report rep;
      if (!xarm::decodeReport(config_.report_kind, std::span(buf.data() + off, len), rep, why)) {
        lose(why);
        return;
      }
      off += len;
      std::lock_guard lk(state_mutex_);
      if (!rep.has_velocity) {
        // Port 30003 has no velocities: backward difference over the controller's fixed report period.
        qd_estimate_ = have_previous_ ? Eigen::Matrix<double, 6, 1>((rep.q_rad - previous_for_fd_.q_rad) / spec.nominal_period_s)
                                      : Eigen::Matrix<double, 6, 1>::Zero();
        previous_for_fd_ = rep;
        have_previous_ = true;
      }
      report_ = rep;
      ++report_seq_;
      report_stamp_ = now;
      stale_flagged_ = false;
      ++counters_.reports;
      state_cv_.notify_all();
    }
    buf.erase(buf.begin(), buf.begin() + static_cast<std::ptrdiff_t>(off));
    watchdog();
  }
}

}  // namespace sonospine::robot
