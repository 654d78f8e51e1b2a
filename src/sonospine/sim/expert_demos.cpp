#include "sonospine/sim/expert_demos.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <random>

#include "sonospine/math/so3.hpp"
#include "sonospine/sim/ik.hpp"

namespace sonospine::sim {

double expertVariability(const Anatomy& anatomy, double y_m, const ExpertDemoConfig& cfg) {
  double bump = 0.0;
  const double s = cfg.bump_sigma_mm * 1e-3;
  for (const Vertebra& v : anatomy.vertebrae()) {
    const double d = (y_m - v.skin_above_tip.y()) / s;
    bump = std::max(bump, std::exp(-0.5 * d * d));
  }
  const double fat = std::max(1.0, anatomy.subject().fat_thickness_mm);
  const double fat_factor = std::clamp(cfg.reference_fat_mm / fat, 0.4, 2.0);
  return (1.0 + cfg.bump_gain * bump) * fat_factor;
}

double expertRegionalLateralSpread(const Anatomy& anatomy, double y_m, const ExpertDemoConfig& cfg) {
  const auto& v = anatomy.vertebrae();
  const double y_junction = 0.5 * (v[static_cast<std::size_t>(levelIndex("T12"))].skin_above_tip.y() +
                                   v[static_cast<std::size_t>(levelIndex("L1"))].skin_above_tip.y());
  // The sweep runs from the waist (low y, lumbar) to the neck (high y, thoracic).
  const double lumbar = 1.0 / (1.0 + std::exp((y_m - y_junction) / (cfg.region_transition_mm * 1e-3)));
  const double u = (y_m - y_junction) / (cfg.junction_sigma_mm * 1e-3);
  const double base = 1.0 + (cfg.lumbar_lateral_gain - 1.0) * lumbar;
  return std::max(base, 1.0 + (cfg.junction_lateral_gain - 1.0) * std::exp(-0.5 * u * u));
}

namespace {

/// A smooth zero-mean unit-variance random signal: first-order filtered
/// white noise run forwards and backwards (no phase lag), normalised.
std::vector<double> smoothNoise(std::mt19937_64& rng, int n, double dt, double tau) {
  std::normal_distribution<double> g(0.0, 1.0);
  std::vector<double> x(static_cast<std::size_t>(n));
  const double a = std::exp(-dt / tau);
  double s = g(rng);
  for (auto& v : x) {
    s = a * s + std::sqrt(1 - a * a) * g(rng);
    v = s;
  }
  for (int i = n - 2; i >= 0; --i) x[static_cast<std::size_t>(i)] = a * x[static_cast<std::size_t>(i) + 1] + (1 - a) * x[static_cast<std::size_t>(i)];
  double m = 0, q = 0;
  for (double v : x) m += v;
  m /= n;
  for (double v : x) q += (v - m) * (v - m);
  const double sd = std::sqrt(q / n) + 1e-12;
  for (auto& v : x) v = (v - m) / sd;
  return x;
}

}  // namespace

std::vector<lfd::Demonstration> expertDemonstrations(const Anatomy& anatomy, int n, std::uint64_t seed,
                                                     const ExpertDemoConfig& cfg) {
  const double y0 = anatomy.sweepStartSkin().y();
  const double y1 = anatomy.sweepEndSkin().y();
  const int N = static_cast<int>(std::lround(cfg.duration_s / cfg.sample_period_s));
  const double dt = cfg.sample_period_s;
  std::vector<lfd::Demonstration> demos;
  std::mt19937_64 rng(seed);
  for (int k = 0; k < n; ++k) {
    const std::vector<double> e_lat = smoothNoise(rng, N + 1, dt, cfg.correlation_s);
    const std::vector<double> e_roll = smoothNoise(rng, N + 1, dt, cfg.correlation_s);
    const std::vector<double> e_pitch = smoothNoise(rng, N + 1, dt, cfg.correlation_s);
    const std::vector<double> e_force = smoothNoise(rng, N + 1, dt, cfg.correlation_s);
    const std::vector<double> e_pace = smoothNoise(rng, N + 1, dt, 2.0 * cfg.correlation_s);
    std::vector<Eigen::Vector3d> P(static_cast<std::size_t>(N) + 1);
    std::vector<Eigen::Matrix3d> R(static_cast<std::size_t>(N) + 1);
    std::vector<double> F(static_cast<std::size_t>(N) + 1);
    Eigen::Matrix3d R0 = Eigen::Matrix3d::Identity();  // the frame: the skin's at the start, on the midline
    for (int i = 0; i <= N; ++i) {
      const std::size_t ii = static_cast<std::size_t>(i);
      const double u = static_cast<double>(i) / N;
      // Pace: a smooth start and stop with a small random variation of the progress.
      const double s = std::clamp(u + cfg.pace_std * std::sin(std::numbers::pi * u) * e_pace[ii], 0.0, 1.0);
      const double y = y0 + s * (y1 - y0);
      const double var = expertVariability(anatomy, y, cfg);
      const Eigen::Vector2d line = anatomy.midline(y);
      // The midline x and skin; the lateral deviation moves along x_E.
      const SkinSample sk0 = anatomy.skin(line.x(), y, 0.0);
      const Eigen::Matrix3d R_skin = probeOrientationOnSkin(sk0.normal());
      if (i == 0) R0 = R_skin;
      const double dx = cfg.lateral_std_mm * 1e-3 * var * expertRegionalLateralSpread(anatomy, y, cfg) * e_lat[ii];
      const Eigen::Vector3d xy = Eigen::Vector3d(line.x(), y, 0.0) + dx * R_skin.col(0);
      const SkinSample sk = anatomy.skin(xy.x(), xy.y(), 0.0);
      const double tilt = cfg.tilt_std_deg * std::numbers::pi / 180.0 * var;
      const Eigen::Matrix3d Rn = probeOrientationOnSkin(sk.normal());
      R[ii] = Rn * math::expSO3(Eigen::Vector3d(tilt * e_pitch[ii], tilt * e_roll[ii], 0.0));
      P[ii] = Eigen::Vector3d(xy.x(), xy.y(), sk.z);
      F[ii] = cfg.force_mean_N + cfg.force_std_N * var * e_force[ii];
    }
    lfd::Demonstration d;
    d.resize(N);
    for (int i = 0; i < N; ++i) {
      const std::size_t ii = static_cast<std::size_t>(i);
      const Eigen::Vector3d p = R0.transpose() * (P[ii] - P[0]);
      const Eigen::Vector3d v = R0.transpose() * (P[ii + 1] - P[ii]) / dt;
      d.t_s[i] = i * dt;
      d.p_m.row(i) << p.x(), p.y();
      d.v_mps.row(i) << v.x(), v.y();
      d.w_radps.row(i) = (R0.transpose() * math::logSO3(R[ii + 1] * R[ii].transpose()) / dt).transpose();
      d.r_rad.row(i) = math::logSO3(R0.transpose() * R[ii]).transpose();
      d.fz_N[i] = F[ii];
    }
    demos.push_back(std::move(d));
  }
  return demos;
}

}  // namespace sonospine::sim
