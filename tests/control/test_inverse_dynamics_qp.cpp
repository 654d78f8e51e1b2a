// The inverse-dynamics QP against MuJoCo's forward dynamics (independent):
// the task map v = A u + b of eq. (10) predicts the accelerations MuJoCo
// computes for the same torques and contact force, and the solution obeys the
// corrected contact equality (zero normal acceleration of frame E).
#include <gtest/gtest.h>
#include <mujoco/mujoco.h>

#include <random>

#include "sonospine/control/inverse_dynamics_qp.hpp"

using namespace sonospine;
using namespace sonospine::control;

namespace {
const robot::RobotModel& model() {
  static const robot::RobotModel m = robot::RobotModel::load(robot::defaultRobotModelPath());
  return m;
}

struct Fixture {
  robot::RobotState s;
  robot::RobotTerms t;
};

Fixture randomState(std::mt19937& g) {
  std::uniform_real_distribution<double> u(-0.5, 0.5);
  Fixture f;
  f.s.q << u(g), -0.2 + u(g), -0.7 + u(g), u(g), 0.9 + u(g), u(g);
  for (int i = 0; i < kDof; ++i) f.s.qd[i] = u(g);
  robot::RobotWorkspace ws(model());
  robot::updateRobotTerms(model(), f.s, ws, f.t);
  return f;
}

/// MuJoCo forward dynamics with torques tau and a force F (on the robot, in I)
/// applied at frame E; returns q'' and the classical acceleration of E.
struct Accel {
  VecN qdd;
  Eigen::Vector3d a_lin, a_ang;
};
Accel mujocoForward(const robot::RobotState& s, const VecN& tau, const Eigen::Vector3d& F) {
  mjModel* m = mj_copyModel(nullptr, model().mj());
  for (int j = 0; j < m->nv; ++j) {
    m->dof_frictionloss[j] = 0.0;
    m->dof_damping[j] = 0.0;
  }
  mjData* d = mj_makeData(m);
  for (int i = 0; i < kDof; ++i) {
    d->qpos[i] = s.q[i];
    d->qvel[i] = s.qd[i];
    d->ctrl[i] = 0.0;
    d->qfrc_applied[i] = tau[i];
  }
  mj_kinematics(m, d);
  mj_comPos(m, d);
  const int site = model().probeSite();
  const int body = m->site_bodyid[site];
  const double T[3] = {0, 0, 0};
  mj_applyFT(m, d, F.data(), T, d->site_xpos + 3 * site, body, d->qfrc_applied);
  mj_forward(m, d);
  Accel a;
  for (int i = 0; i < kDof; ++i) a.qdd[i] = d->qacc[i];
  mj_rnePostConstraint(m, d);
  double acc[6];
  mj_objectAcceleration(m, d, mjOBJ_SITE, site, acc, 0);  // [rot; lin] in world, classical
  a.a_ang = Eigen::Vector3d(acc[0], acc[1], acc[2]);
  // MuJoCo's body accelerations carry the gravity offset (the world accelerates at -g).
  a.a_lin = Eigen::Vector3d(acc[3], acc[4], acc[5]) + Eigen::Map<const Eigen::Vector3d>(m->opt.gravity);
  mj_deleteData(d);
  mj_deleteModel(m);
  return a;
}
}  // namespace

TEST(InverseDynamicsQp, TaskMapMatchesMujocoForwardDynamics) {
  std::mt19937 g(31);
  std::uniform_real_distribution<double> u(-5.0, 5.0);
  InverseDynamicsConfig cfg;  // normal point contact, torque mode
  InverseDynamicsQp idqp(cfg, model().limits());
  for (int trial = 0; trial < 30; ++trial) {
    Fixture f = randomState(g);
    // The model terms hold h = c + g; the simulated copy has no damping or friction.
    ContactGeometry c = contactFromProbe(f.t);
    c.force_u_on_robot = Eigen::Vector3d(u(g), u(g), 0.0);
    c.force_u_on_robot -= c.normal_in * c.normal_in.dot(c.force_u_on_robot);
    idqp.build(f.t, c, VirtualInput{});
    Eigen::VectorXd uu(kDof + 1);
    for (int i = 0; i < kDof; ++i) uu[i] = u(g);
    uu[kDof] = 10.0 + u(g);
    const Eigen::VectorXd v = idqp.taskMatrix() * uu + idqp.taskBias();
    const Eigen::Vector3d F = -c.normal_in * uu[kDof] + c.force_u_on_robot;
    const Accel a = mujocoForward(f.s, uu.head<kDof>(), F);
    EXPECT_LT((v.head<kDof>() - a.qdd).norm(), 1e-8 * (1 + a.qdd.norm()));
    EXPECT_NEAR(v[kDof], c.tangent_x.dot(a.a_lin), 1e-7 * (1 + a.a_lin.norm()));
    EXPECT_NEAR(v[kDof + 1], c.tangent_y.dot(a.a_lin), 1e-7 * (1 + a.a_lin.norm()));
    EXPECT_LT((v.segment<3>(kDof + 2) - a.a_ang).norm(), 1e-7 * (1 + a.a_ang.norm()));
    EXPECT_DOUBLE_EQ(v[kDof + 5], uu[kDof]);
    EXPECT_LT((idqp.jointAcceleration(uu) - a.qdd).norm(), 1e-8 * (1 + a.qdd.norm()));
  }
}

TEST(InverseDynamicsQp, SolutionHasZeroNormalAccelerationOfTheProbe) {
  std::mt19937 g(32);
  InverseDynamicsConfig cfg;
  InverseDynamicsQp idqp(cfg, model().limits());
  QpSolver solver;
  for (int trial = 0; trial < 30; ++trial) {
    Fixture f = randomState(g);
    f.s.qd *= 0.2;
    robot::RobotWorkspace ws(model());
    robot::updateRobotTerms(model(), f.s, ws, f.t);
    const ContactGeometry c = contactFromProbe(f.t);
    VirtualInput v;
    v.pdd = Eigen::Vector3d(0.1, -0.05, 0.0);
    v.force_N = 10.0;
    const QpResult& r = solver.solve(idqp.build(f.t, c, v));
    ASSERT_EQ(r.status, QpStatus::Optimal);
    const Eigen::Vector3d F = -c.normal_in * idqp.normalForce(r.x);
    const Accel a = mujocoForward(f.s, idqp.torques(r.x), F);
    EXPECT_NEAR(c.normal_in.dot(a.a_lin), 0.0, 1e-7) << "trial " << trial;
    EXPECT_NEAR(idqp.normalForce(r.x), 10.0, 1.0);
  }
}

TEST(InverseDynamicsQp, TorqueAndForceBoundsAreInTheProblem) {
  InverseDynamicsConfig cfg;
  cfg.force_max_N = 20.0;
  InverseDynamicsQp idqp(cfg, model().limits());
  std::mt19937 g(33);
  Fixture f = randomState(g);
  const QpProblem& p = idqp.build(f.t, contactFromProbe(f.t), VirtualInput{});
  ASSERT_EQ(p.lb.size(), kDof + 1);
  for (int i = 0; i < kDof; ++i) {
    EXPECT_DOUBLE_EQ(p.ub[i], model().limits().tau_max_Nm[i]);
    EXPECT_DOUBLE_EQ(p.lb[i], -model().limits().tau_max_Nm[i]);
  }
  EXPECT_DOUBLE_EQ(p.lb[kDof], 0.0);
  EXPECT_DOUBLE_EQ(p.ub[kDof], 20.0);
  EXPECT_EQ(p.A_eq.rows(), 1);
}

TEST(InverseDynamicsQp, FrictionPyramidKeepsTangentialForceInside) {
  InverseDynamicsConfig cfg;
  cfg.contact = ContactType::FrictionPyramid;
  cfg.friction_coefficient = 0.2;
  InverseDynamicsQp idqp(cfg, model().limits());
  QpSolver solver;
  std::mt19937 g(34);
  for (int trial = 0; trial < 20; ++trial) {
    Fixture f = randomState(g);
    VirtualInput v;
    v.force_N = 8.0;
    v.wd = Eigen::Vector3d(3.0, -2.0, 1.0);  // an orientation demand that needs tangential force
    const QpResult& r = solver.solve(idqp.build(f.t, contactFromProbe(f.t), v));
    ASSERT_EQ(r.status, QpStatus::Optimal);
    const double fn = r.x[kDof];
    EXPECT_GE(fn, -1e-9);
    EXPECT_LE(std::abs(r.x[kDof + 1]), 0.2 * fn + 1e-8);
    EXPECT_LE(std::abs(r.x[kDof + 2]), 0.2 * fn + 1e-8);
    // Sticking contact: all three components of the acceleration of E vanish.
    const ContactGeometry c = contactFromProbe(f.t);
    const Eigen::Vector3d F = -c.normal_in * fn + c.tangent_x * r.x[kDof + 1] + c.tangent_y * r.x[kDof + 2];
    const Accel a = mujocoForward(f.s, idqp.torques(r.x), F);
    EXPECT_LT(a.a_lin.norm(), 1e-6) << "trial " << trial;
  }
}

// The stacked map of eq. (10) is the tasks' rows in the order posture,
// position, orientation, force, each row weighted by its task's weight, and the
// objective is ||A u + b - v*||_W^2: checked on a solution-independent u by the
// objective's value, 1/2 u'Pu + q'u + const = 1/2 ||A u + b - v*||_W^2.
TEST(InverseDynamicsQp, TasksStackInOrderWithTheirWeights) {
  std::mt19937 g(35);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (ContactType ct : {ContactType::None, ContactType::NormalPoint, ContactType::FrictionPyramid}) {
    for (ActuationMode mode : {ActuationMode::Torque, ActuationMode::Velocity}) {
      InverseDynamicsConfig cfg;
      cfg.contact = ct;
      cfg.mode = mode;
      cfg.weights = TaskWeights::human();
      InverseDynamicsQp idqp(cfg, model().limits());
      const Fixture f = randomState(g);
      VirtualInput v;
      v.qdd = VecN::Constant(0.3);
      v.pdd = Eigen::Vector3d(0.1, -0.2, 0.3);
      v.wd = Eigen::Vector3d(-0.4, 0.5, 0.6);
      v.force_N = 9.0;
      v.normal_acc = 0.7;
      const QpProblem& p = idqp.build(f.t, contactFromProbe(f.t), v);
      // Expected row counts: posture 6; position 3 in free space, 0 for a
      // sticking pyramid (torque mode), else 2; orientation 3; force rows.
      const bool contact = ct != ContactType::None, torque = mode == ActuationMode::Torque;
      const int npos = !contact ? 3 : (ct == ContactType::FrictionPyramid && torque ? 0 : 2);
      const int nforce = !contact ? 0 : (torque ? (ct == ContactType::FrictionPyramid ? 3 : 1) : 1);
      const int counts[4] = {kDof, npos, 3, nforce};
      const double weights[4] = {0.1, 1.0, 1.5, 5.0};
      int r = 0;
      for (int k = 0; k < 4; ++k) {
        const TaskRows& task = idqp.task(static_cast<InverseDynamicsQp::TaskIndex>(k));
        ASSERT_EQ(task.rows(), counts[k]) << "task " << k;
        if (task.rows() == 0) continue;
        EXPECT_EQ(task.weight, weights[k]);
        EXPECT_EQ(idqp.taskMatrix().middleRows(r, task.rows()), task.A);
        EXPECT_EQ(idqp.taskBias().segment(r, task.rows()), task.b);
        EXPECT_EQ(idqp.taskTarget().segment(r, task.rows()), task.target);
        EXPECT_TRUE((idqp.taskWeights().segment(r, task.rows()).array() == weights[k]).all());
        r += task.rows();
      }
      ASSERT_EQ(r, idqp.taskMatrix().rows());
      // The posture rows are q'' itself; the targets are v*'s components.
      Eigen::VectorXd uu(idqp.numVariables());
      for (int i = 0; i < uu.size(); ++i) uu[i] = 5.0 * u(g);
      const VecN qdd = idqp.jointAcceleration(uu);
      EXPECT_LT((idqp.task(InverseDynamicsQp::kPosture).A * uu + idqp.task(InverseDynamicsQp::kPosture).b - qdd).norm(),
                1e-12 * (1.0 + qdd.norm()));
      EXPECT_EQ(idqp.task(InverseDynamicsQp::kOrientation).target, Eigen::VectorXd(v.wd));
      if (nforce > 0) {
        EXPECT_EQ(idqp.task(InverseDynamicsQp::kForce).target[0], torque ? 9.0 : 0.7);
      }
      // Objective differences between two points equal those of the weighted residual.
      Eigen::VectorXd u2(uu.size());
      for (int i = 0; i < u2.size(); ++i) u2[i] = 5.0 * u(g);
      auto residual = [&](const Eigen::VectorXd& x) {
        const Eigen::VectorXd e = idqp.taskMatrix() * x + idqp.taskBias() - idqp.taskTarget();
        return (e.array().square() * idqp.taskWeights().array()).sum();
      };
      auto objective = [&](const Eigen::VectorXd& x) { return x.dot(p.P * x) + 2.0 * p.q.dot(x); };
      const double want = residual(uu) - residual(u2), got = objective(uu) - objective(u2);
      EXPECT_NEAR(got, want, 1e-9 * (1.0 + std::abs(residual(uu)) + std::abs(residual(u2))));
    }
  }
}
