#pragma once
// Shared by the safety tests: a ScanIo recorder (the twin's true contact
// force at every physics step, every command that reaches the twin) and a
// short closed-loop scan on the twin with injected faults.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "sonospine/scan/fault_injection.hpp"
#include "sonospine/scan/scan_imaging.hpp"
#include "sonospine/scan/scan_session.hpp"
#include "sonospine/scan/twin_scan_io.hpp"

namespace safety_test {

using namespace sonospine;

/// Forwards to the inner ScanIo; records the truth after every step, the
/// raw force samples, and the commands as they reach the actuators.
class Recorder final : public scan::ScanIo {
 public:
  explicit Recorder(scan::ScanIo& inner) : inner_(inner) {}
  double time() const override { return inner_.time(); }
  double controlPeriod_s() const override { return inner_.controlPeriod_s(); }
  robot::RobotState jointState() const override { return inner_.jointState(); }
  std::optional<robot::VecN> jointTorque() const override { return inner_.jointTorque(); }
  std::optional<scan::ForceSample> takeForceSample() override {
    auto s = inner_.takeForceSample();
    if (s) raw_samples.push_back(*s);
    return s;
  }
  void setMode(control::ActuationMode m) override { inner_.setMode(m); }
  void commandTorque(const robot::VecN& tau) override {
    ++commands;
    if (!tau.allFinite()) ++non_finite;
    inner_.commandTorque(tau);
  }
  void commandVelocity(const robot::VecN& qd) override {
    ++commands;
    if (!qd.allFinite()) ++non_finite;
    inner_.commandVelocity(qd);
  }
  void step() override {
    inner_.step();
    if (auto tr = inner_.truth()) true_force.emplace_back(inner_.time(), tr->contact_force_N);
  }
  std::optional<scan::TruthSample> truth() const override { return inner_.truth(); }

  std::vector<std::pair<double, double>> true_force;  ///< (time, true contact force) after every step
  std::vector<scan::ForceSample> raw_samples;
  long commands = 0, non_finite = 0;

 private:
  scan::ScanIo& inner_;
};

struct FaultScanResult {
  scan::ScanResult result;
  std::vector<std::pair<double, double>> truth;
  double force_ref_N = 0.0;
  double fault_start_s = 0.0;  ///< on the twin's clock
  double sweep_start_s = 0.0;
  long commands = 0, non_finite = 0;
  double force_limit_N = 25.0;
};

struct FaultScanSetup {
  std::string subject = "phantom";
  std::vector<std::string> faults;
  control::ActuationMode mode = control::ActuationMode::Torque;
  double sweep_s = 3.0;
  bool images = false;
  std::uint64_t seed = 3;
  /// Called with the session before the run (e.g. to request a stop from a hook).
  std::function<void(scan::ScanSession&, scan::SessionHooks&)> prepare;
  /// Changes to the session's settings, and the impedance schedule.
  std::function<void(scan::ScanSessionConfig&)> configure;
  lfd::ImpedanceSchedule schedule = lfd::ImpedanceSchedule::constant();
};

/// The scan path of a subject, planned once per test program (the depth
/// image and surface fit are the slow part of a short scan).
inline const scan::ScanPath& plannedPath(const std::string& subject, sim::Twin& twin) {
  static std::map<std::string, scan::ScanPath> cache;
  auto it = cache.find(subject);
  if (it == cache.end()) it = cache.emplace(subject, scan::planPathOnTwin(twin)).first;
  return it->second;
}

inline FaultScanResult runFaultScan(const FaultScanSetup& s) {
  const sim::Subject subject = sim::builtinSubject(s.subject);
  auto anatomy = std::make_shared<const sim::Anatomy>(subject);
  sim::TwinConfig tc;
  tc.seed = s.seed;
  tc.mode = s.mode == control::ActuationMode::Torque ? sim::ActuationMode::Torque : sim::ActuationMode::Velocity;
  sim::Twin twin(tc, anatomy);
  const scan::ScanPath path = plannedPath(s.subject, twin);
  FaultScanResult out;
  out.force_ref_N = scan::defaultForceN(subject.bmi, subject.phantom);
  const scan::ScanPlanner planner(path, scan::SweepConfig{0.003, out.force_ref_N});
  scan::placeProbeAboveStart(twin, path, 0.05);
  scan::ScanSessionConfig cfg;
  cfg.mode = s.mode;
  cfg.sweep_limit_s = s.sweep_s;
  cfg.approach_time_s = 1.0;
  if (subject.phantom) cfg.weights = control::TaskWeights::phantom();
  if (s.configure) s.configure(cfg);
  out.force_limit_N = std::min(cfg.safety.force_limit_N, cfg.force_max_N);
  const lfd::ImpedanceSchedule& schedule = s.schedule;

  scan::TwinScanIo tio(twin);
  Recorder rec(tio);
  std::vector<scan::FaultSpec> specs;
  for (const auto& f : s.faults) specs.push_back(scan::parseFaultSpec(f));
  scan::FaultInjector inj(rec, specs, scan::FaultProfile{}, s.seed);
  inj.setPatientMover([&](const Eigen::Vector3d& o, const Eigen::Vector3d& v) { tio.setPatientOffset(o, v); });
  scan::ScanSession session(twin.robotModel(), inj, planner, schedule, cfg);
  scan::SessionHooks hooks;
  std::unique_ptr<scan::ScanImaging> imaging;
  if (s.images) {
    scan::ScanImagingConfig ic;
    ic.detector = "classical";
    imaging = std::make_unique<scan::ScanImaging>(
        *anatomy, std::filesystem::path(::testing::TempDir()) / ("safety_" + s.subject), ic);
    hooks.on_image = [&](double t, const Eigen::Matrix3d& R, const Eigen::Vector3d& p, double f) {
      return imaging->onFrame(t, R, p, f);
    };
  }
  double sweep_t0 = std::nan("");
  hooks.on_phase = [&](scan::Phase p, double t) {
    if (p == scan::Phase::Sweep && std::isnan(sweep_t0)) sweep_t0 = t;
  };
  if (s.prepare) s.prepare(session, hooks);
  hooks = inj.attach(hooks);
  out.result = session.run(hooks);
  out.truth = std::move(rec.true_force);
  out.fault_start_s = inj.firstStart();
  out.sweep_start_s = sweep_t0;
  out.commands = rec.commands;
  out.non_finite = rec.non_finite;
  return out;
}

}  // namespace safety_test
