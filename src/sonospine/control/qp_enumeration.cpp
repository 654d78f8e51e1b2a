#include "sonospine/control/qp_enumeration.hpp"

#include <Eigen/Cholesky>
#include <Eigen/LU>
#include <algorithm>
#include <cmath>

namespace sonospine::control {

namespace {
bool finiteBound(const Eigen::VectorXd& v, int i) { return v.size() > i && std::isfinite(v[i]) && std::abs(v[i]) < 1e20; }

bool allFinite(const Eigen::MatrixXd& m) { return m.size() == 0 || m.allFinite(); }

// Next combination of k out of m in lexicographic order; false after the last.
bool nextCombination(std::vector<int>& pick, int m) {
  const int k = static_cast<int>(pick.size());
  int j = k - 1;
  while (j >= 0 && pick[static_cast<std::size_t>(j)] == m - k + j) --j;
  if (j < 0) return false;
  ++pick[static_cast<std::size_t>(j)];
  for (int l = j + 1; l < k; ++l) pick[static_cast<std::size_t>(l)] = pick[static_cast<std::size_t>(l - 1)] + 1;
  return true;
}
}  // namespace

void EnumerationQpSolver::listInequalities(const QpProblem& p) {
  const int n = static_cast<int>(p.q.size());
  const int mr = p.A.size() > 0 ? static_cast<int>(p.A.rows()) : 0;
  cons_.clear();
  for (int i = 0; i < n; ++i)
    if (finiteBound(p.lb, i) || finiteBound(p.ub, i)) cons_.push_back({i, -1, finiteBound(p.lb, i), finiteBound(p.ub, i)});
  for (int r = 0; r < mr; ++r)
    if (finiteBound(p.lA, r) || finiteBound(p.uA, r)) cons_.push_back({-1, r, finiteBound(p.lA, r), finiteBound(p.uA, r)});
}

const QpResult& EnumerationQpSolver::solve(const QpProblem& p) {
  result_.status = QpStatus::InvalidInput;
  result_.iterations = 0;
  result_.objective = 0.0;
  if (!hasConsistentSizes(p) || !allFinite(p.P) || !allFinite(p.q) || !allFinite(p.A_eq) || !allFinite(p.b_eq) ||
      !allFinite(p.A)) {
    result_.status = QpStatus::InvalidInput;
    return result_;
  }
  const int n = static_cast<int>(p.q.size());
  const int me = p.A_eq.size() > 0 ? static_cast<int>(p.A_eq.rows()) : 0;
  if (llt_.compute(p.P).info() != Eigen::Success) {
    result_.status = QpStatus::NonConvex;
    return result_;
  }
  listInequalities(p);
  const int m = static_cast<int>(cons_.size());
  const int complete = std::max(0, std::min(m, n - me));
  const int kmax = std::min(complete, max_active_);
  std::vector<int> pick;
  for (int k = 0; k <= kmax; ++k) {
    pick.resize(static_cast<std::size_t>(k));
    for (int j = 0; j < k; ++j) pick[static_cast<std::size_t>(j)] = j;
    do {
      for (unsigned sides = 0; sides < (1u << k); ++sides)
        if (tryWorkingSet(p, pick, sides)) return result_;
    } while (nextCombination(pick, m));
  }
  result_.status = kmax < complete ? QpStatus::MaxIterations : QpStatus::Infeasible;
  return result_;
}

bool EnumerationQpSolver::tryWorkingSet(const QpProblem& p, const std::vector<int>& pick, unsigned sides) {
  const int n = static_cast<int>(p.q.size());
  const int me = p.A_eq.size() > 0 ? static_cast<int>(p.A_eq.rows()) : 0;
  const int k = static_cast<int>(pick.size());
  for (int j = 0; j < k; ++j) {  // side bit 1: upper; the side must exist
    const Con& c = cons_[static_cast<std::size_t>(pick[static_cast<std::size_t>(j)])];
    if (((sides >> j) & 1u) ? !c.has_hi : !c.has_lo) return false;
  }
  const int dim = n + me + k;
  Eigen::MatrixXd K = Eigen::MatrixXd::Zero(dim, dim);
  Eigen::VectorXd rhs = Eigen::VectorXd::Zero(dim);
  K.topLeftCorner(n, n) = p.P;
  rhs.head(n) = -p.q;
  if (me) {
    K.block(n, 0, me, n) = p.A_eq;
    K.block(0, n, n, me) = p.A_eq.transpose();
    rhs.segment(n, me) = p.b_eq;
  }
  for (int j = 0; j < k; ++j) {
    const Con& c = cons_[static_cast<std::size_t>(pick[static_cast<std::size_t>(j)])];
    const bool upper = (sides >> j) & 1u;
    const int r = n + me + j;
    if (c.bound >= 0) {
      K(r, c.bound) = K(c.bound, r) = 1.0;
      rhs[r] = upper ? p.ub[c.bound] : p.lb[c.bound];
    } else {
      K.block(r, 0, 1, n) = p.A.row(c.row);
      K.block(0, r, n, 1) = p.A.row(c.row).transpose();
      rhs[r] = upper ? p.uA[c.row] : p.lA[c.row];
    }
  }
  ++result_.iterations;
  const Eigen::FullPivLU<Eigen::MatrixXd> lu(K);
  if (!lu.isInvertible()) return false;
  const Eigen::VectorXd sol = lu.solve(rhs);
  const Eigen::VectorXd xs = sol.head(n);
  // Multipliers: P x + q + A_eq' y_eq + N' y = 0, y >= 0 at an upper side, <= 0 at a lower side.
  const double scale = 1.0 + p.q.cwiseAbs().maxCoeff() + p.P.cwiseAbs().maxCoeff() * (1.0 + xs.cwiseAbs().maxCoeff());
  const double ytol = 1e-9 * scale;
  for (int j = 0; j < k; ++j) {
    const double y = sol[n + me + j];
    if (((sides >> j) & 1u) ? y < -ytol : y > ytol) return false;
  }
  if (!feasibleOutside(p, pick, xs)) return false;
  writeOptimum(p, pick, sides, sol);
  return true;
}

bool EnumerationQpSolver::feasibleOutside(const QpProblem& p, const std::vector<int>& pick,
                                          const Eigen::VectorXd& x) const {
  std::vector<char> active(cons_.size(), 0);
  for (int j : pick) active[static_cast<std::size_t>(j)] = 1;
  for (std::size_t c = 0; c < cons_.size(); ++c) {
    if (active[c]) continue;
    const Con& cc = cons_[c];
    const double v = cc.bound >= 0 ? x[cc.bound] : p.A.row(cc.row).dot(x);
    const double lo = cc.bound >= 0 ? (cc.has_lo ? p.lb[cc.bound] : -1e300) : (cc.has_lo ? p.lA[cc.row] : -1e300);
    const double hi = cc.bound >= 0 ? (cc.has_hi ? p.ub[cc.bound] : 1e300) : (cc.has_hi ? p.uA[cc.row] : 1e300);
    const double tol = 1e-9 * std::max(1.0, std::max(std::abs(lo) < 1e299 ? std::abs(lo) : 0.0,
                                                     std::abs(hi) < 1e299 ? std::abs(hi) : 0.0));
    if (v < lo - tol || v > hi + tol) return false;
  }
  return true;
}

void EnumerationQpSolver::writeOptimum(const QpProblem& p, const std::vector<int>& pick, unsigned sides,
                                       const Eigen::VectorXd& sol) {
  const int n = static_cast<int>(p.q.size());
  const int me = p.A_eq.size() > 0 ? static_cast<int>(p.A_eq.rows()) : 0;
  const int mr = p.A.size() > 0 ? static_cast<int>(p.A.rows()) : 0;
  result_.status = QpStatus::Optimal;
  result_.x = sol.head(n);  // no allocation when the size is that of the previous solve
  result_.y_eq = sol.segment(n, me);
  result_.y_A.setZero(mr);
  result_.y_bounds.setZero(n);
  for (std::size_t j = 0; j < pick.size(); ++j) {
    const Con& c = cons_[static_cast<std::size_t>(pick[j])];
    // A multiplier within the tolerance of zero but of the wrong sign is zero.
    const double raw = sol[n + me + static_cast<int>(j)];
    const double y = ((sides >> j) & 1u) ? std::max(raw, 0.0) : std::min(raw, 0.0);
    if (c.bound >= 0)
      result_.y_bounds[c.bound] = y;
    else
      result_.y_A[c.row] = y;
  }
  result_.objective = result_.x.dot(0.5 * (p.P * result_.x) + p.q);
}

}  // namespace sonospine::control
