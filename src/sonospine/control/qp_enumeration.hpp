#pragma once
// Reference QP solver by enumeration, the baseline of `sonospine bench` and the
// second implementation the tests hold QpSolver against.
//
// For a strictly convex QP the optimum is the solution of the KKT system of
// some working set of inequality constraints (bounds and rows of A, each at
// one side) that is feasible and has multipliers of the right sign. The
// solver tries working sets smallest first, solving each KKT system from
// scratch with Eigen's full-pivot LU, and returns the first that qualifies.
// The cost grows combinatorially with the number of constraints; it is meant
// for the controller's small QPs and for tests. It allocates on every solve
// and has no warm start. The equalities must be linearly independent (a
// dependent set leaves every KKT system singular: reported infeasible).
#include <Eigen/Cholesky>
#include <vector>

#include "sonospine/control/qp_solver.hpp"

namespace sonospine::control {

class EnumerationQpSolver final : public DenseQpSolver {
 public:
  /// Working sets of up to max_active inequality constraints are tried; an
  /// optimum with more active ones is reported as max_iterations.
  explicit EnumerationQpSolver(int max_active = 4) : max_active_(max_active) {}

  /// Status optimal, infeasible (every working set tried), max_iterations
  /// (the optimum needs more than max_active), non_convex (P not positive
  /// definite) or invalid_input. iterations counts the KKT systems solved.
  const QpResult& solve(const QpProblem& p) override;
  void resetWarmStart() override {}
  const char* name() const override { return "enumeration-full-piv-lu"; }
  const QpResult& result() const { return result_; }

 private:
  struct Con {
    int bound;  // variable index, or -1
    int row;    // row of A, or -1
    bool has_lo, has_hi;
  };

  void listInequalities(const QpProblem& p);
  bool tryWorkingSet(const QpProblem& p, const std::vector<int>& pick, unsigned sides);
  bool feasibleOutside(const QpProblem& p, const std::vector<int>& pick, const Eigen::VectorXd& x) const;
  void writeOptimum(const QpProblem& p, const std::vector<int>& pick, unsigned sides, const Eigen::VectorXd& sol);

  int max_active_;
  std::vector<Con> cons_;
  Eigen::LLT<Eigen::MatrixXd> llt_;  // the convexity check, reused
  QpResult result_;
};

}  // namespace sonospine::control
