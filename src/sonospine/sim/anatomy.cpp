#include "sonospine/sim/anatomy.hpp"

#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <cmath>
#include <stdexcept>

#include "sonospine/sim/world.hpp"

namespace sonospine::sim {

using Eigen::Matrix3d;
using Eigen::Vector3d;

namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kRefHeight_m = 1.70;
/// Body + disc height of each level for a 1.70 m adult (mm); S1: spacing to the sacral base.
constexpr std::array<double, kNumLevels> kSegment_mm = {21.0, 22.0, 22.5, 23.0, 23.5, 24.0, 24.5, 25.0, 26.0,
                                                        27.0, 28.5, 30.0, 33.0, 34.0, 35.0, 35.0, 34.0, 40.0};
constexpr int kS1 = kNumLevels - 1;
constexpr int kL5 = kNumLevels - 2;
constexpr double kEndFall_m = 0.10;  ///< length over which the torso falls to the table beyond its ends

double rad(double d) { return d * kPi / 180.0; }
double deg(double r) { return r * 180.0 / kPi; }

/// 0 for the upper thoracic spine, 1 for the lumbar spine.
double lumbarness(int level) {
  if (level <= 9) return 0.0;
  if (level == 10) return 0.33;
  if (level == 11) return 0.66;
  return 1.0;
}

struct Knots {
  std::vector<double> x, y;
  void add(double xi, double yi) {
    if (!x.empty() && xi <= x.back()) return;  // a level already used as a knot
    x.push_back(xi);
    y.push_back(yi);
  }
};

/// The spline inside its knots; beyond them a bounded C1 continuation
/// (value + slope L tanh(dy / L)), so the back never dives under the table.
Sample1d bounded(const CubicSpline& s, double y, double L = 0.04) {
  if (y >= s.front() && y <= s.back()) return s(y);
  const double y0 = y < s.front() ? s.front() : s.back();
  const Sample1d e = s(y0);
  const double th = std::tanh((y - y0) / L);
  return {e.value + e.slope * L * th, e.slope * (1.0 - th * th)};
}

double smoothstep(double u, double& d) {
  if (u <= 0.0) {
    d = 0.0;
    return 0.0;
  }
  if (u >= 1.0) {
    d = 0.0;
    return 1.0;
  }
  d = 6.0 * u * (1.0 - u);
  return u * u * (3.0 - 2.0 * u);
}

}  // namespace

Anatomy::Anatomy(const Subject& subject) : subject_(subject) {
  buildSpine();
  buildSolids();
  buildSkin();
}

void Anatomy::buildSpine() {
  const SpineShape& sp = subject_.spine;
  const double g = subject_.height_m / kRefHeight_m;

  // Arc length of each level's centre from T1, caudally.
  std::array<double, kNumLevels> sigma{};
  for (int i = 1; i < kNumLevels; ++i) {
    sigma[static_cast<size_t>(i)] =
        sigma[static_cast<size_t>(i - 1)] + 0.5e-3 * g * (kSegment_mm[static_cast<size_t>(i - 1)] + kSegment_mm[static_cast<size_t>(i)]);
  }
  auto at = [&](int level) { return sigma[static_cast<size_t>(level)]; };

  // Coronal tilt (deg) and axial rotation (deg) knots. The end vertebrae of
  // each curve carry the extreme tilts; outside the outermost curves the tilt
  // relaxes by half of that curve's Cobb angle (compensation), so every end
  // vertebra is a turning point of the tilt sequence and the Cobb angle
  // measured from the vertebrae equals the requested one.
  const double s = sp.side == Side::Right ? 1.0 : -1.0;
  const double C = sp.cobb_deg, A = sp.axial_rotation_deg;
  const int a = sp.apex_level;
  Knots tilt, rot;
  if (sp.curve == CurveType::Double) {
    const double C2 = sp.secondary_cobb_deg;
    const int a2 = sp.secondary_apex_level;
    const int U = std::max(0, a - 4), J = (a + a2) / 2, Lo = std::min(kL5, a2 + 3);
    const double ratio = C > 0.0 ? C2 / C : 0.0;
    // Only tilt differences matter for the Cobb angles: shift the profile so
    // that the extreme tilts are balanced (a larger lumbar curve would
    // otherwise lean the lumbar spine by C2 - C/2).
    const double c = C2 > C ? (C2 - C) / 2 : 0.0;
    if (U > 0) {
      tilt.add(at(0), s * c);
      rot.add(at(0), 0.0);
    }
    tilt.add(at(U), s * (c - C / 2));
    rot.add(at(U), 0.0);
    tilt.add(at(a), s * c);
    rot.add(at(a), -s * A);
    tilt.add(at(J), s * (c + C / 2));
    rot.add(at(J), 0.0);
    tilt.add(at(a2), s * (c + C / 2 - C2 / 2));
    rot.add(at(a2), s * A * ratio);
    tilt.add(at(Lo), s * (c + C / 2 - C2));
    rot.add(at(Lo), 0.0);
    tilt.add(at(kS1), s * (c + (C - C2) / 2));
    rot.add(at(kS1), 0.0);
  } else {
    const bool thoracic = sp.curve == CurveType::Thoracic;
    const int U = thoracic ? std::max(0, a - 4) : a - 3;
    const int Lo = std::min(kL5, a + (thoracic ? 4 : 3));
    if (U > 0) {
      tilt.add(at(0), 0.0);
      rot.add(at(0), 0.0);
    }
    tilt.add(at(U), -s * C / 2);
    rot.add(at(U), 0.0);
    tilt.add(at(a), 0.0);
    rot.add(at(a), -s * A);
    tilt.add(at(Lo), s * C / 2);
    rot.add(at(Lo), 0.0);
    tilt.add(at(kS1), 0.0);
    rot.add(at(kS1), 0.0);
  }
  const MonotoneCubic phi(tilt.x, tilt.y), psi(rot.x, rot.y);

  // Sagittal elevation of the cranial tangent (deg): kyphosis between T4 and
  // T12, lordosis between L1 and S1, peak at the thoracolumbar junction.
  const double K = sp.kyphosis_deg, Lr = sp.lordosis_deg;
  // Knots on straight lines (T4..T12 and L1..S1) keep the curvature even
  // along each region: a monotone cubic through collinear knots is that line.
  Knots sag;
  sag.add(at(0), -K / 2 - 0.1 * K);
  for (int i = 3; i <= 11; ++i) sag.add(at(i), -K / 2 + K * (at(i) - at(3)) / (at(11) - at(3)));
  for (int i = 12; i <= kS1; ++i) sag.add(at(i), K / 2 - Lr * (at(i) - at(12)) / (at(kS1) - at(12)));
  const MonotoneCubic beta(sag.x, sag.y);

  // Fine grid along the arc; level centres are grid nodes.
  std::vector<double> grid{0.0};
  std::vector<int> level_node(kNumLevels, 0);
  for (int i = 1; i < kNumLevels; ++i) {
    const double s0 = at(i - 1), s1 = at(i);
    const int n = std::max(4, static_cast<int>(std::ceil((s1 - s0) / 0.0005)));
    for (int k = 1; k <= n; ++k) grid.push_back(s0 + (s1 - s0) * k / n);
    level_node[static_cast<size_t>(i)] = static_cast<int>(grid.size()) - 1;
  }
  // Level the spine: the offset delta of the elevation makes T1 and S1 equally high.
  double delta = 0.0;
  for (int it = 0; it < 20; ++it) {
    double f = 0.0, df = 0.0;
    for (size_t k = 1; k < grid.size(); ++k) {
      const double h = grid[k] - grid[k - 1];
      const double b = rad(beta(0.5 * (grid[k] + grid[k - 1])).value) + delta;
      f += std::sin(b) * h;
      df += std::cos(b) * h;
    }
    const double step = f / df;
    delta -= step;
    if (std::abs(step) < 1e-12) break;
  }
  auto tangent = [&](double sg) {
    const double ph = rad(phi(sg).value), be = rad(beta(sg).value) + delta;
    return Vector3d(std::sin(ph) * std::cos(be), std::cos(ph) * std::cos(be), std::sin(be));
  };
  // Integrate the centreline caudally from T1 (p' = -t), midpoint rule.
  dense_centreline_.assign(grid.size(), Vector3d::Zero());
  for (size_t k = 1; k < grid.size(); ++k) {
    const double h = grid[k] - grid[k - 1];
    dense_centreline_[k] = dense_centreline_[k - 1] - h * tangent(0.5 * (grid[k] + grid[k - 1]));
  }

  vertebrae_.assign(kNumLevels, Vertebra{});
  for (int i = 0; i < kNumLevels; ++i) {
    Vertebra& v = vertebrae_[static_cast<size_t>(i)];
    v.level = i;
    v.centre = dense_centreline_[static_cast<size_t>(level_node[static_cast<size_t>(i)])];
    v.segment_length_m = 1e-3 * g * kSegment_mm[static_cast<size_t>(i)];
    const Vector3d t = tangent(at(i));
    const Vector3d z0 = (Vector3d::UnitZ() - Vector3d::UnitZ().dot(t) * t).normalized();
    Matrix3d R0;
    R0.col(0) = t.cross(z0);
    R0.col(1) = t;
    R0.col(2) = z0;
    const double ax = psi(at(i)).value;
    v.R = R0 * Eigen::AngleAxisd(rad(ax), Vector3d::UnitY()).toRotationMatrix();
    v.coronal_tilt_deg = deg(std::atan2(t.x(), t.y()));
    v.sagittal_tilt_deg = deg(std::atan2(t.z(), t.y()));
    v.axial_rotation_deg = ax;
  }
}

void Anatomy::buildSolids() {
  const double g = subject_.height_m / kRefHeight_m;
  solids_.clear();
  for (Vertebra& v : vertebrae_) {
    const int i = v.level;
    v.first_solid = static_cast<int>(solids_.size());
    auto toWorld = [&](const Vector3d& pl) { return Vector3d(v.centre + v.R * (g * pl)); };
    auto capsule = [&](BonePart part, const Vector3d& a, const Vector3d& b, double r) {
      Solid s;
      s.shape = Solid::Shape::Capsule;
      s.part = part;
      s.level = i;
      s.a = toWorld(a);
      s.b = toWorld(b);
      s.radius = g * r;
      solids_.push_back(s);
    };
    auto box = [&](BonePart part, const Vector3d& c, const Matrix3d& Rl, const Vector3d& half) {
      Solid s;
      s.shape = Solid::Shape::Box;
      s.part = part;
      s.level = i;
      s.centre = toWorld(c);
      s.R = v.R * Rl;
      s.half = g * half;
      solids_.push_back(s);
    };
    const double seg = kSegment_mm[static_cast<size_t>(i)] * 1e-3;
    if (i == kS1) {
      // Sacrum: a posterior plate sloping caudally and the median sacral crest.
      box(BonePart::Sacrum, Vector3d(0.0, -0.030, 0.030), Matrix3d::Identity(), Vector3d(0.045, 0.050, 0.012));
      const Vector3d ca(0.0, 0.0, 0.056), cb(0.0, -0.050, 0.050);
      capsule(BonePart::Sacrum, ca, cb, 0.004);
      v.spinous_tip = toWorld(ca + Vector3d(0.0, 0.0, 0.004));
    } else {
      const double lam = lumbarness(i);
      const double lin = i / 16.0;
      const Vector3d body_half(0.015 + 0.010 * lin, 0.38 * seg, 0.011 + 0.006 * lin);
      box(BonePart::Body, Vector3d::Zero(), Matrix3d::Identity(), body_half);
      const double zl = body_half.z() + 0.016;  // laminae behind the canal
      const double lx = 0.010 + 0.002 * lam;
      const Vector3d lam_half(0.008, 0.35 * seg, 0.0025);
      const double roof = 0.45;  // rad: laminae slope anteriorly away from the midline
      box(BonePart::Lamina, Vector3d(lx, 0.0, zl), Eigen::AngleAxisd(roof, Vector3d::UnitY()).toRotationMatrix(), lam_half);
      box(BonePart::Lamina, Vector3d(-lx, 0.0, zl), Eigen::AngleAxisd(-roof, Vector3d::UnitY()).toRotationMatrix(), lam_half);
      // Transverse processes: posterolateral in the thorax, lateral and deeper in the lumbar spine.
      const double tx0 = 0.012 + 0.002 * lam, tx1 = 0.032 + 0.008 * lam;
      const double tz0 = zl - 0.004 - 0.004 * lam, tz1 = zl + 0.002 - 0.012 * lam;
      const double tr = 0.0045 - 0.0005 * lam;
      capsule(BonePart::TransverseProcess, Vector3d(tx0, 0.0, tz0), Vector3d(tx1, -0.002, tz1), tr);
      capsule(BonePart::TransverseProcess, Vector3d(-tx0, 0.0, tz0), Vector3d(-tx1, -0.002, tz1), tr);
      // Spinous process: strongly caudal in the mid-thorax, horizontal in the lumbar spine.
      constexpr std::array<double, kNumVertebrae> kCaudal_m = {0.008, 0.011, 0.014, 0.017, 0.019, 0.019,
                                                                  0.019, 0.019, 0.017, 0.014, 0.011, 0.008,
                                                                  0.006, 0.005, 0.004, 0.004, 0.004};
      const double dy = kCaudal_m[static_cast<size_t>(i)];
      const double dsp = 0.022 + 0.004 * lam, rsp = 0.0035 + 0.001 * lam;
      const Vector3d sa(0.0, -0.002, zl + 0.003), sb(0.0, -dy, zl + dsp);
      capsule(BonePart::SpinousProcess, sa, sb, rsp);
      v.spinous_tip = toWorld(sb + rsp * (sb - sa).normalized());
    }
    v.solid_count = static_cast<int>(solids_.size()) - v.first_solid;
  }

  // Place the spine in the world (world.hpp).
  const Vector3d& t1 = vertebrae_[0].spinous_tip;
  const Vector3d& s1 = vertebrae_[kS1].spinous_tip;
  const Vector3d& l5 = vertebrae_[kL5].spinous_tip;
  double top = -1e9;
  for (const Vertebra& v : vertebrae_) top = std::max(top, v.spinous_tip.z());
  const Vector3d shift(kMidlineX_m - 0.5 * (t1.x() + s1.x()), kSpineCentreY_m - 0.5 * (t1.y() + l5.y()),
                       kSkinTopZ_m - 1e-3 * subject_.fat_thickness_mm - top);
  for (Vertebra& v : vertebrae_) {
    v.centre += shift;
    v.spinous_tip += shift;
  }
  for (Solid& s : solids_) {
    s.a += shift;
    s.b += shift;
    s.centre += shift;
  }
  for (Vector3d& p : dense_centreline_) p += shift;
  level_bounds_.assign(kNumLevels, Eigen::Vector4d::Zero());
  for (const Vertebra& v : vertebrae_) {
    // Sphere around the level's solids, centred at the first solid's centre.
    Vector3d c0;
    double r0 = 0.0;
    boundingSphere(solids_[static_cast<size_t>(v.first_solid)], c0, r0);
    double r = r0;
    for (int k = v.first_solid; k < v.first_solid + v.solid_count; ++k) {
      Vector3d c;
      double rk = 0.0;
      boundingSphere(solids_[static_cast<size_t>(k)], c, rk);
      r = std::max(r, (c - c0).norm() + rk);
    }
    level_bounds_[static_cast<size_t>(v.level)] << c0, r;
  }
}

void Anatomy::buildSkin() {
  const double g = subject_.height_m / kRefHeight_m;
  const double f = 1e-3 * subject_.fat_thickness_mm;
  const double build = std::sqrt(subject_.bmi / 22.0);
  z_table_ = kSkinTopZ_m - 0.20 * g * build;
  half_width_ = 0.16 * g * build;
  groove_depth_ = 0.003 + 0.1 * f;
  groove_sigma_ = 0.010 + 0.3 * f;
  bump_height_ = 0.003 * std::exp(-f / 0.020);
  bump_sigma_ = 0.006 + 0.3 * f;
  stiff_sigma_ = 0.008 + 0.3 * f;
  stiff_gain_ = subject_.tissue.bone_gain * std::min(2.0, 0.010 / f);
  k_base_ = 1000.0 * subject_.tissue.stiffness_N_per_mm;
  y_t12_ = vertebrae_[11].spinous_tip.y();
  y_s1_ = vertebrae_[kS1].spinous_tip.y();
  y_lo_ = y_s1_ - 0.12 * g;
  y_hi_ = vertebrae_[0].spinous_tip.y() + 0.08 * g;

  // The skin point over each tip lies fat_thickness from the tip along the
  // skin normal there; the normal depends on the surface through those
  // points, so iterate (under-relaxed; converges to below a nanometre). The
  // skin is a function of y, so the points must be ordered along y: T1..L5
  // always are; the sacral crest (S1) joins when it keeps 5 mm of order.
  std::vector<Vector3d> q(kNumLevels);
  for (int i = 0; i < kNumLevels; ++i) q[static_cast<size_t>(i)] = vertebrae_[static_cast<size_t>(i)].spinous_tip + f * Vector3d::UnitZ();
  bool use_s1 = true;
  auto buildLines = [&](int iter) {
    if (use_s1 && q[kS1].y() > q[kL5].y() - 0.005) use_s1 = false;
    const int last = use_s1 ? kS1 : kL5;
    bumps_.clear();
    for (int i = last; i >= 0; --i) bumps_.push_back({q[static_cast<size_t>(i)].x(), q[static_cast<size_t>(i)].y()});
    std::vector<double> ky, kx, km;
    if (!use_s1) {
      // Keep the skin over the sacrum: a knot fat_thickness above the crest,
      // moved caudally to stay in order.
      const Vector3d& tip = vertebrae_[kS1].spinous_tip;
      ky.push_back(std::min(tip.y(), q[kL5].y() - 0.01));
      kx.push_back(tip.x());
      km.push_back(tip.z() + f);
    }
    for (int i = last; i >= 0; --i) {  // increasing y: the caudal end first
      const Vector3d& p = q[static_cast<size_t>(i)];
      double bump = 0.0;
      for (const Knot& b : bumps_) {
        bump += bump_height_ * std::exp(-((p.x() - b.x) * (p.x() - b.x) + (p.y() - b.y) * (p.y() - b.y)) /
                                        (2.0 * bump_sigma_ * bump_sigma_));
      }
      if (!ky.empty() && p.y() <= ky.back()) {
        throw AnatomyError(std::string("the skin over the spinous processes folds at ") + levelName(i) +
                           " (iteration " + std::to_string(iter) + ")");
      }
      ky.push_back(p.y());
      kx.push_back(p.x());
      km.push_back(p.z() - bump);
    }
    line_x_ = CubicSpline(ky, kx);
    line_m_ = CubicSpline(ky, km);
  };
  for (int iter = 0; iter < 100; ++iter) {
    buildLines(iter);
    double change = 0.0;
    for (int i = 0; i <= (use_s1 ? kS1 : kL5); ++i) {
      Vector3d& p = q[static_cast<size_t>(i)];
      const Vector3d next = vertebrae_[static_cast<size_t>(i)].spinous_tip + f * skin(p.x(), p.y(), 0.0).normal();
      change = std::max(change, (next - p).norm());
      p = 0.5 * (p + next);  // the normals depend on the neighbours' points
    }
    if (change < 1e-10) break;
  }
  buildLines(100);  // the final points are exact knots
  for (int i = 0; i <= (use_s1 ? kS1 : kL5); ++i) {
    const Vector3d& p = q[static_cast<size_t>(i)];
    const Vector3d off = p - vertebrae_[static_cast<size_t>(i)].spinous_tip - f * skin(p.x(), p.y(), 0.0).normal();
    if (off.norm() > 1e-7) {
      throw AnatomyError(std::string("the skin over the spinous processes does not converge at ") + levelName(i));
    }
  }
  if (!use_s1) {
    const Vector3d& tip = vertebrae_[kS1].spinous_tip;
    q[kS1] = Vector3d(tip.x(), tip.y(), skin(tip.x(), tip.y(), 0.0).z);
  }
  if (!use_s1) {
    const Vector3d& tip = vertebrae_[kS1].spinous_tip;
    if (skin(tip.x(), tip.y(), 0.0).z - tip.z() < 0.5 * f) {
      throw AnatomyError("the sacrum would come within half the fat thickness of the skin");
    }
  }
  // Where the back is steep and curved, the skin can pass closer to a tip
  // than the foot of its normal: only skin points within a horizontal radius
  // fat_thickness can be that close, so sample that disc.
  for (int i = 0; i <= (use_s1 ? kS1 : kL5); ++i) {
    const Vector3d& tip = vertebrae_[static_cast<size_t>(i)].spinous_tip;
    for (int ri = 1; ri <= 10; ++ri) {
      for (int ai = 0; ai < 32; ++ai) {
        const double r = f * ri / 10.0, ang = 2.0 * kPi * ai / 32.0;
        const double x = tip.x() + r * std::cos(ang), y = tip.y() + r * std::sin(ang);
        const double dz = skin(x, y, 0.0).z - tip.z();
        if (r * r + dz * dz < (f - 4e-4) * (f - 4e-4)) {
          throw AnatomyError(std::string("the skin passes closer than the fat thickness to the tip of ") + levelName(i));
        }
      }
    }
  }
  for (int i = 0; i < kNumLevels; ++i) {
    vertebrae_[static_cast<size_t>(i)].skin_above_tip = q[static_cast<size_t>(i)];
    vertebrae_[static_cast<size_t>(i)].skin_knot = i != kS1 || use_s1;
  }
  // The table lies below the whole back (including its bounded continuation
  // beyond the end knots), whatever the curves.
  for (const double y : {line_m_.front(), line_m_.back()}) {
    const Sample1d e = line_m_(y);
    z_table_ = std::min(z_table_, e.value - std::abs(e.slope) * 0.04 - 0.03);
  }
  for (const Vector3d& p : q) z_table_ = std::min(z_table_, p.z() - 0.08);

  // Slope bound for ray casting: sampled on a 1 cm grid at exhalation with a
  // margin (breathing adds at most amp * 0.7 / (y_T12 - y_S1) of slope); the
  // ray caster falls back to bisection where it is exceeded.
  double slope = 0.0, zmax = -1e9;
  const double amp = 1e-3 * subject_.breathing.amplitude_mm;
  for (double y = y_lo_ - 2 * kEndFall_m; y <= y_hi_ + 2 * kEndFall_m; y += 0.01) {
    const double xc = bounded(line_x_, y).value;
    for (double x = xc - 2.5 * half_width_; x <= xc + 2.5 * half_width_; x += 0.01) {
      const SkinSample sk = skin(x, y, 0.0);
      slope = std::max(slope, std::hypot(sk.dz_dx, sk.dz_dy));
      zmax = std::max(zmax, sk.z);
    }
  }
  max_slope_ = 1.3 * slope + 0.2 + amp * 0.7 / (y_t12_ - y_s1_);
  max_height_ = zmax + amp + groove_depth_ + bump_height_ + 0.005;
}

double Anatomy::breathingOffset_m(double y, double t) const {
  const double amp = 1e-3 * subject_.breathing.amplitude_mm;
  if (amp <= 0.0) return 0.0;
  double d = 0.0;
  const double w = 0.3 + 0.7 * smoothstep((y - y_s1_) / (y_t12_ - y_s1_), d);
  return amp * w * 0.5 * (1.0 - std::cos(2.0 * kPi * subject_.breathing.rate_hz * t));
}

Eigen::Vector3d Anatomy::sweepStartSkin() const {
  const auto& l5 = vertebrae_[static_cast<std::size_t>(levelIndex("L5"))];
  const auto& s1 = vertebrae_[static_cast<std::size_t>(levelIndex("S1"))];
  return 0.5 * (l5.skin_above_tip + s1.skin_above_tip);
}

Eigen::Vector3d Anatomy::sweepEndSkin() const { return vertebrae_[static_cast<std::size_t>(levelIndex("T1"))].skin_above_tip; }

Eigen::Vector2d Anatomy::midline(double y) const {
  const double x = bounded(line_x_, y).value;
  return Eigen::Vector2d(x, skin(x, y, 0.0).z);
}

void Anatomy::breathingPhase(double t, double& phase, double& rate) const {
  const double om = 2.0 * kPi * subject_.breathing.rate_hz;
  phase = 0.5 * (1.0 - std::cos(om * t));
  rate = 0.5 * om * std::sin(om * t);
}

SkinSample Anatomy::skin(double x, double y, double t) const {
  double phase = 0.0, rate = 0.0;
  if (subject_.breathing.amplitude_mm > 0.0) breathingPhase(t, phase, rate);
  return skinAtPhase(x, y, phase, rate);
}

void Anatomy::sampleTissue(const Vector3d* points, int n, double t, TissuePoint* out) const {
  double phase = 0.0, rate = 0.0;
  if (subject_.breathing.amplitude_mm > 0.0) breathingPhase(t, phase, rate);
  for (int i = 0; i < n; ++i) {
    out[i].skin = skinAtPhase(points[i].x(), points[i].y(), phase, rate);
    out[i].stiffness_N_per_m = stiffness_N_per_m(points[i].x(), points[i].y());
  }
}

SkinSample Anatomy::skinAtPhase(double x, double y, double phase, double phase_rate) const {
  const Sample1d X = bounded(line_x_, y);
  const Sample1d M = bounded(line_m_, y);
  const double u = x - X.value;

  // Breathing: b(y, t) = amp w(y) phase(t), phase = (1 - cos(2 pi f t)) / 2.
  double b = 0.0, b_y = 0.0, b_t = 0.0;
  const double amp = 1e-3 * subject_.breathing.amplitude_mm;
  if (amp > 0.0) {
    double dw = 0.0;
    const double span = y_t12_ - y_s1_;
    const double w = 0.3 + 0.7 * smoothstep((y - y_s1_) / span, dw);
    b = amp * w * phase;
    b_y = amp * 0.7 * dw / span * phase;
    b_t = amp * w * phase_rate;
  }
  const double H0 = M.value - z_table_ + b;
  const double H0_y = M.slope + b_y;

  // Midline groove between the paraspinal muscles.
  const double eg = std::exp(-u * u / (2.0 * groove_sigma_ * groove_sigma_));
  const double G = groove_depth_ * (1.0 - eg);
  const double G_u = groove_depth_ * u / (groove_sigma_ * groove_sigma_) * eg;

  // Bumps over the spinous processes.
  double B = 0.0, B_x = 0.0, B_y = 0.0;
  const double inv2s2 = 1.0 / (2.0 * bump_sigma_ * bump_sigma_);
  const double reach = 6.0 * bump_sigma_;
  for (const Knot& k : bumps_) {
    const double dx = x - k.x, dy = y - k.y;
    if (std::abs(dy) > reach || std::abs(dx) > reach) continue;
    const double e = bump_height_ * std::exp(-(dx * dx + dy * dy) * inv2s2);
    B += e;
    B_x -= 2.0 * dx * inv2s2 * e;
    B_y -= 2.0 * dy * inv2s2 * e;
  }

  // Lateral fall-off of the torso (super-Gaussian) and longitudinal ends.
  const double uw = u / half_width_;
  const double uw2 = uw * uw;
  const double S = std::exp(-uw2 * uw2);
  const double S_u = -4.0 * uw2 * uw / half_width_ * S;
  double E = 1.0, E_y = 0.0;
  if (y > y_hi_ || y < y_lo_) {
    const double d = y > y_hi_ ? y - y_hi_ : y_lo_ - y;
    const double sgn = y > y_hi_ ? 1.0 : -1.0;
    E = std::exp(-(d / kEndFall_m) * (d / kEndFall_m));
    E_y = -2.0 * d / (kEndFall_m * kEndFall_m) * E * sgn;
  }

  const double inner = H0 + G + B;
  SkinSample out;
  out.z = z_table_ + inner * S * E;
  out.dz_dx = (G_u + B_x) * S * E + inner * S_u * E;
  out.dz_dy = (H0_y - G_u * X.slope + B_y) * S * E - inner * S_u * X.slope * E + inner * S * E_y;
  out.dz_dt = b_t * S * E;
  return out;
}

double Anatomy::stiffness_N_per_m(double x, double y) const {
  double sum = 0.0;
  const double inv2s2 = 1.0 / (2.0 * stiff_sigma_ * stiff_sigma_);
  const double reach = 6.0 * stiff_sigma_;
  for (const Knot& k : bumps_) {
    const double dx = x - k.x, dy = y - k.y;
    if (std::abs(dy) > reach || std::abs(dx) > reach) continue;
    sum += std::exp(-(dx * dx + dy * dy) * inv2s2);
  }
  return k_base_ * (1.0 + stiff_gain_ * sum);
}

RayHit Anatomy::raycastBone(const Vector3d& origin, const Vector3d& dir, double t_max, double t) const {
  RayHit best;
  best.t = t_max;
  for (const Vertebra& v : vertebrae_) {
    const double shift = levelShift(v.level, t);
    const Vector3d o = origin - shift * Vector3d::UnitZ();
    const Eigen::Vector4d& bs = level_bounds_[static_cast<size_t>(v.level)];
    const Vector3d co = bs.head<3>() - o;
    const double along = co.dot(dir);  // distance to the sphere centre's foot on the ray
    // Skip the level when the ray passes outside its bounding sphere.
    if ((co - along * dir).norm() > bs[3] || (along < 0.0 && co.norm() > bs[3]) || along - bs[3] > best.t) continue;
    for (int k = v.first_solid; k < v.first_solid + v.solid_count; ++k) {
      RayHit h = intersect(solids_[static_cast<size_t>(k)], o, dir, best.t);
      if (h.hit && h.t <= best.t) {
        h.solid = k;
        h.point.z() += shift;
        best = h;
      }
    }
  }
  if (!best.hit) best.t = std::numeric_limits<double>::infinity();
  return best;
}

SurfaceDistance Anatomy::boneDistance(const Vector3d& p, double t) const {
  SurfaceDistance best;
  for (const Vertebra& v : vertebrae_) {
    const Vector3d q = p - levelShift(v.level, t) * Vector3d::UnitZ();
    const Eigen::Vector4d& bs = level_bounds_[static_cast<size_t>(v.level)];
    if ((q - bs.head<3>()).norm() - bs[3] > best.distance) continue;
    for (int k = v.first_solid; k < v.first_solid + v.solid_count; ++k) {
      SurfaceDistance d = signedDistance(solids_[static_cast<size_t>(k)], q);
      if (d.distance < best.distance) {
        d.solid = k;
        best = d;
      }
    }
  }
  return best;
}

std::vector<Vector3d> Anatomy::centreline(double spacing_m) const {
  std::vector<Vector3d> out;
  if (dense_centreline_.empty()) return out;
  out.push_back(dense_centreline_.front());
  double acc = 0.0;
  for (size_t k = 1; k < dense_centreline_.size(); ++k) {
    acc += (dense_centreline_[k] - dense_centreline_[k - 1]).norm();
    if (acc >= spacing_m || k + 1 == dense_centreline_.size()) {
      out.push_back(dense_centreline_[k]);
      acc = 0.0;
    }
  }
  return out;
}

std::vector<CobbCurve> Anatomy::coronalCurves() const {
  std::vector<double> tilt, lateral, height;
  for (const Vertebra& v : vertebrae_) {
    tilt.push_back(v.coronal_tilt_deg);
    lateral.push_back(v.centre.x());
    height.push_back(v.centre.y());
  }
  return measureCobb(tilt, lateral, height);
}

namespace {
/// Cobb angles of the primary and secondary curves: the measured curves
/// containing the requested apexes. When a double curve's two apexes fall in
/// one measured curve (one of the two requested angles is below the
/// measurement's resolution), that curve is the larger requested one.
std::pair<double, double> primaryAndSecondary(const Anatomy& a) {
  const SpineShape& sp = a.subject().spine;
  const auto curves = a.coronalCurves();
  const int i = curveContaining(curves, sp.apex_level);
  const double primary = i < 0 ? 0.0 : curves[static_cast<size_t>(i)].cobb_deg;
  if (sp.curve != CurveType::Double) return {primary, 0.0};
  const int j = curveContaining(curves, sp.secondary_apex_level);
  const double secondary = j < 0 ? 0.0 : curves[static_cast<size_t>(j)].cobb_deg;
  if (i != j) return {primary, secondary};
  return sp.cobb_deg >= sp.secondary_cobb_deg ? std::make_pair(primary, 0.0) : std::make_pair(0.0, secondary);
}
}  // namespace

double Anatomy::trueCobb_deg() const { return primaryAndSecondary(*this).first; }

double Anatomy::trueSecondaryCobb_deg() const { return primaryAndSecondary(*this).second; }

double Anatomy::measuredKyphosis_deg() const {
  return vertebrae_[11].sagittal_tilt_deg - vertebrae_[3].sagittal_tilt_deg;
}
double Anatomy::measuredLordosis_deg() const {
  return vertebrae_[12].sagittal_tilt_deg - vertebrae_[kS1].sagittal_tilt_deg;
}

}  // namespace sonospine::sim
