#include "sonospine/imaging/cobb_estimate.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <stdexcept>

#include <Eigen/Geometry>

namespace sonospine::imaging {

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kDeg = 180.0 / std::numbers::pi;

/// Middle of each row's data in the coronal image (NaN: row without data).
std::vector<double> dataCentres(const Image8& im) {
  std::vector<double> centre(static_cast<std::size_t>(im.height), kNaN);
  for (int r = 0; r < im.height; ++r) {
    int lo = -1, hi = -1;
    for (int c = 0; c < im.width; ++c)
      if (im.at(c, r) != 0) {
        if (lo < 0) lo = c;
        hi = c;
      }
    if (lo >= 0) centre[static_cast<std::size_t>(r)] = 0.5 * (lo + hi);
  }
  return centre;
}

/// Local linear fit with Gaussian weights of the finite values v[j] around
/// every row (t in mm): value and slope per row; NaN without enough support.
void localLinear(const std::vector<double>& v, double row_mm, double sigma_mm, std::vector<double>& value,
                 std::vector<double>& slope) {
  const int n = static_cast<int>(v.size());
  value.assign(v.size(), kNaN);
  slope.assign(v.size(), kNaN);
  const int reach = static_cast<int>(std::ceil(3.0 * sigma_mm / row_mm));
  const double full = std::sqrt(2.0 * std::numbers::pi) * sigma_mm / row_mm;
  for (int r = 0; r < n; ++r) {
    double s0 = 0, s1 = 0, s2 = 0, b0 = 0, b1 = 0;
    for (int j = std::max(0, r - reach); j <= std::min(n - 1, r + reach); ++j) {
      const double x = v[static_cast<std::size_t>(j)];
      if (!std::isfinite(x)) continue;
      const double t = (j - r) * row_mm, w = std::exp(-0.5 * t * t / (sigma_mm * sigma_mm));
      s0 += w;
      s1 += w * t;
      s2 += w * t * t;
      b0 += w * x;
      b1 += w * t * x;
    }
    const double det = s0 * s2 - s1 * s1;
    if (s0 < 0.1 * full || !(det > 1e-9 * s0 * s0 * sigma_mm * sigma_mm)) continue;
    value[static_cast<std::size_t>(r)] = (s2 * b0 - s1 * b1) / det;
    slope[static_cast<std::size_t>(r)] = (s0 * b1 - s1 * b0) / det;
  }
}

/// Gaussian smoothing of the finite values (normalised convolution).
std::vector<double> smoothFinite(const std::vector<double>& v, double sigma_px) {
  const int n = static_cast<int>(v.size());
  const int reach = std::max(1, static_cast<int>(std::ceil(3.0 * sigma_px)));
  std::vector<double> out(v.size(), kNaN);
  for (int r = 0; r < n; ++r) {
    if (!std::isfinite(v[static_cast<std::size_t>(r)])) continue;
    double s = 0, w = 0;
    for (int j = std::max(0, r - reach); j <= std::min(n - 1, r + reach); ++j) {
      const double x = v[static_cast<std::size_t>(j)];
      if (!std::isfinite(x)) continue;
      const double wj = std::exp(-0.5 * (j - r) * (j - r) / (sigma_px * sigma_px));
      s += wj * x;
      w += wj;
    }
    out[static_cast<std::size_t>(r)] = s / w;
  }
  return out;
}

/// A profile per row from estimates at some rows (NaN elsewhere): linear
/// between estimates at most `max_gap` rows apart, then smoothed (sigma in rows).
std::vector<double> profileFromSteps(const std::vector<double>& at_steps, int max_gap, double sigma_px) {
  std::vector<double> v(at_steps.size(), kNaN);
  int prev = -1;
  for (int r = 0; r < static_cast<int>(v.size()); ++r) {
    const double x = at_steps[static_cast<std::size_t>(r)];
    if (!std::isfinite(x)) continue;
    v[static_cast<std::size_t>(r)] = x;
    if (prev >= 0 && r - prev <= max_gap)
      for (int q = prev + 1; q < r; ++q) {
        const double f = static_cast<double>(q - prev) / (r - prev);
        v[static_cast<std::size_t>(q)] = (1 - f) * at_steps[static_cast<std::size_t>(prev)] + f * x;
      }
    prev = r;
  }
  return smoothFinite(v, sigma_px);
}

/// Bone depth at a continuous pixel position: bilinear when the four
/// neighbours are known, else the nearest pixel; NaN outside or unknown.
double sampleDepth(const BoneSurface& bone, double c, double r) {
  if (!(c >= 0.0) || !(r >= 0.0) || c > bone.width - 1 || r > bone.height - 1) return kNaN;
  const int c0 = static_cast<int>(c), r0 = static_cast<int>(r);
  const int c1 = std::min(c0 + 1, bone.width - 1), r1 = std::min(r0 + 1, bone.height - 1);
  const double fc = c - c0, fr = r - r0;
  const double a = bone.at(c0, r0), b = bone.at(c1, r0), d = bone.at(c0, r1), e = bone.at(c1, r1);
  if (std::isfinite(a) && std::isfinite(b) && std::isfinite(d) && std::isfinite(e))
    return (1 - fr) * ((1 - fc) * a + fc * b) + fr * ((1 - fc) * d + fc * e);
  const int cn = static_cast<int>(std::lround(c)), rn = static_cast<int>(std::lround(r));
  return bone.at(cn, rn);
}

/// Axes of a vertebra in the coronal frame (X = columns, Y = cranial = -rows,
/// Z = posterior = -depth) for coronal tilt phi and sagittal tilt beta
/// (radians), before the axial rotation: x0 lateral (horizontal), z0 posterior.
void vertebraAxes(double phi, double beta, Eigen::Vector3d& x0, Eigen::Vector3d& z0) {
  x0 = Eigen::Vector3d(std::cos(phi), -std::sin(phi), 0.0);
  z0 = Eigen::Vector3d(-std::sin(beta) * std::sin(phi), -std::sin(beta) * std::cos(phi), std::cos(beta));
}

struct PlaneFit {
  double theta = kNaN;  ///< rad
  double phi = kNaN;    ///< rad, coronal tilt of the plane's vertebra
  double offset_mm = 0.0;
  double rms_mm = kNaN;
};

/// The mid-sagittal plane through `tip` (+ offset along x0) with the normal
/// cos(theta) x0 - sin(theta) z0 (axes of vertebraAxes(phi, beta)) whose
/// mirror image of the surface points best matches the surface. The coronal
/// tilt phi is searched within +-max_tilt_change_deg of phi0: a plane turned
/// in the coronal plane mirrors the arch to the wrong heights.
PlaneFit fitPlane(const std::vector<Eigen::Vector3d>& pts, const BoneSurface& bone, double sc, double sr,
                  const Eigen::Vector3d& tip, double phi0, double beta, const CobbEstimateConfig& cfg) {
  const double cap2 = cfg.residual_cap_mm * cfg.residual_cap_mm;
  const std::size_t min_count = std::max<std::size_t>(20, pts.size() * 2 / 5);
  const auto cost = [&](double theta, double phi, double off) {
    Eigen::Vector3d x0, z0;
    vertebraAxes(phi, beta, x0, z0);
    const Eigen::Vector3d n = std::cos(theta) * x0 - std::sin(theta) * z0;
    const Eigen::Vector3d a = tip + off * x0;
    double s = 0.0;
    std::size_t cnt = 0;
    for (const Eigen::Vector3d& p : pts) {
      const double u = (p - a).dot(n);
      if (std::abs(u) < cfg.min_distance_mm) continue;
      const Eigen::Vector3d q = p - 2.0 * u * n;
      const double dz = sampleDepth(bone, q.x() / sc, -q.y() / sr);
      if (!std::isfinite(dz)) continue;
      // e > 0: the mirror point lies above the seen surface, where the beam
      // would have met it first (a contradiction); e < 0: it may be hidden
      // under other bone (the process of a rotated vertebra leans over one
      // lamina), so it weighs less.
      const double e = q.z() + dz;  // q.z - (-depth)
      s += (e > 0.0 ? 1.0 : cfg.hidden_weight) * std::min(e * e, cap2);
      ++cnt;
    }
    return cnt >= min_count ? s / static_cast<double>(cnt) : std::numeric_limits<double>::infinity();
  };
  PlaneFit best;
  best.phi = phi0;
  double best_cost = std::numeric_limits<double>::infinity();
  const auto consider = [&](double th, double ph, double off) {
    const double c = cost(th, ph, off);
    if (c < best_cost) {
      best_cost = c;
      best.theta = th;
      best.phi = ph;
      best.offset_mm = off;
    }
  };
  const double tmax = cfg.max_rotation_deg / kDeg, pmax = cfg.max_tilt_change_deg / kDeg;
  const double deg = 1.0 / kDeg;
  // Coarse: rotation and offset at the given tilt, then the tilt, then again.
  for (double th = -tmax; th <= tmax + 1e-12; th += deg)
    for (double off = -cfg.max_offset_mm; off <= cfg.max_offset_mm + 1e-12; off += 1.0) consider(th, phi0, off);
  if (!std::isfinite(best_cost)) return best;
  for (int round = 0; round < 2; ++round) {
    const double th0 = best.theta, off0 = best.offset_mm;
    for (double ph = phi0 - pmax; ph <= phi0 + pmax + 1e-12; ph += deg) consider(th0, ph, off0);
    const double ph0 = best.phi;
    for (double th = th0 - 3 * deg; th <= th0 + 3 * deg + 1e-12; th += deg)
      for (double off = off0 - 1.0; off <= off0 + 1.0 + 1e-12; off += 0.5) consider(th, ph0, off);
  }
  // Fine: rotation and offset, then tilt, at the resolution.
  const double fine = std::max(0.02, cfg.rotation_step_deg) / kDeg;
  {
    const double th0 = best.theta, off0 = best.offset_mm, ph0 = best.phi;
    for (double th = th0 - deg; th <= th0 + deg + 1e-12; th += fine)
      for (double off = off0 - 0.5; off <= off0 + 0.5 + 1e-12; off += 0.25) consider(th, ph0, off);
    for (double ph = ph0 - deg; ph <= ph0 + deg + 1e-12; ph += 2 * fine) consider(best.theta, ph, best.offset_mm);
  }
  // Parabola through the best step and its neighbours in theta.
  const double cm = cost(best.theta - fine, best.phi, best.offset_mm), cp = cost(best.theta + fine, best.phi, best.offset_mm);
  const double den = cm - 2.0 * best_cost + cp;
  if (std::isfinite(cm) && std::isfinite(cp) && den > 0.0)
    best.theta += std::clamp(0.5 * (cm - cp) / den, -1.0, 1.0) * fine;
  best.rms_mm = std::sqrt(best_cost);
  return best;
}

/// Slope dZ/dX of the line Z = a + b X through the points (X, Z), refitted
/// without points farther than `reject_mm` from it; NaN with too few points.
double traceSlope(std::vector<Eigen::Vector2d>& p, double reject_mm, std::size_t min_points) {
  double slope = kNaN;
  for (int it = 0; it < 3; ++it) {
    if (p.size() < min_points) return kNaN;
    double mx = 0, mz = 0;
    for (const Eigen::Vector2d& q : p) {
      mx += q.x();
      mz += q.y();
    }
    mx /= static_cast<double>(p.size());
    mz /= static_cast<double>(p.size());
    double sxx = 0, sxz = 0;
    for (const Eigen::Vector2d& q : p) {
      sxx += (q.x() - mx) * (q.x() - mx);
      sxz += (q.x() - mx) * (q.y() - mz);
    }
    if (!(sxx > 1e-6)) return kNaN;
    slope = sxz / sxx;
    const std::size_t before = p.size();
    p.erase(std::remove_if(p.begin(), p.end(),
                           [&](const Eigen::Vector2d& q) { return std::abs(q.y() - mz - slope * (q.x() - mx)) > reject_mm; }),
            p.end());
    if (p.size() == before) break;
  }
  return slope;
}

/// Slope dZ/ds, along the horizontal direction `dir` of a depth slice, of
/// the posterior face of a lamina (side +1: towards +X) of roof angle alpha,
/// for a vertebra with the axes of vertebraAxes(phi, beta) rotated by theta.
/// The vertebra's axes rotated by theta (cos and sin given): xa, za.
struct RotatedAxes {
  Eigen::Vector3d xa, za;
  RotatedAxes(double c, double s, const Eigen::Vector3d& x0, const Eigen::Vector3d& z0)
      : xa(c * x0 - s * z0), za(s * x0 + c * z0) {}
};
double laminaSlope(double side, double sin_alpha, double cos_alpha, const RotatedAxes& axes, const Eigen::Vector3d& dir) {
  const Eigen::Vector3d n = side * sin_alpha * axes.xa + cos_alpha * axes.za;
  return -n.dot(dir) / n.z();
}

/// Rotation from the laminae in one depth slice across the vertebra: the
/// traces of the flat left and right posterior faces have slopes that fix
/// the roof angle and the rotation (with the vertebra's coronal and sagittal
/// tilt). `slice`: points (X, Y, Z) along the horizontal direction `dir`
/// (unit, Z = 0); NaN when either trace is not seen well enough.
double laminaRotation(const std::vector<Eigen::Vector3d>& slice, const Eigen::Vector3d& dir, const Eigen::Vector3d& tip,
                      const PlaneFit& fit, double phi, double beta, const CobbEstimateConfig& cfg) {
  Eigen::Vector3d x0, z0;
  vertebraAxes(fit.phi, beta, x0, z0);
  const Eigen::Vector3d n = std::cos(fit.theta) * x0 - std::sin(fit.theta) * z0;
  const Eigen::Vector3d zaxis = std::sin(fit.theta) * x0 + std::cos(fit.theta) * z0;
  const Eigen::Vector3d a = tip + fit.offset_mm * x0;
  std::vector<Eigen::Vector2d> left, right;
  for (const Eigen::Vector3d& p : slice) {
    const double u = (p - a).dot(n), v = (p - a).dot(zaxis);
    if (v > -cfg.lamina_min_depth_mm || v < -cfg.lamina_max_depth_mm) continue;
    if (std::abs(u) < cfg.lamina_inner_mm || std::abs(u) > cfg.lamina_outer_mm) continue;
    (u < 0 ? left : right).emplace_back(p.dot(dir), p.z());
  }
  const std::size_t min_points = 8;
  const double sl = traceSlope(left, 0.6, min_points), sr = traceSlope(right, 0.6, min_points);
  if (!std::isfinite(sl) || !std::isfinite(sr)) return kNaN;
  // Both traces must span most of the face's width.
  const auto span = [](const std::vector<Eigen::Vector2d>& p) {
    double lo = 1e9, hi = -1e9;
    for (const Eigen::Vector2d& q : p) {
      lo = std::min(lo, q.x());
      hi = std::max(hi, q.x());
    }
    return hi - lo;
  };
  const double need = 0.6 * (cfg.lamina_outer_mm - cfg.lamina_inner_mm);
  if (span(left) < need || span(right) < need) return kNaN;
  vertebraAxes(phi, beta, x0, z0);
  const double deg = 1.0 / kDeg;
  double best = std::numeric_limits<double>::infinity(), bt = kNaN, ba = kNaN;
  // Grid search over (theta, alpha), then two finer grids around the best; the
  // sines and cosines of each grid's values are computed once.
  struct Angle {
    double value, sin, cos;
  };
  const auto angles = [](double from, double to, double step) {
    std::vector<Angle> out;
    for (double a = from; a <= to + 1e-12; a += step) out.push_back({a, std::sin(a), std::cos(a)});
    return out;
  };
  const auto search = [&](const std::vector<Angle>& thetas, const std::vector<Angle>& alphas) {
    for (const Angle& th : thetas) {
      const RotatedAxes axes(th.cos, th.sin, x0, z0);
      for (const Angle& al : alphas) {
        const double el = laminaSlope(-1.0, al.sin, al.cos, axes, dir) - sl, er = laminaSlope(1.0, al.sin, al.cos, axes, dir) - sr;
        const double c = el * el + er * er;
        if (c < best) {
          best = c;
          bt = th.value;
          ba = al.value;
        }
      }
    }
  };
  const double tmax = cfg.max_rotation_deg * deg;
  search(angles(-tmax, tmax, 0.5 * deg), angles(5.0 * deg, 60.0 * deg, 0.5 * deg));
  for (double step : {0.1 * deg, 0.02 * deg}) {
    const double t0 = bt, a0 = ba;
    search(angles(t0 - 5 * step, t0 + 5 * step, step), angles(a0 - 5 * step, a0 + 5 * step, step));
  }
  // The two slopes are met exactly by some (theta, alpha) unless the traces are not a roof.
  if (!(best < 0.01)) return kNaN;
  return bt;
}

}  // namespace

std::pair<double, double> spinousBand(const BoneSurface& bone, const CoronalImage& cor, double above_mm, double below_mm,
                                      double min_start_mm, double min_tip_mm) {
  const std::pair<double, double> fallback{5.0, 25.0};
  if (bone.empty() || bone.width != cor.image.width || bone.height != cor.image.height ||
      cor.skin_depth_mm.size() != bone.depth_mm.size() || !(cor.column_spacing_mm > 0.0))
    return fallback;
  const std::vector<double> centre = dataCentres(cor.image);
  const double reach_px = 20.0 / cor.column_spacing_mm;
  std::vector<double> tips;
  for (int r = 0; r < bone.height; ++r) {
    const double cen = centre[static_cast<std::size_t>(r)];
    if (!std::isfinite(cen)) continue;
    double best = std::numeric_limits<double>::infinity();
    for (int c = std::max(0, static_cast<int>(cen - reach_px)); c <= std::min(bone.width - 1, static_cast<int>(cen + reach_px)); ++c) {
      const std::size_t p = static_cast<std::size_t>(r) * static_cast<std::size_t>(bone.width) + static_cast<std::size_t>(c);
      const double rel = static_cast<double>(bone.depth_mm[p]) - static_cast<double>(cor.skin_depth_mm[p]);
      if (std::isfinite(rel) && rel >= min_tip_mm) best = std::min(best, rel);
    }
    if (std::isfinite(best)) tips.push_back(best);
  }
  if (tips.size() < 20) return fallback;
  // The lower quartile: rows between lumbar processes show deeper bone.
  std::nth_element(tips.begin(), tips.begin() + static_cast<std::ptrdiff_t>(tips.size() / 4), tips.end());
  const double tip = tips[tips.size() / 4];
  const double start = std::max(min_start_mm, tip - above_mm);
  return {start, std::max(start, tip + below_mm)};
}

CobbEstimateConfig scaledToHeight(CobbEstimateConfig cfg, double height_m) {
  cfg.process_length_mm *= height_m / 1.70;
  return cfg;
}

namespace {

/// 0. Breathing lifts the whole back while the probe sweeps, so each row of
///    the volume (one instant) is shifted in depth by the breathing at that
///    instant. The shift between neighbouring rows is the median difference
///    of their bone depths (most of the surface is smooth along the spine);
///    summed along the rows and high-passed (the back's own shape is slow),
///    it is removed from every row.
BoneSurface withoutBreathing(const CoronalImage& cor, const BoneSurface& bone_in, const CurveResult& spinous,
                             const CobbEstimateConfig& cfg) {
  BoneSurface bone = bone_in;
  if (!(cfg.motion_smoothing_mm > 0.0)) return bone;
  const int h = cor.image.height;
  const double sc = cor.column_spacing_mm, sr = cor.row_spacing_mm;
  const int reach = static_cast<int>(std::ceil(30.0 / sc));
  const std::vector<double> centre = dataCentres(cor.image);
  std::vector<double> level(static_cast<std::size_t>(h), kNaN), diffs;
  double acc = 0.0;
  for (int r = 0; r + 1 < h; ++r) {
    double mid = spinous.line_col[static_cast<std::size_t>(r)];
    if (!std::isfinite(mid)) mid = centre[static_cast<std::size_t>(r)];
    if (!std::isfinite(mid)) continue;
    diffs.clear();
    const int m = static_cast<int>(std::lround(mid));
    for (int c = std::max(0, m - reach); c <= std::min(bone.width - 1, m + reach); ++c) {
      const double d0 = bone.at(c, r), d1 = bone.at(c, r + 1);
      if (std::isfinite(d0) && std::isfinite(d1) && std::abs(d1 - d0) < 1.5) diffs.push_back(d1 - d0);
    }
    if (diffs.size() < 10) continue;
    std::nth_element(diffs.begin(), diffs.begin() + static_cast<std::ptrdiff_t>(diffs.size() / 2), diffs.end());
    acc += diffs[diffs.size() / 2];
    level[static_cast<std::size_t>(r + 1)] = acc;
  }
  const std::vector<double> slow = smoothFinite(level, cfg.motion_smoothing_mm / sr);
  for (int r = 0; r < h; ++r) {
    const double off = level[static_cast<std::size_t>(r)] - slow[static_cast<std::size_t>(r)];
    if (!std::isfinite(off)) continue;
    for (int c = 0; c < bone.width; ++c)
      bone.depth_mm[static_cast<std::size_t>(r) * static_cast<std::size_t>(bone.width) + static_cast<std::size_t>(c)] -=
          static_cast<float>(off);
  }
  return bone;
}

/// The sagittal profile of the spinous-process tips, per row: their depth and
/// the sagittal tilt beta (rad; NaN where unknown).
struct SagittalProfile {
  std::vector<double> tip_depth;
  std::vector<double> beta;
};

/// 1. Bone depth on the detected line, local linear fit.
SagittalProfile sagittalProfile(const BoneSurface& bone, const CurveResult& spinous, double sr,
                                const CobbEstimateConfig& cfg) {
  const int h = bone.height;
  std::vector<double> tip_depth_raw(static_cast<std::size_t>(h), kNaN);
  for (int r = 0; r < h; ++r) {
    const double c = spinous.detected_col[static_cast<std::size_t>(r)];
    if (!std::isfinite(c)) continue;
    tip_depth_raw[static_cast<std::size_t>(r)] = sampleDepth(bone, c, r);
  }
  SagittalProfile sp;
  std::vector<double> tip_slope;
  localLinear(tip_depth_raw, sr, cfg.sagittal_smoothing_mm, sp.tip_depth, tip_slope);
  sp.beta.assign(static_cast<std::size_t>(h), kNaN);
  for (int r = 0; r < h; ++r)
    if (std::isfinite(tip_slope[static_cast<std::size_t>(r)])) {
      // Depth growing towards the feet: the cranial end lies nearer the skin.
      sp.beta[static_cast<std::size_t>(r)] = std::atan(tip_slope[static_cast<std::size_t>(r)]);
    }
  return sp;
}

/// Everything the arch fits along the line share: the motion-corrected bone
/// surface, the line, the tip profile and the sampling of the surface in pixels.
struct ArchSampling {
  const BoneSurface& bone;
  const CurveResult& spinous;
  const SagittalProfile& sagittal;
  const CobbEstimateConfig& cfg;
  double sc, sr;     ///< column and row spacing, mm
  int h;             ///< rows
  int wr;            ///< half window along the rows
  int reach_c;       ///< lateral reach in columns
  int step_r;        ///< rows between fits
  int sub_c, sub_r;  ///< surface points every ~1 mm
};

ArchSampling archSampling(const BoneSurface& bone, const CurveResult& spinous, const SagittalProfile& sagittal,
                          const CobbEstimateConfig& cfg, double sc, double sr) {
  return ArchSampling{bone,
                      spinous,
                      sagittal,
                      cfg,
                      sc,
                      sr,
                      bone.height,
                      std::max(1, static_cast<int>(std::lround(cfg.window_mm / sr))),
                      static_cast<int>(std::ceil(cfg.lateral_reach_mm / sc)),
                      std::max(1, static_cast<int>(std::lround(cfg.step_mm / sr))),
                      std::max(1, static_cast<int>(std::lround(1.0 / sc))),
                      std::max(1, static_cast<int>(std::lround(1.0 / sr)))};
}

/// The coronal tilt (deg) at row r: from `tangent`, else from the spinous-process line.
double tiltAt(const std::vector<double>& tangent, const CurveResult& spinous, int r) {
  double tg = tangent[static_cast<std::size_t>(r)];
  if (!std::isfinite(tg)) tg = spinous.tangent_deg[static_cast<std::size_t>(r)];
  return tg;
}

/// Surface points (X, Y, Z in mm) of the window around row r0 beside the line.
void archPoints(const ArchSampling& s, int r0, std::vector<Eigen::Vector3d>& pts) {
  pts.clear();
  for (int r = std::max(0, r0 - s.wr); r <= std::min(s.h - 1, r0 + s.wr); r += s.sub_r) {
    const double xr = s.spinous.line_col[static_cast<std::size_t>(r)];
    if (!std::isfinite(xr)) continue;
    const int cc = static_cast<int>(std::lround(xr));
    for (int c = std::max(0, cc - s.reach_c); c <= std::min(s.bone.width - 1, cc + s.reach_c); c += s.sub_c) {
      const double z = s.bone.at(c, r);
      if (std::isfinite(z)) pts.emplace_back(c * s.sc, -r * s.sr, -z);
    }
  }
}

/// Median of the rotation estimates from slices across the vertebra (along
/// its lateral axis, which the fitted plane's coronal tilt turns away from
/// the rows: a row would cut the left and right laminae of a tilted vertebra
/// at different heights), one slice through each row of the window; the
/// plane fit's rotation when fewer than three slices give one.
/// A turned slice spans a few seconds of the sweep (its rows), so breathing
/// enters, less the motion correction of step 0. The slopes are modelled
/// with the line's coronal tilt: with the plane's fitted tilt instead,
/// subject-3's lumbar curve reads too little rotation and its double curve single.
double laminaRefinedRotation(const ArchSampling& s, int r0, const Eigen::Vector3d& tip, const PlaneFit& fit, double tg,
                             std::vector<Eigen::Vector3d>& slice) {
  const double sc = s.sc, sr = s.sr;
  const Eigen::Vector3d across(std::cos(fit.phi), -std::sin(fit.phi), 0.0);
  std::vector<double> ths;
  for (int r = std::max(0, r0 - s.wr); r <= std::min(s.h - 1, r0 + s.wr); ++r) {
    const double xr = s.spinous.line_col[static_cast<std::size_t>(r)];
    if (!std::isfinite(xr)) continue;
    slice.clear();
    for (int k = -s.reach_c; k <= s.reach_c; ++k) {
      const Eigen::Vector3d q = Eigen::Vector3d(xr * sc, -r * sr, 0.0) + (k * sc) * across;
      const double z = sampleDepth(s.bone, q.x() / sc, -q.y() / sr);
      if (std::isfinite(z)) slice.emplace_back(q.x(), q.y(), -z);
    }
    // The plane's anchor moved to this row along the vertebra's cranial direction.
    const Eigen::Vector3d tip_r(xr * sc, -r * sr, tip.z());
    const double tl =
        laminaRotation(slice, across, tip_r, fit, -tg / kDeg, s.sagittal.beta[static_cast<std::size_t>(r0)], s.cfg);
    if (std::isfinite(tl)) ths.push_back(tl);
  }
  if (ths.size() < 3) return fit.theta;
  std::nth_element(ths.begin(), ths.begin() + static_cast<std::ptrdiff_t>(ths.size() / 2), ths.end());
  return ths[ths.size() / 2];
}

/// Rotation (rad), the plane's lateral offset (mm) and its fit residual (mm)
/// at every step along the line (NaN between steps and where no plane fits).
struct ArchFits {
  std::vector<double> theta, offset_mm, residual_mm;
};

/// 2. Rotation and the plane's lateral offset every step along the line;
///    the fitted planes' coronal tilt goes into est.plane_tilt_deg.
ArchFits fitArches(const ArchSampling& s, const std::vector<double>& tangent, CobbEstimate& est) {
  ArchFits fits;
  fits.theta.assign(static_cast<std::size_t>(s.h), kNaN);
  fits.offset_mm = fits.theta;
  fits.residual_mm = fits.theta;
  std::vector<Eigen::Vector3d> pts, slice;
  for (int r0 = 0; r0 < s.h; r0 += s.step_r) {
    const std::size_t k = static_cast<std::size_t>(r0);
    const double xl = s.spinous.line_col[k];
    const double dt = s.sagittal.tip_depth[k];
    const double tg = tiltAt(tangent, s.spinous, r0);
    if (!std::isfinite(xl) || !std::isfinite(dt) || !std::isfinite(tg) || !std::isfinite(s.sagittal.beta[k])) continue;
    archPoints(s, r0, pts);
    if (pts.size() < 50) continue;
    const Eigen::Vector3d tip(xl * s.sc, -r0 * s.sr, -dt);
    const PlaneFit fit = fitPlane(pts, s.bone, s.sc, s.sr, tip, -tg / kDeg, s.sagittal.beta[k], s.cfg);
    if (!std::isfinite(fit.theta) || !std::isfinite(fit.rms_mm)) continue;
    fits.theta[k] = s.cfg.lamina_refine ? laminaRefinedRotation(s, r0, tip, fit, tg, slice) : fit.theta;
    fits.offset_mm[k] = fit.offset_mm;
    est.plane_tilt_deg[k] = -fit.phi * kDeg;
    fits.residual_mm[k] = fit.rms_mm;
  }
  return fits;
}

/// 3. Body centres per row: L below each plane's anchor (beside the tip by
///    the offset: the plane of the vertebra whose arch lies at a row need not
///    pass through the process seen there, which in the thorax belongs to
///    the vertebra above) along the rotated posterior axis, put onto the
///    image rows (the centres lie at other heights than their tips).
std::vector<double> bodyCentres(const ArchSampling& s, const std::vector<double>& theta,
                                const std::vector<double>& offset, const std::vector<double>& tangent) {
  const int h = s.h;
  const double sc = s.sc, sr = s.sr;
  std::vector<double> brow, bcol;
  for (int r = 0; r < h; ++r) {
    const double xc = s.spinous.line_col[static_cast<std::size_t>(r)];
    const double th = theta[static_cast<std::size_t>(r)], off = offset[static_cast<std::size_t>(r)];
    const double dt = s.sagittal.tip_depth[static_cast<std::size_t>(r)];
    const double tg = tiltAt(tangent, s.spinous, r);
    if (!std::isfinite(xc) || !std::isfinite(th) || !std::isfinite(off) || !std::isfinite(dt) || !std::isfinite(tg))
      continue;
    // centre = tip + off x0 - L (sin(theta) x0 + cos(theta) z0) + (caudal offset of the tip) t: the parts
    // along z0 and t only slide the point along the line (z0 leans along the line's direction
    // by the sagittal tilt), so the centre line is the tip line moved by off - L sin(theta) along x0.
    Eigen::Vector3d x0, z0;
    vertebraAxes(-tg / kDeg, 0.0, x0, z0);
    const Eigen::Vector3d b =
        Eigen::Vector3d(xc * sc, -r * sr, -dt) + (off - s.cfg.process_length_mm * std::sin(th)) * x0;
    brow.push_back(-b.y() / sr);
    bcol.push_back(b.x() / sc);
  }
  std::vector<double> body_pts(static_cast<std::size_t>(h), kNaN);
  for (std::size_t k = 0; k < brow.size(); ++k) {
    const int rr = static_cast<int>(std::lround(brow[k]));
    if (rr < 0 || rr >= h) continue;
    double& slot = body_pts[static_cast<std::size_t>(rr)];
    slot = std::isfinite(slot) ? 0.5 * (slot + bcol[k]) : bcol[k];  // two centres on one row: their mean
  }
  return body_pts;
}

/// One pass over the line: the arch fits with the coronal tilt `tangent`,
/// their rotation into est.rotation_deg (and residuals, plane tilts), and the
/// vertebral-body line they give.
CurveResult bodyLinePass(const ArchSampling& s, const std::vector<double>& tangent, CobbEstimate& est) {
  const int h = s.h;
  const ArchFits fits = fitArches(s, tangent, est);
  for (int r = 0; r < h; ++r)
    est.residual_mm[static_cast<std::size_t>(r)] = fits.residual_mm[static_cast<std::size_t>(r)];
  const std::vector<double> theta = profileFromSteps(fits.theta, 3 * s.step_r, s.cfg.rotation_smoothing_mm / s.sr);
  const std::vector<double> offset = profileFromSteps(fits.offset_mm, 3 * s.step_r, s.cfg.rotation_smoothing_mm / s.sr);
  const std::vector<double> body_pts = bodyCentres(s, theta, offset, tangent);
  CurveConfig body_cfg = s.cfg.curve;
  body_cfg.smoothing_mm = s.cfg.body_smoothing_mm;  // the tip line is smooth already
  est.rotation_deg.assign(static_cast<std::size_t>(h), kNaN);
  for (int r = 0; r < h; ++r)
    if (std::isfinite(theta[static_cast<std::size_t>(r)]))
      est.rotation_deg[static_cast<std::size_t>(r)] = theta[static_cast<std::size_t>(r)] * kDeg;
  // The measured rotation also tells a structural second curve from a compensatory one.
  return analyseLine(body_pts, s.sc, s.sr, body_cfg, &est.rotation_deg);
}

}  // namespace

CobbEstimate estimateCobb(const CoronalImage& cor, const BoneSurface& bone_in, const CurveResult& spinous,
                          const CobbEstimateConfig& cfg) {
  CobbEstimate est;
  const int h = cor.image.height;
  const double sc = cor.column_spacing_mm, sr = cor.row_spacing_mm;
  est.rotation_deg.assign(static_cast<std::size_t>(std::max(h, 0)), kNaN);
  est.residual_mm = est.rotation_deg;
  est.sagittal_deg = est.rotation_deg;
  est.plane_tilt_deg = est.rotation_deg;
  if (!spinous.valid) {
    est.reason = "no spinous-process line: " + spinous.reason;
    return est;
  }
  if (bone_in.empty() || bone_in.width != cor.image.width || bone_in.height != h || !(sc > 0.0) || !(sr > 0.0) ||
      spinous.line_col.size() != static_cast<std::size_t>(h) || spinous.detected_col.size() != static_cast<std::size_t>(h)) {
    est.reason = "bone surface, coronal image and spinous-process line do not match";
    return est;
  }
  const BoneSurface bone = withoutBreathing(cor, bone_in, spinous, cfg);
  const SagittalProfile sagittal = sagittalProfile(bone, spinous, sr, cfg);
  for (int r = 0; r < h; ++r)
    if (std::isfinite(sagittal.beta[static_cast<std::size_t>(r)]))
      est.sagittal_deg[static_cast<std::size_t>(r)] = sagittal.beta[static_cast<std::size_t>(r)] * kDeg;
  const ArchSampling sampling = archSampling(bone, spinous, sagittal, cfg, sc, sr);
  // Coronal tilt of the vertebrae: from the spinous-process line in the first
  // pass, then from the body line (the two differ where the rotation changes).
  std::vector<double> tangent = spinous.tangent_deg;
  CurveResult body;
  for (int pass = 0; pass < std::max(1, cfg.passes); ++pass) {
    body = bodyLinePass(sampling, tangent, est);
    if (!body.valid) break;
    tangent = body.tangent_deg;
  }
  est.body = body;
  est.max_abs_rotation_deg = 0.0;
  int rows_rot = 0;
  for (double v : est.rotation_deg)
    if (std::isfinite(v)) {
      est.max_abs_rotation_deg = std::max(est.max_abs_rotation_deg, std::abs(v));
      ++rows_rot;
    }
  if (rows_rot == 0) {
    est.reason = "the vertebral arches are not seen well enough for a rotation";
    return est;
  }
  if (!body.valid) {
    est.reason = "vertebral-body line: " + body.reason;
    return est;
  }
  est.valid = true;
  return est;
}

}  // namespace sonospine::imaging
