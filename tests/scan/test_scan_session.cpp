// A shortened closed-loop scan on the twin, end to end: the session goes
// through its phases, holds the force, stays on the spinous line and normal
// to the skin, and reports figures that agree with the twin's ground truth.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <functional>

#include <filesystem>
#include <set>

#include "sonospine/scan/scan_imaging.hpp"
#include "sonospine/scan/scan_session.hpp"
#include "sonospine/scan/cloud_input.hpp"
#include "sonospine/scan/twin_scan_io.hpp"

using namespace sonospine;

namespace {

struct ShortScan {
  scan::ScanResult result;
  std::size_t frames = 0;
};

/// Perfect detections from the twin's anatomy: the spinous-process line's
/// offset along the image's lateral axis, on frames where `seen(t)`.
scan::ImageCallback truthDetector(const sim::Anatomy& anatomy, std::function<bool(double)> seen) {
  return [&anatomy, seen](double t, const Eigen::Matrix3d& R, const Eigen::Vector3d& p, double) {
    scan::FrameObservation obs;
    if (!seen(t)) return std::optional<scan::FrameObservation>(obs);
    const Eigen::Vector3d line(anatomy.midline(p.y()).x(), p.y(), p.z());
    obs.detected = true;
    obs.confidence = 1.0;
    obs.lateral_offset_m = (line - p).dot(R.col(0));
    return std::optional<scan::FrameObservation>(obs);
  };
}

ShortScan runShortScan(const std::string& subject, control::ActuationMode mode, double sweep_s, bool images,
                       const std::function<scan::ImageCallback(const sim::Anatomy&)>& detector = {},
                       const scan::SessionHooks& hooks = {}) {
  // A built-in subject by name, or a subject file (path ending in .yaml).
  const bool file = subject.size() > 5 && subject.ends_with(".yaml");
  auto anatomy = std::make_shared<const sim::Anatomy>(file ? sim::loadSubject(subject) : sim::builtinSubject(subject));
  sim::TwinConfig tc;
  tc.seed = 7;
  tc.mode = mode == control::ActuationMode::Torque ? sim::ActuationMode::Torque : sim::ActuationMode::Velocity;
  sim::Twin twin(tc, anatomy);
  // The short scans start over L5's process (the default range starts lower,
  // between L5 and S1): the scenarios below are set up on the lumbar spine.
  scan::ScanPathConfig range = scan::pathRangeFromAnatomy(*anatomy);
  const sim::Vertebra& l5 = anatomy->vertebrae()[static_cast<std::size_t>(sim::levelIndex("L5"))];
  range.start_y_m = l5.skin_above_tip.y();
  range.midline_guess_x_m = l5.skin_above_tip.x();
  const scan::ScanPath path = scan::planPathOnTwin(twin, range);
  const scan::ScanPlanner planner(path, scan::SweepConfig{0.003, 10.0});
  scan::placeProbeAboveStart(twin, path, 0.05);
  scan::ScanSessionConfig cfg;
  cfg.mode = mode;
  cfg.sweep_limit_s = sweep_s;
  cfg.approach_time_s = 1.0;
  const lfd::ImpedanceSchedule schedule = lfd::ImpedanceSchedule::constant();
  scan::TwinScanIo io(twin);
  scan::ScanSession session(twin.robotModel(), io, planner, schedule, cfg);
  ShortScan out;
  if (detector) {
    scan::SessionHooks with_detector = hooks;
    with_detector.on_image = detector(*anatomy);
    out.result = session.run(with_detector);
  } else if (images) {
    const auto dir = std::filesystem::path(::testing::TempDir()) / ("scan_" + subject);
    scan::ScanImagingConfig ic;
    ic.detector = "classical";
    scan::ScanImaging imaging(*anatomy, dir, ic);
    out.result = session.run([&](double t, const Eigen::Matrix3d& R, const Eigen::Vector3d& p, double f) {
      return imaging.onFrame(t, R, p, f);
    });
    out.frames = imaging.finish().frames;
  } else {
    out.result = session.run(hooks);
  }
  return out;
}

}  // namespace

TEST(ScanSession, ShortTorqueModeScanHoldsForceAndPose) {
  const ShortScan s = runShortScan("phantom", control::ActuationMode::Torque, 6.0, false);
  const scan::ScanFigures& f = s.result.figures;
  EXPECT_FALSE(f.aborted);
  EXPECT_EQ(f.qp_failures, 0);
  EXPECT_TRUE(f.has_truth);
  EXPECT_LT(f.force_max_abs_error_N, 1.5);
  EXPECT_LT(f.force_rms_error_N, 0.6);
  EXPECT_LT(f.force_max_N, 25.0);
  EXPECT_LT(f.orientation_rms_deg, 4.0);
  EXPECT_LT(f.lateral_rms_mm, 6.0);
  EXPECT_NEAR(f.sweep_length_m, 0.018, 1e-9);
  // Every phase in order, ending with the probe lifted off.
  std::vector<scan::Phase> seen;
  for (const auto& r : s.result.log)
    if (seen.empty() || seen.back() != r.phase) seen.push_back(r.phase);
  const std::vector<scan::Phase> expected{scan::Phase::Approach, scan::Phase::Tare,    scan::Phase::Descend,
                                          scan::Phase::Settle,   scan::Phase::Sweep,   scan::Phase::Release,
                                          scan::Phase::Retract};
  EXPECT_EQ(seen, expected);
  EXPECT_NEAR(s.result.log.back().force_true_N, 0.0, 1e-9);
}

TEST(ScanSession, ShortVelocityModeScanWithImagesSteersOnTheSpine) {
  const ShortScan s = runShortScan("subject-1", control::ActuationMode::Velocity, 4.0, true);
  const scan::ScanFigures& f = s.result.figures;
  EXPECT_FALSE(f.aborted);
  EXPECT_LT(f.force_max_abs_error_N, 1.5);
  EXPECT_LT(f.orientation_rms_deg, 4.0);
  EXPECT_LT(f.lateral_rms_mm, 6.0);
  EXPECT_EQ(f.frames, 41);  // 10 fps over 4 s, both ends included
  EXPECT_EQ(s.frames, 41u);
  // The admittance is scheduled by the stiffness the dither measures after
  // the force ramp: subject-1's tissue is 1.6 N/mm away from bone and stiffer
  // over the processes (the start is over L5's): between 1 and 2.5 times 1.6 N/mm.
  EXPECT_TRUE(f.stiffness_by_dither);
  EXPECT_GT(f.contact_stiffness_N_per_mm, 1.6);
  EXPECT_LT(f.contact_stiffness_N_per_mm, 4.0);
  EXPECT_EQ(f.admittance_cuts, 0);
  const scan::ScanSessionConfig defaults;
  EXPECT_DOUBLE_EQ(f.admittance_m_per_s_per_N,
                   std::clamp(defaults.admittance_loop_gain_per_s / (1e3 * f.contact_stiffness_N_per_mm),
                              defaults.admittance_min_m_per_s_per_N, defaults.admittance_max_m_per_s_per_N));
  // The sensor figures (filtered FT300) agree with the truth to within its noise.
  EXPECT_NEAR(f.sensor_rms_error_N, f.force_rms_error_N, 0.5);
}

TEST(ScanSession, TheReleaseRampsNoFasterThanTheAdmittanceCanWithdraw) {
  // heavy-lumbar (0.55 N/mm away from bone, 15 N) in velocity mode: the
  // release takes max(1 s, 1.5 f / (k v_max)) with k as the dither measured
  // it (over L5's process here; from between L5 and S1, where the full scan
  // starts, the release takes 1.5 s), and the force follows the ramp down
  // without a fault.
  const ShortScan s = runShortScan(std::string(SONOSPINE_SOURCE_DIR) + "/models/subjects/examples/heavy-lumbar.yaml",
                                   control::ActuationMode::Velocity, 2.0, false);
  const scan::ScanFigures& f = s.result.figures;
  EXPECT_FALSE(f.aborted);
  double release_start = -1.0, release_end = -1.0, worst_over_N = 0.0;
  for (const auto& r : s.result.log) {
    if (r.phase == scan::Phase::Release) {
      if (release_start < 0) release_start = r.t;
      worst_over_N = std::max(worst_over_N, r.force_true_N - r.force_ref_N);
    }
    if (r.phase == scan::Phase::Retract && release_end < 0) release_end = r.t;
  }
  const scan::ScanSessionConfig defaults;
  const control::ImpedanceGains gains;
  double f_d = 0.0;  // the sweep's reference (the subject's default force)
  for (const auto& r : s.result.log)
    if (r.phase == scan::Phase::Sweep) f_d = std::max(f_d, r.force_ref_N);
  const double withdraw_s = f_d / (1e3 * f.contact_stiffness_N_per_mm) / gains.admittance_max_speed_m_per_s;
  ASSERT_GE(release_start, 0.0);
  ASSERT_GT(release_end, release_start);
  EXPECT_GT(withdraw_s, 0.3);
  EXPECT_NEAR(release_end - release_start, std::max(defaults.release_time_s, defaults.release_speed_margin * withdraw_s), 0.02);
  EXPECT_LT(worst_over_N, 5.0);
}

TEST(ScanSession, AStopDuringTheStiffnessDitherEndsTheDitherMotion) {
  // Velocity mode: an operator stop while the dither moves the probe. From
  // then on only the force may move it: no dither speed in the reference,
  // and the probe never goes further into the body than where it was.
  bool stop = false;
  double stop_depth = 0.0, deepest_after = -1e9;
  int periods_after = 0, dither_speed_after = 0;
  scan::SessionHooks hooks;
  hooks.stop_requested = [&](double) { return stop; };
  hooks.on_step = [&](const scan::SessionState& st) {
    const double depth = st.terms.p_E.dot(st.terms.R_E.col(2));  // along z_E, into the body
    if (!stop && st.dither.running() && st.t - st.dither_t0 > 0.5) {
      stop = true;
      stop_depth = depth;
      return;
    }
    if (!stop) return;
    ++periods_after;
    if (st.ref.normal_speed_m_per_s != 0.0) ++dither_speed_after;
    deepest_after = std::max(deepest_after, depth);
  };
  const ShortScan s = runShortScan("phantom", control::ActuationMode::Velocity, 2.0, false, {}, hooks);
  ASSERT_TRUE(stop);
  EXPECT_TRUE(s.result.figures.aborted);
  EXPECT_GT(periods_after, 100);
  EXPECT_EQ(dither_speed_after, 0);
  EXPECT_LT(deepest_after - stop_depth, 0.05e-3);  // the dither's 0.3 mm would show
}

TEST(ScanSession, TheLateralCorrectionMovesNoFasterThanItsLimit) {
  // subject-6: its spinous line lies off the surface midline, so the first
  // detections ask for a sideways jump; the correction ramps at its limit.
  const double limit = scan::ScanSessionConfig{}.lateral_max_speed_m_per_s;
  double last = 0.0, last_t = -1.0, fastest = 0.0, travelled = 0.0;
  scan::SessionHooks hooks;
  hooks.on_step = [&](const scan::SessionState& st) {
    if (last_t >= 0.0 && st.t > last_t) {
      const double speed = std::abs(st.lateral.correction_m - last) / (st.t - last_t);
      fastest = std::max(fastest, speed);
      travelled += std::abs(st.lateral.correction_m - last);
    }
    last = st.lateral.correction_m;
    last_t = st.t;
  };
  const ShortScan s = runShortScan("subject-6", control::ActuationMode::Torque, 4.0, false,
                                   [](const sim::Anatomy& a) { return truthDetector(a, [](double) { return true; }); },
                                   hooks);
  EXPECT_FALSE(s.result.figures.aborted);
  EXPECT_GT(travelled, 1e-3);               // it did move ...
  EXPECT_LE(fastest, limit * (1.0 + 1e-6));  // ... never faster than the limit
  EXPECT_GT(fastest, 0.9 * limit);           // and the first jump was held to it
}

TEST(ScanSession, DetectionsSteerTheProbeOntoTheSpinousLineAndHoldItOverGaps) {
  // subject-6's back: the surface midline the path follows lies off its
  // spinous-process line. With the line's true offset reported on the frames
  // of 0.4 s out of every 1.2 s (gaps like lumbar interspaces), the probe
  // goes onto the line and stays there between detections.
  const ShortScan blind = runShortScan("subject-6", control::ActuationMode::Torque, 8.0, false);
  const ShortScan steered = runShortScan("subject-6", control::ActuationMode::Torque, 8.0, false, [](const sim::Anatomy& a) {
    return truthDetector(a, [](double t) { return std::fmod(t, 1.2) < 0.4; });
  });
  const double b = blind.result.figures.lateral_rms_mm, s = steered.result.figures.lateral_rms_mm;
  EXPECT_FALSE(steered.result.figures.aborted);
  EXPECT_GT(b, 1.0);
  EXPECT_LT(s, 0.4 * b);
  // From 2 s into the sweep to 2 s before its end the probe stays within 1.5 mm
  // of the line (which curves under the straight fit through the detections).
  double sweep_t0 = 1e9, sweep_t1 = -1e9;
  for (const auto& r : steered.result.log) {
    if (r.phase != scan::Phase::Sweep) continue;
    sweep_t0 = std::min(sweep_t0, r.t);
    sweep_t1 = std::max(sweep_t1, r.t);
  }
  double worst = 0.0;
  for (const auto& r : steered.result.log) {
    if (r.phase == scan::Phase::Sweep && r.t > sweep_t0 + 2.0 && r.t < sweep_t1 - 2.0) {
      worst = std::max(worst, std::abs(r.lateral_error_mm));
    }
  }
  EXPECT_LT(worst, 1.5) << "blind " << b << " mm rms, steered " << s << " mm rms";
}
