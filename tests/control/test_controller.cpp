// Controller tests on a MuJoCo simulation of the robot alone (no patient):
// each task converges; with a stiff flat tissue patch the force task settles
// at the reference; torque bounds are never exceeded.
//
// The torque-mode simulation assumes friction-compensated joints (the
// description's joint friction is set to zero in the simulated copy); joint
// damping and armature stay.
#include <gtest/gtest.h>
#include <mujoco/mujoco.h>

#include <cstdio>
#include <cstdlib>
#include <memory>
#include <numbers>

#include "sonospine/control/controller.hpp"
#include "sonospine/math/so3.hpp"

using namespace sonospine;
using namespace sonospine::control;

namespace {

const robot::RobotModel& model() {
  static const robot::RobotModel m = robot::RobotModel::load(robot::defaultRobotModelPath());
  return m;
}

const VecN kStart = (VecN() << 0.0, -0.2, -0.7, 0.0, 0.9, 0.0).finished();

/// A flat patch of tissue at height z_top (normal +z): per face point
/// f = max(0, k d + c d'), applied at frame E through xfrc_applied.
struct FlatPatch {
  double z_top = 0.0;
  double k_N_per_m = 5000.0;  // 5 N/mm: a "rigid table" for the controller (DESIGN section 4)
  double c_N_s_per_m = 20.0;
};

class Sim {
 public:
  Sim() : m_(mj_copyModel(nullptr, model().mj()), mj_deleteModel), d_(mj_makeData(m_.get()), mj_deleteData) {
    for (int j = 0; j < m_->nv; ++j) m_->dof_frictionloss[j] = 0.0;
    probe_body_ = mj_name2id(m_.get(), mjOBJ_BODY, "probe");
    site_ = model().probeSite();
  }
  void reset(const VecN& q) {
    mj_resetData(m_.get(), d_.get());
    for (int i = 0; i < kDof; ++i) d_->qpos[i] = q[i];
    mj_forward(m_.get(), d_.get());
  }
  robot::RobotState state() const {
    robot::RobotState s;
    for (int i = 0; i < kDof; ++i) {
      s.q[i] = d_->qpos[i];
      s.qd[i] = d_->qvel[i];
    }
    return s;
  }
  /// Applies tau (and the patch force if any) for one 1 ms step; returns the contact force.
  double step(const VecN& tau) {
    double f = 0.0;
    mju_zero(d_->xfrc_applied, 6 * m_->nbody);
    if (patch_) {
      mj_kinematics(m_.get(), d_.get());
      mj_comPos(m_.get(), d_.get());
      const double* p = d_->site_xpos + 3 * site_;
      double jacp[3 * kDof];
      mj_jacSite(m_.get(), d_.get(), jacp, nullptr, site_);
      double vz = 0;
      for (int j = 0; j < kDof; ++j) vz += jacp[2 * kDof + j] * d_->qvel[j];
      const double depth = patch_->z_top - p[2];
      f = std::max(0.0, patch_->k_N_per_m * depth - patch_->c_N_s_per_m * vz);
      if (depth <= 0) f = 0;
      const double F[3] = {0, 0, f}, T[3] = {0, 0, 0};
      mj_applyFT(m_.get(), d_.get(), F, T, p, probe_body_, d_->qfrc_applied);
    } else {
      mju_zero(d_->qfrc_applied, m_->nv);
    }
    for (int i = 0; i < kDof; ++i) d_->ctrl[i] = tau[i];
    mj_step(m_.get(), d_.get());
    if (patch_) mju_zero(d_->qfrc_applied, m_->nv);
    return f;
  }
  void setPatch(const FlatPatch& p) { patch_ = p; }

 private:
  std::unique_ptr<mjModel, void (*)(mjModel*)> m_;
  std::unique_ptr<mjData, void (*)(mjData*)> d_;
  std::optional<FlatPatch> patch_;
  int probe_body_ = -1, site_ = -1;
};

robot::RobotTerms termsAt(const robot::RobotState& s) {
  robot::RobotWorkspace ws(model());
  robot::RobotTerms t;
  robot::updateRobotTerms(model(), s, ws, t);
  return t;
}

ControllerConfig freeSpaceConfig(TaskWeights w) {
  ControllerConfig c;
  c.qp.contact = ContactType::None;
  c.qp.weights = w;
  return c;
}

void expectWithinTorqueBounds(const VecN& tau) {
  const VecN& lim = model().limits().tau_max_Nm;
  for (int i = 0; i < kDof; ++i) ASSERT_LE(std::abs(tau[i]), lim[i] + 1e-9) << "joint " << i;
}

/// Runs the controller for `seconds`, sampling err(state, terms) every 50 ms.
template <typename Err>
std::vector<double> run(Sim& sim, Controller& ctl, const TaskReferences& ref, const ImpedanceGains& g, double seconds,
                        Err err) {
  std::vector<double> samples;
  const int n = static_cast<int>(seconds * 1000);
  for (int k = 0; k < n; ++k) {
    const robot::RobotState s = sim.state();
    const ControlOutput& out = ctl.step({s, ref, g});
    EXPECT_EQ(out.status, QpStatus::Optimal);
    expectWithinTorqueBounds(out.tau);
    if (k % 50 == 0) samples.push_back(err(s, ctl.terms()));
    sim.step(out.tau);
  }
  return samples;
}

void expectMonotoneDecayAfter(const std::vector<double>& e, size_t from, double final_tol) {
  for (size_t i = from + 1; i < e.size(); ++i) EXPECT_LE(e[i], e[i - 1] * 1.0001 + 1e-7) << "sample " << i;
  EXPECT_LT(e.back(), final_tol);
}

}  // namespace

TEST(Controller, PostureTaskConverges) {
  Sim sim;
  sim.reset(kStart);
  Controller ctl(model(), freeSpaceConfig({1.0, 0.0, 0.0, 0.0}));
  ctl.reset(sim.state());
  TaskReferences ref;
  ref.q = kStart + (VecN() << 0.2, -0.1, 0.15, 0.2, -0.2, 0.3).finished();
  ImpedanceGains g;
  g.kp_posture.setConstant(100.0);
  g.kd_posture.setConstant(20.0);  // critically damped
  const auto e = run(sim, ctl, ref, g, 2.0, [&](const robot::RobotState& s, const robot::RobotTerms&) {
    return (s.q - ref.q).norm();
  });
  expectMonotoneDecayAfter(e, 4, 1e-3);
}

TEST(Controller, PositionStepOfTwoCentimetresConverges) {
  Sim sim;
  sim.reset(kStart);
  Controller ctl(model(), freeSpaceConfig({1e-3, 1.0, 0.0, 0.0}));
  ctl.reset(sim.state());
  const robot::RobotTerms t0 = termsAt(sim.state());
  TaskReferences ref;
  ref.q = kStart;  // posture: damping only
  ref.p = t0.p_E + Eigen::Vector3d(0.02, 0.0, 0.0);
  ImpedanceGains g;
  g.kp_posture.setZero();
  g.kd_posture.setConstant(5.0);
  g.kp_position = Mat3::Identity() * 100.0;
  g.kd_position = Mat3::Identity() * 20.0;
  const auto e = run(sim, ctl, ref, g, 2.0, [&](const robot::RobotState&, const robot::RobotTerms& t) {
    return (t.p_E - ref.p).norm();
  });
  EXPECT_NEAR(e.front(), 0.02, 1e-6);
  expectMonotoneDecayAfter(e, 4, 2e-4);
}

TEST(Controller, OrientationStepOfTwentyDegreesConverges) {
  Sim sim;
  sim.reset(kStart);
  Controller ctl(model(), freeSpaceConfig({1e-3, 0.0, 1.0, 0.0}));
  ctl.reset(sim.state());
  const robot::RobotTerms t0 = termsAt(sim.state());
  TaskReferences ref;
  ref.q = kStart;
  ref.R = math::expSO3(Eigen::Vector3d(1, 1, 0).normalized() * (20.0 * std::numbers::pi / 180.0)) * t0.R_E;
  ImpedanceGains g;
  g.kp_posture.setZero();
  g.kd_posture.setConstant(5.0);
  g.kp_orientation = Mat3::Identity() * 100.0;
  g.kd_orientation = Mat3::Identity() * 20.0;
  const auto e = run(sim, ctl, ref, g, 2.0, [&](const robot::RobotState&, const robot::RobotTerms& t) {
    return math::rotationAngle(ref.R.transpose() * t.R_E);
  });
  EXPECT_NEAR(e.front(), 20.0 * std::numbers::pi / 180.0, 1e-6);
  expectMonotoneDecayAfter(e, 4, 1e-3);
}

TEST(Controller, ForceOnStiffPatchSettlesAtTenNewtons) {
  Sim sim;
  sim.reset(kStart);
  const robot::RobotTerms t0 = termsAt(sim.state());
  FlatPatch patch;
  patch.z_top = t0.p_E.z();  // probe touching the surface
  sim.setPatch(patch);
  ControllerConfig cfg;
  cfg.qp.contact = ContactType::NormalPoint;
  cfg.qp.weights = TaskWeights::phantom();
  Controller ctl(model(), cfg);
  ctl.reset(sim.state());
  TaskReferences ref;
  ref.q = kStart;
  ref.p = t0.p_E;
  ref.R = t0.R_E;
  ref.force_N = 10.0;
  ImpedanceGains g;
  g.kp_posture.setZero();
  g.kd_posture.setConstant(5.0);
  // The force sensor: sampled at 100 Hz, delivered 10 ms late (as the FT300
  // stream); the reference ramps up over 0.5 s as in the scan's contact phase.
  double f = 0.0, f_max = 0.0, f_sensor = 0.0;
  std::vector<double> history;
  std::vector<double> settled;
  for (int k = 0; k < 4000; ++k) {
    const robot::RobotState s = sim.state();
    ref.force_N = std::min(10.0, 10.0 * k / 500.0);
    if (k % 10 == 0 && k >= 10) f_sensor = history[k - 10];
    const ControlOutput& out = ctl.step({s, ref, g, f_sensor, true});
    ASSERT_EQ(out.status, QpStatus::Optimal) << "step " << k;
    expectWithinTorqueBounds(out.tau);
    f = sim.step(out.tau);
    history.push_back(f);
    if (std::getenv("SONOSPINE_TRACE") && k % 20 == 0) std::printf("%d %.3f %.3f\n", k, f, out.planned_force_N);
    f_max = std::max(f_max, f);
    if (k >= 2000) settled.push_back(f);
  }
  for (double x : settled) EXPECT_NEAR(x, 10.0, 1.0);
  EXPECT_NEAR(settled.back(), 10.0, 0.05);
  EXPECT_LT(f_max, 12.0);  // no more than 2 N overshoot
}

TEST(Controller, VelocityModeAdmittanceHoldsTenNewtons) {
  // The xArm's joint-velocity mode: commands at 250 Hz, applied 4 ms later by
  // a stiff joint-velocity servo with gravity compensation (the controller's
  // own servo on the real arm, modelled as PD around the integral of the
  // command). The normal direction is an admittance.
  Sim sim;
  sim.reset(kStart);
  const robot::RobotTerms t0 = termsAt(sim.state());
  FlatPatch patch;
  patch.z_top = t0.p_E.z();
  sim.setPatch(patch);
  ControllerConfig cfg;
  cfg.qp.contact = ContactType::NormalPoint;
  cfg.qp.mode = ActuationMode::Velocity;
  cfg.qp.weights = TaskWeights::phantom();
  Controller ctl(model(), cfg);
  ctl.reset(sim.state());
  TaskReferences ref;
  ref.q = kStart;
  ref.p = t0.p_E;
  ref.R = t0.R_E;
  ImpedanceGains g;
  g.kp_posture.setZero();
  g.kd_posture.setConstant(5.0);
  // The defaults suit tissue of about 1 N/mm; this patch is 5 N/mm stiffer, so
  // the admittance (force error -> velocity) is scaled down by 5.
  g.admittance_m_per_s_per_N /= 5.0;
  g.admittance_i_m_per_s2_per_N /= 5.0;
  VecN qd_cmd = VecN::Zero(), qd_pending = VecN::Zero(), q_servo = kStart;
  int pending_at = -1;
  double f = 0.0, f_sensor = 0.0, f_max = 0.0;
  std::vector<double> history, settled;
  robot::RobotWorkspace ws(model());
  robot::RobotTerms t;
  for (int k = 0; k < 5000; ++k) {
    const robot::RobotState s = sim.state();
    ref.force_N = std::min(10.0, 10.0 * k / 500.0);
    if (k % 10 == 0 && k >= 10) f_sensor = history[k - 10];
    const ControlOutput& out = ctl.step({s, ref, g, f_sensor, true});
    ASSERT_EQ(out.status, QpStatus::Optimal) << "step " << k;
    if (k == pending_at) qd_cmd = qd_pending;  // the command sent 4 ms ago takes effect
    if (out.velocity_command_due) {
      qd_pending = out.qd_command;
      pending_at = k + 4;
    }
    robot::updateRobotTerms(model(), s, ws, t);
    q_servo += qd_cmd * 0.001;  // the servo tracks the integral of the commanded velocity
    const VecN tau = t.h + 400.0 * (q_servo - s.q) + 40.0 * (qd_cmd - s.qd);
    f = sim.step(tau.cwiseMax(-model().limits().tau_max_Nm).cwiseMin(model().limits().tau_max_Nm));
    history.push_back(f);
    if (std::getenv("SONOSPINE_TRACE") && k % 50 == 0)
      std::printf("%d f=%.3f z=%.5f an*=%.4f qd0=%.4f\n", k, f, t.p_E.z(), out.virtual_input.normal_acc, qd_cmd[1]);
    f_max = std::max(f_max, f);
    if (k >= 3000) settled.push_back(f);
  }
  for (double x : settled) EXPECT_NEAR(x, 10.0, 1.0);
  EXPECT_NEAR(settled.back(), 10.0, 0.2);
  EXPECT_LT(f_max, 12.0);
}

TEST(VelocityCommandIntegrator, IntegratesAccelerationAndIssuesAt250Hz) {
  VelocityCommandIntegrator integ;  // 1 kHz control, 4 ms command period
  integ.reset(VecN::Constant(0.1));
  VecN cmd = VecN::Zero();
  int issued = 0;
  for (int k = 0; k < 100; ++k) {
    if (integ.update(VecN::Constant(2.0), cmd)) ++issued;
  }
  EXPECT_EQ(issued, 25);
  EXPECT_NEAR(cmd[0], 0.1 + 2.0 * 0.1, 1e-12);  // 100 ms at 2 rad/s^2
  for (int k = 0; k < 10000; ++k) integ.update(VecN::Constant(50.0), cmd);
  EXPECT_LE(cmd.maxCoeff(), 3.14 + 1e-12);  // clamped to the joint speed limit
}
