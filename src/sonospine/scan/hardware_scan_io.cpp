#include "sonospine/scan/hardware_scan_io.hpp"

#include <chrono>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <thread>

namespace sonospine::scan {

namespace {
robot::RobotState nanState() {
  robot::RobotState s;
  s.q.setConstant(std::numeric_limits<double>::quiet_NaN());
  s.qd.setConstant(std::numeric_limits<double>::quiet_NaN());
  return s;
}
}  // namespace

HardwareScanIo::HardwareScanIo(const robot::RobotModel& model, robot::XArmClient& arm, robot::ForceSensor& ft,
                               const HardwareScanIoConfig& cfg)
    : model_(model), ws_(std::make_unique<robot::RobotWorkspace>(model)), arm_(arm), ft_(ft), cfg_(cfg), t0_(robot::HwClock::now()), state_(nanState()) {
  if (!(cfg_.control_period_s > 0) || !(cfg_.command_duration_s > 0) || !(cfg_.report_wait_s > 0)) {
    throw std::invalid_argument("hardware scan io: periods and durations must be > 0");
  }
}

HardwareScanIo::~HardwareScanIo() { finish(); }

double HardwareScanIo::since0(robot::HwClock::time_point tp) const {
  return std::chrono::duration<double>(tp - t0_).count();
}

void HardwareScanIo::start() {
  arm_.cleanError();
  arm_.cleanWarning();
  arm_.enable(true);
  arm_.setMode(robot::RobotMode::JointVelocity);  // mode 4, then state 0; throws if the arm is not ready
  const robot::XArmStatus st = arm_.status();
  if (st.error_code != 0) {
    throw robot::HardwareError("xArm: controller error C" + std::to_string(st.error_code) + " after clearing errors");
  }
  // The sensor's stream may have just been started: wait for its first samples (at most 1 s).
  const auto ft_deadline = robot::HwClock::now() + std::chrono::seconds(1);
  while (!ft_.health().ok() && robot::HwClock::now() < ft_deadline) std::this_thread::sleep_for(std::chrono::milliseconds(2));
  const robot::LinkHealth ft_health = ft_.health();
  if (!ft_health.ok()) throw robot::HardwareError("force sensor not streaming: " + ft_health.message);
  if (const auto w = ft_.latest()) ft_seq_ = w->sequence - 1;  // the latest sample is the session's first
  started_ = true;
  step();  // the first fresh report
  if (!fresh_) throw robot::HardwareError("xArm: no joint state from the report stream (" + arm_.health().message + ")");
}

void HardwareScanIo::finish() noexcept {
  if (!started_) return;
  started_ = false;
  try {
    arm_.stop();
  } catch (const std::exception&) {
    // The deadman of the last command stops the arm within command_duration_s.
  }
}

robot::RobotState HardwareScanIo::jointState() const { return fresh_ ? state_ : nanState(); }

std::optional<robot::VecN> HardwareScanIo::jointTorque() const {
  if (!cfg_.use_reported_torques || !fresh_) return std::nullopt;
  return tau_;
}

void HardwareScanIo::step() {
  ++counters_.steps;
  fresh_ = false;
  if (!failure().empty()) {
    // The link is gone: keep the clock going at the control rate so the
    // session's watchdogs and retract timing run out, but do not spin.
    std::this_thread::sleep_for(std::chrono::duration<double>(cfg_.control_period_s));
    t_ = since0(robot::HwClock::now());
    ++counters_.missed_reports;
    return;
  }
  const auto timeout = std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::duration<double>(cfg_.report_wait_s));
  const auto got = arm_.waitForReport(report_seq_, timeout);
  const std::optional<robot::JointStateSample> js = arm_.jointState();
  const robot::LinkHealth health = arm_.health();
  if (got && js && js->sequence > report_seq_ && health.ok()) {
    report_seq_ = js->sequence;
    state_.q = js->q_rad;
    state_.qd = js->qd_rad_per_s;
    tau_ = js->tau_Nm;
    t_ = std::max(t_, since0(js->stamp));
    fresh_ = true;
    ++counters_.fresh_reports;
  } else {
    t_ = std::max(t_, since0(robot::HwClock::now()));
    ++counters_.missed_reports;
    if (health.state == robot::LinkState::Lost) fail("xArm link lost: " + health.message);
  }
}

std::optional<ForceSample> HardwareScanIo::takeForceSample() {
  const std::optional<robot::WrenchSample> w = ft_.latest();
  if (!w || w->sequence <= ft_seq_) {
    const robot::LinkHealth h = ft_.health();
    if (h.state == robot::LinkState::Lost && ft_seq_ > 0) {
      // Report the loss once as an invalid sample: the supervisor's force watchdog acts.
      ft_seq_ = std::numeric_limits<std::uint64_t>::max();
      ForceSample f;
      f.arrival_s = t_;
      f.force_N = std::nan("");
      f.valid = false;
      return f;
    }
    return std::nullopt;
  }
  ft_seq_ = w->sequence;
  ++counters_.force_samples;
  ForceSample f;
  f.arrival_s = std::min(t_, since0(w->stamp));
  if (fresh_) {
    Eigen::Matrix3d R_E;
    Eigen::Vector3d p_E;
    robot::probePose(model_, state_.q, *ws_, R_E, p_E);
    f.force_N = robot::contactForceEstimate_N(w->wrench, R_E, cfg_.tool);
    f.valid = w->wrench.allFinite() && std::isfinite(f.force_N);
  } else {
    f.force_N = std::nan("");  // the orientation (for the gravity compensation) is unknown
    f.valid = false;
  }
  return f;
}

void HardwareScanIo::setMode(control::ActuationMode mode) {
  if (mode != control::ActuationMode::Velocity) {
    throw std::invalid_argument("hardware scan: only velocity mode (xArm mode 4) is supported; use --mode velocity");
  }
  // The arm is already in mode 4 (start()). The session calls this after building its
  // controllers, just before its loop: take a fresh report so the loop's clock starts now,
  // and the time spent building does not look like a gap in the streams.
  if (started_ && failure().empty()) step();
}

void HardwareScanIo::commandTorque(const robot::VecN&) {
  fail("torque command on the hardware back-end (velocity mode only)");
}

void HardwareScanIo::commandVelocity(const robot::VecN& qd) {
  if (!failure().empty()) return;
  try {
    arm_.sendJointVelocity(qd, cfg_.command_duration_s);
    ++counters_.commands_sent;
  } catch (const robot::XArmError& e) {
    if (e.kind() == robot::XArmError::Kind::Stale) {
      ++counters_.skipped_commands;  // a late report: the deadman stops the arm; the supervisor sees the gap
      return;
    }
    fail(std::string("velocity command not delivered: ") + e.what());
  } catch (const std::exception& e) {
    fail(std::string("velocity command not delivered: ") + e.what());
  }
}

void HardwareScanIo::fail(const std::string& why) noexcept {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (!failure_.empty()) return;
    failure_ = why;
  }
  fresh_ = false;
  try {
    arm_.stop();
  } catch (const std::exception&) {
    // The deadman of the last command stops the arm.
  }
}

std::string HardwareScanIo::failure() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return failure_;
}

}  // namespace sonospine::scan
