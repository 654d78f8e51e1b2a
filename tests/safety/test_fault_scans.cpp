// Closed-loop scans on the twin with one injected fault each, on the phantom
// and on subject-1 (short sweeps, the fault 1.5 s into the sweep). For every
// fault: the twin's true contact force never exceeds the hard limit, no
// NaN/inf command reaches the twin, and the scan either rides through and
// completes or aborts with the compliant retract (force reference only
// decreasing, the probe never deeper than at the fault, off the skin soon
// after). Faults of the robot's own making keep the true force within the
// reference + 5 N; the patient's own motion exceeds it for less than 0.2 s.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>

#include "fault_scan.hpp"
#include "sonospine/math/so3.hpp"

using namespace sonospine;
using safety_test::FaultScanResult;
using safety_test::FaultScanSetup;
using safety_test::runFaultScan;

namespace {

enum class Origin { Robot, Patient };

struct Case {
  const char* fault;
  Origin origin;
  bool aborts;
  const char* cause;  ///< first fault's key ("overload": force_limit, force_rate or force_above_reference)
  bool images = false;
  control::ActuationMode mode = control::ActuationMode::Torque;
};

std::string caseName(const std::string& subject, const Case& c) {
  std::string n = subject + "_" + c.fault + (c.mode == control::ActuationMode::Velocity ? "_velocity" : "");
  for (char& ch : n)
    if (!std::isalnum(static_cast<unsigned char>(ch))) ch = '_';
  return n;
}

const scan::SafetyEvent* firstFault(const scan::ScanFigures& f) {
  for (const auto& e : f.events)
    if (e.severity == scan::EventSeverity::Fault) return &e;
  return nullptr;
}

bool causeMatches(const std::string& cause, const std::string& key) {
  if (key == "overload") {
    return cause.rfind("force_limit", 0) == 0 || cause.rfind("force_rate", 0) == 0 ||
           cause.rfind("force_above_reference", 0) == 0;
  }
  return cause.rfind(key + ":", 0) == 0;
}

/// Checks common to every fault scan.
void checkScan(const FaultScanResult& r, const Case& c) {
  const scan::ScanFigures& f = r.result.figures;
  ASSERT_FALSE(r.truth.empty());
  ASSERT_FALSE(std::isnan(r.fault_start_s)) << "the fault never started";
  EXPECT_GT(r.commands, 1000);
  EXPECT_EQ(r.non_finite, 0) << "a non-finite command reached the twin";

  // The true contact force, every physics step.
  double max_true = 0.0, above_s = 0.0;
  const double dt = 0.001;
  for (const auto& [t, force] : r.truth) {
    max_true = std::max(max_true, force);
    if (force > r.force_ref_N + 5.0) above_s += dt;
  }
  EXPECT_LE(max_true, r.force_limit_N) << "true force above the hard limit";
  if (c.origin == Origin::Robot) {
    EXPECT_LE(max_true, r.force_ref_N + 5.0) << "a fault of the robot's own making pushed more than 5 N over the reference";
  } else {
    EXPECT_LT(above_s, 0.2) << "patient motion: above the reference + 5 N for too long";
  }

  EXPECT_EQ(f.aborted, c.aborts);
  const scan::SafetyEvent* e = firstFault(f);
  if (!c.aborts) {
    EXPECT_EQ(e, nullptr) << e->text();
    // The scan completed: the sweep ran its length and the release followed.
    std::vector<scan::Phase> seen;
    for (const auto& row : r.result.log)
      if (seen.empty() || seen.back() != row.phase) seen.push_back(row.phase);
    EXPECT_NE(std::find(seen.begin(), seen.end(), scan::Phase::Release), seen.end());
    EXPECT_EQ(seen.back(), scan::Phase::Retract);
    EXPECT_NEAR(r.result.log.back().force_true_N, 0.0, 1e-9);
    return;
  }
  ASSERT_NE(e, nullptr);
  EXPECT_TRUE(causeMatches(e->text(), c.cause)) << e->text();
  EXPECT_GE(e->t, r.fault_start_s - 1e-6) << "fault raised before it was injected";
  EXPECT_LT(e->t, r.fault_start_s + 1.2) << "fault detected too late";
  EXPECT_NE(e->action.find("hold"), std::string::npos) << e->action;

  // The retract: from the fault on, the force reference only decreases, the
  // probe is never deeper along the fault-time z_E than it was at the fault
  // (beyond 1 mm of tracking), and it is off the skin within a second.
  const auto& log = r.result.log;
  std::size_t k0 = 0;
  while (k0 < log.size() && log[k0].t < e->t) ++k0;
  ASSERT_LT(k0, log.size());
  const Eigen::Matrix3d R0 = math::expSO3(log[k0].rotvec);
  const Eigen::Vector3d z0 = R0.col(2), p0 = log[k0].p;
  double off_at = std::numeric_limits<double>::quiet_NaN();
  for (std::size_t k = k0 + 1; k < log.size(); ++k) {
    EXPECT_LE(log[k].force_ref_N, log[k - 1].force_ref_N + 1e-9) << "force reference rose at t = " << log[k].t;
    EXPECT_LE((log[k].p - p0).dot(z0), 1e-3) << "probe pushed deeper at t = " << log[k].t;
    if (std::isnan(off_at) && log[k].force_true_N <= 0.0) off_at = log[k].t;
  }
  ASSERT_FALSE(std::isnan(off_at)) << "the probe never left the skin";
  EXPECT_LT(off_at - e->t, 1.0);
  EXPECT_EQ(log.back().phase, scan::Phase::Retract);
  EXPECT_NEAR(log.back().force_true_N, 0.0, 1e-9);
  // And it lifted: the last pose is at least 3 cm out along -z_E.
  EXPECT_GT((log.back().p - p0).dot(-z0), 0.03);
}

// Fault times: 1.5 s into a 3 s sweep.
const Case kCases[] = {
    {"ft-dropout@1.5", Origin::Robot, false, ""},
    {"ft-dropout@1.5+0.1", Origin::Robot, true, "force_stream"},
    {"ft-stale@1.5", Origin::Robot, true, "force_stream"},
    {"ft-spike@1.5", Origin::Robot, false, ""},
    {"ft-bias@1.0", Origin::Robot, true, "force_inconsistent"},
    {"ft-nan@1.5", Origin::Robot, false, ""},
    {"ft-nan@1.5+0.1", Origin::Robot, true, "force_stream"},
    {"image-dropout@1.5", Origin::Robot, false, "", true},
    {"image-dropout@1.5+0.5", Origin::Robot, true, "image_stream", true},
    {"joint-noise@1.5", Origin::Robot, true, "joint_stream"},
    {"joint-noise@1.5+0.001", Origin::Robot, false, ""},
    {"patient-shift@1.5", Origin::Patient, false, ""},
    {"cough@1.5", Origin::Patient, true, "overload"},
    {"qp-fail@1.5", Origin::Robot, true, "qp_failure"},
    {"qp-fail@1.5+0.002", Origin::Robot, false, ""},
    {"stop@1.5", Origin::Robot, true, "operator_stop"},
    // Velocity mode (the real xArm's interface): the branches without torques.
    {"stop@1.5", Origin::Robot, true, "operator_stop", false, control::ActuationMode::Velocity},
    {"qp-fail@1.5", Origin::Robot, true, "qp_failure", false, control::ActuationMode::Velocity},
    {"ft-stale@1.5", Origin::Robot, true, "force_stream", false, control::ActuationMode::Velocity},
    {"joint-noise@1.5", Origin::Robot, true, "joint_stream", false, control::ActuationMode::Velocity},
    {"ft-spike@1.5", Origin::Robot, false, "", false, control::ActuationMode::Velocity},
    // ... and the two that need the joint-torque force estimate: the bias
    // against it, the cough caught before the F/T sees it.
    {"ft-bias@1.0", Origin::Robot, true, "force_inconsistent", false, control::ActuationMode::Velocity},
    {"cough@1.5", Origin::Patient, true, "overload", false, control::ActuationMode::Velocity},
};

/// Runs every case of `mode` on a subject (one test program run plans the
/// path once: it is the slow part of a short scan).
void runCases(const std::string& subject, control::ActuationMode mode) {
  for (const Case& c : kCases) {
    if (c.mode != mode) continue;
    SCOPED_TRACE(caseName(subject, c));
    FaultScanSetup s;
    s.subject = subject;
    s.faults = {c.fault};
    s.mode = c.mode;
    s.images = c.images;
    const FaultScanResult r = runFaultScan(s);
    checkScan(r, c);
    const std::string fault = c.fault;
    if (fault.rfind("ft-spike", 0) == 0) {
      // The 200 N reading never reached the force loop: a sensor fault, not a force.
      EXPECT_LT(r.result.figures.sensor_max_N, r.force_ref_N + 5.0);
    }
  }
}

/// Corrupts the joint state read by the session: NaN once, then inf for a while.
class CorruptJoints final : public scan::ScanIo {
 public:
  CorruptJoints(scan::ScanIo& inner, double t_nan, double t_inf0, double t_inf1)
      : inner_(inner), t_nan_(t_nan), t0_(t_inf0), t1_(t_inf1) {}
  double time() const override { return inner_.time(); }
  double controlPeriod_s() const override { return inner_.controlPeriod_s(); }
  robot::RobotState jointState() const override {
    robot::RobotState s = inner_.jointState();
    const double t = inner_.time();
    if (std::abs(t - t_nan_) < 5e-4) s.q[1] = std::numeric_limits<double>::quiet_NaN();
    if (t >= t0_ && t < t1_) s.qd.setConstant(std::numeric_limits<double>::infinity());
    return s;
  }
  std::optional<robot::VecN> jointTorque() const override { return inner_.jointTorque(); }
  std::optional<scan::ForceSample> takeForceSample() override { return inner_.takeForceSample(); }
  void setMode(control::ActuationMode m) override { inner_.setMode(m); }
  void commandTorque(const robot::VecN& tau) override { inner_.commandTorque(tau); }
  void commandVelocity(const robot::VecN& qd) override { inner_.commandVelocity(qd); }
  void step() override { inner_.step(); }
  std::optional<scan::TruthSample> truth() const override { return inner_.truth(); }

 private:
  scan::ScanIo& inner_;
  double t_nan_, t0_, t1_;
};

void nonFiniteJointStatesNeverReachTheActuators() {
  auto anatomy = std::make_shared<const sim::Anatomy>(sim::builtinSubject("subject-1"));
  sim::TwinConfig tc;
  tc.seed = 5;
  sim::Twin twin(tc, anatomy);
  const scan::ScanPath& path = safety_test::plannedPath("subject-1", twin);
  const scan::ScanPlanner planner(path, scan::SweepConfig{0.003, 10.0});
  scan::placeProbeAboveStart(twin, path, 0.05);
  scan::ScanSessionConfig cfg;
  cfg.sweep_limit_s = 4.0;
  cfg.approach_time_s = 1.0;
  scan::TwinScanIo tio(twin);
  safety_test::Recorder rec(tio);
  // One NaN sample during the approach (ridden through), then 50 ms of inf in contact.
  double sweep_t0 = 0.0;
  CorruptJoints bad(rec, 0.5, 1e9, 1e9);
  scan::ScanSession probe(twin.robotModel(), bad, planner, lfd::ImpedanceSchedule::constant(), cfg);
  scan::SessionHooks hooks;
  hooks.on_phase = [&](scan::Phase p, double t) {
    if (p == scan::Phase::Sweep) sweep_t0 = t;
  };
  const scan::ScanResult first = probe.run(hooks);
  EXPECT_FALSE(first.figures.aborted);  // a single NaN state is ridden through
  EXPECT_EQ(rec.non_finite, 0);

  scan::placeProbeAboveStart(twin, path, 0.05);
  CorruptJoints worse(rec, 0.5, sweep_t0 + 1.0, sweep_t0 + 1.05);
  scan::ScanSession session(twin.robotModel(), worse, planner, lfd::ImpedanceSchedule::constant(), cfg);
  rec.true_force.clear();
  const scan::ScanResult r = session.run(hooks);
  EXPECT_TRUE(r.figures.aborted);
  if (firstFault(r.figures) == nullptr) {
    ADD_FAILURE() << "no fault";
    return;
  }
  EXPECT_TRUE(causeMatches(firstFault(r.figures)->text(), "joint_stream")) << firstFault(r.figures)->text();
  EXPECT_EQ(rec.non_finite, 0);
  double max_true = 0.0;
  for (const auto& [t, f] : rec.true_force) max_true = std::max(max_true, f);
  EXPECT_LE(max_true, 15.0);
}

void stopCommandFromAnotherCallerRetracts() {
  FaultScanSetup s;
  s.subject = "subject-1";
  s.faults = {"ft-dropout@scan:0.2"};  // a ridden-through glitch, so the injector runs
  s.prepare = [](scan::ScanSession& session, scan::SessionHooks& hooks) {
    hooks.on_progress = [&session](double frac, double, scan::Phase phase) {
      if (phase == scan::Phase::Sweep && frac > 0.3) session.requestStop();
    };
  };
  const FaultScanResult r = runFaultScan(s);
  const scan::SafetyEvent* e = firstFault(r.result.figures);
  if (e == nullptr) {
    ADD_FAILURE() << "no fault";
    return;
  }
  EXPECT_NE(e->text().find("operator_stop: operator stop (stop command)"), std::string::npos) << e->text();
  EXPECT_TRUE(r.result.figures.aborted);
  EXPECT_NEAR(r.result.log.back().force_true_N, 0.0, 1e-9);
  double max_true = 0.0;
  for (const auto& [t, f] : r.truth) max_true = std::max(max_true, f);
  EXPECT_LE(max_true, r.force_ref_N + 5.0);
}

}  // namespace

TEST(FaultScans, PhantomTorqueMode) { runCases("phantom", control::ActuationMode::Torque); }

TEST(FaultScans, Subject1TorqueMode) {
  runCases("subject-1", control::ActuationMode::Torque);
  {
    SCOPED_TRACE("non-finite joint states");
    nonFiniteJointStatesNeverReachTheActuators();
  }
  {
    SCOPED_TRACE("stop command");
    stopCommandFromAnotherCallerRetracts();
  }
}

TEST(FaultScans, Subject1VelocityMode) { runCases("subject-1", control::ActuationMode::Velocity); }

TEST(FaultScans, PhantomVelocityMode) { runCases("phantom", control::ActuationMode::Velocity); }
