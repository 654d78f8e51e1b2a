// Goldfarb-Idnani dual active-set method; see qp_solver.hpp for the problem
// and docs of the factorisation. Notation follows the paper: a constraint is
// n'x >= b (the upper side of a two-sided row is -a'x >= -u), the active set
// has q constraints with normals N (n x q) and multipliers u >= 0 (free for
// equalities), and  P x + q = N u  holds at every iterate.
#include "sonospine/control/qp_solver.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace sonospine::control {

namespace {
constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kUnbounded = 1e20;
// A new normal is linearly dependent on the active ones when the part of
// L^-1 n outside their span is below this fraction of ||L^-1 n||.
constexpr double kDependencyTol = 1e-10;
// Entries of r = R^-1 d below this fraction of max |r| count as zero when
// choosing the constraint to drop.
constexpr double kDropTol = 1e-12;
// P counts as positive definite when every Cholesky pivot exceeds this
// fraction of the largest diagonal entry.
constexpr double kPivotTol = 1e-13;
// Allowed asymmetry |P_ij - P_ji| relative to max |P_ij|.
constexpr double kSymmetryTol = 1e-10;

template <typename Dense>
bool allFinite(const Dense& m) {  // by reference: no temporary copies
  const double* v = m.data();
  for (Eigen::Index i = 0; i < m.size(); ++i)
    if (!std::isfinite(v[i])) return false;
  return true;
}
bool anyNaN(const Eigen::VectorXd& v) {
  for (Eigen::Index i = 0; i < v.size(); ++i)
    if (std::isnan(v[i])) return true;
  return false;
}
double lowerValue(double v) { return (v <= -kUnbounded || v >= kUnbounded) ? -kInf : v; }
double upperValue(double v) { return (v <= -kUnbounded || v >= kUnbounded) ? kInf : v; }

// Givens rotation (a, b) -> (rho, 0): [c s; -s c] [a; b] = [rho; 0].
inline void givens(double a, double b, double& c, double& s, double& rho) {
  rho = std::sqrt(a * a + b * b);
  c = a / rho;
  s = b / rho;
}
// Columns (x, y) of length n -> (c x + s y, -s x + c y).
inline void rotateColumns(double* x, double* y, int n, double c, double s) {
  for (int i = 0; i < n; ++i) {
    const double xi = x[i], yi = y[i];
    x[i] = c * xi + s * yi;
    y[i] = c * yi - s * xi;
  }
}
inline double dot(const double* a, const double* b, int n) {
  double s = 0.0;
  for (int i = 0; i < n; ++i) s += a[i] * b[i];
  return s;
}
}  // namespace

const char* toString(QpStatus s) {
  switch (s) {
    case QpStatus::Optimal: return "optimal";
    case QpStatus::Infeasible: return "infeasible";
    case QpStatus::MaxIterations: return "max_iterations";
    case QpStatus::NonConvex: return "non_convex";
    case QpStatus::InvalidInput: return "invalid_input";
  }
  return "invalid_input";
}

QpSolver::QpSolver(QpSettings s) : settings_(s) {}

void QpSolver::resetWarmStart() {
  warm_valid_ = false;
  warm_count_ = 0;
}

bool hasConsistentSizes(const QpProblem& p) {
  const Eigen::Index n = p.q.size();
  if (n < 1 || p.P.rows() != n || p.P.cols() != n) return false;
  const Eigen::Index m_eq = p.A_eq.size() > 0 ? p.A_eq.rows() : 0;
  if (m_eq > 0 && p.A_eq.cols() != n) return false;
  if (p.b_eq.size() != m_eq) return false;
  const Eigen::Index m = p.A.size() > 0 ? p.A.rows() : 0;
  if (m > 0 && p.A.cols() != n) return false;
  if ((p.lA.size() != 0 && p.lA.size() != m) || (p.uA.size() != 0 && p.uA.size() != m)) return false;
  return (p.lb.size() == 0 || p.lb.size() == n) && (p.ub.size() == 0 || p.ub.size() == n);
}

int scaledIterationLimit(const QpProblem& p) {
  const Eigen::Index n = p.q.size();
  const Eigen::Index m_eq = p.A_eq.size() > 0 ? p.A_eq.rows() : 0;
  const Eigen::Index m = p.A.size() > 0 ? p.A.rows() : 0;
  const Eigen::Index limit = 10 * (n + m_eq + m);
  return static_cast<int>(std::clamp<Eigen::Index>(limit, 200, std::numeric_limits<int>::max()));
}

bool QpSolver::validate(const QpProblem& p) {
  if (!hasConsistentSizes(p)) return false;
  const Eigen::Index n = p.q.size();
  const Eigen::Index m_eq = p.A_eq.size() > 0 ? p.A_eq.rows() : 0;
  const Eigen::Index m = p.A.size() > 0 ? p.A.rows() : 0;
  if (!allFinite(p.P) || !allFinite(p.q) || !allFinite(p.A_eq) || !allFinite(p.b_eq) || !allFinite(p.A)) return false;
  if (anyNaN(p.lA) || anyNaN(p.uA) || anyNaN(p.lb) || anyNaN(p.ub)) return false;
  const double scale = p.P.cwiseAbs().maxCoeff();
  for (Eigen::Index j = 0; j < n; ++j)
    for (Eigen::Index i = j + 1; i < n; ++i)
      if (std::abs(p.P(i, j) - p.P(j, i)) > kSymmetryTol * scale) return false;
  resize(static_cast<int>(n), static_cast<int>(m_eq), static_cast<int>(m));
  return true;
}

void QpSolver::resize(int n, int m_eq, int m) {
  if (n == n_ && m_eq == m_eq_ && m == m_) return;
  n_ = n;
  m_eq_ = m_eq;
  m_ = m;
  const int mc = m_eq + m + n;
  L_.setZero(n, n);
  J_.setZero(n, n);
  R_.setZero(n, n);
  NT_.setZero(n, m_eq + m);
  lo_.setZero(mc);
  hi_.setZero(mc);
  tol_lo_.setZero(mc);
  tol_hi_.setZero(mc);
  inv_norm_.setOnes(mc);
  x_.setZero(n);
  x0_.setZero(n);
  d_.setZero(n);
  r_.setZero(n);
  u_.setZero(n);
  rhs_.setZero(n);
  w_.setZero(n);
  act_.assign(static_cast<size_t>(n), Active{0, 0});
  state_.assign(static_cast<size_t>(mc), 0);
  warm_.assign(static_cast<size_t>(n), Active{0, 0});
  result_.x.setZero(n);
  result_.y_eq.setZero(m_eq);
  result_.y_A.setZero(m);
  result_.y_bounds.setZero(n);
  resetWarmStart();
}

void QpSolver::load(const QpProblem& p) {
  const int n = n_, me = m_eq_, m = m_;
  const double tol = settings_.feasibility_tol;
  auto thresholds = [&](int c) {
    tol_lo_[c] = std::isfinite(lo_[c]) ? tol * std::max(1.0, std::abs(lo_[c])) : 0.0;
    tol_hi_[c] = std::isfinite(hi_[c]) ? tol * std::max(1.0, std::abs(hi_[c])) : 0.0;
  };
  for (int c = 0; c < me; ++c) {
    double s = 0.0;
    for (int j = 0; j < n; ++j) {
      const double v = p.A_eq(c, j);
      NT_(j, c) = v;
      s += v * v;
    }
    inv_norm_[c] = s > 0.0 ? 1.0 / std::sqrt(s) : 1.0;
    lo_[c] = hi_[c] = p.b_eq[c];
    thresholds(c);
  }
  for (int i = 0; i < m; ++i) {
    const int c = me + i;
    double s = 0.0;
    for (int j = 0; j < n; ++j) {
      const double v = p.A(i, j);
      NT_(j, c) = v;
      s += v * v;
    }
    inv_norm_[c] = s > 0.0 ? 1.0 / std::sqrt(s) : 1.0;
    lo_[c] = p.lA.size() ? lowerValue(p.lA[i]) : -kInf;
    hi_[c] = p.uA.size() ? upperValue(p.uA[i]) : kInf;
    thresholds(c);
  }
  for (int i = 0; i < n; ++i) {
    const int c = me + m + i;
    lo_[c] = p.lb.size() ? lowerValue(p.lb[i]) : -kInf;
    hi_[c] = p.ub.size() ? upperValue(p.ub[i]) : kInf;
    thresholds(c);
  }
}

bool QpSolver::factorise(const QpProblem& p) {
  const int n = n_;
  double* L = L_.data();
  double dmax = 0.0;
  for (int j = 0; j < n; ++j) {
    dmax = std::max(dmax, p.P(j, j));
    for (int i = j; i < n; ++i) L[i + j * n] = p.P(i, j);
  }
  if (!(dmax > 0.0)) return false;
  const double pivot_min = kPivotTol * dmax;
  // Right-looking Cholesky on the lower triangle, column operations only.
  for (int j = 0; j < n; ++j) {
    double* cj = L + j * n;
    if (!(cj[j] > pivot_min)) return false;
    const double ljj = std::sqrt(cj[j]);
    cj[j] = ljj;
    const double inv = 1.0 / ljj;
    for (int i = j + 1; i < n; ++i) cj[i] *= inv;
    for (int k = j + 1; k < n; ++k) {
      double* ck = L + k * n;
      const double f = cj[k];
      for (int i = k; i < n; ++i) ck[i] -= f * cj[i];
    }
  }
  // J = L^-T (upper triangular): column j solves L' J_j = e_j.
  double* J = J_.data();
  for (int j = 0; j < n; ++j) {
    double* col = J + j * n;
    for (int i = j + 1; i < n; ++i) col[i] = 0.0;
    col[j] = 1.0 / L[j + j * n];
    for (int i = j - 1; i >= 0; --i) {
      const double* li = L + i * n;  // column i of L holds row i of L'
      double s = 0.0;
      for (int k = i + 1; k <= j; ++k) s += li[k] * col[k];
      col[i] = -s / li[i];
    }
  }
  // x0 = -P^-1 q = -J (J' q).
  double* x0 = x0_.data();
  for (int i = 0; i < n; ++i) x0[i] = 0.0;
  for (int j = 0; j < n; ++j) {
    const double* col = J + j * n;
    double t = 0.0;
    for (int i = 0; i <= j; ++i) t += col[i] * p.q[i];
    for (int i = 0; i <= j; ++i) x0[i] -= col[i] * t;
  }
  return true;
}

double QpSolver::computeD(int c, int side) {
  const int n = n_;
  const double* J = J_.data();
  double* d = d_.data();
  double s2 = 0.0;
  const double sg = static_cast<double>(side);
  if (c < m_eq_ + m_) {
    const double* a = NT_.data() + static_cast<Eigen::Index>(c) * n;
    for (int j = 0; j < n; ++j) {
      const double v = sg * dot(J + j * n, a, n);
      d[j] = v;
      s2 += v * v;
    }
  } else {
    const int i = c - m_eq_ - m_;
    for (int j = 0; j < n; ++j) {
      const double v = sg * J[i + j * n];  // the bound's normal is +-e_i: d is a row of J
      d[j] = v;
      s2 += v * v;
    }
  }
  return s2;
}

double QpSolver::rotateD() {
  const int n = n_;
  double* d = d_.data();
  double* J = J_.data();
  for (int j = n - 1; j > nq_; --j) {
    if (d[j] == 0.0) continue;
    double c, s, rho;
    givens(d[j - 1], d[j], c, s, rho);
    d[j - 1] = rho;
    d[j] = 0.0;
    rotateColumns(J + (j - 1) * n, J + j * n, n, c, s);
  }
  return d[nq_];
}

void QpSolver::solveR() {
  const int n = n_;
  const double* R = R_.data();
  double* r = r_.data();
  for (int i = 0; i < nq_; ++i) r[i] = d_[i];
  for (int k = nq_ - 1; k >= 0; --k) {
    const double* ck = R + k * n;
    const double v = r[k] / ck[k];
    r[k] = v;
    for (int i = 0; i < k; ++i) r[i] -= v * ck[i];
  }
}

void QpSolver::addActive(int c, int side, double u) {
  double* col = R_.data() + static_cast<Eigen::Index>(nq_) * n_;
  for (int i = 0; i <= nq_; ++i) col[i] = d_[i];
  act_[static_cast<size_t>(nq_)] = Active{c, side};
  u_[nq_] = u;
  state_[static_cast<size_t>(c)] = static_cast<std::int8_t>(side);
  ++nq_;
}

void QpSolver::dropActive(int k) {
  const int n = n_;
  double* R = R_.data();
  double* J = J_.data();
  state_[static_cast<size_t>(act_[static_cast<size_t>(k)].index)] = 0;
  for (int j = k; j + 1 < nq_; ++j) {
    const double* src = R + (j + 1) * n;
    double* dst = R + j * n;
    for (int i = 0; i <= j + 1; ++i) dst[i] = src[i];
    act_[static_cast<size_t>(j)] = act_[static_cast<size_t>(j + 1)];
    u_[j] = u_[j + 1];
  }
  --nq_;
  // R is now upper Hessenberg from column k: restore it with rotations of
  // rows (j, j+1), applied to columns (j, j+1) of J.
  for (int j = k; j < nq_; ++j) {
    double* cj = R + j * n;
    const double b = cj[j + 1];
    if (b == 0.0) continue;
    double c, s, rho;
    givens(cj[j], b, c, s, rho);
    cj[j] = rho;
    cj[j + 1] = 0.0;
    for (int l = j + 1; l < nq_; ++l) {
      double* cl = R + l * n;
      const double t1 = cl[j], t2 = cl[j + 1];
      cl[j] = c * t1 + s * t2;
      cl[j + 1] = c * t2 - s * t1;
    }
    rotateColumns(J + j * n, J + (j + 1) * n, n, c, s);
  }
}

double QpSolver::slack(int c, int side) const {
  double v;
  if (c < m_eq_ + m_)
    v = dot(NT_.data() + static_cast<Eigen::Index>(c) * n_, x_.data(), n_);
  else
    v = x_[c - m_eq_ - m_];
  return side > 0 ? v - lo_[c] : hi_[c] - v;
}

void QpSolver::recomputeFromActiveSet() {
  // With x = x0 + J1 w: the active constraints hold when R'w = b - N'x0, and
  // P x + q = N u gives u = R^-1 w.
  const int n = n_, q = nq_;
  const double* R = R_.data();
  const double* J = J_.data();
  double* w = w_.data();
  for (int j = 0; j < q; ++j) {
    const Active a = act_[static_cast<size_t>(j)];
    double nx0;
    if (a.index < m_eq_ + m_)
      nx0 = dot(NT_.data() + static_cast<Eigen::Index>(a.index) * n, x0_.data(), n);
    else
      nx0 = x0_[a.index - m_eq_ - m_];
    const double b = a.side > 0 ? lo_[a.index] : -hi_[a.index];
    rhs_[j] = b - a.side * nx0;
  }
  for (int i = 0; i < q; ++i) {
    const double* ci = R + i * n;
    w[i] = (rhs_[i] - dot(ci, w, i)) / ci[i];
  }
  for (int i = 0; i < n; ++i) x_[i] = x0_[i];
  for (int j = 0; j < q; ++j) {
    const double* cj = J + j * n;
    const double wj = w[j];
    for (int i = 0; i < n; ++i) x_[i] += wj * cj[i];
  }
  for (int j = 0; j < q; ++j) {
    const Active a = act_[static_cast<size_t>(j)];
    if (a.index >= m_eq_ + m_) x_[a.index - m_eq_ - m_] = a.side > 0 ? lo_[a.index] : hi_[a.index];
  }
  for (int i = 0; i < q; ++i) u_[i] = w[i];
  for (int k = q - 1; k >= 0; --k) {
    const double* ck = R + k * n;
    const double v = u_[k] / ck[k];
    u_[k] = v;
    for (int i = 0; i < k; ++i) u_[i] -= v * ck[i];
  }
}

QpStatus QpSolver::run() {
  const int n = n_, me = m_eq_, mg = m_eq_ + m_, mc = m_eq_ + m_ + n_;
  std::fill(state_.begin(), state_.end(), std::int8_t{0});
  nq_ = 0;
  nq_eq_ = 0;
  int& it = result_.iterations;
  it = 0;
  const int max_it = settings_.max_iterations;

  for (int c = me; c < mc; ++c)
    if (lo_[c] - hi_[c] > std::max(tol_lo_[c], tol_hi_[c])) return QpStatus::Infeasible;

  // Equalities first (never dropped); a dependent one is checked afterwards.
  bool skipped_eq = false;
  for (int c = 0; c < me; ++c) {
    const double dn2 = computeD(c, 1);
    const double dq = nq_ < n ? std::abs(rotateD()) : 0.0;
    if (nq_ < n && dq > kDependencyTol * std::sqrt(dn2)) {
      addActive(c, 1, 0.0);
      ++nq_eq_;
      ++it;
    } else {
      state_[static_cast<size_t>(c)] = 2;
      skipped_eq = true;
    }
  }
  // Warm start: the previous active set, in order, as if equalities; then
  // constraints whose multiplier has the wrong sign leave until the pair is
  // dual feasible, which is where the dual method may start.
  bool warmed = false;
  if (warm_valid_) {
    for (int w = 0; w < warm_count_ && nq_ < n; ++w) {
      const Active a = warm_[static_cast<size_t>(w)];
      if (state_[static_cast<size_t>(a.index)] != 0) continue;
      if (!std::isfinite(a.side > 0 ? lo_[a.index] : hi_[a.index])) continue;
      const double dn2 = computeD(a.index, a.side);
      const double dq = std::abs(rotateD());
      if (dq <= kDependencyTol * std::sqrt(dn2)) continue;
      addActive(a.index, a.side, 0.0);
      ++it;
      warmed = true;
    }
  }
  if (nq_ > 0) {
    recomputeFromActiveSet();
  } else {
    for (int i = 0; i < n; ++i) x_[i] = x0_[i];
  }
  if (skipped_eq) {
    for (int c = 0; c < me; ++c) {
      if (state_[static_cast<size_t>(c)] != 2) continue;
      const double s = slack(c, 1);
      if (s < -tol_lo_[c] || s > tol_hi_[c]) return QpStatus::Infeasible;
    }
  }
  if (warmed) {
    for (;;) {
      int k = -1;
      double umin = 0.0;
      for (int j = nq_eq_; j < nq_; ++j)
        if (u_[j] < umin) {
          umin = u_[j];
          k = j;
        }
      if (k < 0) break;
      if (it >= max_it) return QpStatus::MaxIterations;
      dropActive(k);
      ++it;
      recomputeFromActiveSet();
    }
  }

  const double* NT = NT_.data();
  double* x = x_.data();
  for (;;) {
    // Step 1: the most violated constraint (distance to its boundary).
    int p = -1, ps = 0;
    double best = 0.0, sp = 0.0;
    for (int c = me; c < mg; ++c) {
      if (state_[static_cast<size_t>(c)] != 0) continue;
      const double v = dot(NT + static_cast<Eigen::Index>(c) * n, x, n);
      const double lo = v - lo_[c], hi = hi_[c] - v;
      if (lo < -tol_lo_[c]) {
        const double viol = -lo * inv_norm_[c];
        if (viol > best) { best = viol; p = c; ps = 1; sp = lo; }
      } else if (hi < -tol_hi_[c]) {
        const double viol = -hi * inv_norm_[c];
        if (viol > best) { best = viol; p = c; ps = -1; sp = hi; }
      }
    }
    for (int i = 0; i < n; ++i) {
      const int c = mg + i;
      if (state_[static_cast<size_t>(c)] != 0) continue;
      const double lo = x[i] - lo_[c], hi = hi_[c] - x[i];
      if (lo < -tol_lo_[c]) {
        if (-lo > best) { best = -lo; p = c; ps = 1; sp = lo; }
      } else if (hi < -tol_hi_[c]) {
        if (-hi > best) { best = -hi; p = c; ps = -1; sp = hi; }
      }
    }
    if (p < 0) return QpStatus::Optimal;

    // Step 2: move towards satisfying p, dropping constraints whose
    // multiplier reaches zero on the way.
    double up = 0.0;
    for (;;) {
      if (it >= max_it) return QpStatus::MaxIterations;
      const double dn2 = computeD(p, ps);
      double dq = 0.0;
      bool dependent = true;
      if (nq_ < n) {
        dq = rotateD();
        dependent = std::abs(dq) <= kDependencyTol * std::sqrt(dn2);
      }
      solveR();
      double rmax = 0.0;
      for (int j = 0; j < nq_; ++j) rmax = std::max(rmax, std::abs(r_[j]));
      const double rthr = kDropTol * rmax;
      double t1 = kInf;
      int k = -1;
      for (int j = nq_eq_; j < nq_; ++j) {
        if (r_[j] > rthr) {
          const double ratio = u_[j] / r_[j];
          if (ratio < t1) { t1 = ratio; k = j; }
        }
      }
      const double t2 = dependent ? kInf : -sp / (dq * dq);
      const double t = std::min(t1, t2);
      if (!(t < kInf)) return QpStatus::Infeasible;  // no primal or dual step exists

      for (int j = 0; j < nq_eq_; ++j) u_[j] -= t * r_[j];
      for (int j = nq_eq_; j < nq_; ++j) u_[j] = std::max(0.0, u_[j] - t * r_[j]);
      up += t;
      if (!dependent) {
        const double* z = J_.data() + static_cast<Eigen::Index>(nq_) * n;  // z = dq * J_q
        const double f = t * dq;
        for (int i = 0; i < n; ++i) x[i] += f * z[i];
      }
      if (t2 <= t1) {  // full step: p becomes active
        if (p >= mg) x[p - mg] = ps > 0 ? lo_[p] : hi_[p];  // an active bound holds exactly
        addActive(p, ps, up);
        ++it;
        break;
      }
      u_[k] = 0.0;  // partial step: k leaves
      dropActive(k);
      ++it;
      if (!dependent) sp = slack(p, ps);
    }
  }
}

void QpSolver::writeResult(QpStatus status) {
  result_.status = status;
  result_.x = x_;
  result_.y_eq.setZero();
  result_.y_A.setZero();
  result_.y_bounds.setZero();
  for (int j = 0; j < nq_; ++j) {
    const Active a = act_[static_cast<size_t>(j)];
    // P x + q = N u with normals side * a: y = -side * u.
    const double y = -a.side * u_[j];
    if (a.index < m_eq_)
      result_.y_eq[a.index] = y;
    else if (a.index < m_eq_ + m_)
      result_.y_A[a.index - m_eq_] = y;
    else
      result_.y_bounds[a.index - m_eq_ - m_] = y;
  }
  if (status == QpStatus::Optimal) {
    warm_count_ = nq_ - nq_eq_;
    for (int j = 0; j < warm_count_; ++j) warm_[static_cast<size_t>(j)] = act_[static_cast<size_t>(nq_eq_ + j)];
    warm_valid_ = true;
  } else {
    resetWarmStart();
  }
}

const QpResult& QpSolver::solve(const QpProblem& p) {
  result_.iterations = 0;
  result_.objective = 0.0;
  if (!validate(p)) {
    result_.status = QpStatus::InvalidInput;
    resetWarmStart();
    return result_;
  }
  load(p);
  if (!factorise(p)) {
    nq_ = 0;
    x_.setZero();
    writeResult(QpStatus::NonConvex);
    return result_;
  }
  const QpStatus status = run();
  writeResult(status);
  // objective = 1/2 x'Px + q'x
  const int n = n_;
  double obj = 0.0;
  for (int j = 0; j < n; ++j) {
    const double* pj = p.P.data() + static_cast<Eigen::Index>(j) * n;
    obj += x_[j] * (0.5 * dot(pj, x_.data(), n) + p.q[j]);
  }
  result_.objective = obj;
  return result_;
}

}  // namespace sonospine::control
