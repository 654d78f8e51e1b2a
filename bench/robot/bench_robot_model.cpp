// One full model update (FK, Jacobian, J'q', M, h) at a new configuration.
#include <benchmark/benchmark.h>
#include <mujoco/mujoco.h>

#include <random>

#include "sonospine/robot/robot_model.hpp"

using namespace sonospine::robot;

namespace {
std::vector<RobotState> randomStates(int n) {
  std::mt19937 g(5);
  std::uniform_real_distribution<double> u(-1.5, 1.5);
  std::vector<RobotState> s(n);
  for (auto& x : s) {
    for (int i = 0; i < kDof; ++i) {
      x.q[i] = u(g);
      x.qd[i] = u(g);
    }
  }
  return s;
}
}  // namespace

static void BM_RobotModelUpdate(benchmark::State& st) {
  const RobotModel model = RobotModel::load(defaultRobotModelPath());
  RobotWorkspace ws(model);
  RobotTerms t;
  const auto states = randomStates(1024);
  size_t k = 0;
  for (auto _ : st) {
    updateRobotTerms(model, states[k++ & 1023], ws, t);
    benchmark::DoNotOptimize(t.h.data());
  }
}
BENCHMARK(BM_RobotModelUpdate);

// Baseline in the same run: MuJoCo's whole forward pass (mj_forward) at a new q.
static void BM_MujocoForwardBaseline(benchmark::State& st) {
  const RobotModel model = RobotModel::load(defaultRobotModelPath());
  mjData* d = mj_makeData(model.mj());
  const auto states = randomStates(1024);
  size_t k = 0;
  for (auto _ : st) {
    const auto& s = states[k++ & 1023];
    for (int i = 0; i < kDof; ++i) {
      d->qpos[i] = s.q[i];
      d->qvel[i] = s.qd[i];
    }
    mj_forward(model.mj(), d);
    benchmark::DoNotOptimize(d->qacc);
  }
  mj_deleteData(d);
}
BENCHMARK(BM_MujocoForwardBaseline);
