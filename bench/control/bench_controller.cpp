// One whole control step (model update + outer loop + QP build + solve) at
// states along a contact trajectory, with baselines in the same run: the
// model update alone, and the same step with the QP solved by a dense
// KKT solve of its equality-constrained form (no inequality handling).
#include <benchmark/benchmark.h>

#include <Eigen/Dense>
#include <random>

#include "sonospine/control/controller.hpp"

using namespace sonospine;

namespace {
const robot::RobotModel& model() {
  static const robot::RobotModel m = robot::RobotModel::load(robot::defaultRobotModelPath());
  return m;
}
std::vector<robot::RobotState> states() {
  std::mt19937 g(9);
  std::normal_distribution<double> n(0.0, 0.02);
  std::vector<robot::RobotState> s(512);
  for (auto& x : s) {
    x.q << n(g), -0.2 + n(g), -0.7 + n(g), n(g), 0.9 + n(g), n(g);
    for (int i = 0; i < robot::kDof; ++i) x.qd[i] = 0.5 * n(g);
  }
  return s;
}
control::TaskReferences reference() {
  robot::RobotWorkspace ws(model());
  robot::RobotTerms t;
  robot::RobotState s;
  s.q << 0, -0.2, -0.7, 0, 0.9, 0;
  robot::updateRobotTerms(model(), s, ws, t);
  control::TaskReferences r;
  r.q = s.q;
  r.p = t.p_E;
  r.R = t.R_E;
  r.pd = Eigen::Vector3d(0, 0.003, 0);
  r.force_N = 10.0;
  return r;
}
}  // namespace

static void BM_ControlStep(benchmark::State& st) {
  control::ControllerConfig cfg;
  cfg.qp.weights = control::TaskWeights::human();
  control::Controller ctl(model(), cfg);
  const auto s = states();
  const auto ref = reference();
  control::ImpedanceGains g;
  ctl.reset(s[0]);
  std::size_t k = 0;
  for (auto _ : st) {
    const auto& out = ctl.step({s[k++ & 511], ref, g, 9.5, true});
    benchmark::DoNotOptimize(out.tau.data());
  }
}
BENCHMARK(BM_ControlStep);

static void BM_ModelUpdateOnlyBaseline(benchmark::State& st) {
  robot::RobotWorkspace ws(model());
  robot::RobotTerms t;
  const auto s = states();
  std::size_t k = 0;
  for (auto _ : st) {
    robot::updateRobotTerms(model(), s[k++ & 511], ws, t);
    benchmark::DoNotOptimize(t.h.data());
  }
}
BENCHMARK(BM_ModelUpdateOnlyBaseline);

// Baseline: the same build, solved as an equality-constrained least-squares
// problem by a full KKT factorisation (ignores the bounds: a lower bound on cost).
static void BM_ControlStepKktBaseline(benchmark::State& st) {
  control::InverseDynamicsConfig cfg;
  cfg.weights = control::TaskWeights::human();
  control::InverseDynamicsQp idqp(cfg, model().limits());
  control::OuterLoop outer;
  robot::RobotWorkspace ws(model());
  robot::RobotTerms t;
  const auto s = states();
  const auto ref = reference();
  control::ImpedanceGains g;
  std::size_t k = 0;
  for (auto _ : st) {
    const auto& x = s[k++ & 511];
    robot::updateRobotTerms(model(), x, ws, t);
    const control::VirtualInput v = outer.compute({x, t, ref, g, 9.5, 0.001, true});
    const control::QpProblem& p = idqp.build(t, control::contactFromProbe(t), v);
    const int n = static_cast<int>(p.q.size()), m = static_cast<int>(p.b_eq.size());
    Eigen::MatrixXd K = Eigen::MatrixXd::Zero(n + m, n + m);
    K.topLeftCorner(n, n) = p.P;
    K.topRightCorner(n, m) = p.A_eq.transpose();
    K.bottomLeftCorner(m, n) = p.A_eq;
    Eigen::VectorXd rhs(n + m);
    rhs << -p.q, p.b_eq;
    const Eigen::VectorXd sol = K.fullPivLu().solve(rhs);
    benchmark::DoNotOptimize(sol.data());
  }
}
BENCHMARK(BM_ControlStepKktBaseline);
