#include <gtest/gtest.h>

#include <Eigen/Geometry>

#include <cmath>
#include <numbers>
#include <random>
#include <optional>
#include <sstream>

#include "sonospine/sim/anatomy.hpp"
#include "sonospine/sim/curve1d.hpp"
#include "sonospine/sim/ground_truth.hpp"
#include "sonospine/sim/world.hpp"

using namespace sonospine::sim;
using Eigen::Vector3d;

namespace {

/// A random subject inside the schema's per-key ranges, written as YAML and
/// parsed. Empty when the parser rejects the combination (a fat layer too
/// thick for the spine's curvature, or overlapping spinous processes).
std::optional<Subject> tryRandomSubject(std::mt19937& g) {
  auto u = [&](double lo, double hi) { return std::uniform_real_distribution<double>(lo, hi)(g); };
  auto coin = [&]() { return std::uniform_int_distribution<int>(0, 1)(g) == 1; };
  auto pick = [&](int lo, int hi) { return std::uniform_int_distribution<int>(lo, hi)(g); };
  std::ostringstream y;
  y << "height_m: " << u(1.40, 2.10) << "\n";
  y << "bmi: " << u(15.0, 45.0) << "\n";
  if (coin()) y << "fat_thickness_mm: " << u(2.0, 50.0) << "\n";
  if (coin()) y << "tissue_stiffness_N_per_mm: " << u(0.2, 20.0) << "\n";
  y << "spine:\n";
  const int curve = pick(0, 2);
  const char* names[] = {"thoracic", "lumbar", "double"};
  y << "  curve: " << names[curve] << "\n";
  y << "  cobb_deg: " << (pick(0, 9) == 0 ? 0.0 : u(0.0, 80.0)) << "\n";
  const int lo[] = {levelIndex("T3"), levelIndex("L1"), levelIndex("T5")};
  const int hi[] = {levelIndex("T12"), levelIndex("L4"), levelIndex("T10")};
  y << "  apex_level: " << levelName(pick(lo[curve], hi[curve])) << "\n";
  y << "  side: " << (coin() ? "right" : "left") << "\n";
  if (curve == 2 && coin()) y << "  secondary_cobb_deg: " << u(0.0, 80.0) << "\n";
  if (curve == 2 && coin()) y << "  secondary_apex_level: " << levelName(pick(levelIndex("L1"), levelIndex("L4"))) << "\n";
  y << "  kyphosis_deg: " << u(0.0, 80.0) << "\n";
  y << "  lordosis_deg: " << u(0.0, 80.0) << "\n";
  if (coin()) y << "  axial_rotation_deg: " << u(0.0, 45.0) << "\n";
  y << "breathing:\n  amplitude_mm: " << u(0.0, 20.0) << "\n  rate_hz: " << u(0.05, 1.0) << "\n";
  try {
    return parseSubject(y.str(), "random.yaml");
  } catch (const SubjectError& e) {
    const std::string m = e.what();
    EXPECT_TRUE(m.find("too thick for this spine") != std::string::npos || m.find("cannot be built") != std::string::npos)
        << m << "\n" << y.str();
    return std::nullopt;
  }
}

/// A random valid subject (retrying rejected combinations); counts rejections.
Subject randomSubject(std::mt19937& g, int* rejected = nullptr) {
  for (;;) {
    if (auto s = tryRandomSubject(g)) return *s;
    if (rejected) ++*rejected;
  }
}

/// Distance from p (under the skin) to the skin at time t: the closest skin
/// point lies within a horizontal radius `bound` of p, sampled densely.
double distanceToSkin(const Anatomy& a, const Vector3d& p, double bound, double t = 0.0) {
  double best = a.skin(p.x(), p.y(), t).z - p.z();
  for (double r = 2.5e-4; r <= bound; r += 2.5e-4) {
    for (int k = 0; k < 96; ++k) {
      const double ang = 2.0 * std::numbers::pi * k / 96.0;
      const double x = p.x() + r * std::cos(ang), y = p.y() + r * std::sin(ang);
      best = std::min(best, std::hypot(r, a.skin(x, y, t).z - p.z()));
    }
  }
  return best;
}

}  // namespace

TEST(Curve1d, MonotoneCubicStaysBetweenKnots) {
  const MonotoneCubic f({0.0, 1.0, 2.0, 3.5, 4.0}, {0.0, 2.0, 2.0, -1.0, 3.0});
  EXPECT_DOUBLE_EQ(f(1.0).value, 2.0);
  EXPECT_DOUBLE_EQ(f(3.5).value, -1.0);
  const std::vector<std::pair<double, double>> iv = {{0, 1}, {1, 2}, {2, 3.5}, {3.5, 4}};
  const std::vector<std::pair<double, double>> vals = {{0, 2}, {2, 2}, {2, -1}, {-1, 3}};
  for (size_t k = 0; k < iv.size(); ++k) {
    for (int i = 0; i <= 100; ++i) {
      const double x = iv[k].first + (iv[k].second - iv[k].first) * i / 100.0;
      const double v = f(x).value;
      EXPECT_GE(v, std::min(vals[k].first, vals[k].second) - 1e-12);
      EXPECT_LE(v, std::max(vals[k].first, vals[k].second) + 1e-12);
      const double h = 1e-6;
      if (x - h > 0 && x + h < 4) {
        EXPECT_NEAR(f(x).slope, (f(x + h).value - f(x - h).value) / (2 * h), 1e-4);  // f'' jumps at knots
      }
    }
  }
  EXPECT_DOUBLE_EQ(f(-1.0).value, 0.0);  // constant beyond the ends
  EXPECT_DOUBLE_EQ(f(9.0).value, 3.0);
}

TEST(Curve1d, CubicSplineInterpolatesAndExtrapolatesLinearly) {
  const CubicSpline s({0.0, 0.5, 1.5, 2.0, 3.0}, {1.0, -1.0, 0.5, 2.0, 0.0});
  EXPECT_NEAR(s(0.5).value, -1.0, 1e-12);
  EXPECT_NEAR(s(2.0).value, 2.0, 1e-12);
  for (double x = -0.5; x <= 3.5; x += 0.01) {
    const double h = 1e-6;
    EXPECT_NEAR(s(x).slope, (s(x + h).value - s(x - h).value) / (2 * h), 1e-5) << x;
  }
  // A natural spline reproduces a straight line exactly.
  const CubicSpline line({0.0, 1.0, 3.0, 4.0}, {1.0, 3.0, 7.0, 9.0});
  for (double x = -1.0; x <= 5.0; x += 0.25) EXPECT_NEAR(line(x).value, 1.0 + 2.0 * x, 1e-12);
  EXPECT_THROW(CubicSpline({0.0, 0.0}, {1.0, 2.0}), std::invalid_argument);
}

TEST(Cobb, TurningPointsOfATiltSequence) {
  // Upper compensatory, main right curve of 40 deg, lower compensatory.
  const std::vector<double> tilt = {0, -10, -20, -10, 0, 10, 20, 15, 5, 0};
  const auto curves = measureCobb(tilt);
  ASSERT_EQ(curves.size(), 3u);
  EXPECT_EQ(curves[1].upper_end, 2);
  EXPECT_EQ(curves[1].lower_end, 6);
  EXPECT_DOUBLE_EQ(curves[1].cobb_deg, 40.0);
  EXPECT_TRUE(curves[1].convex_right);
  EXPECT_FALSE(curves[0].convex_right);
  EXPECT_EQ(curveContaining(curves, 4), 1);
  // Reversals within the hysteresis do not split a curve.
  const auto one = measureCobb({0, 5, 4.99, 10, 20}, {}, {}, 0.05);
  ASSERT_EQ(one.size(), 1u);
  EXPECT_DOUBLE_EQ(one[0].cobb_deg, 20.0);
  EXPECT_EQ(measureCobb({0, 0, 0}).size(), 1u);
}

TEST(Anatomy, CobbFromVertebraTiltsEqualsTheSubjectsForRandomSubjects) {
  std::mt19937 g(20240611);
  int doubles = 0, rejected = 0;
  for (int n = 0; n < 300; ++n) {
    const Subject s = randomSubject(g, &rejected);
    const Anatomy a(s);
    ASSERT_NEAR(a.trueCobb_deg(), s.spine.cobb_deg, 0.5)
        << "subject " << n << ": " << curveTypeName(s.spine.curve) << " apex " << levelName(s.spine.apex_level);
    // The tilts come from the vertebra rotations: check they agree.
    for (const Vertebra& v : a.vertebrae()) {
      const Vector3d y = v.R.col(1);
      ASSERT_NEAR(v.coronal_tilt_deg, std::atan2(y.x(), y.y()) * 180.0 / std::numbers::pi, 1e-9);
    }
    if (s.spine.curve == CurveType::Double) {
      ++doubles;
      if (s.spine.secondary_cobb_deg > 0.2) {
        ASSERT_NEAR(a.trueSecondaryCobb_deg(), s.spine.secondary_cobb_deg, 0.5) << "subject " << n;
      }
    }
    // The primary curve bulges to the stated side.
    const auto curves = a.coronalCurves();
    const int c = curveContaining(curves, s.spine.apex_level);
    if (s.spine.cobb_deg > 1.0) {
      ASSERT_GE(c, 0);
      EXPECT_EQ(curves[static_cast<size_t>(c)].convex_right, s.spine.side == Side::Right) << "subject " << n;
    }
  }
  EXPECT_GT(doubles, 50);
  EXPECT_LT(rejected, 30);  // the per-key ranges are nearly always buildable
}

TEST(Anatomy, SpinousTipsLieFatThicknessUnderTheSkin) {
  std::mt19937 g(7);
  std::vector<Subject> subjects;
  for (const auto& n : builtinSubjectNames()) subjects.push_back(builtinSubject(n));
  for (int i = 0; i < 40; ++i) subjects.push_back(randomSubject(g));
  for (const Subject& s : subjects) {
    const Anatomy a(s);
    const double fat = 1e-3 * s.fat_thickness_mm;
    for (const Vertebra& v : a.vertebrae()) {
      const Vector3d& tip = v.spinous_tip;
      ASSERT_GT(a.skin(tip.x(), tip.y(), 0.0).z, tip.z()) << s.name << " " << levelName(v.level);
      const double d = distanceToSkin(a, tip, (v.skin_above_tip - tip).norm() + 1e-3);
      if (v.skin_knot) {
        EXPECT_NEAR(d, fat, 1e-3) << s.name << " " << levelName(v.level);
        EXPECT_NEAR((v.skin_above_tip - tip).norm(), fat, 1e-9);
        EXPECT_NEAR(a.skin(v.skin_above_tip.x(), v.skin_above_tip.y(), 0.0).z, v.skin_above_tip.z(), 1e-9);
      } else {
        EXPECT_EQ(v.level, levelIndex("S1"));  // only the sacral crest may be off the skin line
        EXPECT_GT(d, 0.5 * fat);
      }
    }
  }
}

TEST(Anatomy, SkinDerivativesMatchFiniteDifferences) {
  const Anatomy a(builtinSubject("subject-3"));
  std::mt19937 g(3);
  std::uniform_real_distribution<double> ux(0.15, 0.65), uy(-0.45, 0.45), ut(0.0, 5.0);
  for (int i = 0; i < 500; ++i) {
    const double x = ux(g), y = uy(g), t = ut(g);
    const SkinSample s = a.skin(x, y, t);
    const double h = 1e-6;
    const double fx = (a.skin(x + h, y, t).z - a.skin(x - h, y, t).z) / (2 * h);
    const double fy = (a.skin(x, y + h, t).z - a.skin(x, y - h, t).z) / (2 * h);
    const double ft = (a.skin(x, y, t + h).z - a.skin(x, y, t - h).z) / (2 * h);
    EXPECT_NEAR(s.dz_dx, fx, 1e-6 * (1 + std::abs(fx))) << x << " " << y;
    EXPECT_NEAR(s.dz_dy, fy, 1e-6 * (1 + std::abs(fy))) << x << " " << y;
    EXPECT_NEAR(s.dz_dt, ft, 1e-7);
    EXPECT_LE(std::hypot(s.dz_dx, s.dz_dy), a.maxSlope());
    EXPECT_LE(s.z, a.maxHeight());
    EXPECT_GE(s.z, a.tableHeight_m() - 1e-12);
  }
}

TEST(Anatomy, WorldLayout) {
  for (const auto& n : builtinSubjectNames()) {
    const Subject s = builtinSubject(n);
    const Anatomy a(s);
    const auto& v = a.vertebrae();
    const Vector3d& t1 = v[0].spinous_tip;
    const Vector3d& l5 = v[static_cast<size_t>(levelIndex("L5"))].spinous_tip;
    const Vector3d& s1 = v[static_cast<size_t>(levelIndex("S1"))].spinous_tip;
    EXPECT_NEAR(0.5 * (t1.x() + s1.x()), kMidlineX_m, 1e-12);
    EXPECT_NEAR(0.5 * (t1.y() + l5.y()), kSpineCentreY_m, 1e-12);
    double top = -1;
    for (const Vertebra& vv : v) top = std::max(top, vv.spinous_tip.z() + 1e-3 * s.fat_thickness_mm);
    EXPECT_NEAR(top, kSkinTopZ_m, 1e-12);
    EXPECT_GT(t1.y(), l5.y() + 0.3);  // head at +y
    for (size_t i = 1; i < v.size(); ++i) EXPECT_LT(v[i].centre.y(), v[i - 1].centre.y());
    for (const Vertebra& vv : v) {
      EXPECT_GT(vv.spinous_tip.z(), vv.centre.z() + 0.03);  // posterior is up
      EXPECT_NEAR(vv.R.determinant(), 1.0, 1e-12);
      EXPECT_NEAR((vv.R.transpose() * vv.R - Eigen::Matrix3d::Identity()).norm(), 0.0, 1e-12);
    }
    EXPECT_NEAR(a.measuredKyphosis_deg(), s.spine.kyphosis_deg, 0.15 * s.spine.kyphosis_deg + 1.0) << n;
    EXPECT_NEAR(a.measuredLordosis_deg(), s.spine.lordosis_deg, 0.15 * s.spine.lordosis_deg + 1.0) << n;
  }
}

TEST(Anatomy, CurveAndRotationFollowTheSubject) {
  // subject-4: right thoracic curve, apex T9, 15 deg apical rotation.
  const Anatomy a(builtinSubject("subject-4"));
  const auto& v = a.vertebrae();
  const int apex = levelIndex("T9");
  const auto curves = a.coronalCurves();
  const CobbCurve& c = curves[static_cast<size_t>(curveContaining(curves, apex))];
  const Vector3d up = v[static_cast<size_t>(c.upper_end)].centre, lo = v[static_cast<size_t>(c.lower_end)].centre;
  const double chord_x = lo.x() + (up.x() - lo.x()) * (v[static_cast<size_t>(apex)].centre.y() - lo.y()) / (up.y() - lo.y());
  EXPECT_GT(v[static_cast<size_t>(apex)].centre.x() - chord_x, 0.01);  // bulges to the right (+x)
  EXPECT_NEAR(v[static_cast<size_t>(apex)].axial_rotation_deg, -15.0, 1e-9);
  // The spinous process turns towards the concave (left, -x) side.
  EXPECT_LT(v[static_cast<size_t>(apex)].R.col(2).x(), -0.2);
  // The groove of the skin follows the spinous-process line.
  for (const Vertebra& vv : v) {
    const Eigen::Vector2d m = a.midline(vv.skin_above_tip.y());
    EXPECT_NEAR(m.x(), vv.skin_above_tip.x(), 1e-12);
  }
}

TEST(Anatomy, BreathingMovesTheBackByTheAmplitude) {
  const Subject s = builtinSubject("subject-3");  // 5 mm at 0.22 Hz
  const Anatomy a(s);
  const double period = 1.0 / s.breathing.rate_hz;
  const Vector3d p = a.vertebrae()[static_cast<size_t>(levelIndex("T6"))].skin_above_tip;
  double lo = 1e9, hi = -1e9;
  for (int i = 0; i <= 1000; ++i) {
    const double z = a.skin(p.x(), p.y(), period * i / 1000.0).z;
    lo = std::min(lo, z);
    hi = std::max(hi, z);
  }
  EXPECT_NEAR(hi - lo, 1e-3 * s.breathing.amplitude_mm, 1e-3 * s.breathing.amplitude_mm * 0.01);
  EXPECT_NEAR(a.skin(p.x(), p.y(), period).z, a.skin(p.x(), p.y(), 0.0).z, 1e-12);
  // The lumbar back moves less; the spine moves with the back.
  const Vector3d l = a.vertebrae()[static_cast<size_t>(levelIndex("L5"))].skin_above_tip;
  EXPECT_LT(a.skin(l.x(), l.y(), period / 2).z - a.skin(l.x(), l.y(), 0.0).z, 0.9 * 1e-3 * s.breathing.amplitude_mm);
  const Vector3d tip = a.vertebrae()[static_cast<size_t>(levelIndex("T6"))].spinous_tip;
  const RayHit h0 = a.raycastBone(tip + Vector3d(0, 0, 0.05), -Vector3d::UnitZ(), 1.0, 0.0);
  const RayHit h1 = a.raycastBone(tip + Vector3d(0, 0, 0.05), -Vector3d::UnitZ(), 1.0, period / 2);
  ASSERT_TRUE(h0.hit && h1.hit);
  EXPECT_NEAR(h1.point.z() - h0.point.z(), a.breathingOffset_m(a.vertebrae()[5].centre.y(), period / 2), 1e-9);
  // A phantom does not move.
  const Anatomy ph(builtinSubject("phantom"));
  EXPECT_DOUBLE_EQ(ph.skin(0.4, 0.0, 1.7).z, ph.skin(0.4, 0.0, 0.0).z);
}

TEST(Anatomy, StiffnessIsHigherOverBoneAndLowerUnderThickFat) {
  struct Profile {
    double over, between, lateral;
  };
  auto profile = [](const Anatomy& a) {
    const auto& v = a.vertebrae();
    const Vector3d over = v[7].skin_above_tip;
    const Vector3d between = 0.5 * (v[7].skin_above_tip + v[8].skin_above_tip);
    return Profile{a.stiffness_N_per_m(over.x(), over.y()), a.stiffness_N_per_m(between.x(), between.y()),
                   a.stiffness_N_per_m(over.x() + 0.12, over.y())};
  };
  const Profile lean = profile(Anatomy(parseSubject("fat_thickness_mm: 5\ntissue_stiffness_N_per_mm: 1.5", "lean.yaml")));
  const Profile thick = profile(Anatomy(parseSubject("fat_thickness_mm: 30\ntissue_stiffness_N_per_mm: 1.5", "thick.yaml")));
  // Lean: clearly stiffer over each spinous process than between or beside them.
  EXPECT_GT(lean.over, 1.2 * lean.between);
  EXPECT_GT(lean.over, 2.5 * lean.lateral);
  EXPECT_NEAR(lean.lateral, 1500.0, 1e-6);
  EXPECT_NEAR(thick.lateral, 1500.0, 1e-6);
  // Thick fat: the bone is felt much less.
  EXPECT_GT(thick.over, thick.lateral);
  EXPECT_GT(lean.over / lean.lateral, thick.over / thick.lateral + 1.0);
}

TEST(Anatomy, BoneRayAndDistanceQueries) {
  const Anatomy a(builtinSubject("subject-1"));
  const Vertebra& t8 = a.vertebrae()[7];
  // Straight down onto the T8 spinous process.
  const Vector3d above = t8.spinous_tip + Vector3d(0, 0, 0.05);
  const RayHit h = a.raycastBone(above, -Vector3d::UnitZ(), 1.0);
  ASSERT_TRUE(h.hit);
  const Solid& s = a.solids()[static_cast<size_t>(h.solid)];
  EXPECT_EQ(s.part, BonePart::SpinousProcess);
  EXPECT_EQ(s.level, 7);
  EXPECT_NEAR(h.point.z(), t8.spinous_tip.z(), 0.003);
  EXPECT_GT(h.normal.z(), 0.5);
  EXPECT_NEAR(a.boneDistance(h.point).distance, 0.0, 1e-9);
  EXPECT_NEAR(a.boneDistance(h.point + 0.004 * h.normal).distance, 0.004, 1e-6);
  // Random rays from above the back: hits lie on a surface; misses never pass through bone.
  std::mt19937 g(11);
  std::uniform_real_distribution<double> ux(0.30, 0.50), uy(-0.25, 0.25), ud(-0.4, 0.4);
  int hits = 0;
  for (int i = 0; i < 400; ++i) {
    const Vector3d o(ux(g), uy(g), 0.0);
    const Vector3d d = Vector3d(ud(g), ud(g), -1.0).normalized();
    const RayHit r = a.raycastBone(o, d, 0.5);
    if (r.hit) {
      ++hits;
      const SurfaceDistance sd = a.boneDistance(r.point);
      EXPECT_NEAR(sd.distance, 0.0, 1e-9);
      EXPECT_LE(r.normal.dot(d), 1e-12);  // entering the solid
      EXPECT_GT(a.boneDistance(o + (r.t - 1e-4) * d).distance, 0.0);
    } else {
      for (double t = 0.0; t <= 0.5; t += 0.001) ASSERT_GT(a.boneDistance(o + t * d).distance, 0.0);
    }
  }
  EXPECT_GT(hits, 100);
}

TEST(Solids, CapsuleAndBoxQueries) {
  Solid c;
  c.shape = Solid::Shape::Capsule;
  c.a = Vector3d(0, 0, 0);
  c.b = Vector3d(0, 0.1, 0);
  c.radius = 0.01;
  RayHit h = intersect(c, Vector3d(0, 0.05, 1.0), -Vector3d::UnitZ(), 2.0);
  ASSERT_TRUE(h.hit);
  EXPECT_NEAR(h.t, 0.99, 1e-12);
  EXPECT_NEAR((h.normal - Vector3d::UnitZ()).norm(), 0.0, 1e-9);
  h = intersect(c, Vector3d(0, -1.0, 0), Vector3d::UnitY(), 2.0);  // along the axis: the cap
  ASSERT_TRUE(h.hit);
  EXPECT_NEAR(h.t, 0.99, 1e-12);
  EXPECT_FALSE(intersect(c, Vector3d(0, 0.05, 1.0), -Vector3d::UnitZ(), 0.5).hit);  // beyond t_max
  EXPECT_FALSE(intersect(c, Vector3d(0.02, 0.05, 1.0), -Vector3d::UnitZ(), 2.0).hit);
  EXPECT_NEAR(signedDistance(c, Vector3d(0, 0.05, 0.03)).distance, 0.02, 1e-12);
  EXPECT_NEAR(signedDistance(c, Vector3d(0, 0.13, 0)).distance, 0.02, 1e-12);
  EXPECT_NEAR(signedDistance(c, Vector3d(0, 0.05, 0.004)).distance, -0.006, 1e-12);

  Solid b;
  b.shape = Solid::Shape::Box;
  b.centre = Vector3d(1, 0, 0);
  b.R = Eigen::AngleAxisd(0.3, Vector3d::UnitZ()).toRotationMatrix();
  b.half = Vector3d(0.1, 0.2, 0.05);
  h = intersect(b, Vector3d(1, 0, 1), -Vector3d::UnitZ(), 2.0);
  ASSERT_TRUE(h.hit);
  EXPECT_NEAR(h.t, 0.95, 1e-12);
  EXPECT_NEAR((h.normal - Vector3d::UnitZ()).norm(), 0.0, 1e-9);
  EXPECT_FALSE(intersect(b, Vector3d(1, 0, 0), Vector3d::UnitZ(), 2.0).hit);  // starts inside
  EXPECT_NEAR(signedDistance(b, Vector3d(1, 0, 0.15)).distance, 0.10, 1e-12);
  EXPECT_NEAR(signedDistance(b, Vector3d(1, 0, 0.01)).distance, -0.04, 1e-12);
  const Vector3d corner = b.centre + b.R * Vector3d(0.1, 0.2, 0.05);
  EXPECT_NEAR(signedDistance(b, corner + 0.01 * Vector3d(1, 1, 1).normalized()).distance, 0.01, 1e-12);
}

TEST(Anatomy, SurfaceRayCast) {
  const Anatomy a(builtinSubject("subject-5"));
  std::mt19937 g(5);
  std::uniform_real_distribution<double> ux(0.0, 0.8), uy(-0.6, 0.6), ud(-0.6, 0.6);
  for (int i = 0; i < 300; ++i) {
    const Vector3d o(0.40, 0.0, 0.60);
    const Vector3d d = Vector3d(ud(g), ud(g), -1.0).normalized();
    const auto s = raycastSurface(a, o, d, 3.0, 0.0);
    ASSERT_TRUE(s.has_value());
    const Vector3d p = o + *s * d;
    EXPECT_NEAR(p.z(), a.skin(p.x(), p.y(), 0.0).z, 1e-6);
    for (double t = 0.0; t < *s - 1e-4; t += 0.002) {
      const Vector3d q = o + t * d;
      ASSERT_GT(q.z(), a.skin(q.x(), q.y(), 0.0).z);  // the first hit
    }
  }
  EXPECT_FALSE(raycastSurface(a, Vector3d(0.4, 0, 0.6), Vector3d::UnitZ(), 3.0, 0.0).has_value());
  EXPECT_FALSE(raycastSurface(a, Vector3d(0.4, 0, -0.5), -Vector3d::UnitZ(), 3.0, 0.0).has_value());
  const FlatPatch flat(0.1, 1.0);
  EXPECT_NEAR(*raycastSurface(flat, Vector3d(0, 0, 1), Vector3d(0.6, 0, -0.8), 3.0, 0.0), 0.9 / 0.8, 1e-9);
}

TEST(Anatomy, GroundTruthJson) {
  const Anatomy a(builtinSubject("subject-3"));
  const nlohmann::json j = groundTruthJson(a);
  ASSERT_EQ(j["vertebrae"].size(), static_cast<size_t>(kNumLevels));
  EXPECT_EQ(j["vertebrae"][0]["level"], "T1");
  EXPECT_EQ(j["vertebrae"][17]["level"], "S1");
  EXPECT_NEAR(j["cobb_deg"].get<double>(), 35.0, 1e-6);
  EXPECT_NEAR(j["secondary_cobb_deg"].get<double>(), 28.0, 1e-6);
  EXPECT_EQ(j["subject"]["spine"]["curve"], "double");
  EXPECT_GT(j["centreline_m"].size(), 80u);
  const auto& tip = j["vertebrae"][7]["spinous_tip_m"];
  EXPECT_DOUBLE_EQ(tip[0].get<double>(), a.vertebrae()[7].spinous_tip.x());
  const auto& q = j["vertebrae"][7]["quaternion_wxyz"];
  const Eigen::Quaterniond quat(q[0].get<double>(), q[1].get<double>(), q[2].get<double>(), q[3].get<double>());
  EXPECT_NEAR((quat.toRotationMatrix() - a.vertebrae()[7].R).norm(), 0.0, 1e-9);
  EXPECT_DOUBLE_EQ(j["world"]["midline_x_m"].get<double>(), kMidlineX_m);
  EXPECT_GE(j["curves"].size(), 3u);
}
