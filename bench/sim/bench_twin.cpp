// Digital-twin step cost at 1 kHz: physics + tissue contact + sensors, against
// a bare MuJoCo step of the robot alone. The counter real_time_factor is
// simulated seconds per wall-clock second (goal >= 50 on one core).
#include <benchmark/benchmark.h>
#include <mujoco/mujoco.h>

#include <array>
#include <memory>

#include "sonospine/sim/twin.hpp"

using namespace sonospine;
using namespace sonospine::sim;

namespace {

void setRealTimeFactor(benchmark::State& state, double dt) {
  state.counters["real_time_factor"] =
      benchmark::Counter(static_cast<double>(state.iterations()) * dt, benchmark::Counter::kIsRate);
}

/// Baseline: mj_step1 + gravity compensation + mj_step2 of models/xarm6/xarm6.xml alone.
void BM_BareRobotStep(benchmark::State& state) {
  std::array<char, 1000> err{};
  mjModel* m = mj_loadXML(robot::defaultRobotModelPath().string().c_str(), nullptr, err.data(), 1000);
  mjData* d = mj_makeData(m);
  const robot::VecN q0 = probeDownSeed();
  for (int i = 0; i < robot::kDof; ++i) d->qpos[i] = q0[i];
  for (auto _ : state) {
    mj_step1(m, d);
    for (int i = 0; i < m->nu; ++i) d->ctrl[i] = d->qfrc_bias[i];
    mj_step2(m, d);
  }
  benchmark::DoNotOptimize(d->qpos[0]);
  setRealTimeFactor(state, m->opt.timestep);
  mj_deleteData(d);
  mj_deleteModel(m);
}
BENCHMARK(BM_BareRobotStep);

/// The twin around subject-1, probe pressed 5 mm into the back over T8.
std::unique_ptr<Twin> makeTwin(ActuationMode mode) {
  TwinConfig cfg;
  cfg.mode = mode;
  auto twin = std::make_unique<Twin>(cfg, std::make_shared<const Anatomy>(builtinSubject("subject-1")));
  const Eigen::Vector3d p = twin->anatomy()->vertebrae()[7].skin_above_tip;
  twin->placeProbeOnSkin(p.x(), p.y(), 0.005);
  return twin;
}

/// Torque mode with a joint-space PD around the start (the controller's cost is a few additions).
void BM_TwinStepTorque(benchmark::State& state) {
  auto twin = makeTwin(ActuationMode::Torque);
  const robot::VecN q0 = twin->jointState().q;
  robot::RobotWorkspace ws(twin->robotModel());
  robot::RobotTerms terms;
  robot::updateRobotTerms(twin->robotModel(), twin->jointState(), ws, terms);
  const robot::VecN g0 = terms.h;
  long contacts = 0;
  for (auto _ : state) {
    const robot::RobotState s = twin->jointState();
    twin->setTorque(g0 + 2000.0 * (q0 - s.q) - 60.0 * s.qd);
    twin->step();
    contacts += twin->contact().in_contact ? 1 : 0;
  }
  state.counters["in_contact"] = benchmark::Counter(static_cast<double>(contacts), benchmark::Counter::kAvgIterations);
  setRealTimeFactor(state, twin->timestep());
}
BENCHMARK(BM_TwinStepTorque);

/// Velocity mode: the 250 Hz joint-velocity servo runs inside the twin.
void BM_TwinStepVelocity(benchmark::State& state) {
  auto twin = makeTwin(ActuationMode::Velocity);
  twin->setJointVelocityCommand(robot::VecN::Zero());
  long contacts = 0;
  for (auto _ : state) {
    twin->step();
    contacts += twin->contact().in_contact ? 1 : 0;
  }
  state.counters["in_contact"] = benchmark::Counter(static_cast<double>(contacts), benchmark::Counter::kAvgIterations);
  setRealTimeFactor(state, twin->timestep());
}
BENCHMARK(BM_TwinStepVelocity);

/// The tissue model alone: 45 face points against the subject's skin.
void BM_TissueContact(benchmark::State& state) {
  const Anatomy anatomy(builtinSubject("subject-1"));
  const TissueContactModel tissue;
  const Eigen::Vector3d p = anatomy.vertebrae()[7].skin_above_tip - Eigen::Vector3d(0, 0, 0.005);
  const Eigen::Matrix3d R = probeOrientationOnSkin(Eigen::Vector3d::UnitZ());
  ContactState c;
  double t = 0.0;
  for (auto _ : state) {
    tissue.compute(anatomy, t, R, p, Eigen::Vector3d(0, 0.01, 0), Eigen::Vector3d::Zero(), c);
    t += 0.001;
    benchmark::DoNotOptimize(c.normal_force_N);
  }
}
BENCHMARK(BM_TissueContact);

/// One depth image (default 424 x 240) of the back.
void BM_DepthCapture(benchmark::State& state) {
  const Anatomy anatomy(builtinSubject("subject-1"));
  const DepthCameraConfig cam;
  std::mt19937_64 rng(1);
  size_t n = 0;
  for (auto _ : state) n = captureDepth(cam, anatomy, 0.0, rng).points.size();
  state.counters["points"] = static_cast<double>(n);
}
BENCHMARK(BM_DepthCapture)->Unit(benchmark::kMillisecond);

/// Building a subject's anatomy (spine, skin, solids).
void BM_AnatomyBuild(benchmark::State& state) {
  const Subject s = builtinSubject("subject-3");
  for (auto _ : state) {
    const Anatomy a(s);
    benchmark::DoNotOptimize(a.vertebrae().data());
  }
}
BENCHMARK(BM_AnatomyBuild)->Unit(benchmark::kMillisecond);

}  // namespace
