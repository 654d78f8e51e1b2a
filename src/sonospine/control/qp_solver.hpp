#pragma once
// Dense strictly convex QP solver: the dual active-set method of Goldfarb and
// Idnani (Math. Programming 27, 1983).
//
//   min 1/2 x'Px + q'x   s.t.  lb <= x <= ub,  A_eq x = b_eq,  lA <= A x <= uA
//
// The method starts at the unconstrained minimiser -P^-1 q and adds violated
// constraints one at a time, keeping x optimal for the constraints in the
// active set with non-negative multipliers; a constraint whose multiplier
// would turn negative is dropped. It keeps J = L^-T Q (P = L L', L^-1 N = Q [R; 0]
// for the active normals N) and the upper-triangular R, updated by Givens
// rotations. Equality constraints enter first and are never dropped; a
// two-sided row or bound is one constraint whose active side is remembered;
// bounds are never formed as rows (their normal is a unit vector, so J'n is a
// row of J). The solver keeps its workspace: once it has seen a problem size,
// solve() allocates nothing.
#include <Eigen/Core>
#include <cstdint>
#include <vector>

namespace sonospine::control {

enum class QpStatus { Optimal, Infeasible, MaxIterations, NonConvex, InvalidInput };

/// "optimal", "infeasible", "max_iterations", "non_convex", "invalid_input".
const char* toString(QpStatus s);

/// min 1/2 x'Px + q'x  s.t.  lb <= x <= ub,  A_eq x = b_eq,  lA <= A x <= uA.
/// Empty matrices/vectors mean "no such constraint"; a bound with |v| >= 1e20 or +-inf means unbounded.
/// P must be symmetric positive definite (n x n, n = q.size()); A_eq is m_eq x n
/// with b_eq of m_eq entries; A is m x n, and lA, uA have m entries each (an
/// empty lA or uA means that side is unbounded for every row); lb, ub have n
/// entries or none.
struct QpProblem {
  Eigen::MatrixXd P;
  Eigen::VectorXd q;
  Eigen::MatrixXd A_eq;
  Eigen::VectorXd b_eq;
  Eigen::MatrixXd A;
  Eigen::VectorXd lA, uA;
  Eigen::VectorXd lb, ub;
};

/// max_iterations caps the number of active-set changes of one solve (the
/// controller's QPs take a handful; scaledIterationLimit() gives a cap that
/// grows with the problem, as `sonospine qp` uses by default).
/// A constraint counts as violated when it is off by more than
/// feasibility_tol * max(1, |bound|).
struct QpSettings {
  int max_iterations = 200;
  double feasibility_tol = 1e-9;
};

/// max(200, 10 (n + m_eq + m)) for n variables (each with its bounds), m_eq
/// equalities and m rows of A. Every iteration adds or drops one constraint,
/// so a solve that ends with k active constraints takes at least k; the
/// factor 10 leaves room for the constraints that enter and leave again.
int scaledIterationLimit(const QpProblem& p);

/// True when the sizes of p are as QpProblem documents (n >= 1).
bool hasConsistentSizes(const QpProblem& p);

/// Multipliers satisfy P x + q + A_eq' y_eq + A' y_A + y_bounds = 0 at the
/// optimum, with y_A, y_bounds > 0 at an active upper side, < 0 at an active
/// lower side and 0 for inactive constraints. y_bounds always has n entries.
struct QpResult {
  QpStatus status = QpStatus::InvalidInput;
  Eigen::VectorXd x;           ///< primal solution (valid when Optimal)
  double objective = 0.0;
  int iterations = 0;          ///< active-set changes (constraints added plus constraints dropped)
  Eigen::VectorXd y_eq, y_A, y_bounds;  ///< Lagrange multipliers (sign: y_A/y_bounds > 0 at the upper side, < 0 at the lower side)
};

/// A dense QP solver the benchmark and the tests can swap: QpSolver (the
/// controller's) and EnumerationQpSolver (qp_enumeration.hpp, the reference
/// baseline) implement it. Both fill the same QpResult.
class DenseQpSolver {
 public:
  virtual ~DenseQpSolver() = default;
  /// Solves p; the result stays valid until the next solve.
  virtual const QpResult& solve(const QpProblem& p) = 0;
  /// Forgets what the previous solve left for the next one (no-op without a warm start).
  virtual void resetWarmStart() = 0;
  /// The method, for tables ("goldfarb-idnani", ...).
  virtual const char* name() const = 0;
};

class QpSolver final : public DenseQpSolver {  // owns its workspace; reuse for warm start
 public:
  explicit QpSolver(QpSettings s = {});

  /// Solves; warm-starts from the previous solve's active set when the dimensions match.
  const QpResult& solve(const QpProblem& p) override;

  /// Forgets the active set of the previous solve (the next solve starts cold).
  void resetWarmStart() override;
  const char* name() const override { return "goldfarb-idnani"; }

  const QpSettings& settings() const { return settings_; }
  const QpResult& result() const { return result_; }

 private:
  // A constraint's global index: [0, m_eq) equalities, [m_eq, m_eq + m) rows
  // of A, [m_eq + m, m_eq + m + n) bounds. side +1: the lower side (normal +a),
  // -1: the upper side (normal -a); equalities use +1.
  struct Active {
    int index;
    int side;
  };

  bool validate(const QpProblem& p);
  void resize(int n, int m_eq, int m);
  void load(const QpProblem& p);
  bool factorise(const QpProblem& p);
  QpStatus run();

  // d = J' n for constraint (c, side); returns ||d||^2.
  double computeD(int c, int side);
  // Rotates d[q..n) onto d[q] (applying the rotations to J); returns |d[q]|.
  double rotateD();
  // Solves R r = d[0..q).
  void solveR();
  void addActive(int c, int side, double u);
  void dropActive(int k);
  // Value of n'x - b for constraint (c, side) at x_.
  double slack(int c, int side) const;
  // x and u from scratch for the current active set (x = x0 + J1 R^-T rhs).
  void recomputeFromActiveSet();
  void writeResult(QpStatus status);

  QpSettings settings_;
  QpResult result_;

  int n_ = -1, m_eq_ = -1, m_ = -1;
  int nq_ = 0;      // active constraints
  int nq_eq_ = 0;   // of which equalities (the first nq_eq_)

  Eigen::MatrixXd L_;   // Cholesky factor (lower)
  Eigen::MatrixXd J_;   // L^-T Q
  Eigen::MatrixXd R_;   // upper triangular, first nq_ columns used
  Eigen::MatrixXd NT_;  // rows of A_eq and A as columns, n x (m_eq + m)
  Eigen::VectorXd lo_, hi_;    // lower/upper values of all m_eq + m + n constraints (+-inf when unbounded)
  Eigen::VectorXd tol_lo_, tol_hi_;  // violation thresholds per side
  Eigen::VectorXd inv_norm_;   // 1 / ||row|| for ranking violations
  Eigen::VectorXd x_, x0_, d_, r_, u_, rhs_, w_;
  std::vector<Active> act_;
  std::vector<std::int8_t> state_;  // 0 inactive, +1 / -1 active side, 2 skipped (dependent equality)
  std::vector<Active> warm_;        // inequality part of the last optimal active set
  int warm_count_ = 0;
  bool warm_valid_ = false;
};

}  // namespace sonospine::control
