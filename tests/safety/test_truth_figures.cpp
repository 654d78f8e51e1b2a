// summary.json safety.truth (scan::truthSafetyJson): the figures of the
// fault table, from a recorded true contact force.
#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "sonospine/scan/scan_outputs.hpp"

using namespace sonospine;

namespace {

/// A world whose true contact force follows a given profile on a 1 ms clock starting at t0.
class ProfileIo final : public scan::ScanIo {
 public:
  ProfileIo(double t0, std::vector<double> force) : t_(t0), force_(std::move(force)) {}
  double time() const override { return t_; }
  double controlPeriod_s() const override { return 0.001; }
  robot::RobotState jointState() const override { return {}; }
  std::optional<robot::VecN> jointTorque() const override { return std::nullopt; }
  std::optional<scan::ForceSample> takeForceSample() override { return std::nullopt; }
  void setMode(control::ActuationMode) override {}
  void commandTorque(const robot::VecN&) override {}
  void commandVelocity(const robot::VecN&) override {}
  void step() override {
    t_ += 0.001;
    ++k_;
  }
  std::optional<scan::TruthSample> truth() const override {
    scan::TruthSample s;
    s.contact_force_N = force_.at(k_);
    return s;
  }
  std::size_t k_ = 0;

 private:
  double t_;
  std::vector<double> force_;
};

}  // namespace

TEST(TruthFigures, MaxAboveDetectionAndSafeState) {
  // 1000 steps on a clock starting at 5 s: 10 N; from step 400 (the fault,
  // 0.4 s into the scan) 18 N for 30 steps, 12 N until step 600, then off the skin.
  std::vector<double> f(1001, 10.0);
  for (int k = 400; k < 430; ++k) f[k] = 18.0;
  for (int k = 430; k < 600; ++k) f[k] = 12.0;
  for (int k = 600; k <= 1000; ++k) f[k] = 0.0;
  ProfileIo world(5.0, f);
  scan::TruthRecorder rec(world);
  for (int k = 0; k < 1000; ++k) rec.step();  // records f[1] .. f[1000]
  scan::ScanResult r;
  r.figures.simulated_s = 1.0;
  r.figures.aborted = true;
  using scan::EventKind, scan::EventSeverity, control::Fault;
  r.figures.events = {{0.2, EventKind::Supervisor, EventSeverity::Fault, Fault::QpFailure, "before the fault", "retract"},
                      {0.42, EventKind::Supervisor, EventSeverity::Notice, Fault::None, "F/T sample discarded", "held"},
                      {0.44, EventKind::ForceNotSettled, EventSeverity::Warning, Fault::None, "force did not settle", "sweep anyway"},
                      {0.45, EventKind::Supervisor, EventSeverity::Fault, Fault::ForceRate, "rising", "retract"},
                      {0.5, EventKind::Supervisor, EventSeverity::Fault, Fault::ForceAboveReference, "late", "logged"}};
  const double fault_start = 5.0 + 0.399;  // on the world's clock (the step after it reads f[400])
  const nlohmann::json j = scan::truthSafetyJson(r, rec, 10.0, 25.0, fault_start);
  EXPECT_DOUBLE_EQ(j["force_max_N"].get<double>(), 18.0);
  EXPECT_DOUBLE_EQ(j["force_limit_N"].get<double>(), 25.0);
  EXPECT_NEAR(j["above_reference_plus_5N_s"].get<double>(), 0.030, 1e-9);  // only the 18 N steps
  EXPECT_NEAR(j["fault_start_s"].get<double>(), 0.399, 1e-9);                // scan clock
  EXPECT_DOUBLE_EQ(j["after_fault"]["force_max_N"].get<double>(), 18.0);
  EXPECT_DOUBLE_EQ(j["after_fault"]["over_reference_max_N"].get<double>(), 8.0);
  EXPECT_NEAR(j["detection_s"].get<double>(), 0.45 - 0.399, 1e-9);  // neither the earlier fault, the notice nor the warning
  // The last step in contact reads f[599] at 5.599 s; safe from the next step.
  EXPECT_NEAR(j["safe_state_s"].get<double>(), 5.600 - fault_start, 1e-9);

  // Still in contact at the end: no safe state; not aborted: none either.
  ProfileIo stuck(0.0, std::vector<double>(101, 10.0));
  scan::TruthRecorder rec2(stuck);
  for (int k = 0; k < 100; ++k) rec2.step();
  scan::ScanResult r2;
  r2.figures.simulated_s = 0.1;
  r2.figures.aborted = true;
  r2.figures.events = {{0.05, EventKind::Supervisor, EventSeverity::Fault, Fault::QpFailure, "QP failed", "retract"}};
  const nlohmann::json j2 = scan::truthSafetyJson(r2, rec2, 10.0, 25.0, 0.04);
  EXPECT_TRUE(j2["safe_state_s"].is_null());
  EXPECT_NEAR(j2["detection_s"].get<double>(), 0.01, 1e-9);
  // Without a fault: the whole-scan figures only.
  const nlohmann::json j3 = scan::truthSafetyJson(r2, rec2, 10.0, 25.0, std::nan(""));
  EXPECT_FALSE(j3.contains("after_fault"));
  EXPECT_DOUBLE_EQ(j3["above_reference_plus_5N_s"].get<double>(), 0.0);
}
