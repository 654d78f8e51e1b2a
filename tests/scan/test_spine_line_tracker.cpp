// The spinous-process line that steers the probe laterally: a least-squares
// line through the detections in body coordinates (analytic cases), followed
// over gaps, and the offset along a turned probe axis that reaches it.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include "sonospine/scan/spine_line_tracker.hpp"

using namespace sonospine::scan;
using Eigen::Vector3d;

namespace {
const Vector3d kAlong = Vector3d::UnitY(), kAcross = Vector3d::UnitX();
// A world point at v along and u across the body, at height z.
Vector3d at(double v, double u, double z = 0.0) { return v * kAlong + u * kAcross + z * Vector3d::UnitZ(); }
}  // namespace

TEST(SpineLineTracker, NothingBeforeTheFirstDetectionAndBadAxesRejected) {
  const SpineLineTracker t(kAlong, kAcross);
  EXPECT_FALSE(t.offsetAt(Vector3d::Zero(), kAcross).has_value());
  EXPECT_THROW(SpineLineTracker(kAlong, Vector3d(0.1, 1.0, 0.0)), std::invalid_argument);
  SpineLineTrackerConfig bad;
  bad.window_m = 0.0;
  EXPECT_THROW(SpineLineTracker(kAlong, kAcross, bad), std::invalid_argument);
}

TEST(SpineLineTracker, RecoversAStraightLineAndFollowsItOverAGap) {
  // u = 2 mm + 0.2 v, detections every 0.3 mm over 10 mm, heights varying.
  SpineLineTracker t(kAlong, kAcross);
  for (int i = 0; i <= 33; ++i) {
    const double v = 0.0003 * i;
    t.add(at(v, 0.002 + 0.2 * v, 0.004 * std::sin(i)));
  }
  const double v_last = 0.0003 * 33;
  // At the newest detection and 15 mm past it (inside the 20 mm extrapolation) ...
  for (double v : {v_last, v_last + 0.015}) {
    const double d = *t.offsetAt(at(v, 0.0, 0.01), kAcross);
    EXPECT_NEAR(d, 0.002 + 0.2 * v, 1e-12) << v;
  }
  // ... beyond it the line is held.
  EXPECT_NEAR(*t.offsetAt(at(v_last + 0.05, 0.0), kAcross), 0.002 + 0.2 * (v_last + 0.020), 1e-12);
  // From an origin off the line the offset is the difference.
  EXPECT_NEAR(*t.offsetAt(at(v_last, 0.001), kAcross), 0.001 + 0.2 * v_last, 1e-12);
}

TEST(SpineLineTracker, LeastSquaresOverTheWindowOnly) {
  SpineLineTrackerConfig cfg;
  cfg.window_m = 0.010;
  cfg.curve_window_m = 0.0;  // a straight line only
  SpineLineTracker t(kAlong, kAcross, cfg);
  t.add(at(0.000, 0.050));  // outside the window once the others arrive: dropped
  t.add(at(0.012, 0.000));
  t.add(at(0.016, 0.002));
  t.add(at(0.020, 0.001));
  EXPECT_EQ(t.size(), 3);
  // Least squares through (12, 0), (16, 2), (20, 1) mm: slope 1/8, mean (16, 1).
  EXPECT_NEAR(*t.offsetAt(at(0.024, 0.0), kAcross), 0.001 + 0.125 * 0.008, 1e-12);
}

TEST(SpineLineTracker, FewOrCloseDetectionsGiveTheirMean) {
  SpineLineTracker t(kAlong, kAcross);
  t.add(at(0.010, 0.003));
  t.add(at(0.012, 0.005));  // 2 mm apart: no slope below min_span_m (6 mm)
  EXPECT_NEAR(*t.offsetAt(at(0.030, 0.0), kAcross), 0.004, 1e-12);
  t.add(at(0.012, std::nan("")));  // ignored
  EXPECT_EQ(t.size(), 2);
}

TEST(SpineLineTracker, OffsetAlongATurnedProbeAxis) {
  // The path has turned by 12 degrees: the probe's lateral axis is no longer
  // across the body. The point level with the line lies 4 / cos(12 deg) mm
  // along it; a plain projection of a process seen 20 mm back would be off
  // by about 20 sin(12 deg) mm.
  SpineLineTracker t(kAlong, kAcross);
  t.add(at(0.180, 0.104));
  const double phi = 12.0 * std::numbers::pi / 180.0;
  const Vector3d axis(std::cos(phi), std::sin(phi), 0.0), origin = at(0.200, 0.100, 0.003);
  const double d = *t.offsetAt(origin, axis);
  EXPECT_NEAR(d, 0.004 / std::cos(phi), 1e-12);
  EXPECT_NEAR((origin + d * axis).dot(kAcross), 0.104, 1e-12);
  EXPECT_GT(std::abs((at(0.180, 0.104) - origin).dot(axis) - d), 0.003);
  EXPECT_NEAR(*t.offsetAt(origin, -axis), -d, 1e-12);
  // An axis nearly along the body is capped at |axis . across| = 0.5.
  EXPECT_NEAR(*t.offsetAt(origin, Vector3d(0.1, 0.995, 0.0).normalized()), 0.004 / 0.5, 1e-12);
}

TEST(SpineLineTracker, ADetectionSteppingBackKeepsTheWindowByDistance) {
  // When the probe's axis turns, a detection can lie a little behind the
  // previous one along the body; the window is measured from the farthest.
  SpineLineTrackerConfig cfg;
  cfg.window_m = 0.010;
  cfg.curve_window_m = 0.0;
  SpineLineTracker t(kAlong, kAcross, cfg);
  t.add(at(0.000, 0.020));
  t.add(at(0.012, 0.000));
  t.add(at(0.011, 0.000));  // a step back
  t.add(at(0.020, 0.000));
  EXPECT_EQ(t.size(), 3);   // the first is 20 mm behind the farthest: dropped
  EXPECT_NEAR(*t.offsetAt(at(0.025, 0.0), kAcross), 0.0, 1e-12);
  t.add(at(0.019, 0.002));  // behind the farthest: the line is still followed from 20 mm
  EXPECT_EQ(t.size(), 4);
}

namespace {
/// Detections on a circular arc of radius r whose apex is at v = 40 mm (the
/// line of a severe curve, slope under 0.5 where it is used), clustered like
/// spinous processes: 8 mm of detections every 25 mm.
double arc(double r, double v) { return r - std::sqrt(r * r - (v - 0.040) * (v - 0.040)); }
SpineLineTracker arcTracker(double r, double v_last, const SpineLineTrackerConfig& cfg = {}) {
  SpineLineTracker t(kAlong, kAcross, cfg);
  for (double v = 0.0; v <= v_last + 1e-9; v += 0.0005) {
    if (std::fmod(v, 0.025) > 0.008) continue;
    t.add(at(v, arc(r, v)));
  }
  return t;
}
/// A straight line seen through detections scattered by about 1 mm.
SpineLineTracker noisyLine(const SpineLineTrackerConfig& cfg = {}) {
  SpineLineTracker t(kAlong, kAcross, cfg);
  for (int i = 0; i <= 200; ++i) {
    const double v = 0.0005 * i;
    if (std::fmod(v, 0.025) > 0.008) continue;
    t.add(at(v, 0.003 + 0.1 * v + 0.001 * std::sin(7.3 * i)));
  }
  return t;
}
}  // namespace

TEST(SpineLineTracker, FollowsTheBendOfASevereCurveOverAGap) {
  // Radius 150 mm; the last detections end at v = 83 mm, the probe is 20 mm
  // past them: a straight line through the last 40 mm misses by over 1 mm,
  // the bent one by a fraction of that.
  const double r = 0.150, v_last = 0.083, v = v_last + 0.020;
  SpineLineTrackerConfig straight;
  straight.curve_window_m = 0.0;
  const double err_straight = std::abs(*arcTracker(r, v_last, straight).offsetAt(at(v, 0.0), kAcross) - arc(r, v));
  const double err_bent = std::abs(*arcTracker(r, v_last).offsetAt(at(v, 0.0), kAcross) - arc(r, v));
  EXPECT_GT(err_straight, 0.001);
  EXPECT_LT(err_bent, 0.3 * err_straight);
}

TEST(SpineLineTracker, AStraightLineStaysStraightAndScatterBendsItLittle) {
  // Exactly straight detections: exactly the line, bend or not.
  SpineLineTracker exact(kAlong, kAcross);
  for (int i = 0; i <= 200; ++i) exact.add(at(0.0005 * i, 0.003 + 0.1 * 0.0005 * i));
  EXPECT_NEAR(*exact.offsetAt(at(0.115, 0.0), kAcross), 0.003 + 0.1 * 0.115, 1e-9);
  // Scattered detections: the prior keeps the bend small, so 20 mm past the
  // last detection the bent line is within 0.5 mm of the straight one.
  SpineLineTrackerConfig straight;
  straight.curve_window_m = 0.0;
  const Vector3d probe = at(0.120, 0.0);
  EXPECT_NEAR(*noisyLine().offsetAt(probe, kAcross), *noisyLine(straight).offsetAt(probe, kAcross), 0.0005);
}
