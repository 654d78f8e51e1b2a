// The URDF (canonical description) and the MJCF must describe the same robot,
// and both must match the UFACTORY modified-DH table (an independent source).
#include <gtest/gtest.h>
#include <mujoco/mujoco.h>

#include <Eigen/Geometry>
#include <array>
#include <numbers>
#include <random>
#include <string>

#include "sonospine/robot/robot_model.hpp"

namespace {
const std::string kDir = std::string(SONOSPINE_SOURCE_DIR) + "/models/xarm6/";

mjModel* load(const std::string& file) {
  std::array<char, 1000> err{};
  mjModel* m = mj_loadXML(file.c_str(), nullptr, err.data(), static_cast<int>(err.size()));
  EXPECT_NE(m, nullptr) << file << ": " << err.data();
  return m;
}

Eigen::Isometry3d bodyPose(const mjModel* m, const mjData* d, const char* name) {
  const int b = mj_name2id(m, mjOBJ_BODY, name);
  EXPECT_GE(b, 0) << name;
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.translation() = Eigen::Map<const Eigen::Vector3d>(d->xpos + 3 * b);
  T.linear() = Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(d->xmat + 9 * b);
  return T;
}

// Craig modified DH: T = RotX(alpha) TransX(a) RotZ(theta) TransZ(d), lengths in mm.
Eigen::Isometry3d mdhFlange(const Eigen::Matrix<double, 6, 1>& q) {
  const double d[6] = {267, 0, 0, 342.5, 0, 97};
  const double alpha[6] = {0, -std::numbers::pi / 2, 0, -std::numbers::pi / 2, std::numbers::pi / 2, -std::numbers::pi / 2};
  const double a[6] = {0, 0, 289.48866, 77.5, 0, 76};
  const double off[6] = {0, -1.3849179, 1.3849179, 0, 0, 0};
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  for (int i = 0; i < 6; ++i) {
    T = T * Eigen::AngleAxisd(alpha[i], Eigen::Vector3d::UnitX()) * Eigen::Translation3d(a[i] / 1000, 0, 0) *
        Eigen::AngleAxisd(q[i] + off[i], Eigen::Vector3d::UnitZ()) * Eigen::Translation3d(0, 0, d[i] / 1000);
  }
  return T;
}
}  // namespace

TEST(RobotDescription, UrdfAndMjcfAgreeOnKinematicsAndMassMatrix) {
  mjModel* mu = load(kDir + "xarm6.urdf");
  mjModel* mx = load(kDir + "xarm6.xml");
  ASSERT_TRUE(mu && mx);
  ASSERT_EQ(mu->nv, 6);
  ASSERT_EQ(mx->nv, 6);
  mjData* du = mj_makeData(mu);
  mjData* dx = mj_makeData(mx);
  std::mt19937 g(21);
  std::uniform_real_distribution<double> U(-std::numbers::pi, std::numbers::pi);
  const int site = mj_name2id(mx, mjOBJ_SITE, "probe_face");
  ASSERT_GE(site, 0);
  std::vector<double> Mu(36), Mx(36);
  for (int trial = 0; trial < 100; ++trial) {
    for (int i = 0; i < 6; ++i) du->qpos[i] = dx->qpos[i] = U(g);
    mj_forward(mu, du);
    mj_forward(mx, dx);
    // Frame E: URDF link probe_face vs MJCF site probe_face.
    const Eigen::Isometry3d Tu = bodyPose(mu, du, "probe_face");
    const Eigen::Vector3d px = Eigen::Map<const Eigen::Vector3d>(dx->site_xpos + 3 * site);
    const Eigen::Matrix3d Rx = Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(dx->site_xmat + 9 * site);
    EXPECT_LT((Tu.translation() - px).norm(), 1e-9);
    EXPECT_LT((Tu.linear() - Rx).norm(), 1e-9);
    for (const char* link : {"link1", "link2", "link3", "link4", "link5", "link6"}) {
      EXPECT_LT((bodyPose(mu, du, link).matrix() - bodyPose(mx, dx, link).matrix()).norm(), 1e-9) << link;
    }
    mj_fullM(mu, Mu.data(), du->qM);
    mj_fullM(mx, Mx.data(), dx->qM);
    for (int i = 0; i < 6; ++i) {
      for (int j = 0; j < 6; ++j) {
        const double arm = (i == j) ? mx->dof_armature[i] : 0.0;  // URDF has no rotor inertia
        EXPECT_NEAR(Mu[6 * i + j], Mx[6 * i + j] - arm, 1e-9) << i << "," << j;
      }
    }
  }
  EXPECT_NEAR(mu->dof_damping[0], mx->dof_damping[0], 1e-12);
  mj_deleteData(du);
  mj_deleteData(dx);
  mj_deleteModel(mu);
  mj_deleteModel(mx);
}

TEST(RobotDescription, MjcfFlangeMatchesModifiedDhTable) {
  mjModel* m = load(kDir + "xarm6.xml");
  ASSERT_TRUE(m);
  mjData* d = mj_makeData(m);
  std::mt19937 g(22);
  std::uniform_real_distribution<double> U(-std::numbers::pi, std::numbers::pi);
  for (int trial = 0; trial < 100; ++trial) {
    Eigen::Matrix<double, 6, 1> q;
    for (int i = 0; i < 6; ++i) d->qpos[i] = q[i] = U(g);
    mj_kinematics(m, d);
    const Eigen::Isometry3d T = bodyPose(m, d, "link6");
    const Eigen::Isometry3d D = mdhFlange(q);
    // The DH table rounds a2 and the offsets: agreement to about 1e-5 m.
    EXPECT_LT((T.translation() - D.translation()).norm(), 2e-5);
    EXPECT_LT((T.linear() - D.linear()).norm(), 2e-5);
  }
  mj_deleteData(d);
  mj_deleteModel(m);
}

TEST(RobotDescription, ToolStackMassesAreTheNamedParameters) {
  mjModel* m = load(kDir + "xarm6.xml");
  ASSERT_TRUE(m);
  EXPECT_NEAR(m->body_mass[mj_name2id(m, mjOBJ_BODY, "ft300")], 0.3, 1e-12);
  EXPECT_NEAR(m->body_mass[mj_name2id(m, mjOBJ_BODY, "probe")], 0.25, 1e-12);
  double total = 0;
  for (int b = 1; b < m->nbody; ++b) total += m->body_mass[b];
  EXPECT_NEAR(total, 12.05 + 0.3 + 0.25, 0.01);  // base and arm links (12.05 kg) + FT300 + probe
  mj_deleteModel(m);
}

TEST(RobotDescription, RobotModelFromTheUrdfGivesTheMjcfsTermsButTheArmature) {
  // Frame E is a site in the MJCF and a link (fixed joint) in the URDF: the
  // same pose, J, J'q' and h; M differs by the drives' armature, which only the
  // MJCF holds.
  using namespace sonospine::robot;
  const RobotModel mjcf = RobotModel::load(kDir + "xarm6.xml");
  const RobotModel urdf = RobotModel::load(kDir + "xarm6.urdf");
  EXPECT_GE(mjcf.probeSite(), 0);
  EXPECT_EQ(urdf.probeSite(), -1);
  EXPECT_GE(urdf.probeBody(), 0);
  EXPECT_EQ(urdf.armature(), VecN::Zero());
  RobotWorkspace wa(mjcf), wb(urdf);
  std::mt19937 g(4);
  std::uniform_real_distribution<double> u(-1.5, 1.5);
  for (int trial = 0; trial < 20; ++trial) {
    RobotState s;
    for (int i = 0; i < kDof; ++i) s.q[i] = u(g), s.qd[i] = u(g);
    RobotTerms a, b;
    updateRobotTerms(mjcf, s, wa, a);
    updateRobotTerms(urdf, s, wb, b);
    EXPECT_LT((a.p_E - b.p_E).norm(), 1e-9);
    EXPECT_LT((a.R_E - b.R_E).norm(), 1e-9);
    EXPECT_LT((a.J - b.J).norm(), 1e-9);
    EXPECT_LT((a.Jdot_qdot - b.Jdot_qdot).norm(), 1e-9);
    EXPECT_LT((a.h - b.h).norm(), 1e-9);
    EXPECT_LT((a.M - b.M - Eigen::Matrix<double, kDof, kDof>(mjcf.armature().asDiagonal())).norm(), 1e-9);
  }
  EXPECT_THROW(RobotModel::load(kDir + "xarm6.urdf", "no_such_link"), ModelError);
}
