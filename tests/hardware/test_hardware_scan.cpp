// The scan session on the hardware back-end (HardwareScanIo) against the xArm
// protocol emulator and the FT300 emulator on a pseudo-terminal. The test
// closes the loop itself: a sampler thread reads the joints the emulator is
// executing, puts the probe face through the robot model, and sets the FT300
// emulator's wrench from a spring skin under the planned path (plus the
// tool's weight). What the emulator received (its counters and the joint
// velocities it executes) is the independent check.
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <memory>
#include <thread>

#include "../stream/igtl_test_server.hpp"

#include "emulators/ft300_emulator.hpp"
#include "emulators/xarm_emulator.hpp"
#include "sonospine/robot/ft300.hpp"
#include "sonospine/robot/xarm_client.hpp"
#include "sonospine/io/sequence_file.hpp"
#include "sonospine/scan/hardware_scan_io.hpp"
#include "sonospine/scan/received_ultrasound.hpp"
#include "sonospine/scan/scan_imaging.hpp"
#include "sonospine/scan/scan_session.hpp"
#include "sonospine/scan/twin_scan_io.hpp"
#include "sonospine/sim/subject.hpp"

using namespace std::chrono_literals;
using namespace sonospine;

namespace {

struct Rig {
  std::shared_ptr<const sim::Anatomy> anatomy;
  std::unique_ptr<sim::Twin> twin;  // for the robot model, the path and a start pose only
  std::unique_ptr<scan::ScanPath> path;
  std::unique_ptr<emulators::XArmEmulator> arm_emu;
  std::unique_ptr<emulators::Ft300Emulator> ft_emu;
  std::unique_ptr<robot::XArmClient> arm;
  std::unique_ptr<robot::Ft300> ft;

  Rig() {
    anatomy = std::make_shared<const sim::Anatomy>(sim::builtinSubject("subject-1"));
    sim::TwinConfig tc;
    tc.mode = sim::ActuationMode::Velocity;
    twin = std::make_unique<sim::Twin>(tc, anatomy);
    path = std::make_unique<scan::ScanPath>(scan::planPathOnTwin(*twin));
    scan::placeProbeAboveStart(*twin, *path, 0.03);
    emulators::XArmEmulatorConfig ec;
    const robot::VecN q0 = twin->jointState().q;
    for (int i = 0; i < 6; ++i) ec.q0_rad[static_cast<std::size_t>(i)] = q0[i];
    arm_emu = std::make_unique<emulators::XArmEmulator>(ec);
    arm_emu->start();
    ft_emu = std::make_unique<emulators::Ft300Emulator>();
    ft_emu->start();
    robot::XArmConfig ac;
    ac.host = "127.0.0.1";
    ac.command_port = arm_emu->commandPort();
    ac.report_port = arm_emu->realtimePort();
    ac.stale_periods = 10.0;
    arm = std::make_unique<robot::XArmClient>(ac);
    arm->connect();
    robot::Ft300Config fc;
    fc.port = ft_emu->devicePath();
    fc.modbus_timeout = 200ms;
    fc.stale_periods = 10.0;
    ft = std::make_unique<robot::Ft300>(fc);
    ft->open();
    ft->startStream();
  }
};

/// The skin the test pretends is under the path: a spring (stiffness k) below
/// the plane of the start station, reading as the FT300 would (the tool's
/// weight plus the contact along -z of the sensor, whose axes are those of E).
class SpringSkin {
 public:
  SpringSkin(Rig& rig, double k_N_per_m) : rig_(rig), k_(k_N_per_m), ws_(rig.twin->robotModel()) {
    const scan::PathStation st = rig.path->at(0.0);
    point_ = st.point;
    normal_ = st.normal_out;
    thread_ = std::thread([this] { loop(); });
  }
  ~SpringSkin() {
    stop_ = true;
    thread_.join();
  }
  double maxSpeedRatio() const { return max_ratio_.load(); }
  bool allFinite() const { return finite_.load(); }
  double maxForce() const { return max_force_.load(); }

 private:
  void loop() {
    const robot::RobotModel& model = rig_.twin->robotModel();
    const robot::ToolLoad tool{};
    while (!stop_) {
      const auto snap = rig_.arm_emu->snapshot();
      robot::VecN q, qd;
      for (int i = 0; i < 6; ++i) {
        q[i] = snap.q_rad[static_cast<std::size_t>(i)];
        qd[i] = snap.qd_rad_per_s[static_cast<std::size_t>(i)];
      }
      if (!q.allFinite() || !qd.allFinite()) finite_ = false;
      double ratio = 0;
      for (int i = 0; i < 6; ++i) ratio = std::max(ratio, std::abs(qd[i]) / model.limits().qd_max_rad_per_s[i]);
      if (ratio > max_ratio_) max_ratio_ = ratio;
      Eigen::Matrix3d R_E;
      Eigen::Vector3d p_E;
      robot::probePose(model, q, ws_, R_E, p_E);
      const double depth = (point_ - p_E).dot(normal_);  // > 0: the face is under the skin
      const double f = depth > 0 ? k_ * depth : 0.0;
      if (f > max_force_) max_force_ = f;
      // Reading: the tool's weight in the sensor frame, and pressing drives F_z negative.
      const Eigen::Vector3d weight_S = R_E.transpose() * Eigen::Vector3d(0, 0, -9.81 * tool.mass_kg);
      // The skin pushes the probe out along the normal, and the probe passes that push on to the sensor.
      const Eigen::Vector3d contact_S = R_E.transpose() * (f * normal_);
      const Eigen::Vector3d F = weight_S + contact_S;
      rig_.ft_emu->setWrench({F.x(), F.y(), F.z(), 0.0, 0.0, 0.0});
      std::this_thread::sleep_for(1ms);
    }
  }
  Rig& rig_;
  double k_;
  robot::RobotWorkspace ws_;
  Eigen::Vector3d point_, normal_;
  std::thread thread_;
  std::atomic<bool> stop_{false};
  std::atomic<double> max_ratio_{0.0}, max_force_{0.0};
  std::atomic<bool> finite_{true};
};

scan::ScanSessionConfig sessionConfig() {
  scan::ScanSessionConfig cfg;
  cfg.mode = control::ActuationMode::Velocity;
  cfg.approach_time_s = 1.0;
  cfg.sweep_limit_s = 1.0;
  // The emulators share this (often loaded) machine with the session: stream
  // gaps come from scheduling, not from the devices (255 ms of F/T seen with
  // other programs saturating both cores), so the stale thresholds are 60
  // periods here (240 ms of joint state, 600 ms of F/T) instead of 3, as the
  // client tests widen theirs; the stale-stream faults themselves are tested
  // by the lost-connection test and tests/safety. Everything else is the
  // supervisor's default.
  cfg.safety.stale_periods = 60;
  return cfg;
}

bool hasEvent(const scan::ScanFigures& fig, const std::string& what) {
  for (const auto& e : fig.events)
    if (e.text().find(what) != std::string::npos) return true;
  return false;
}

}  // namespace

TEST(HardwareScan, ReportedJointTorquesReachTheSessionOnlyWhenAskedFor) {
  // Off by default (the xArm's estimate is rough): no joint-torque force estimate.
  {
    Rig rig;
    scan::HardwareScanIo io(rig.twin->robotModel(), *rig.arm, *rig.ft);
    io.start();
    EXPECT_FALSE(io.jointTorque().has_value());
  }
  // --xarm-torques: the report's torques as the emulator sends them.
  Rig rig;
  scan::HardwareScanIoConfig cfg;
  cfg.use_reported_torques = true;
  scan::HardwareScanIo io(rig.twin->robotModel(), *rig.arm, *rig.ft, cfg);
  io.start();
  const std::optional<robot::VecN> tau = io.jointTorque();
  ASSERT_TRUE(tau.has_value());
  const emulators::XArmEmulatorConfig sent;
  for (int i = 0; i < robot::kDof; ++i) EXPECT_NEAR((*tau)[i], sent.tau_Nm[i], 1e-5) << "joint " << i + 1;
}

TEST(HardwareScan, ShortSessionOnTheEmulatorsSweepsAtTheCommandRate) {
  Rig rig;
  SpringSkin skin(rig, 2500.0);
  scan::HardwareScanIo io(rig.twin->robotModel(), *rig.arm, *rig.ft);
  io.start();
  const auto before = rig.arm_emu->snapshot();
  EXPECT_TRUE(before.enabled);
  EXPECT_EQ(before.mode, 4);
  EXPECT_EQ(before.error, 0);
  EXPECT_TRUE(before.state == 1 || before.state == 2) << "state " << before.state << " (1 moving, 2 ready; 4 would be stopped)";

  scan::ScanPlanner planner(*rig.path, scan::SweepConfig{0.003, 8.0});
  scan::ScanSession session(rig.twin->robotModel(), io, planner, lfd::ImpedanceSchedule::constant(), sessionConfig());
  bool swept = false;
  scan::SessionHooks hooks;
  hooks.on_phase = [&](scan::Phase p, double) { swept = swept || p == scan::Phase::Sweep; };
  const auto w0 = std::chrono::steady_clock::now();
  const scan::ScanResult r = session.run(hooks);
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - w0).count();
  io.finish();
  const auto after = rig.arm_emu->snapshot();

  // No fault; ride-through notices (a joint state rejected for host timing jitter) are allowed and printed.
  for (const auto& e : r.figures.events) {
    if (e.severity == scan::EventSeverity::Notice) {
      std::cerr << "notice at " << e.t << " s: " << e.text() << "\n";
    } else {
      ADD_FAILURE() << "event at " << e.t << " s: " << e.text() << " -> " << e.action;
    }
  }
  EXPECT_FALSE(r.figures.aborted);
  EXPECT_TRUE(swept);
  // Commands as the emulator received them: at most the xArm's 250 Hz, and not
  // much less (one per report), none refused, finite and within the joint limits.
  const double commands = static_cast<double>(after.velocity_commands - before.velocity_commands);
  const double rate = commands / wall;
  const auto n = io.counters();
  std::cerr << "control step median " << r.figures.control_step_us_median << " us, qp " << r.figures.qp_us_median
            << " us; steps " << n.steps << ", fresh reports " << n.fresh_reports << ", missed " << n.missed_reports
            << ", skipped commands " << n.skipped_commands << ", force samples " << n.force_samples << "\n";
  std::cerr << "session " << wall << " s, " << commands << " commands (" << rate << " Hz), max |qd|/qd_max "
            << skin.maxSpeedRatio() << ", max spring force " << skin.maxForce() << " N\n";
  EXPECT_LE(rate, 255.0);
  EXPECT_GE(rate, 150.0);
  EXPECT_EQ(after.refused_velocity, before.refused_velocity);
  // Every command the session sent arrived, plus the zero velocity of XArmClient::stop() at the end.
  EXPECT_EQ(io.counters().commands_sent + 1, after.velocity_commands - before.velocity_commands);
  EXPECT_TRUE(skin.allFinite());
  EXPECT_LE(skin.maxSpeedRatio(), 0.5);  // the supervisor's speed fault threshold
  EXPECT_GT(skin.maxForce(), 4.0);       // the probe did press into the spring skin
  EXPECT_LT(skin.maxForce(), 25.0);      // ... and not beyond the force limit
  // Stopped at the end: the emulator executes no velocity.
  for (double v : after.qd_rad_per_s) EXPECT_EQ(v, 0.0);
}

// Frames from an OpenIGTLink sender during the sweep on the real-time loop:
// recorded with the served poses, and taking them never slows the loop.
TEST(HardwareScan, ReceivedUltrasoundIsRecordedWithoutSlowingTheLoop) {
  Rig rig;
  SpringSkin skin(rig, 2500.0);
  igtl_test::Sender sender;
  stream::IgtlClientConfig cc;
  cc.port = sender.port();
  stream::IgtlClient client(cc);
  client.start();
  ASSERT_TRUE(client.waitConnected(5.0));
  const std::filesystem::path out = std::filesystem::path(::testing::TempDir()) / "hardware_ultrasound";
  scan::ScanImagingConfig ic;
  ic.detector = "classical";
  scan::ScanImaging imaging(out, ic);
  scan::ReceivedUltrasound received(client, imaging);  // frame_wait_s 0: never waits

  scan::HardwareScanIo io(rig.twin->robotModel(), *rig.arm, *rig.ft);
  io.start();
  scan::ScanPlanner planner(*rig.path, scan::SweepConfig{0.003, 8.0});
  scan::ScanSession session(rig.twin->robotModel(), io, planner, lfd::ImpedanceSchedule::constant(), sessionConfig());
  scan::SessionHooks hooks;
  double worst_image_ms = 0.0;
  hooks.on_image = [&](double t, const Eigen::Matrix3d&, const Eigen::Vector3d&, double f) {
    const auto w0 = std::chrono::steady_clock::now();
    auto obs = received.onFrame(t, f);
    worst_image_ms = std::max(worst_image_ms, std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - w0).count());
    return obs;
  };
  const scan::ScanResult r = session.run(hooks);
  io.finish();
  client.stop();
  const scan::ImagingOutputs im = imaging.finish();
  for (const auto& e : r.figures.events) {
    if (e.severity != scan::EventSeverity::Notice) ADD_FAILURE() << "event at " << e.t << " s: " << e.text() << " -> " << e.action;
  }
  EXPECT_FALSE(r.figures.aborted);
  std::cerr << received.counters().recorded << " frames recorded, " << received.counters().missing
            << " periods without a frame; slowest image period " << worst_image_ms << " ms\n";
  EXPECT_GE(received.counters().recorded, 8u) << "a 1 s sweep at 10 fps";
  EXPECT_LT(worst_image_ms, 60.0) << "copy, record and detect; never a wait for the network";
  const io::SequenceReadResult seq = io::readSequenceFile(im.sequence);
  ASSERT_EQ(seq.frames.size(), received.counters().recorded);
  for (const imaging::TrackedFrame& f : seq.frames) {
    const int n = igtl_test::frameNumber(f.image.pixels);
    EXPECT_TRUE(f.image.pixels == igtl_test::servedPixels(n));
    EXPECT_LT((f.probe_to_tracker - igtl_test::servedPose(n)).cwiseAbs().maxCoeff(), 1e-3);
  }
}

TEST(HardwareScan, LostConnectionMidScanEndsTheSessionWithASafetyEventAndTheArmStill) {
  Rig rig;
  SpringSkin skin(rig, 2500.0);
  scan::HardwareScanIo io(rig.twin->robotModel(), *rig.arm, *rig.ft);
  io.start();
  scan::ScanPlanner planner(*rig.path, scan::SweepConfig{0.003, 8.0});
  auto cfg = sessionConfig();
  cfg.sweep_limit_s = 20.0;
  scan::ScanSession session(rig.twin->robotModel(), io, planner, lfd::ImpedanceSchedule::constant(), cfg);
  std::atomic<bool> in_contact{false};
  scan::SessionHooks hooks;
  hooks.on_phase = [&](scan::Phase p, double) {
    if (p == scan::Phase::Sweep) in_contact = true;
  };
  std::atomic<bool> done{false};
  scan::ScanResult r;
  std::thread runner([&] {
    r = session.run(hooks);
    done = true;
  });
  // However the test ends, the session is stopped and its thread joined.
  struct Joiner {
    std::thread& t;
    scan::ScanSession& s;
    ~Joiner() {
      if (t.joinable()) {
        s.requestStop();
        t.join();
      }
    }
  } joiner{runner, session};
  const auto limit = std::chrono::steady_clock::now() + 60s;
  while (!in_contact && !done && std::chrono::steady_clock::now() < limit) std::this_thread::sleep_for(5ms);
  if (!in_contact) {
    runner.join();
    for (const auto& e : r.figures.events) std::cerr << "  event " << e.t << " s: " << e.text() << " -> " << e.action << "\n";
    FAIL() << "the session never reached the sweep";
  }
  std::this_thread::sleep_for(300ms);
  const auto t_drop = std::chrono::steady_clock::now();
  rig.arm_emu->dropConnections();
  while (!done && std::chrono::steady_clock::now() < t_drop + 20s) std::this_thread::sleep_for(5ms);
  const double ended_after = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_drop).count();
  EXPECT_TRUE(done.load()) << "the session hangs after the connection was lost";
  runner.join();
  std::cerr << "session ended " << ended_after << " s after the drop; failure: " << io.failure() << "\n";
  for (const auto& e : r.figures.events)
    if (e.severity != scan::EventSeverity::Notice) std::cerr << "  event " << e.t << " s: " << e.text() << " -> " << e.action << "\n";
  // The supervisor's fault within a few joint periods, then the session's end
  // once the lift has waited lift_wait_max_s for a joint state that cannot come.
  EXPECT_LT(ended_after, cfg.lift_wait_max_s + 3.0);
  EXPECT_TRUE(hasEvent(r.figures, "during the retract (link lost?)"));
  EXPECT_TRUE(r.figures.aborted);
  EXPECT_TRUE(hasEvent(r.figures, "joint")) << "expected a joint-stream fault";
  EXPECT_FALSE(io.failure().empty());
  // The emulator stopped executing motion: the deadman of the last command ran out.
  std::this_thread::sleep_for(100ms);
  for (double v : rig.arm_emu->snapshot().qd_rad_per_s) EXPECT_EQ(v, 0.0);
}
