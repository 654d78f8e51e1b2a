// QpSolver: KKT conditions on random problems with known solutions and on
// plain random ones, analytic cases, infeasibility, degenerate and duplicated
// constraints, warm start against cold start, input checks, and no heap
// allocation once the solver has seen the problem size; the iteration cap that
// grows with the problem; and QpSolver against the enumeration baseline
// (EnumerationQpSolver) through the DenseQpSolver interface.
#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/QR>
#include <Eigen/SVD>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "sonospine/control/qp_enumeration.hpp"
#include "sonospine/control/qp_solver.hpp"

using namespace sonospine::control;
using Eigen::MatrixXd;
using Eigen::VectorXd;

// ---- heap allocation counter (glibc, not under sanitizers) ----------------
#if defined(__GLIBC__) && !defined(__SANITIZE_ADDRESS__)
#define SONOSPINE_COUNT_ALLOCS 1
extern "C" {
void* __libc_malloc(size_t);
void* __libc_calloc(size_t, size_t);
void* __libc_realloc(void*, size_t);
}
namespace {
volatile bool g_counting = false;
volatile long g_allocations = 0;
}  // namespace
extern "C" void* malloc(size_t n) {
  if (g_counting) g_allocations = g_allocations + 1;
  return __libc_malloc(n);
}
extern "C" void* calloc(size_t a, size_t b) {
  if (g_counting) g_allocations = g_allocations + 1;
  return __libc_calloc(a, b);
}
extern "C" void* realloc(void* p, size_t n) {
  if (g_counting) g_allocations = g_allocations + 1;
  return __libc_realloc(p, n);
}
#endif

namespace {
constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kKktTol = 1e-8;

double uniform(std::mt19937& g, double a, double b) { return std::uniform_real_distribution<double>(a, b)(g); }
int uniformInt(std::mt19937& g, int a, int b) { return std::uniform_int_distribution<int>(a, b)(g); }
bool coin(std::mt19937& g, double p) { return uniform(g, 0.0, 1.0) < p; }
MatrixXd randn(std::mt19937& g, int r, int c) {
  std::normal_distribution<double> nd(0.0, 1.0);
  MatrixXd m(r, c);
  for (int j = 0; j < c; ++j)
    for (int i = 0; i < r; ++i) m(i, j) = nd(g);
  return m;
}
VectorXd randv(std::mt19937& g, int n) { return randn(g, n, 1); }

// SPD with eigenvalues log-spread over [scale, scale * cond].
MatrixXd randomSpd(std::mt19937& g, int n, double cond, double scale) {
  const MatrixXd Q = Eigen::HouseholderQR<MatrixXd>(randn(g, n, n)).householderQ();
  VectorXd lambda(n);
  for (int i = 0; i < n; ++i) lambda[i] = scale * std::pow(cond, n == 1 ? 1.0 : double(i) / (n - 1));
  MatrixXd P = Q * lambda.asDiagonal() * Q.transpose();
  return 0.5 * (P + P.transpose());
}

// Checks the KKT conditions of `r` for `p` to `tol` relative; returns "" or what failed.
std::string kktError(const QpProblem& p, const QpResult& r, double tol = kKktTol) {
  const Eigen::Index n = p.q.size();
  if (r.x.size() != n) return "x has the wrong size";
  const VectorXd& x = r.x;
  const double xs = std::max(1.0, x.cwiseAbs().maxCoeff());
  // stationarity
  VectorXd res = p.P * x + p.q + r.y_bounds;
  double scale = std::max({1.0, (p.P * x).cwiseAbs().maxCoeff(), p.q.cwiseAbs().maxCoeff(),
                           r.y_bounds.size() ? r.y_bounds.cwiseAbs().maxCoeff() : 0.0});
  if (p.A_eq.size()) {
    res += p.A_eq.transpose() * r.y_eq;
    scale = std::max(scale, (p.A_eq.transpose() * r.y_eq).cwiseAbs().maxCoeff());
  }
  if (p.A.size()) {
    res += p.A.transpose() * r.y_A;
    scale = std::max(scale, (p.A.transpose() * r.y_A).cwiseAbs().maxCoeff());
  }
  if (res.cwiseAbs().maxCoeff() > tol * scale)
    return "stationarity residual " + std::to_string(res.cwiseAbs().maxCoeff()) + " scale " + std::to_string(scale);
  // One two-sided constraint: value v, sides lo/hi, multiplier y, row scale.
  auto check = [&](const char* what, int i, double v, double lo, double hi, double y, double rs) -> std::string {
    const bool lo_fin = std::isfinite(lo) && std::abs(lo) < 1e20, hi_fin = std::isfinite(hi) && std::abs(hi) < 1e20;
    const double vs = std::max({1.0, rs * xs, lo_fin ? std::abs(lo) : 0.0, hi_fin ? std::abs(hi) : 0.0});
    if (lo_fin && v < lo - tol * vs) return std::string(what) + " " + std::to_string(i) + " below its lower side";
    if (hi_fin && v > hi + tol * vs) return std::string(what) + " " + std::to_string(i) + " above its upper side";
    if (y > 0.0) {  // upper side
      if (!hi_fin) return std::string(what) + " " + std::to_string(i) + " positive multiplier without an upper side";
      if (y * (hi - v) > tol * vs * std::max(1.0, scale)) return std::string(what) + " " + std::to_string(i) + " complementarity (upper)";
    } else if (y < 0.0) {
      if (!lo_fin) return std::string(what) + " " + std::to_string(i) + " negative multiplier without a lower side";
      if (-y * (v - lo) > tol * vs * std::max(1.0, scale)) return std::string(what) + " " + std::to_string(i) + " complementarity (lower)";
    }
    return "";
  };
  for (Eigen::Index i = 0; i < p.A_eq.rows() && p.A_eq.size(); ++i) {
    const double v = p.A_eq.row(i).dot(x);
    const double vs = std::max({1.0, p.A_eq.row(i).cwiseAbs().sum() * xs, std::abs(p.b_eq[i])});
    if (std::abs(v - p.b_eq[i]) > tol * vs) return "equality " + std::to_string(i) + " violated";
  }
  for (Eigen::Index i = 0; i < p.A.rows() && p.A.size(); ++i) {
    const double lo = p.lA.size() ? p.lA[i] : -kInf, hi = p.uA.size() ? p.uA[i] : kInf;
    std::string e = check("row", int(i), p.A.row(i).dot(x), lo, hi, r.y_A[i], p.A.row(i).cwiseAbs().sum());
    if (!e.empty()) return e;
  }
  for (Eigen::Index i = 0; i < n; ++i) {
    const double lo = p.lb.size() ? p.lb[i] : -kInf, hi = p.ub.size() ? p.ub[i] : kInf;
    std::string e = check("bound", int(i), x[i], lo, hi, r.y_bounds[i], 1.0);
    if (!e.empty()) return e;
  }
  const double obj = 0.5 * x.dot(p.P * x) + p.q.dot(x);
  if (std::abs(obj - r.objective) > 1e-9 * std::max(1.0, std::abs(obj))) return "objective mismatch";
  return "";
}

// A QP built around a chosen solution, active set and multipliers.
struct KnownQp {
  QpProblem p;
  VectorXd x, y_eq, y_A, y_b;
  int active = 0;
  double active_cond = 1.0;  // condition number of the active normals (columns scaled to unit length)
};

KnownQp makeKnownQp(std::mt19937& g, int n, bool weakly_active = false) {
  KnownQp k;
  QpProblem& p = k.p;
  p.P = randomSpd(g, n, std::pow(10.0, uniform(g, 0.0, 4.0)), std::pow(10.0, uniform(g, -2.0, 2.0)));
  k.x = 2.0 * randv(g, n);
  const int m_eq = uniformInt(g, 0, std::min(3, n - 1));
  const int m = uniformInt(g, 0, 2 * n);
  int budget = uniformInt(g, 0, n - m_eq);  // active inequalities
  if (m_eq) {
    p.A_eq = randn(g, m_eq, n);
    p.b_eq = p.A_eq * k.x;
    k.y_eq = randv(g, m_eq);
  } else {
    k.y_eq.resize(0);
  }
  auto multiplier = [&] { return weakly_active && coin(g, 0.3) ? 0.0 : std::pow(10.0, uniform(g, -2.0, 1.0)); };
  // Sets lo/hi around value v: active (side +-1) with multiplier y, or inactive.
  auto sides = [&](double v, bool active, double& lo, double& hi, double& y) {
    const double unb = coin(g, 0.5) ? kInf : 1e20;
    lo = coin(g, 0.25) ? -unb : v - uniform(g, 0.05, 2.0);
    hi = coin(g, 0.25) ? unb : v + uniform(g, 0.05, 2.0);
    y = 0.0;
    if (!active) return;
    if (coin(g, 0.05)) {  // lo == hi: a two-sided row pinned, multiplier of either sign
      lo = hi = v;
      y = coin(g, 0.5) ? multiplier() : -multiplier();
    } else if (coin(g, 0.5)) {
      hi = v;
      y = multiplier();
    } else {
      lo = v;
      y = -multiplier();
    }
  };
  k.y_A = VectorXd::Zero(m);
  if (m) {
    p.A = randn(g, m, n);
    for (int i = 0; i < m; ++i) p.A.row(i) *= std::pow(10.0, uniform(g, -1.0, 1.0));
    p.lA.resize(m);
    p.uA.resize(m);
  }
  k.y_b = VectorXd::Zero(n);
  const bool with_bounds = coin(g, 0.8);
  if (with_bounds) {
    p.lb.resize(n);
    p.ub.resize(n);
  }
  // Decide which inequalities are active, over rows and bounds at random.
  const int slots = m + (with_bounds ? n : 0);
  std::vector<int> order(static_cast<size_t>(slots));
  for (int i = 0; i < slots; ++i) order[static_cast<size_t>(i)] = i;
  std::shuffle(order.begin(), order.end(), g);
  std::vector<bool> active(static_cast<size_t>(slots), false);
  for (int i = 0; i < slots && budget > 0; ++i, --budget) active[static_cast<size_t>(order[static_cast<size_t>(i)])] = true;
  for (int i = 0; i < m; ++i) {
    sides(p.A.row(i).dot(k.x), active[static_cast<size_t>(i)], p.lA[i], p.uA[i], k.y_A[i]);
    k.active += active[static_cast<size_t>(i)];
  }
  if (with_bounds)
    for (int i = 0; i < n; ++i) {
      sides(k.x[i], active[static_cast<size_t>(m + i)], p.lb[i], p.ub[i], k.y_b[i]);
      k.active += active[static_cast<size_t>(m + i)];
    }
  MatrixXd N(n, m_eq + k.active);
  int col = 0;
  for (int i = 0; i < m_eq; ++i) N.col(col++) = p.A_eq.row(i).transpose().normalized();
  for (int i = 0; i < m; ++i)
    if (active[static_cast<size_t>(i)]) N.col(col++) = p.A.row(i).transpose().normalized();
  if (with_bounds)
    for (int i = 0; i < n; ++i)
      if (active[static_cast<size_t>(m + i)]) N.col(col++) = VectorXd::Unit(n, i);
  if (N.cols() > 0) {
    const VectorXd sv = Eigen::JacobiSVD<MatrixXd>(N).singularValues();
    k.active_cond = sv[0] / sv[sv.size() - 1];
  }
  p.q = -(p.P * k.x + k.y_b);
  if (m_eq) p.q -= p.A_eq.transpose() * k.y_eq;
  if (m) p.q -= p.A.transpose() * k.y_A;
  return k;
}

// A random QP that is feasible (built around a feasible point), solution unknown.
QpProblem makeRandomQp(std::mt19937& g, int n) {
  QpProblem p;
  p.P = randomSpd(g, n, std::pow(10.0, uniform(g, 0.0, 4.0)), 1.0);
  p.q = 10.0 * randv(g, n);
  const VectorXd xf = randv(g, n);
  const int m_eq = uniformInt(g, 0, std::min(2, n - 1));
  if (m_eq) {
    p.A_eq = randn(g, m_eq, n);
    p.b_eq = p.A_eq * xf;
  }
  const int m = uniformInt(g, 0, 3 * n);
  if (m) {
    p.A = randn(g, m, n);
    const VectorXd v = p.A * xf;
    p.lA.resize(m);
    p.uA.resize(m);
    for (int i = 0; i < m; ++i) {
      p.lA[i] = coin(g, 0.3) ? -kInf : v[i] - uniform(g, 0.0, 1.0);
      p.uA[i] = coin(g, 0.3) ? kInf : v[i] + uniform(g, 0.0, 1.0);
    }
  }
  if (coin(g, 0.8)) {
    p.lb = xf.array() - VectorXd::NullaryExpr(n, [&] { return uniform(g, 0.0, 1.0); }).array();
    p.ub = xf.array() + VectorXd::NullaryExpr(n, [&] { return uniform(g, 0.0, 1.0); }).array();
  }
  return p;
}

QpProblem box1(double P, double q, double lb, double ub) {
  QpProblem p;
  p.P = MatrixXd::Constant(1, 1, P);
  p.q = VectorXd::Constant(1, q);
  p.lb = VectorXd::Constant(1, lb);
  p.ub = VectorXd::Constant(1, ub);
  return p;
}
}  // namespace

// ---- random problems -------------------------------------------------------

TEST(QpSolver, KnownSolutionsOfRandomProblems) {
  std::mt19937 g(11);
  // A tight tolerance so that constraints with a small effect are not left
  // inactive within the tolerance (their multipliers are compared).
  QpSolver solver({1000, 1e-12});
  int solved = 0;
  long drops = 0;
  int compared = 0;
  double worst_x = 0.0, worst_y = 0.0;
  for (int trial = 0; trial < 10000; ++trial) {
    const int n = uniformInt(g, 2, 30);
    const KnownQp k = makeKnownQp(g, n);
    solver.resetWarmStart();
    const QpResult& r = solver.solve(k.p);
    ASSERT_EQ(r.status, QpStatus::Optimal) << "trial " << trial << " n " << n;
    const std::string e = kktError(k.p, r);
    ASSERT_TRUE(e.empty()) << "trial " << trial << " n " << n << ": " << e;
    const double ex = (r.x - k.x).cwiseAbs().maxCoeff() / (1.0 + k.x.cwiseAbs().maxCoeff());
    const double ys = 1.0 + std::max({k.y_A.size() ? k.y_A.cwiseAbs().maxCoeff() : 0.0, k.y_b.cwiseAbs().maxCoeff(),
                                      k.y_eq.size() ? k.y_eq.cwiseAbs().maxCoeff() : 0.0});
    double ey = (r.y_bounds - k.y_b).cwiseAbs().maxCoeff();
    if (k.y_A.size()) ey = std::max(ey, (r.y_A - k.y_A).cwiseAbs().maxCoeff());
    if (k.y_eq.size()) ey = std::max(ey, (r.y_eq - k.y_eq).cwiseAbs().maxCoeff());
    ey /= ys;
    worst_x = std::max(worst_x, ex);
    ASSERT_LT(ex, 1e-6) << "trial " << trial;
    // The multipliers are as well determined as the active normals are
    // independent: y = -N^+ (P x + q) moves by |N^+| |P| |dx| for an error dx
    // in x, itself up to eps cond(N) |x|. Compared where cond(N) is moderate.
    if (k.active_cond < 1e3) {
      ASSERT_LT(ey, 1e-6) << "trial " << trial << " n " << n << " cond " << k.active_cond;
      worst_y = std::max(worst_y, ey);
      ++compared;
    }
    // iterations = adds + drops and the final active set has k.active + m_eq members
    drops += (r.iterations - k.active - int(k.y_eq.size())) / 2;
    ++solved;
  }
  EXPECT_EQ(solved, 10000);
  EXPECT_GT(drops, 100);  // partial steps with dropping are exercised
  EXPECT_GT(compared, 8000);
  char buf[96];
  std::snprintf(buf, sizeof buf, "%.3g / %.3g (%d compared)", worst_x, worst_y, compared);
  RecordProperty("worst_x_y_error", buf);
}

TEST(QpSolver, KnownSolutionsWithWeaklyActiveConstraints) {
  std::mt19937 g(12);
  QpSolver solver({1000, 1e-9});
  for (int trial = 0; trial < 2000; ++trial) {
    const int n = uniformInt(g, 2, 20);
    const KnownQp k = makeKnownQp(g, n, true);
    const QpResult& r = solver.solve(k.p);
    ASSERT_EQ(r.status, QpStatus::Optimal) << "trial " << trial;
    const std::string e = kktError(k.p, r);
    ASSERT_TRUE(e.empty()) << "trial " << trial << ": " << e;
    ASSERT_LT((r.x - k.x).cwiseAbs().maxCoeff(), 1e-6 * (1.0 + k.x.cwiseAbs().maxCoeff())) << "trial " << trial;
  }
}

TEST(QpSolver, KktOfPlainRandomProblems) {
  std::mt19937 g(13);
  QpSolver solver({1000, 1e-9});
  int with_active = 0;
  for (int trial = 0; trial < 3000; ++trial) {
    const int n = uniformInt(g, 2, 30);
    const QpProblem p = makeRandomQp(g, n);
    const QpResult& r = solver.solve(p);
    ASSERT_EQ(r.status, QpStatus::Optimal) << "trial " << trial;
    const std::string e = kktError(p, r);
    ASSERT_TRUE(e.empty()) << "trial " << trial << " n " << n << ": " << e;
    with_active += (r.y_bounds.cwiseAbs().maxCoeff() > 0.0) || (r.y_A.size() && r.y_A.cwiseAbs().maxCoeff() > 0.0);
  }
  EXPECT_GT(with_active, 2500);  // the random problems do exercise the constraints
}

// ---- analytic cases ----------------------------------------------------------

TEST(QpSolver, Unconstrained) {
  QpProblem p;
  p.P = (MatrixXd(2, 2) << 4, 1, 1, 3).finished();
  p.q = VectorXd::Constant(2, -1.0);
  QpSolver s;
  const QpResult& r = s.solve(p);
  ASSERT_EQ(r.status, QpStatus::Optimal);
  EXPECT_TRUE(r.x.isApprox(-p.P.ldlt().solve(p.q), 1e-14));
  EXPECT_EQ(r.iterations, 0);
  EXPECT_EQ(r.y_bounds.size(), 2);
  EXPECT_TRUE(r.y_bounds.isZero());
}

TEST(QpSolver, OneDimensionalBoundSigns) {
  QpSolver s;
  // min 1/2 x^2 - x = (x - 1)^2 / 2 - 1/2
  const QpResult& r1 = s.solve(box1(1.0, -1.0, -kInf, 0.5));
  ASSERT_EQ(r1.status, QpStatus::Optimal);
  EXPECT_NEAR(r1.x[0], 0.5, 1e-15);
  EXPECT_NEAR(r1.y_bounds[0], 0.5, 1e-15);  // upper side: positive
  EXPECT_NEAR(r1.objective, -0.375, 1e-15);
  const QpResult& r2 = s.solve(box1(1.0, -1.0, 2.0, 1e20));
  ASSERT_EQ(r2.status, QpStatus::Optimal);
  EXPECT_NEAR(r2.x[0], 2.0, 1e-15);
  EXPECT_NEAR(r2.y_bounds[0], -1.0, 1e-15);  // lower side: negative
  const QpResult& r3 = s.solve(box1(1.0, -1.0, -3.0, 3.0));
  EXPECT_NEAR(r3.x[0], 1.0, 1e-15);
  EXPECT_EQ(r3.y_bounds[0], 0.0);
}

TEST(QpSolver, NocedalWrightExample16_4) {
  // min (x1 - 1)^2 + (x2 - 2.5)^2 s.t. x1 - 2 x2 >= -2, -x1 - 2 x2 >= -6, -x1 + 2 x2 >= -2, x >= 0.
  // Solution (1.4, 1.7) with only the first constraint active, multiplier 0.8.
  QpProblem p;
  p.P = 2.0 * MatrixXd::Identity(2, 2);
  p.q = (VectorXd(2) << -2.0, -5.0).finished();
  p.A = (MatrixXd(3, 2) << 1, -2, -1, -2, -1, 2).finished();
  p.lA = (VectorXd(3) << -2, -6, -2).finished();
  p.uA = VectorXd::Constant(3, kInf);
  p.lb = VectorXd::Zero(2);
  QpSolver s;
  const QpResult& r = s.solve(p);
  ASSERT_EQ(r.status, QpStatus::Optimal);
  EXPECT_NEAR(r.x[0], 1.4, 1e-14);
  EXPECT_NEAR(r.x[1], 1.7, 1e-14);
  EXPECT_NEAR(r.y_A[0], -0.8, 1e-14);
  EXPECT_EQ(r.y_A[1], 0.0);
  EXPECT_EQ(r.y_A[2], 0.0);
  EXPECT_TRUE(kktError(p, r).empty()) << kktError(p, r);
}

TEST(QpSolver, EqualityOnlyMinimumNorm) {
  // min 1/2 ||x||^2 s.t. sum x = 1: x = 1/n, y_eq = -1/n.
  const int n = 5;
  QpProblem p;
  p.P = MatrixXd::Identity(n, n);
  p.q = VectorXd::Zero(n);
  p.A_eq = MatrixXd::Ones(1, n);
  p.b_eq = VectorXd::Ones(1);
  QpSolver s;
  const QpResult& r = s.solve(p);
  ASSERT_EQ(r.status, QpStatus::Optimal);
  EXPECT_TRUE(r.x.isApprox(VectorXd::Constant(n, 0.2), 1e-14));
  EXPECT_NEAR(r.y_eq[0], -0.2, 1e-14);
  EXPECT_NEAR(r.objective, 0.1, 1e-14);
}

TEST(QpSolver, RowAndBoundActiveTogether) {
  // min 1/2||x||^2 + x1 + x2 s.t. x1 + x2 >= 4, x1 >= 3: x = (3, 1), both at their lower side.
  QpProblem p;
  p.P = MatrixXd::Identity(2, 2);
  p.q = VectorXd::Ones(2);
  p.A = (MatrixXd(1, 2) << 1, 1).finished();
  p.lA = VectorXd::Constant(1, 4.0);
  p.uA = VectorXd::Constant(1, kInf);
  p.lb = (VectorXd(2) << 3.0, -kInf).finished();
  p.ub = VectorXd::Constant(2, kInf);
  QpSolver s;
  const QpResult& r = s.solve(p);
  ASSERT_EQ(r.status, QpStatus::Optimal);
  EXPECT_NEAR(r.x[0], 3.0, 1e-14);
  EXPECT_NEAR(r.x[1], 1.0, 1e-14);
  EXPECT_NEAR(r.y_A[0], -2.0, 1e-14);
  EXPECT_NEAR(r.y_bounds[0], -2.0, 1e-14);
  EXPECT_EQ(r.y_bounds[1], 0.0);
  EXPECT_EQ(r.iterations, 2);
  EXPECT_TRUE(kktError(p, r).empty());
}

TEST(QpSolver, UnboundedMarkersAreEquivalent) {
  std::mt19937 g(3);
  QpSolver s;
  for (int trial = 0; trial < 50; ++trial) {
    QpProblem p = makeRandomQp(g, 6);
    p.lb = VectorXd::Constant(6, -kInf);
    p.ub = VectorXd::Constant(6, 1e20);
    if (p.A.size()) {
      p.lA.setConstant(-1e25);
      p.uA.setConstant(kInf);
    }
    const VectorXd x1 = s.solve(p).x;
    ASSERT_EQ(s.result().status, QpStatus::Optimal);
    p.lb.resize(0);
    p.ub.resize(0);
    p.lA.resize(0);
    p.uA.resize(0);
    const QpResult& r = s.solve(p);
    ASSERT_EQ(r.status, QpStatus::Optimal);
    EXPECT_LT((r.x - x1).norm(), 1e-12 * (1 + x1.norm()));
  }
}

// ---- infeasible problems -----------------------------------------------------

TEST(QpSolver, InfeasibleBounds) {
  QpSolver s;
  EXPECT_EQ(s.solve(box1(1.0, 0.0, 1.0, 0.0)).status, QpStatus::Infeasible);
}

TEST(QpSolver, InfeasibleRowsFoundByTheIteration) {
  // x >= 1 and x <= 0 as two separate rows.
  QpProblem p;
  p.P = MatrixXd::Identity(1, 1);
  p.q = VectorXd::Constant(1, -0.5);
  p.A = MatrixXd::Ones(2, 1);
  p.lA = (VectorXd(2) << 1.0, -kInf).finished();
  p.uA = (VectorXd(2) << kInf, 0.0).finished();
  QpSolver s;
  EXPECT_EQ(s.solve(p).status, QpStatus::Infeasible);
  // x1 + x2 >= 3 with x <= 1: needs dual steps before it is detected.
  QpProblem p2;
  p2.P = MatrixXd::Identity(2, 2);
  p2.q = VectorXd::Zero(2);
  p2.A = MatrixXd::Ones(1, 2);
  p2.lA = VectorXd::Constant(1, 3.0);
  p2.uA = VectorXd::Constant(1, kInf);
  p2.ub = VectorXd::Ones(2);
  EXPECT_EQ(s.solve(p2).status, QpStatus::Infeasible);
  // feasible again when the limit allows it
  p2.lA[0] = 2.0;
  EXPECT_EQ(s.solve(p2).status, QpStatus::Optimal);
  EXPECT_TRUE(s.result().x.isApprox(VectorXd::Ones(2), 1e-14));
}

TEST(QpSolver, InconsistentEqualities) {
  QpProblem p;
  p.P = MatrixXd::Identity(3, 3);
  p.q = VectorXd::Zero(3);
  p.A_eq = (MatrixXd(2, 3) << 1, 1, 0, 2, 2, 0).finished();
  p.b_eq = (VectorXd(2) << 1.0, 3.0).finished();
  QpSolver s;
  EXPECT_EQ(s.solve(p).status, QpStatus::Infeasible);
  p.b_eq[1] = 2.0;  // now the second is the first, doubled: consistent
  ASSERT_EQ(s.solve(p).status, QpStatus::Optimal);
  EXPECT_TRUE(kktError(p, s.result()).empty());
  // equality against bounds: x1 + x2 = 5 with 0 <= x <= 2
  QpProblem p2;
  p2.P = MatrixXd::Identity(2, 2);
  p2.q = VectorXd::Zero(2);
  p2.A_eq = MatrixXd::Ones(1, 2);
  p2.b_eq = VectorXd::Constant(1, 5.0);
  p2.lb = VectorXd::Zero(2);
  p2.ub = VectorXd::Constant(2, 2.0);
  EXPECT_EQ(s.solve(p2).status, QpStatus::Infeasible);
}

TEST(QpSolver, RandomInfeasibleProblemsAreDetected) {
  // a_i'x >= 1 for i = 1..k and -(sum a_i)'x >= 1 sum to 0 >= k + 1 (Farkas).
  std::mt19937 g(21);
  QpSolver s({500, 1e-9});
  for (int trial = 0; trial < 500; ++trial) {
    const int n = uniformInt(g, 2, 20);
    const int k = uniformInt(g, 1, n);
    QpProblem p = makeRandomQp(g, n);
    const MatrixXd Ak = randn(g, k, n);
    const int m0 = p.A.size() ? int(p.A.rows()) : 0;
    MatrixXd A(m0 + k + 1, n);
    VectorXd lA(m0 + k + 1), uA(m0 + k + 1);
    if (m0) {
      A.topRows(m0) = p.A;
      lA.head(m0) = p.lA;
      uA.head(m0) = p.uA;
    }
    A.middleRows(m0, k) = Ak;
    A.row(m0 + k) = -Ak.colwise().sum();
    lA.tail(k + 1).setOnes();
    uA.tail(k + 1).setConstant(kInf);
    p.A = A;
    p.lA = lA;
    p.uA = uA;
    p.lb.resize(0);
    p.ub.resize(0);
    EXPECT_EQ(s.solve(p).status, QpStatus::Infeasible) << "trial " << trial;
  }
}

TEST(QpSolver, MaxIterationsCap) {
  // Three bounds must become active; a cap of 2 stops it.
  QpProblem p;
  p.P = MatrixXd::Identity(3, 3);
  p.q = -VectorXd::Ones(3);
  p.ub = VectorXd::Constant(3, 0.5);
  QpSolver capped({2, 1e-9});
  const QpResult& r = capped.solve(p);
  EXPECT_EQ(r.status, QpStatus::MaxIterations);
  EXPECT_EQ(r.iterations, 2);
  QpSolver s;
  EXPECT_EQ(s.solve(p).status, QpStatus::Optimal);
  EXPECT_EQ(s.result().iterations, 3);
}

// ---- degenerate and duplicated constraints -----------------------------------

TEST(QpSolver, DuplicatedRowsAndBoundsAsRows) {
  // The same row three times and bound rows duplicating bounds.
  QpProblem p;
  p.P = (MatrixXd(3, 3) << 3, 1, 0, 1, 2, 0.5, 0, 0.5, 1).finished();
  p.q = (VectorXd(3) << -4, -4, -4).finished();
  p.A = (MatrixXd(5, 3) << 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 0, 0, 0, 0, 1).finished();
  p.lA = VectorXd::Constant(5, -kInf);
  p.uA = (VectorXd(5) << 2, 2, 2, 0.25, 0.5).finished();
  p.ub = (VectorXd(3) << 0.25, kInf, 0.5).finished();
  QpSolver s;
  const QpResult& r = s.solve(p);
  ASSERT_EQ(r.status, QpStatus::Optimal);
  EXPECT_TRUE(kktError(p, r).empty()) << kktError(p, r);
  // the same problem without duplicates has the same x
  QpProblem u = p;
  u.A = p.A.topRows(1);
  u.lA = p.lA.head(1);
  u.uA = p.uA.head(1);
  QpSolver s2;
  const QpResult& r2 = s2.solve(u);
  ASSERT_EQ(r2.status, QpStatus::Optimal);
  EXPECT_LT((r.x - r2.x).norm(), 1e-12);
  // a duplicate with a tighter limit replaces the looser one
  p.uA[1] = 1.5;
  const QpResult& r3 = s.solve(p);
  ASSERT_EQ(r3.status, QpStatus::Optimal);
  EXPECT_NEAR(r3.x.sum(), 1.5, 1e-12);
  EXPECT_TRUE(kktError(p, r3).empty()) << kktError(p, r3);
}

TEST(QpSolver, DegenerateVertex) {
  // Four lines through (1, 1), all active at the optimum; the minimiser is at (1, 1).
  QpProblem p;
  p.P = MatrixXd::Identity(2, 2);
  p.q = (VectorXd(2) << -3.0, -3.0).finished();
  p.A = (MatrixXd(4, 2) << 1, 0, 0, 1, 1, 1, 1, 2).finished();
  p.lA = VectorXd::Constant(4, -kInf);
  p.uA = (VectorXd(4) << 1, 1, 2, 3).finished();
  p.ub = VectorXd::Constant(2, 1.0);
  QpSolver s;
  const QpResult& r = s.solve(p);
  ASSERT_EQ(r.status, QpStatus::Optimal);
  EXPECT_LT((r.x - VectorXd::Ones(2)).norm(), 1e-14);
  EXPECT_TRUE(kktError(p, r).empty()) << kktError(p, r);
}

TEST(QpSolver, DependentEqualitiesAndZeroRows) {
  std::mt19937 g(31);
  QpSolver s;
  for (int trial = 0; trial < 300; ++trial) {
    const int n = uniformInt(g, 3, 12);
    QpProblem p = makeRandomQp(g, n);
    // A_eq: two random rows, their sum, a copy, and a zero row with b = 0.
    const MatrixXd E = randn(g, 2, n);
    const VectorXd xf = randv(g, n);
    MatrixXd A_eq(5, n);
    A_eq << E, E.row(0) + E.row(1), E.row(1), MatrixXd::Zero(1, n);
    p.A_eq = A_eq;
    p.b_eq = A_eq * xf;
    p.b_eq[4] = 0.0;
    p.lb = xf.array() - 1.0;
    p.ub = xf.array() + 1.0;
    p.A.resize(0, 0);
    p.lA.resize(0);
    p.uA.resize(0);
    const QpResult& r = s.solve(p);
    ASSERT_EQ(r.status, QpStatus::Optimal) << "trial " << trial;
    ASSERT_TRUE(kktError(p, r).empty()) << "trial " << trial << ": " << kktError(p, r);
    p.b_eq[4] = 1e-3;  // 0'x = 1e-3
    EXPECT_EQ(s.solve(p).status, QpStatus::Infeasible);
  }
}

TEST(QpSolver, RandomProblemsWithDuplicatedConstraints) {
  std::mt19937 g(41);
  QpSolver s({1000, 1e-9});
  for (int trial = 0; trial < 1000; ++trial) {
    const int n = uniformInt(g, 2, 15);
    KnownQp k = makeKnownQp(g, n);
    QpProblem& p = k.p;
    // Append copies of the rows (scaled), and each bound again as a row.
    const int m = p.A.size() ? int(p.A.rows()) : 0;
    const int extra = m + (p.lb.size() ? n : 0);
    if (extra == 0) continue;
    MatrixXd A(m + extra, n);
    VectorXd lA(m + extra), uA(m + extra);
    if (m) {
      const double f = uniform(g, 0.5, 2.0);
      A << p.A, f * p.A, MatrixXd::Zero(extra - m, n);
      lA << p.lA, f * p.lA, VectorXd::Zero(extra - m);
      uA << p.uA, f * p.uA, VectorXd::Zero(extra - m);
    }
    if (p.lb.size()) {
      A.bottomRows(n) = MatrixXd::Identity(n, n);
      lA.tail(n) = p.lb;
      uA.tail(n) = p.ub;
    }
    p.A = A;
    p.lA = lA;
    p.uA = uA;
    const QpResult& r = s.solve(p);
    ASSERT_EQ(r.status, QpStatus::Optimal) << "trial " << trial;
    ASSERT_TRUE(kktError(p, r).empty()) << "trial " << trial << ": " << kktError(p, r);
    ASSERT_LT((r.x - k.x).cwiseAbs().maxCoeff(), 1e-6 * (1.0 + k.x.cwiseAbs().maxCoeff())) << "trial " << trial;
  }
}

// ---- warm start --------------------------------------------------------------

namespace {
void expectSameResult(const QpResult& a, const QpResult& b, int step) {
  ASSERT_EQ(a.status, b.status) << "step " << step;
  const double xs = 1.0 + b.x.cwiseAbs().maxCoeff();
  EXPECT_LT((a.x - b.x).cwiseAbs().maxCoeff(), 1e-9 * xs) << "step " << step;
  EXPECT_NEAR(a.objective, b.objective, 1e-9 * (1.0 + std::abs(b.objective))) << "step " << step;
  const double ys = 1.0 + b.y_bounds.cwiseAbs().maxCoeff() + (b.y_A.size() ? b.y_A.cwiseAbs().maxCoeff() : 0.0);
  EXPECT_LT((a.y_bounds - b.y_bounds).cwiseAbs().maxCoeff(), 1e-8 * ys) << "step " << step;
  if (b.y_A.size()) {
    EXPECT_LT((a.y_A - b.y_A).cwiseAbs().maxCoeff(), 1e-8 * ys) << "step " << step;
  }
  if (b.y_eq.size()) {
    EXPECT_LT((a.y_eq - b.y_eq).cwiseAbs().maxCoeff(), 1e-8 * (1.0 + b.y_eq.cwiseAbs().maxCoeff())) << "step " << step;
  }
}
}  // namespace

TEST(QpSolver, WarmStartEqualsColdStartOnSlowlyVaryingProblems) {
  std::mt19937 g(51);
  long warm_iters = 0, cold_iters = 0;
  int changed = 0;
  for (int seq = 0; seq < 40; ++seq) {
    const int n = uniformInt(g, 3, 20);
    QpProblem base = makeRandomQp(g, n);
    const VectorXd dq = 5.0 * randv(g, n);
    const MatrixXd dP = randn(g, n, n);
    const VectorXd dx = randv(g, n);  // the limits move with a feasible point xf + s dx
    QpSolver warm, cold;
    VectorXd prev_active;
    for (int step = 0; step < 100; ++step) {
      const double t = 0.02 * step, s = 0.3 * std::sin(2.0 * t);
      QpProblem p = base;
      p.q = base.q + std::sin(3.0 * t) * dq;
      p.P = base.P + 0.05 * std::sin(t) * (dP * dP.transpose());
      p.P = 0.5 * (p.P + p.P.transpose());
      if (p.A.size()) {
        p.lA += s * (p.A * dx);
        p.uA += s * (p.A * dx);
      }
      if (p.A_eq.size()) p.b_eq += s * (p.A_eq * dx);
      if (p.lb.size()) {
        p.lb += s * dx;
        p.ub += s * dx;
      }
      cold.resetWarmStart();
      const QpResult& rc = cold.solve(p);
      const QpResult& rw = warm.solve(p);
      ASSERT_EQ(rc.status, QpStatus::Optimal);
      expectSameResult(rw, rc, step);
      ASSERT_TRUE(kktError(p, rw).empty()) << kktError(p, rw);
      warm_iters += rw.iterations;
      cold_iters += rc.iterations;
      VectorXd active = (rw.y_bounds.array() != 0.0).cast<double>();
      if (prev_active.size() && (active - prev_active).cwiseAbs().sum() > 0) ++changed;
      prev_active = active;
    }
  }
  EXPECT_GT(changed, 20);  // the sequences do change the active set
  RecordProperty("warm_iterations", std::to_string(warm_iters));
  RecordProperty("cold_iterations", std::to_string(cold_iters));
}

TEST(QpSolver, WarmStartSurvivesStaleAndSignFlippedActiveSets) {
  // Alternate between problems whose active sets differ completely.
  std::mt19937 g(52);
  QpSolver warm, cold;
  for (int trial = 0; trial < 500; ++trial) {
    const int n = uniformInt(g, 2, 12);
    const KnownQp a = makeKnownQp(g, n);
    QpProblem b = a.p;
    b.q = -b.q;  // typically pushes to the opposite sides
    for (const QpProblem* p : std::initializer_list<const QpProblem*>{&a.p, &b, &a.p}) {
      cold.resetWarmStart();
      const QpResult& rc = cold.solve(*p);
      const QpResult& rw = warm.solve(*p);
      if (rc.status != QpStatus::Optimal) {
        EXPECT_EQ(rw.status, rc.status);
        continue;
      }
      expectSameResult(rw, rc, trial);
      ASSERT_TRUE(kktError(*p, rw).empty()) << kktError(*p, rw);
    }
  }
}

TEST(QpSolver, WarmStartAcrossDimensionChangesAndFailures) {
  std::mt19937 g(53);
  QpSolver s;
  const KnownQp a = makeKnownQp(g, 5), b = makeKnownQp(g, 8);
  ASSERT_EQ(s.solve(a.p).status, QpStatus::Optimal);
  ASSERT_EQ(s.solve(b.p).status, QpStatus::Optimal);
  EXPECT_LT((s.result().x - b.x).norm(), 1e-8 * (1 + b.x.norm()));
  ASSERT_EQ(s.solve(box1(1.0, 0.0, 1.0, 0.0)).status, QpStatus::Infeasible);
  ASSERT_EQ(s.solve(a.p).status, QpStatus::Optimal);
  EXPECT_LT((s.result().x - a.x).norm(), 1e-8 * (1 + a.x.norm()));
}

// ---- input checks ----------------------------------------------------------

TEST(QpSolver, NonConvexDetected) {
  QpSolver s;
  QpProblem p;
  p.P = (MatrixXd(2, 2) << 1, 2, 2, 1).finished();  // eigenvalues 3, -1
  p.q = VectorXd::Zero(2);
  EXPECT_EQ(s.solve(p).status, QpStatus::NonConvex);
  p.P = (MatrixXd(2, 2) << 1, 1, 1, 1).finished();  // singular
  EXPECT_EQ(s.solve(p).status, QpStatus::NonConvex);
  p.P = -MatrixXd::Identity(2, 2);
  EXPECT_EQ(s.solve(p).status, QpStatus::NonConvex);
  p.P = MatrixXd::Zero(2, 2);
  EXPECT_EQ(s.solve(p).status, QpStatus::NonConvex);
  std::mt19937 g(61);
  for (int trial = 0; trial < 200; ++trial) {
    const int n = uniformInt(g, 2, 20);
    const MatrixXd Q = Eigen::HouseholderQR<MatrixXd>(randn(g, n, n)).householderQ();
    VectorXd lambda = VectorXd::NullaryExpr(n, [&] { return std::pow(10.0, uniform(g, 0.0, 2.0)); });
    lambda[uniformInt(g, 0, n - 1)] = -uniform(g, 1e-3, 1.0);
    MatrixXd P = Q * lambda.asDiagonal() * Q.transpose();
    P = 0.5 * (P + P.transpose());
    QpProblem q;
    q.P = P;
    q.q = randv(g, n);
    ASSERT_LT(Eigen::SelfAdjointEigenSolver<MatrixXd>(P).eigenvalues()[0], 0.0);
    EXPECT_EQ(s.solve(q).status, QpStatus::NonConvex) << "trial " << trial;
  }
}

TEST(QpSolver, InvalidInputOnSizeMismatch) {
  QpSolver s;
  auto good = [] {
    QpProblem p;
    p.P = MatrixXd::Identity(3, 3);
    p.q = VectorXd::Zero(3);
    p.A_eq = MatrixXd::Ones(1, 3);
    p.b_eq = VectorXd::Ones(1);
    p.A = MatrixXd::Ones(2, 3);
    p.lA = VectorXd::Zero(2);
    p.uA = VectorXd::Ones(2);
    p.lb = -VectorXd::Ones(3);
    p.ub = VectorXd::Ones(3);
    return p;
  };
  ASSERT_EQ(s.solve(good()).status, QpStatus::Optimal);
  std::vector<std::pair<const char*, QpProblem>> bad;
  { auto p = good(); p.q = VectorXd::Zero(2); bad.emplace_back("q size", p); }
  { auto p = good(); p.P = MatrixXd::Identity(3, 2); bad.emplace_back("P not square", p); }
  { auto p = good(); p.A_eq = MatrixXd::Ones(1, 2); bad.emplace_back("A_eq cols", p); }
  { auto p = good(); p.b_eq = VectorXd::Ones(2); bad.emplace_back("b_eq size", p); }
  { auto p = good(); p.b_eq.resize(0); bad.emplace_back("b_eq missing", p); }
  { auto p = good(); p.A = MatrixXd::Ones(2, 4); bad.emplace_back("A cols", p); }
  { auto p = good(); p.lA = VectorXd::Zero(3); bad.emplace_back("lA size", p); }
  { auto p = good(); p.uA = VectorXd::Zero(1); bad.emplace_back("uA size", p); }
  { auto p = good(); p.lb = VectorXd::Zero(2); bad.emplace_back("lb size", p); }
  { auto p = good(); p.ub = VectorXd::Zero(4); bad.emplace_back("ub size", p); }
  { auto p = good(); p.A.resize(0, 0); bad.emplace_back("lA without A", p); }
  { auto p = good(); p.P(0, 1) = 0.5; bad.emplace_back("P not symmetric", p); }
  { auto p = good(); p.q[1] = std::nan(""); bad.emplace_back("q NaN", p); }
  { auto p = good(); p.lb[1] = std::nan(""); bad.emplace_back("lb NaN", p); }
  { auto p = good(); p.A(0, 0) = kInf; bad.emplace_back("A inf", p); }
  { QpProblem p; bad.emplace_back("empty", p); }
  for (const auto& [what, p] : bad) EXPECT_EQ(s.solve(p).status, QpStatus::InvalidInput) << what;
  // lA/uA may be empty (that side unbounded for every row)
  auto p = good();
  p.lA.resize(0);
  EXPECT_EQ(s.solve(p).status, QpStatus::Optimal);
}

TEST(QpSolver, StatusNames) {
  EXPECT_STREQ(toString(QpStatus::Optimal), "optimal");
  EXPECT_STREQ(toString(QpStatus::Infeasible), "infeasible");
  EXPECT_STREQ(toString(QpStatus::MaxIterations), "max_iterations");
  EXPECT_STREQ(toString(QpStatus::NonConvex), "non_convex");
  EXPECT_STREQ(toString(QpStatus::InvalidInput), "invalid_input");
}

TEST(QpSolver, NoHeapAllocationOnceSized) {
#ifndef SONOSPINE_COUNT_ALLOCS
  GTEST_SKIP() << "allocation counting needs glibc without sanitizers";
#else
  std::mt19937 g(71);
  KnownQp base;
  do base = makeKnownQp(g, 7);
  while (!(base.p.A_eq.rows() == 1 && base.p.A.size() && base.p.A.rows() == 4 && base.p.lb.size()));
  std::vector<KnownQp> qps(50, base);
  for (KnownQp& k : qps) k.p.q += 3.0 * randv(g, 7);  // same constraints, other active sets
  QpSolver s;
  s.solve(qps[0].p);  // sizes the workspace
  long total = 0;
  for (int rep = 0; rep < 3; ++rep)
    for (const KnownQp& k : qps) {
      g_allocations = 0;
      g_counting = true;
      const QpResult& r = s.solve(k.p);
      g_counting = false;
      total += g_allocations;
      ASSERT_EQ(r.status, QpStatus::Optimal);
    }
  EXPECT_EQ(total, 0);
  // the counter does count
  g_allocations = 0;
  g_counting = true;
  QpSolver other;
  other.solve(qps[0].p);
  g_counting = false;
  EXPECT_GT(g_allocations, 0);
#endif
}

// ---- iteration cap -------------------------------------------------------------

TEST(QpSolver, IterationLimitScalesWithTheProblem) {
  // min 1/2 |x|^2 - 2 sum x with x <= 1: x = 1, all 201 bounds active, so at
  // least 201 iterations; the fixed default of 200 stops short.
  const int n = 201;
  QpProblem p;
  p.P = MatrixXd::Identity(n, n);
  p.q = VectorXd::Constant(n, -2.0);
  p.ub = VectorXd::Ones(n);
  EXPECT_EQ(scaledIterationLimit(p), 10 * n);
  QpSolver fixed;
  EXPECT_EQ(fixed.solve(p).status, QpStatus::MaxIterations);
  QpSolver scaled({scaledIterationLimit(p), 1e-9});
  const QpResult& r = scaled.solve(p);
  ASSERT_EQ(r.status, QpStatus::Optimal);
  EXPECT_EQ(r.iterations, n);
  EXPECT_LT((r.x - VectorXd::Ones(n)).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_TRUE(kktError(p, r).empty());
  // Never below the fixed default; equalities and rows of A count.
  EXPECT_EQ(scaledIterationLimit(box1(1.0, 0.0, -1.0, 1.0)), 200);
  QpProblem q;
  q.P = MatrixXd::Identity(30, 30);
  q.q = VectorXd::Zero(30);
  q.A_eq = MatrixXd::Ones(2, 30);
  q.b_eq = VectorXd::Zero(2);
  q.A = MatrixXd::Ones(10, 30);
  EXPECT_EQ(scaledIterationLimit(q), 420);
}

// ---- the solver interface: QpSolver against the enumeration baseline ------------

TEST(DenseQpSolver, GoldfarbIdnaniAndEnumerationAgreeOnRandomProblems) {
  std::mt19937 g(71);
  QpSolver gi({1000, 1e-9});
  EnumerationQpSolver enumeration(8);  // every working set of these sizes: complete
  DenseQpSolver* solvers[] = {&gi, &enumeration};
  EXPECT_STREQ(gi.name(), "goldfarb-idnani");
  EXPECT_STREQ(enumeration.name(), "enumeration-full-piv-lu");
  int with_active = 0;
  for (int trial = 0; trial < 400; ++trial) {
    const int n = uniformInt(g, 2, 4);
    const QpProblem p = trial % 2 ? makeRandomQp(g, n) : makeKnownQp(g, n, trial % 4 == 0).p;
    VectorXd x[2];
    double objective[2] = {0.0, 0.0};
    for (int k = 0; k < 2; ++k) {
      DenseQpSolver& s = *solvers[k];
      s.resetWarmStart();
      const QpResult& r = s.solve(p);
      ASSERT_EQ(r.status, QpStatus::Optimal) << s.name() << " trial " << trial;
      const std::string e = kktError(p, r, 1e-7);
      ASSERT_TRUE(e.empty()) << s.name() << " trial " << trial << ": " << e;
      x[k] = r.x;
      objective[k] = r.objective;
      if (k == 1) with_active += (r.y_bounds.cwiseAbs().maxCoeff() > 0.0) || (r.y_A.size() && r.y_A.cwiseAbs().maxCoeff() > 0.0);
    }
    EXPECT_LT((x[0] - x[1]).cwiseAbs().maxCoeff(), 1e-7 * (1.0 + x[0].cwiseAbs().maxCoeff())) << "trial " << trial;
    EXPECT_NEAR(objective[0], objective[1], 1e-8 * (1.0 + std::abs(objective[0]))) << "trial " << trial;
  }
  EXPECT_GT(with_active, 250);  // most problems have active constraints
}

TEST(DenseQpSolver, BothReportInfeasibleNonConvexAndInvalidInput) {
  std::mt19937 g(72);
  QpSolver gi;
  EnumerationQpSolver enumeration(8);
  DenseQpSolver* solvers[] = {&gi, &enumeration};
  for (int trial = 0; trial < 100; ++trial) {
    // a_i'x >= 1 (i = 1..k) and -(sum a_i)'x >= 1 sum to 0 >= k + 1 (Farkas).
    const int n = uniformInt(g, 2, 4), k = uniformInt(g, 1, n);
    QpProblem p;
    p.P = randomSpd(g, n, 100.0, 1.0);
    p.q = randv(g, n);
    p.A.resize(k + 1, n);
    p.A.topRows(k) = randn(g, k, n);
    p.A.row(k) = -p.A.topRows(k).colwise().sum();
    p.lA = VectorXd::Ones(k + 1);
    for (DenseQpSolver* s : solvers) EXPECT_EQ(s->solve(p).status, QpStatus::Infeasible) << s->name() << " trial " << trial;
  }
  QpProblem indefinite;
  indefinite.P = (MatrixXd(2, 2) << 1, 2, 2, 1).finished();
  indefinite.q = VectorXd::Zero(2);
  QpProblem mismatched = box1(1.0, 0.0, -1.0, 1.0);
  mismatched.ub = VectorXd::Ones(2);
  for (DenseQpSolver* s : solvers) {
    EXPECT_EQ(s->solve(indefinite).status, QpStatus::NonConvex) << s->name();
    EXPECT_EQ(s->solve(mismatched).status, QpStatus::InvalidInput) << s->name();
  }
  // An optimum with more active constraints than the enumeration may try.
  QpProblem three;
  three.P = MatrixXd::Identity(3, 3);
  three.q = -VectorXd::Ones(3);
  three.ub = VectorXd::Constant(3, 0.5);
  EXPECT_EQ(EnumerationQpSolver(2).solve(three).status, QpStatus::MaxIterations);
  EXPECT_EQ(EnumerationQpSolver(3).solve(three).status, QpStatus::Optimal);
}
