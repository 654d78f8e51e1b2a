#pragma once
// Synthetic demonstrations for the lfd tests: M sweeps of 10 s at 0.05 s along
// y_E with a lateral bend and a slow tilt, whose spread between demonstrations
// is small near the ends of the scan and large around the middle (a "bony"
// region at progress 0.4 .. 0.6).
#include <cmath>
#include <numbers>
#include <random>
#include <vector>

#include "sonospine/lfd/demonstration.hpp"

namespace sonospine::lfd::lfdtest {

/// Spread envelope along the progress d: `low` everywhere, up to low + high at d = 0.5.
inline double spreadEnvelope(double d, double low = 1.0, double high = 6.0) {
  const double u = (d - 0.5) / 0.1;
  return low + high * std::exp(-u * u);
}

inline std::vector<Demonstration> syntheticDemos(int m = 5, int n = 200, unsigned seed = 7, double high = 6.0) {
  std::mt19937 g(seed);
  std::normal_distribution<double> nd(0.0, 1.0);
  std::uniform_real_distribution<double> ph(0.0, 2.0 * std::numbers::pi);
  const double T = 0.05 * (n - 1);
  std::vector<Demonstration> out;
  for (int k = 0; k < m; ++k) {
    // Per-demo deviation: a few sines with random amplitude and phase, for each of
    // px, py, rx, ry, rz; zero at the start (everything is relative to it).
    double amp[5][3], phase[5][3];
    const double freq[3] = {2.0, 3.5, 5.0};  // cycles per scan
    for (auto i = 0; i < 5; ++i)
      for (int j = 0; j < 3; ++j) {
        amp[i][j] = nd(g) / std::sqrt(3.0);
        phase[i][j] = ph(g);
      }
    const double speed = 1.0 + 0.03 * nd(g);
    auto dev = [&](int i, double d) {
      double s = 0.0;
      for (int j = 0; j < 3; ++j) s += amp[i][j] * (std::sin(2 * std::numbers::pi * freq[j] * d + phase[i][j]) - std::sin(phase[i][j]));
      return spreadEnvelope(d, 1.0, high) * s;
    };
    // Pose as a function of time: [px, py, rx, ry, rz].
    auto pose = [&](double t, double out5[5]) {
      const double d = t / T;
      out5[0] = 0.010 * std::sin(std::numbers::pi * d) + 0.0006 * dev(0, d);
      out5[1] = 0.25 * speed * d + 0.0006 * dev(1, d);
      out5[2] = 0.08 * std::sin(std::numbers::pi * d) + 0.008 * dev(2, d);
      out5[3] = 0.05 * (1.0 - std::cos(std::numbers::pi * d)) + 0.008 * dev(3, d);
      out5[4] = 0.03 * d + 0.008 * dev(4, d);
    };
    Demonstration demo;
    demo.resize(n);
    for (int i = 0; i < n; ++i) {
      const double t = 0.05 * i, h = 1e-4;
      double a[5], b[5], c[5];
      pose(t, a);
      pose(t + h, b);
      pose(t - h, c);
      demo.t_s[i] = t;
      demo.p_m.row(i) << a[0], a[1];
      demo.v_mps.row(i) << (b[0] - c[0]) / (2 * h), (b[1] - c[1]) / (2 * h);
      demo.r_rad.row(i) << a[2], a[3], a[4];
      // Small angles: w ~ r'.
      demo.w_radps.row(i) << (b[2] - c[2]) / (2 * h), (b[3] - c[3]) / (2 * h), (b[4] - c[4]) / (2 * h);
      demo.fz_N[i] = 10.0 + 0.5 * nd(g);
    }
    out.push_back(std::move(demo));
  }
  return out;
}

/// A smooth zero-mean, unit-variance random signal of n samples (first-order
/// filtered white noise with time constant tau_s, run forwards and backwards).
inline std::vector<double> smoothNoise(std::mt19937& g, int n, double dt, double tau_s) {
  std::normal_distribution<double> nd(0.0, 1.0);
  const double a = std::exp(-dt / tau_s);
  std::vector<double> x(static_cast<size_t>(n));
  double s = nd(g);
  for (auto& v : x) v = s = a * s + std::sqrt(1 - a * a) * nd(g);
  for (int i = n - 2; i >= 0; --i) x[static_cast<size_t>(i)] = a * x[static_cast<size_t>(i) + 1] + (1 - a) * x[static_cast<size_t>(i)];
  double m = 0, q = 0;
  for (double v : x) m += v;
  m /= n;
  for (double v : x) q += (v - m) * (v - m);
  for (auto& v : x) v = (v - m) / std::sqrt(q / n);
  return x;
}

/// True lateral spread (m) of stepSpreadDemos() at progress d: `low_m` over the
/// first half, `ratio` times that over the second, a logistic step of width 0.05.
inline double stepSpread(double d, double low_m = 1e-3, double ratio = 6.0) {
  return low_m * (1.0 + (ratio - 1.0) / (1.0 + std::exp(-(d - 0.5) / 0.05)));
}

/// M sweeps of 10 s at 0.05 s: a lateral bend of 10 mm plus a deviation of
/// spread stepSpread(d) (correlation time 0.6 s), a pace variation, and an
/// orientation deviation of constant spread (0.02 rad).
inline std::vector<Demonstration> stepSpreadDemos(int m = 5, unsigned seed = 1, double ratio = 6.0) {
  std::mt19937 g(seed);
  std::normal_distribution<double> nd(0.0, 1.0);
  const int n = 200;
  const double dt = 0.05;
  std::vector<Demonstration> out;
  for (int k = 0; k < m; ++k) {
    const auto ex = smoothNoise(g, n + 1, dt, 0.6), ep = smoothNoise(g, n + 1, dt, 1.2);
    const std::vector<double> er[3] = {smoothNoise(g, n + 1, dt, 0.6), smoothNoise(g, n + 1, dt, 0.6), smoothNoise(g, n + 1, dt, 0.6)};
    auto pose = [&](int i, double p[5]) {
      const double d = static_cast<double>(i) / n;
      const size_t ii = static_cast<size_t>(i);
      p[0] = 0.01 * std::sin(std::numbers::pi * d) + stepSpread(d, 1e-3, ratio) * ex[ii];
      p[1] = 0.25 * d + 0.002 * std::sin(std::numbers::pi * d) * ep[ii];
      for (int a = 0; a < 3; ++a) p[2 + a] = 0.02 * std::sin(std::numbers::pi * d) + 0.02 * er[a][ii];
    };
    double p0[5], a[5], b[5];
    pose(0, p0);
    Demonstration demo;
    demo.resize(n);
    for (int i = 0; i < n; ++i) {
      pose(i, a);
      pose(i + 1, b);
      demo.t_s[i] = i * dt;
      demo.p_m.row(i) << a[0] - p0[0], a[1] - p0[1];
      demo.v_mps.row(i) << (b[0] - a[0]) / dt, (b[1] - a[1]) / dt;
      demo.r_rad.row(i) << a[2] - p0[2], a[3] - p0[3], a[4] - p0[4];
      demo.w_radps.row(i) << (b[2] - a[2]) / dt, (b[3] - a[3]) / dt, (b[4] - a[4]) / dt;
      demo.fz_N[i] = 10.0 + 0.5 * nd(g);
    }
    out.push_back(std::move(demo));
  }
  return out;
}

}  // namespace sonospine::lfd::lfdtest
