// The fault injector on its own: SPEC parsing, and what each fault does to
// the streams, the hooks and the twin (flat patch or a subject's back).
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "fault_scan.hpp"
#include "sonospine/sim/surface.hpp"
#include "sonospine/sim/world.hpp"

using namespace sonospine;
using scan::FaultInjector;
using scan::FaultKind;
using scan::parseFaultSpec;

TEST(FaultSpec, ParsesKindsClocksAndDurations) {
  scan::FaultSpec f = parseFaultSpec("ft-spike@3");
  EXPECT_EQ(f.kind, FaultKind::FtSpike);
  EXPECT_DOUBLE_EQ(f.at_s, 3.0);
  EXPECT_FALSE(f.scan_clock);
  EXPECT_DOUBLE_EQ(f.duration_s, scan::defaultFaultDuration_s(FaultKind::FtSpike));
  f = parseFaultSpec("ft-dropout@scan:12.5+0.25");
  EXPECT_EQ(f.kind, FaultKind::FtDropout);
  EXPECT_TRUE(f.scan_clock);
  EXPECT_DOUBLE_EQ(f.at_s, 12.5);
  EXPECT_DOUBLE_EQ(f.duration_s, 0.25);
  for (const char* k : {"ft-dropout", "ft-stale", "ft-spike", "ft-bias", "ft-nan", "image-dropout", "joint-noise",
                        "patient-shift", "cough", "qp-fail", "stop"}) {
    const scan::FaultSpec g = parseFaultSpec(std::string(k) + "@0");
    EXPECT_STREQ(scan::faultKindName(g.kind), k);
  }
  for (const char* bad : {"ft-spike", "ft-spike@", "spike@3", "ft-spike@-1", "ft-spike@3+0", "ft-spike@3+x",
                          "ft-spike@3s", "ft-spike@nan", "ft-spike@scan:", "@3"}) {
    EXPECT_THROW(parseFaultSpec(bad), std::invalid_argument) << bad;
  }
}

namespace {

/// A twin over a flat patch with the probe resting 5 mm into it, run by a
/// hold command (gravity compensation) so that the streams are live.
struct FlatWorld {
  std::shared_ptr<const sim::FlatPatch> patch = std::make_shared<sim::FlatPatch>(sim::kSkinTopZ_m - 0.03, 1.0);
  sim::Twin twin{sim::TwinConfig{}, std::shared_ptr<const sim::TissueSurface>(patch)};
  scan::TwinScanIo tio{twin};
  safety_test::Recorder rec{tio};
  robot::RobotWorkspace ws{twin.robotModel()};
  FlatWorld() { EXPECT_TRUE(twin.placeProbeOnSkin(sim::kMidlineX_m, 0.0, 0.005).converged); }
  /// Gravity compensation with joint damping.
  robot::VecN hold() {
    robot::RobotTerms t;
    const robot::RobotState s = twin.jointState();
    robot::updateRobotTerms(twin.robotModel(), s, ws, t);
    return t.h - 0.5 * s.qd;
  }
};

/// Runs n steps through the injector, collecting the samples it hands on.
std::vector<scan::ForceSample> collect(FlatWorld& w, FaultInjector& inj, int n) {
  std::vector<scan::ForceSample> out;
  for (int k = 0; k < n; ++k) {
    if (auto s = inj.takeForceSample()) out.push_back(*s);
    inj.commandTorque(w.hold());
    inj.step();
  }
  return out;
}

scan::SessionHooks started(FaultInjector& inj) {
  scan::SessionHooks h = inj.attach({});
  h.on_phase(scan::Phase::Approach, inj.time());  // the scan clock starts now
  return h;
}

}  // namespace

TEST(FaultInjector, DropoutSpikeNanAndBiasOnTheForceSamples) {
  FlatWorld w;
  FaultInjector inj(w.rec, {parseFaultSpec("ft-dropout@scan:0.1+0.05"), parseFaultSpec("ft-spike@scan:0.3"),
                            parseFaultSpec("ft-nan@scan:0.4"), parseFaultSpec("ft-bias@scan:0.5+0.5")});
  started(inj);
  const auto out = collect(w, inj, 1200);
  const auto& raw = w.rec.raw_samples;
  EXPECT_GE(raw.size(), 119u);
  EXPECT_EQ(out.size(), raw.size() - 5);  // 50 ms without samples
  int spikes = 0, nans = 0;
  std::size_t j = 0;
  for (const auto& s : out) {
    while (raw[j].arrival_s != s.arrival_s) ++j;
    const double d = s.force_N - raw[j].force_N;
    const double t = s.arrival_s;
    EXPECT_FALSE(t > 0.1 && t < 0.15);
    if (std::isnan(s.force_N)) {
      ++nans;
      EXPECT_TRUE(s.valid);  // the worst case: flagged valid
      continue;
    }
    if (std::abs(d - 200.0) < 1e-9) ++spikes;
    if (t > 1.01) {
      EXPECT_NEAR(d, -5.0, 1e-9);  // the drift is complete and stays
    } else if (t > 0.51 && t < 0.99) {
      EXPECT_LT(d, 0.0);
    } else if (t < 0.5 && std::abs(d - 200.0) > 1e-9) {
      EXPECT_EQ(d, 0.0);
    }
  }
  EXPECT_EQ(spikes, 1);
  EXPECT_EQ(nans, 1);
}

TEST(FaultInjector, StaleSensorRepeatsItsLastSample) {
  FlatWorld w;
  FaultInjector inj(w.rec, {parseFaultSpec("ft-stale@scan:0.2+0.1")});
  started(inj);
  const auto out = collect(w, inj, 500);
  int repeats = 0;
  for (std::size_t k = 1; k < out.size(); ++k) {
    if (out[k].arrival_s == out[k - 1].arrival_s) {
      ++repeats;
      EXPECT_EQ(out[k].force_N, out[k - 1].force_N);
    }
  }
  EXPECT_GE(repeats, 9);
  EXPECT_LE(repeats, 10);
  EXPECT_GT(out.back().arrival_s, 0.45);  // fresh again after the fault
}

TEST(FaultInjector, JointNoiseOnlyInsideItsWindow) {
  FlatWorld w;
  FaultInjector inj(w.rec, {parseFaultSpec("joint-noise@scan:0.1+0.05")});
  started(inj);
  int noisy = 0;
  for (int k = 0; k < 300; ++k) {
    const double t = inj.time();
    const robot::RobotState a = inj.jointState(), b = w.tio.jointState();
    const bool differs = (a.q - b.q).norm() > 0.0;
    if (differs) ++noisy;
    EXPECT_EQ(differs, t > 0.1 - 5e-4 && t < 0.15 - 5e-4) << t;
    if (differs) {
      EXPECT_LT((a.q - b.q).cwiseAbs().maxCoeff(), 0.02);
    }
    inj.commandTorque(w.hold());
    inj.step();
  }
  EXPECT_EQ(noisy, 50);
}

TEST(FaultInjector, HooksForImagesQpAndStopFollowTheSweepClock) {
  FlatWorld w;
  FaultInjector inj(w.rec, {parseFaultSpec("image-dropout@1+0.2"), parseFaultSpec("qp-fail@1.5+0.01"),
                            parseFaultSpec("stop@2")});
  int calls = 0;
  scan::SessionHooks in;
  in.on_image = [&](double, const Eigen::Matrix3d&, const Eigen::Vector3d&, double) {
    ++calls;
    return std::optional<scan::FrameObservation>(scan::FrameObservation{});
  };
  scan::SessionHooks h = inj.attach(in);
  h.on_phase(scan::Phase::Approach, 0.0);
  EXPECT_FALSE(h.stop_requested(100.0));  // the sweep clock has not started
  h.on_phase(scan::Phase::Sweep, 10.0);
  const Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  EXPECT_TRUE(h.on_image(10.9, R, Eigen::Vector3d::Zero(), 10.0)->received);
  EXPECT_FALSE(h.on_image(11.0, R, Eigen::Vector3d::Zero(), 10.0)->received);
  EXPECT_FALSE(h.on_image(11.1, R, Eigen::Vector3d::Zero(), 10.0)->received);
  EXPECT_TRUE(h.on_image(11.2, R, Eigen::Vector3d::Zero(), 10.0)->received);
  EXPECT_EQ(calls, 2);  // dropped frames never reach the imaging
  EXPECT_FALSE(h.qp_fault(11.49));
  EXPECT_TRUE(h.qp_fault(11.5));
  EXPECT_TRUE(h.qp_fault(11.509));
  EXPECT_FALSE(h.qp_fault(11.51));
  EXPECT_FALSE(h.stop_requested(11.99));
  EXPECT_TRUE(h.stop_requested(12.0));
  EXPECT_TRUE(h.stop_requested(30.0));
  EXPECT_DOUBLE_EQ(inj.firstStart(), 11.0);
}

TEST(FaultInjector, CountsNonFiniteCommands) {
  FlatWorld w;
  FaultInjector inj(w.rec, {});
  robot::VecN tau = robot::VecN::Zero();
  inj.commandTorque(tau);
  tau[2] = std::numeric_limits<double>::quiet_NaN();
  inj.commandTorque(tau);
  inj.commandVelocity(robot::VecN::Constant(std::numeric_limits<double>::infinity()));
  EXPECT_EQ(inj.commands(), 3);
  EXPECT_EQ(inj.nonFiniteCommands(), 2);
}

TEST(FaultInjector, CoughPushesTheSurfaceIntoTheProbeAndBack) {
  FlatWorld w;
  FaultInjector inj(w.rec, {parseFaultSpec("cough@scan:0.1")});
  inj.setPatientMover([&](const Eigen::Vector3d& o, const Eigen::Vector3d& v) { w.tio.setPatientOffset(o, v); });
  started(inj);
  double peak = 0.0, peak_t = 0.0, integral = 0.0, prev_z = 0.0;
  for (int k = 0; k < 600; ++k) {
    inj.commandTorque(w.hold());
    inj.step();
    const Eigen::Vector3d& o = w.twin.surfaceOffset();
    EXPECT_NEAR(o.x(), 0.0, 1e-12);  // along the normal of the flat patch: +z
    if (o.z() > peak) {
      peak = o.z();
      peak_t = inj.time();
    }
    integral += std::abs(o.z() - prev_z);
    prev_z = o.z();
  }
  EXPECT_NEAR(peak, 0.01, 1e-5);
  EXPECT_NEAR(peak_t, 0.1 + 0.375 * 0.4, 2e-3);
  EXPECT_NEAR(w.twin.surfaceOffset().z(), 0.0, 1e-12);  // back after 0.4 s
  EXPECT_NEAR(integral, 0.02, 1e-4);                     // up 1 cm, down 1 cm
}

TEST(TwinPatientOffset, ContactAndTruthFollowTheDisplacedBack) {
  // Flat patch: the probe 5 mm in; raising the surface by 2 mm adds 2 mm of depth.
  {
    FlatWorld w;
    w.twin.setTorque(w.hold());
    w.twin.step();
    const double d0 = w.twin.contact().penetration_m;
    EXPECT_NEAR(d0, 0.005, 5e-4);
    w.tio.setPatientOffset(Eigen::Vector3d(0, 0, 0.002), Eigen::Vector3d::Zero());
    w.twin.step();
    EXPECT_NEAR(w.twin.contact().penetration_m - d0, 0.002, 2e-4);
    w.twin.reset(w.twin.jointState().q);
    EXPECT_TRUE(w.twin.surfaceOffset().isZero());
  }
  // A subject: the spine line of the truth moves with a sideways shift.
  auto anatomy = std::make_shared<const sim::Anatomy>(sim::builtinSubject("subject-1"));
  sim::Twin twin(sim::TwinConfig{}, anatomy);
  const auto& l5 = anatomy->vertebrae()[static_cast<std::size_t>(sim::levelIndex("L5"))];
  ASSERT_TRUE(twin.placeProbeOnSkin(l5.skin_above_tip.x(), l5.skin_above_tip.y(), 0.0).converged);
  scan::TwinScanIo tio(twin);
  const double x0 = tio.truth()->spine_line_x_m;
  tio.setPatientOffset(Eigen::Vector3d(0.02, 0, 0), Eigen::Vector3d::Zero());
  EXPECT_NEAR(tio.truth()->spine_line_x_m - x0, 0.02, 1e-9);
}
