#include <gtest/gtest.h>
#include <mujoco/mujoco.h>

#include <fstream>
#include <numbers>
#include <random>

#include "sonospine/math/so3.hpp"
#include "sonospine/robot/robot_model.hpp"

using namespace sonospine::robot;
using sonospine::math::logSO3;

namespace {
const RobotModel& model() {
  static const RobotModel m = RobotModel::load(defaultRobotModelPath());
  return m;
}

VecN randomQ(std::mt19937& g) {
  const auto& L = model().limits();
  VecN q;
  for (int i = 0; i < kDof; ++i) {
    const double lo = std::max(L.q_min_rad[i], -std::numbers::pi), hi = std::min(L.q_max_rad[i], std::numbers::pi);
    q[i] = std::uniform_real_distribution<double>(lo, hi)(g);
  }
  return q;
}
VecN randomVec(std::mt19937& g, double s) {
  std::uniform_real_distribution<double> u(-s, s);
  VecN v;
  for (int i = 0; i < kDof; ++i) v[i] = u(g);
  return v;
}
RobotTerms termsAt(const VecN& q, const VecN& qd) {
  RobotWorkspace ws(model());
  RobotTerms t;
  updateRobotTerms(model(), RobotState{q, qd}, ws, t);
  return t;
}
}  // namespace

TEST(RobotModel, LoadsSixJointsWithXarmLimits) {
  const auto& L = model().limits();
  EXPECT_NEAR(L.tau_max_Nm[0], 50.0, 1e-12);
  EXPECT_NEAR(L.tau_max_Nm[2], 32.0, 1e-12);
  EXPECT_NEAR(L.tau_max_Nm[5], 20.0, 1e-12);
  EXPECT_NEAR(L.q_min_rad[1], -2.059, 1e-12);
  EXPECT_NEAR(L.q_max_rad[2], 0.19198, 1e-12);
}

TEST(RobotModel, ForwardKinematicsAtZero) {
  // Flange (link6) at (0.207, 0, 0.112) m with the tool axis pointing down.
  const mjModel* m = model().mj();
  mjData* d = mj_makeData(m);
  mj_kinematics(m, d);
  const int link6 = mj_name2id(m, mjOBJ_BODY, "link6");
  EXPECT_NEAR(d->xpos[3 * link6 + 0], 0.207, 1e-9);
  EXPECT_NEAR(d->xpos[3 * link6 + 1], 0.0, 1e-9);
  EXPECT_NEAR(d->xpos[3 * link6 + 2], 0.112, 1e-9);
  const double expect[9] = {1, 0, 0, 0, -1, 0, 0, 0, -1};
  for (int k = 0; k < 9; ++k) EXPECT_NEAR(d->xmat[9 * link6 + k], expect[k], 1e-9);
  mj_deleteData(d);

  // Frame E is 41.5 mm (FT300) + 120 mm (probe) further along the tool axis.
  const RobotTerms t = termsAt(VecN::Zero(), VecN::Zero());
  EXPECT_NEAR(t.p_E.x(), 0.207, 1e-9);
  EXPECT_NEAR(t.p_E.y(), 0.0, 1e-9);
  EXPECT_NEAR(t.p_E.z(), 0.112 - 0.0415 - 0.120, 1e-9);
  EXPECT_NEAR(t.R_E(2, 2), -1.0, 1e-9);
}

TEST(RobotModel, JacobianMatchesFiniteDifferencesOfPose) {
  std::mt19937 g(11);
  RobotWorkspace ws(model());
  for (int trial = 0; trial < 50; ++trial) {
    const VecN q = randomQ(g);
    const RobotTerms t = termsAt(q, VecN::Zero());
    const double eps = 1e-6;
    for (int i = 0; i < kDof; ++i) {
      VecN qp = q, qm = q;
      qp[i] += eps;
      qm[i] -= eps;
      Eigen::Matrix3d Rp, Rm;
      Eigen::Vector3d pp, pm;
      probePose(model(), qp, ws, Rp, pp);
      probePose(model(), qm, ws, Rm, pm);
      const Eigen::Vector3d v = (pp - pm) / (2 * eps);
      const Eigen::Vector3d w = logSO3(Rp * Rm.transpose()) / (2 * eps);
      EXPECT_LT((t.J.col(i).head<3>() - v).norm(), 1e-7);
      EXPECT_LT((t.J.col(i).tail<3>() - w).norm(), 1e-7);
    }
  }
}

TEST(RobotModel, JdotQdotMatchesFiniteDifferenceOfJacobian) {
  std::mt19937 g(12);
  for (int trial = 0; trial < 50; ++trial) {
    const VecN q = randomQ(g), qd = randomVec(g, 2.0);
    const RobotTerms t = termsAt(q, qd);
    const double eps = 1e-6;
    const RobotTerms tp = termsAt(q + eps * qd, qd), tm = termsAt(q - eps * qd, qd);
    const Eigen::Matrix<double, 6, 1> fd = (tp.J - tm.J) / (2 * eps) * qd;
    EXPECT_LT((t.Jdot_qdot - fd).norm(), 1e-6 * (1.0 + fd.norm())) << "trial " << trial;
  }
}

TEST(RobotModel, MassMatrixAndBiasReproduceInverseDynamics) {
  std::mt19937 g(13);
  const mjModel* m = model().mj();
  mjData* d = mj_makeData(m);
  for (int trial = 0; trial < 100; ++trial) {
    const VecN q = randomQ(g), qd = randomVec(g, 2.0), qdd = randomVec(g, 5.0);
    const RobotTerms t = termsAt(q, qd);
    for (int i = 0; i < kDof; ++i) {
      d->qpos[i] = q[i];
      d->qvel[i] = qd[i];
      d->qacc[i] = qdd[i];
    }
    mj_fwdPosition(m, d);
    mj_fwdVelocity(m, d);
    VecN tau;
    mj_rne(m, d, 1, tau.data());  // recursive Newton-Euler: torque for (q, q', q'') without passive forces
    tau += model().armature().cwiseProduct(qdd);  // rotor inertia is on M's diagonal, not in the RNE
    const VecN mine = t.M * qdd + t.h;
    EXPECT_LT((mine - tau).norm(), 1e-9 * (1.0 + tau.norm())) << "trial " << trial;
    EXPECT_LT((t.M - t.M.transpose()).norm(), 1e-12);
    EXPECT_GT(t.M.llt().info() == Eigen::Success, 0);
  }
  mj_deleteData(d);
}

TEST(RobotModel, GravityTermMatchesPotentialEnergyGradient) {
  // g(q) = dV/dq with V = sum m_i g z_i, from the body masses and COM positions.
  std::mt19937 g(14);
  const mjModel* m = model().mj();
  mjData* d = mj_makeData(m);
  auto potential = [&](const VecN& q) {
    for (int i = 0; i < kDof; ++i) d->qpos[i] = q[i];
    mj_kinematics(m, d);
    double V = 0;
    for (int b = 1; b < m->nbody; ++b) V += m->body_mass[b] * 9.81 * d->xipos[3 * b + 2];
    return V;
  };
  for (int trial = 0; trial < 20; ++trial) {
    const VecN q = randomQ(g);
    const RobotTerms t = termsAt(q, VecN::Zero());
    for (int i = 0; i < kDof; ++i) {
      VecN qp = q, qm = q;
      qp[i] += 1e-6;
      qm[i] -= 1e-6;
      EXPECT_NEAR(t.h[i], (potential(qp) - potential(qm)) / 2e-6, 1e-6);
    }
  }
  mj_deleteData(d);
}

TEST(RobotModel, MissingFileGivesOneLineError) {
  try {
    (void)RobotModel::load("/nonexistent/robot.xml");
    FAIL() << "no exception";
  } catch (const ModelError& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find("/nonexistent/robot.xml"), std::string::npos);
    EXPECT_EQ(msg.find('\n'), std::string::npos);
  }
}

TEST(RobotModel, MalformedFileGivesOneLineError) {
  const std::string path = ::testing::TempDir() + "/bad_robot.xml";
  std::ofstream(path) << "<mujoco><worldbody><body name='a'><joint type='hinge'/></body></worldbody";
  try {
    (void)RobotModel::load(path);
    FAIL() << "no exception";
  } catch (const ModelError& e) {
    const std::string msg = e.what();
    EXPECT_EQ(msg.rfind(path, 0), 0u) << msg;
    EXPECT_EQ(msg.find('\n'), std::string::npos) << msg;
  }
}

TEST(RobotModel, WrongRobotIsRejected) {
  const std::string path = ::testing::TempDir() + "/one_joint.xml";
  std::ofstream(path) << "<mujoco><worldbody><body><joint type='hinge'/><geom size='0.1'/></body></worldbody></mujoco>";
  EXPECT_THROW((void)RobotModel::load(path), ModelError);
}
