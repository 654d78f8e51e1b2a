// The controller's QP (DESIGN section 4): u = [tau (6); f_c], P = A'WA from a
// mass-matrix-like M, one contact equality, torque bounds 50/50/32/32/32/20 N m
// and 0 <= f_c <= 25 N. Cold solves, warm solves along a slowly varying
// sequence, and a baseline in the same run: an active-set loop that solves the
// KKT system from scratch with Eigen's full-pivot LU at every step (a primal
// active-set method from a feasible start).
//
// Each solve is timed on its own (steady_clock); the counters median_ns and
// p99_ns are percentiles over all solves of the run (clock_ns is the cost of
// one clock read pair, included in them).
#include <benchmark/benchmark.h>

#include <Eigen/Eigenvalues>
#include <Eigen/LU>
#include <Eigen/QR>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <numbers>
#include <random>
#include <vector>

#include "sonospine/control/qp_solver.hpp"
#include "sonospine/control/task_weights.hpp"

using namespace sonospine::control;
using Eigen::MatrixXd;
using Eigen::VectorXd;

namespace {
constexpr int kN = 7;
using Clock = std::chrono::steady_clock;

// Robot-like data of one control step; v* changes from step to step.
struct ControllerScene {
  MatrixXd task;  // 12 x 7: [q''; p_u'' (2); w_E' (3); f_c] = task u + b
  VectorXd b;     // 12
  VectorXd w;     // task weights (diagonal of W)
  MatrixXd eq;    // 1 x 7: J_c M^-1 [I, J_c']
  double eq_rhs = 0.0;
};

ControllerScene makeScene(std::mt19937& g) {
  std::normal_distribution<double> nd(0.0, 1.0);
  auto randn = [&](int r, int c) {
    MatrixXd m(r, c);
    for (int j = 0; j < c; ++j)
      for (int i = 0; i < r; ++i) m(i, j) = nd(g);
    return m;
  };
  // Mass matrix: eigenvalues 0.02 .. 2 kg m^2 (condition 1e2), so that
  // P = A'WA with A ~ M^-1 has a condition of about 1e4.
  const MatrixXd Q = Eigen::HouseholderQR<MatrixXd>(randn(6, 6)).householderQ();
  VectorXd lambda(6);
  for (int i = 0; i < 6; ++i) lambda[i] = 0.02 * std::pow(100.0, i / 5.0);
  const MatrixXd M = Q * lambda.asDiagonal() * Q.transpose();
  const MatrixXd Minv = M.inverse();
  const MatrixXd J = 0.4 * randn(6, 6);  // Jacobian at E: rows 0-2 linear, 3-5 angular
  const MatrixXd Jc = J.row(2);          // normal direction
  MatrixXd B(6, kN);                     // q'' = B u + Gamma
  B.leftCols(6) = Minv;
  B.col(6) = Minv * Jc.transpose();
  ControllerScene s;
  s.task.resize(12, kN);
  s.task.topRows(6) = B;
  s.task.middleRows(6, 2) = J.topRows(2) * B;
  s.task.middleRows(8, 3) = J.bottomRows(3) * B;
  s.task.row(11).setZero();
  s.task(11, 6) = 1.0;
  s.b = 2.0 * randn(12, 1);
  s.b[11] = 0.0;
  s.w.resize(12);
  const TaskWeights w = TaskWeights::phantom();
  s.w << VectorXd::Constant(6, w.posture), VectorXd::Constant(2, w.position), VectorXd::Constant(3, w.orientation),
      VectorXd::Constant(1, w.force);
  s.eq = Jc * B;
  s.eq_rhs = 0.5 * nd(g);
  return s;
}

// Fills the QP for a desired task vector v*.
void buildQp(const ControllerScene& s, const VectorXd& vstar, QpProblem& p) {
  const MatrixXd WA = s.w.asDiagonal() * s.task;
  p.P = s.task.transpose() * WA;
  p.P = 0.5 * (p.P + p.P.transpose());
  p.q = WA.transpose() * (s.b - vstar);
  p.A_eq = s.eq;
  p.b_eq = VectorXd::Constant(1, s.eq_rhs);
  p.lb.resize(kN);
  p.ub.resize(kN);
  p.ub << 50, 50, 32, 32, 32, 20, 25;
  p.lb << -50, -50, -32, -32, -32, -20, 0;
}

// Desired task values: accelerations and a force target of 7-15 N, large
// enough that some torque limits bind.
VectorXd randomVstar(std::mt19937& g, double scale) {
  std::normal_distribution<double> nd(0.0, 1.0);
  VectorXd v(12);
  for (int i = 0; i < 11; ++i) v[i] = scale * nd(g);
  v[11] = 7.0 + 8.0 * std::abs(nd(g)) / 3.0;
  return v;
}

std::vector<QpProblem> coldSet(int count) {
  std::mt19937 g(2024);
  std::vector<QpProblem> qps(static_cast<size_t>(count));
  for (auto& p : qps) buildQp(makeScene(g), randomVstar(g, 40.0), p);
  return qps;
}

// One scene, v* moving smoothly (1 kHz steps of a 0.5 Hz motion).
std::vector<QpProblem> warmSequence(int count) {
  std::mt19937 g(7);
  const ControllerScene s = makeScene(g);
  const VectorXd a = randomVstar(g, 40.0), c = randomVstar(g, 40.0);
  std::vector<QpProblem> qps(static_cast<size_t>(count));
  for (int k = 0; k < count; ++k) {
    const double t = 1e-3 * k;
    buildQp(s, std::cos(std::numbers::pi * t) * a + std::sin(std::numbers::pi * t) * c, qps[static_cast<size_t>(k)]);
  }
  return qps;
}

struct Percentiles {
  std::vector<double> ns;
  void add(Clock::duration d) { ns.push_back(std::chrono::duration<double, std::nano>(d).count()); }
  void report(benchmark::State& st) {
    if (ns.empty()) return;
    std::sort(ns.begin(), ns.end());
    st.counters["median_ns"] = ns[ns.size() / 2];
    st.counters["p99_ns"] = ns[std::min(ns.size() - 1, static_cast<size_t>(0.99 * static_cast<double>(ns.size())))];
  }
};

double conditionOf(const MatrixXd& P) {
  const VectorXd ev = Eigen::SelfAdjointEigenSolver<MatrixXd>(P).eigenvalues();
  return ev[ev.size() - 1] / ev[0];
}

// Baseline: the textbook primal active-set method (Nocedal & Wright, alg.
// 16.3) for equalities and bounds, solving the KKT system of every working
// set from scratch with Eigen's full-pivot LU. The feasible start solves the
// single equality a'x = b inside the box by bisection on x(s) = clamp(s a).
class NaiveKktActiveSet {
 public:
  bool solve(const QpProblem& p, VectorXd& x) {
    const int n = static_cast<int>(p.q.size()), me = static_cast<int>(p.A_eq.rows());
    if (me != 1) return false;
    const VectorXd a = p.A_eq.row(0).transpose();
    auto at = [&](double s) { return (s * a).cwiseMax(p.lb).cwiseMin(p.ub).eval(); };
    double lo = -1e6, hi = 1e6;
    if ((at(lo).dot(a) - p.b_eq[0]) * (at(hi).dot(a) - p.b_eq[0]) > 0.0) return false;
    for (int k = 0; k < 200; ++k) {
      const double mid = 0.5 * (lo + hi);
      (at(mid).dot(a) < p.b_eq[0] ? lo : hi) = mid;
    }
    x = at(0.5 * (lo + hi));
    // Put x exactly on the equality by moving the free variables along a.
    VectorXd free = VectorXd::Zero(n);
    for (int i = 0; i < n; ++i) free[i] = (x[i] > p.lb[i] && x[i] < p.ub[i]) ? a[i] : 0.0;
    if (free.squaredNorm() > 0.0) x += free * ((p.b_eq[0] - a.dot(x)) / free.squaredNorm());
    side_.assign(static_cast<size_t>(n), 0);
    for (int it = 0; it < 100; ++it) {
      int na = 0;
      for (int s : side_) na += s != 0;
      const int k = n + me + na;
      MatrixXd K = MatrixXd::Zero(k, k);
      VectorXd rhs = VectorXd::Zero(k);
      K.topLeftCorner(n, n) = p.P;
      rhs.head(n) = -(p.P * x + p.q);
      K.block(n, 0, me, n) = p.A_eq;
      K.block(0, n, n, me) = p.A_eq.transpose();
      int row = n + me;
      for (int i = 0; i < n; ++i) {
        if (!side_[static_cast<size_t>(i)]) continue;
        K(row, i) = K(i, row) = 1.0;
        ++row;
      }
      const VectorXd sol = K.fullPivLu().solve(rhs);
      const VectorXd step = sol.head(n);
      if (step.cwiseAbs().maxCoeff() < 1e-12 * (1.0 + x.cwiseAbs().maxCoeff())) {
        // multiplier of bound i: P x + q + A_eq' y_eq + y e_i = 0, y > 0 at the upper side
        int worst = -1;
        double worst_v = 1e-12;
        row = n + me;
        for (int i = 0; i < n; ++i) {
          if (!side_[static_cast<size_t>(i)]) continue;
          const double y = sol[row++];
          const double wrong = side_[static_cast<size_t>(i)] > 0 ? -y : y;
          if (wrong > worst_v) {
            worst_v = wrong;
            worst = i;
          }
        }
        if (worst < 0) return true;
        side_[static_cast<size_t>(worst)] = 0;
        continue;
      }
      double alpha = 1.0;
      int block = -1, block_side = 0;
      for (int i = 0; i < n; ++i) {
        if (side_[static_cast<size_t>(i)]) continue;
        if (step[i] > 0.0 && (p.ub[i] - x[i]) < alpha * step[i]) {
          alpha = std::max(0.0, (p.ub[i] - x[i]) / step[i]);
          block = i;
          block_side = 1;
        } else if (step[i] < 0.0 && (p.lb[i] - x[i]) > alpha * step[i]) {
          alpha = std::max(0.0, (p.lb[i] - x[i]) / step[i]);
          block = i;
          block_side = -1;
        }
      }
      x += alpha * step;
      if (block >= 0) {
        x[block] = block_side > 0 ? p.ub[block] : p.lb[block];
        side_[static_cast<size_t>(block)] = block_side;
      }
    }
    return false;
  }

 private:
  std::vector<int> side_;
};
}  // namespace

static void BM_ClockOverhead(benchmark::State& st) {
  Percentiles pc;
  pc.ns.reserve(1 << 22);
  for (auto _ : st) {
    const auto t0 = Clock::now();
    const auto t1 = Clock::now();
    if (pc.ns.size() < (1u << 22)) pc.add(t1 - t0);
  }
  pc.report(st);
}
BENCHMARK(BM_ClockOverhead);

static void BM_QpCold(benchmark::State& st) {
  const auto qps = coldSet(256);
  QpSolver solver;
  Percentiles pc;
  pc.ns.reserve(1 << 22);
  double active = 0.0, iters = 0.0, cond = 0.0;
  for (const auto& p : qps) {
    const QpResult& r = solver.solve(p);
    if (r.status != QpStatus::Optimal) st.SkipWithError("a cold problem is not optimal");
    active += static_cast<double>((r.y_bounds.array() != 0.0).count());
    cond += std::log10(conditionOf(p.P));
  }
  size_t k = 0;
  for (auto _ : st) {
    const QpProblem& p = qps[k++ & 255];
    solver.resetWarmStart();
    const auto t0 = Clock::now();
    const QpResult& r = solver.solve(p);
    const auto t1 = Clock::now();
    benchmark::DoNotOptimize(r.x.data());
    iters += r.iterations;
    if (pc.ns.size() < (1u << 22)) pc.add(t1 - t0);
  }
  pc.report(st);
  st.counters["active_bounds"] = active / 256.0;
  st.counters["log10_cond_P"] = cond / 256.0;
  st.counters["iterations"] = iters / static_cast<double>(st.iterations());
}
BENCHMARK(BM_QpCold);

static void BM_QpWarm(benchmark::State& st) {
  const auto qps = warmSequence(2000);
  QpSolver solver, cold;
  double active = 0.0, changes = 0.0, max_diff = 0.0;
  for (size_t i = 0; i < qps.size(); ++i) {  // the warm answers equal the cold ones
    const VectorXd xw = solver.solve(qps[i]).x;
    const VectorXd prev = i ? cold.result().y_bounds : VectorXd::Zero(kN);
    cold.resetWarmStart();
    const QpResult& rc = cold.solve(qps[i]);
    if (rc.status != QpStatus::Optimal || solver.result().status != QpStatus::Optimal) st.SkipWithError("not optimal");
    max_diff = std::max(max_diff, (xw - rc.x).cwiseAbs().maxCoeff());
    active += static_cast<double>((rc.y_bounds.array() != 0.0).count());
    changes += ((prev.array() != 0.0) != (rc.y_bounds.array() != 0.0)).any();
  }
  Percentiles pc;
  pc.ns.reserve(1 << 22);
  size_t k = 0;
  double iters = 0.0;
  for (auto _ : st) {
    const QpProblem& p = qps[k];
    k = k + 1 == qps.size() ? 0 : k + 1;
    const auto t0 = Clock::now();
    const QpResult& r = solver.solve(p);
    const auto t1 = Clock::now();
    benchmark::DoNotOptimize(r.x.data());
    iters += r.iterations;
    if (pc.ns.size() < (1u << 22)) pc.add(t1 - t0);
  }
  pc.report(st);
  st.counters["active_bounds"] = active / static_cast<double>(qps.size());
  st.counters["active_set_changes"] = changes;
  st.counters["max_warm_cold_dx"] = max_diff;
  st.counters["iterations"] = iters / static_cast<double>(st.iterations());
}
BENCHMARK(BM_QpWarm);

static void BM_BaselineKktFullPivLu(benchmark::State& st) {
  const auto qps = coldSet(256);
  NaiveKktActiveSet naive;
  QpSolver solver;
  VectorXd x;
  int failures = 0;
  double max_diff = 0.0;
  for (const auto& p : qps) {
    const bool ok = naive.solve(p, x);
    failures += !ok;
    if (ok) max_diff = std::max(max_diff, (x - solver.solve(p).x).cwiseAbs().maxCoeff());
  }
  Percentiles pc;
  pc.ns.reserve(1 << 22);
  size_t k = 0;
  for (auto _ : st) {
    const QpProblem& p = qps[k++ & 255];
    const auto t0 = Clock::now();
    const bool ok = naive.solve(p, x);
    const auto t1 = Clock::now();
    benchmark::DoNotOptimize(ok);
    benchmark::DoNotOptimize(x.data());
    if (pc.ns.size() < (1u << 22)) pc.add(t1 - t0);
  }
  pc.report(st);
  st.counters["failures"] = failures;
  st.counters["max_dx_vs_qp"] = max_diff;
}
BENCHMARK(BM_BaselineKktFullPivLu);
