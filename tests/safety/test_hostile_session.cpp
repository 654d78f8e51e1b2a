// The force bound holds whatever the inputs: a sensor dead from power-up, a
// tare without samples, a recording that fails mid-sweep, unstable gains in
// the retract. Every case on the twin, checked on its true contact force.
#include <gtest/gtest.h>

#include <algorithm>
#include <stdexcept>

#include "fault_scan.hpp"

using namespace safety_test;
using sonospine::control::ActuationMode;
using sonospine::control::Fault;

namespace {

double maxTrueForce(const FaultScanResult& r) {
  double m = 0.0;
  for (const auto& [t, f] : r.truth) m = std::max(m, f);
  return m;
}

const scan::SafetyEvent* firstFault(const scan::ScanFigures& f) {
  for (const auto& e : f.events)
    if (e.severity == scan::EventSeverity::Fault) return &e;
  return nullptr;
}

bool phaseSeen(const scan::ScanResult& r, scan::Phase p) {
  return std::any_of(r.log.begin(), r.log.end(), [p](const scan::LogRow& row) { return row.phase == p; });
}

}  // namespace

TEST(HostileSession, ForceSensorDeadFromPowerUpNeverTouchesThePatient) {
  for (const char* subject : {"phantom", "subject-1"}) {
    for (const ActuationMode mode : {ActuationMode::Torque, ActuationMode::Velocity}) {
      for (const char* fault : {"ft-stale@scan:0+100", "ft-nan@scan:0+100", "ft-dropout@scan:0+100"}) {
        FaultScanSetup s;
        s.subject = subject;
        s.mode = mode;
        s.faults = {fault};
        const FaultScanResult r = runFaultScan(s);
        const std::string name = std::string(subject) + " " + fault + (mode == ActuationMode::Velocity ? " velocity" : " torque");
        EXPECT_TRUE(r.result.figures.aborted) << name;
        const scan::SafetyEvent* e = firstFault(r.result.figures);
        ASSERT_NE(e, nullptr) << name;
        EXPECT_EQ(e->fault, Fault::ForceStream) << name << ": " << e->text();
        EXPECT_LT(e->t, 0.5) << name << ": the watchdog runs from power-up";
        EXPECT_FALSE(phaseSeen(r.result, scan::Phase::Descend)) << name << ": descended on a dead sensor";
        EXPECT_LT(maxTrueForce(r), 1e-6) << name;
      }
    }
  }
}

TEST(HostileSession, TareWithTooFewSamplesStopsBeforeTheDescent) {
  // The stream watchdog is made blind to a 0.4 s gap in the tare, so only the
  // tare's own count can stop the descent.
  FaultScanSetup s;
  s.faults = {"ft-dropout@scan:1.05+0.4"};  // approach 1 s, tare 0.5 s
  s.configure = [](scan::ScanSessionConfig& c) { c.safety.stale_periods = 100; };
  const FaultScanResult r = runFaultScan(s);
  const scan::SafetyEvent* e = firstFault(r.result.figures);
  ASSERT_NE(e, nullptr);
  EXPECT_EQ(e->fault, Fault::ForceStream) << e->text();
  EXPECT_NE(e->cause.find("tare"), std::string::npos) << e->text();
  EXPECT_FALSE(phaseSeen(r.result, scan::Phase::Descend));
  EXPECT_LT(maxTrueForce(r), 1e-6);
}

TEST(HostileSession, AFailedRecordingIsAFaultThatReleasesAndRetracts) {
  for (const ActuationMode mode : {ActuationMode::Torque, ActuationMode::Velocity}) {
    FaultScanSetup s;
    s.mode = mode;
    s.sweep_s = 4.0;
    int frames = 0;
    s.prepare = [&frames](scan::ScanSession&, scan::SessionHooks& hooks) {
      hooks.on_image = [&frames](double, const Eigen::Matrix3d&, const Eigen::Vector3d&, double) {
        if (++frames > 10) throw std::runtime_error("scan.seq.mha: write failed (No space left on device)");
        return std::optional<scan::FrameObservation>(scan::FrameObservation{});
      };
    };
    const FaultScanResult r = runFaultScan(s);
    const scan::ScanFigures& f = r.result.figures;
    EXPECT_TRUE(f.aborted);
    const scan::SafetyEvent* e = firstFault(f);
    ASSERT_NE(e, nullptr);
    EXPECT_EQ(e->fault, Fault::Recording) << e->text();
    EXPECT_NE(e->cause.find("No space left"), std::string::npos) << e->text();
    EXPECT_EQ(frames, 11) << "no frame is asked for after the failure";
    EXPECT_TRUE(phaseSeen(r.result, scan::Phase::Release));
    EXPECT_EQ(r.result.log.back().phase, scan::Phase::Retract);
    EXPECT_LT(r.truth.back().second, 1e-6) << "off the skin at the end";
    EXPECT_LE(maxTrueForce(r), r.force_limit_N);
    EXPECT_FALSE(f.sweep_completed);
    EXPECT_NEAR(f.sweep_duration_s, 1.0, 0.15) << "what was swept: 10 frames at 10 fps";
  }
}

TEST(HostileSession, TheStiffestGainsAFileMayHoldStopSafely) {
  // The top of the safe gain range a schedule file may hold (lfd::SafeGainRanges:
  // 2000 1/s^2 position, 800 orientation): the stop mid-sweep must not drive
  // the probe into the patient. (Gains beyond it are refused at load.)
  for (const ActuationMode mode : {ActuationMode::Torque, ActuationMode::Velocity}) {
    FaultScanSetup s;
    s.mode = mode;
    s.faults = {"stop@1"};
    s.schedule = lfd::ImpedanceSchedule::constant(2000.0, 800.0);
    const FaultScanResult r = runFaultScan(s);
    const std::string name = mode == ActuationMode::Velocity ? "velocity" : "torque";
    EXPECT_TRUE(r.result.figures.aborted) << name;
    EXPECT_LE(maxTrueForce(r), r.force_limit_N) << name;
    EXPECT_LT(r.truth.back().second, 1e-6) << name << ": off the skin at the end";
  }
}

TEST(HostileSession, TheFastestCoughInsideTheEnvelopeStaysUnderTheLimit) {
  // The envelope's edge on the stiffest back: a 10 mm cough in 0.3 s (peak 0.14 m/s).
  const scan::FaultSpec edge = scan::parseFaultSpec("cough@1.5+0.3");
  EXPECT_EQ(scan::outsideEnvelope(edge), "");
  EXPECT_NEAR(scan::patientMotionPeakSpeed_m_per_s(edge), 0.1396, 1e-4);
  for (const ActuationMode mode : {ActuationMode::Torque, ActuationMode::Velocity}) {
    FaultScanSetup s;
    s.mode = mode;
    s.faults = {"cough@1.5+0.3"};
    const FaultScanResult r = runFaultScan(s);
    EXPECT_LE(maxTrueForce(r), r.force_limit_N) << (mode == ActuationMode::Velocity ? "velocity" : "torque");
  }
}

TEST(HostileSession, FasterPatientMotionIsReportedOutsideTheEnvelope) {
  const std::string cough = scan::outsideEnvelope(scan::parseFaultSpec("cough@1.5+0.05"));
  EXPECT_NE(cough.find("outside the patient-motion envelope"), std::string::npos) << cough;
  EXPECT_NE(cough.find("838 mm/s"), std::string::npos) << cough;  // pi 10 mm / (2 0.375 0.05 s)
  EXPECT_NE(scan::outsideEnvelope(scan::parseFaultSpec("cough@1.5+0.25")), "");
  EXPECT_EQ(scan::outsideEnvelope(scan::parseFaultSpec("patient-shift@1.5")), "") << "the default shift is inside";
  EXPECT_NE(scan::outsideEnvelope(scan::parseFaultSpec("patient-shift@1.5+0.1")), "");
  EXPECT_EQ(scan::outsideEnvelope(scan::parseFaultSpec("ft-spike@1.5")), "") << "no patient motion";
}

TEST(HostileSession, APushDuringTheRetractStopsTheQpAndTheArmLeavesWithoutIt) {
  // The operator stops the sweep; while the probe lifts off, the back pushes
  // into it (a slow 10 mm push, inside the envelope). The force rising in the
  // retract is the retract_force fault: the QP is dropped and the arm leaves
  // (velocity mode) or floats (torque mode) without it.
  for (const ActuationMode mode : {ActuationMode::Torque, ActuationMode::Velocity}) {
    FaultScanSetup s;
    s.mode = mode;
    s.faults = {"stop@1", "cough@1.45+0.8"};
    const FaultScanResult r = runFaultScan(s);
    const std::string name = mode == ActuationMode::Velocity ? "velocity" : "torque";
    bool retract_force = false;
    for (const auto& e : r.result.figures.events) retract_force |= e.fault == Fault::RetractForce;
    EXPECT_TRUE(retract_force) << name;
    EXPECT_LE(maxTrueForce(r), r.force_limit_N) << name;
    EXPECT_EQ(r.result.log.back().phase, scan::Phase::Retract) << name;
  }
}
