#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <mujoco/mujoco.h>

#include <array>
#include <filesystem>
#include <fstream>
#include <numbers>

#include "sonospine/sim/anatomy.hpp"
#include "sonospine/sim/tissue.hpp"

using namespace sonospine::sim;
using Eigen::Matrix3d;
using Eigen::Vector3d;

namespace {

/// A probe (0.25 kg box, face 80 x 15 mm) pointing down on a vertical slide
/// (an arm holds its orientation), with frame E at the centre of its face;
/// gravity off, so only the applied push and the tissue act on it.
class FreeProbe {
 public:
  explicit FreeProbe(double face_z) {
    const auto dir = std::filesystem::temp_directory_path() / "sonospine_test_tissue";
    std::filesystem::create_directories(dir);
    const auto file = dir / "free_probe.xml";
    std::ofstream(file) << R"(<mujoco>
  <option timestep="0.001" gravity="0 0 0"/>
  <worldbody>
    <body name="probe" pos="0 0 0.12" quat="0 1 0 0">
      <joint type="slide" axis="0 0 1"/>
      <geom type="box" size="0.04 0.0075 0.06" pos="0 0 0.06" mass="0.25" contype="0" conaffinity="0"/>
      <site name="face" pos="0 0 0.12"/>
    </body>
  </worldbody>
</mujoco>)";
    std::array<char, 1000> err{};
    m_ = mj_loadXML(file.string().c_str(), nullptr, err.data(), static_cast<int>(err.size()));
    if (m_ == nullptr) throw std::runtime_error(err.data());
    d_ = mj_makeData(m_);
    d_->qpos[0] = face_z;  // the face starts at z = face_z
    mj_forward(m_, d_);
    body_ = mj_name2id(m_, mjOBJ_BODY, "probe");
    site_ = mj_name2id(m_, mjOBJ_SITE, "face");
  }
  ~FreeProbe() {
    mj_deleteData(d_);
    mj_deleteModel(m_);
  }
  /// One step with the tissue model and an extra force on the probe.
  void step(const TissueContactModel& tissue, const TissueSurface& surface, const Vector3d& push) {
    mj_step1(m_, d_);
    const Vector3d p = Eigen::Map<const Vector3d>(d_->site_xpos + 3 * site_);
    const Matrix3d R = Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(d_->site_xmat + 9 * site_);
    std::array<double, 6> vel{};
    mj_objectVelocity(m_, d_, mjOBJ_SITE, site_, vel.data(), 0);
    tissue.compute(surface, d_->time, R, p, Vector3d(vel[3], vel[4], vel[5]), Vector3d(vel[0], vel[1], vel[2]), contact);
    const Vector3d com = Eigen::Map<const Vector3d>(d_->xipos + 3 * body_);
    const Vector3d f = contact.force_N + push;
    const Vector3d tq = contact.torque_Nm + (p - com).cross(contact.force_N);
    for (int i = 0; i < 3; ++i) {
      d_->xfrc_applied[6 * body_ + i] = f[i];
      d_->xfrc_applied[6 * body_ + 3 + i] = tq[i];
    }
    mj_step2(m_, d_);
  }
  double faceZ() {
    mj_kinematics(m_, d_);
    return d_->site_xpos[3 * site_ + 2];
  }
  ContactState contact;

 private:
  mjModel* m_ = nullptr;
  mjData* d_ = nullptr;
  int body_ = -1, site_ = -1;
};

}  // namespace

TEST(Tissue, ProbeSinksByForceOverStiffness) {
  const TissueContactModel tissue;
  for (double k_N_per_mm : {0.5, 1.0, 3.0, 10.0}) {
    for (double force : {7.0, 10.0, 15.0}) {
      const FlatPatch patch(0.0, k_N_per_mm);
      FreeProbe probe(0.002);  // lowered onto the patch from 2 mm above
      for (int i = 0; i < 3000; ++i) probe.step(tissue, patch, Vector3d(0, 0, -force));
      const double sink = -probe.faceZ();
      const double expect = force / (1000.0 * k_N_per_mm);
      EXPECT_NEAR(sink, expect, 0.10 * expect) << k_N_per_mm << " N/mm, " << force << " N";
      EXPECT_NEAR(sink, expect, 0.01 * expect) << "static stiffness should be exact";
      EXPECT_NEAR(probe.contact.normal_force_N, force, 0.01 * force);
      EXPECT_EQ(probe.contact.points_in_contact, 45);
      EXPECT_NEAR(probe.contact.force_along_minus_zE_N, force, 0.01 * force);
      EXPECT_NEAR(probe.contact.penetration_m, sink, 1e-6);
    }
  }
}

TEST(Tissue, WrenchOfATiltedFace) {
  // Face tilted about y_E over a flat patch: only one edge dips in; the
  // resultant acts there and its torque about E follows from the points.
  const TissueContactModel tissue;
  const FlatPatch patch(0.0, 1.0);
  Matrix3d R;
  R.col(0) = Vector3d(-1, 0, 0);
  R.col(1) = Vector3d(0, 1, 0);
  R.col(2) = Vector3d(0, 0, -1);
  R = Eigen::AngleAxisd(0.05, Vector3d::UnitY()).toRotationMatrix() * R;
  const Vector3d p_E(0.0, 0.0, 0.0005);
  ContactState c;
  tissue.compute(patch, 0.0, R, p_E, Vector3d::Zero(), Vector3d::Zero(), c);
  ASSERT_TRUE(c.in_contact);
  EXPECT_LT(c.points_in_contact, 45);
  Vector3d f = Vector3d::Zero(), tq = Vector3d::Zero();
  double fn = 0;
  for (const Vector3d& local : tissue.samplePoints()) {
    const Vector3d r = R * local;
    const double depth = -(p_E + r).z();
    if (depth <= 0) continue;
    const double fi = 1000.0 / 45.0 * depth;
    f += Vector3d(0, 0, fi);
    tq += r.cross(Vector3d(0, 0, fi));
    fn += fi;
  }
  EXPECT_NEAR((c.force_N - f).norm(), 0.0, 1e-12);
  EXPECT_NEAR((c.torque_Nm - tq).norm(), 0.0, 1e-12);
  EXPECT_NEAR(c.normal_force_N, fn, 1e-12);
  EXPECT_GT(c.point.x(), p_E.x() + 0.01);  // the face dips in on the +x side
}

TEST(Tissue, DampingAndGelFriction) {
  TissueContactConfig cfg;
  cfg.gel_viscosity_N_s_per_m = 5.0;
  const TissueContactModel tissue(cfg);
  const FlatPatch patch(0.0, 1.0, 0.02);
  Matrix3d R = Eigen::AngleAxisd(std::numbers::pi, Vector3d::UnitX()).toRotationMatrix();  // z_E down
  ContactState still, pressing, sliding, leaving;
  tissue.compute(patch, 0.0, R, Vector3d(0, 0, -0.005), Vector3d::Zero(), Vector3d::Zero(), still);
  tissue.compute(patch, 0.0, R, Vector3d(0, 0, -0.005), Vector3d(0, 0, -0.01), Vector3d::Zero(), pressing);
  tissue.compute(patch, 0.0, R, Vector3d(0, 0, -0.005), Vector3d(0, 0.02, 0), Vector3d::Zero(), sliding);
  tissue.compute(patch, 0.0, R, Vector3d(0, 0, -0.005), Vector3d(0, 0, 1.0), Vector3d::Zero(), leaving);
  EXPECT_NEAR(still.normal_force_N, 5.0, 1e-9);
  EXPECT_NEAR(pressing.normal_force_N, 5.0 + 0.02 * 1000.0 * 0.01, 1e-9);  // c = damping_s * k
  EXPECT_NEAR(sliding.force_N.y(), -5.0 * 0.02, 1e-9);                     // viscous gel
  EXPECT_NEAR(sliding.force_N.z(), 5.0, 1e-9);
  EXPECT_DOUBLE_EQ(leaving.normal_force_N, 0.0);  // never pulls
  EXPECT_FALSE(leaving.in_contact);
}

TEST(Tissue, BreathingRaisesThePenetrationByTheAmplitude) {
  const Subject s = builtinSubject("subject-1");
  const Anatomy a(s);
  const TissueContactModel tissue;
  const Vector3d skin = a.vertebrae()[5].skin_above_tip;  // T6
  Matrix3d R = Eigen::AngleAxisd(std::numbers::pi, Vector3d::UnitX()).toRotationMatrix();
  ContactState c0, c1;
  const Vector3d p_E = skin - Vector3d(0, 0, 0.004);
  tissue.compute(a, 0.0, R, p_E, Vector3d::Zero(), Vector3d::Zero(), c0);
  tissue.compute(a, 0.5 / s.breathing.rate_hz, R, p_E, Vector3d::Zero(), Vector3d::Zero(), c1);
  const double amp = 1e-3 * s.breathing.amplitude_mm;
  EXPECT_NEAR(c1.penetration_m - c0.penetration_m, amp, 0.05 * amp);
  EXPECT_GT(c1.normal_force_N, c0.normal_force_N + 0.5 * amp * 1000.0 * s.tissue.stiffness_N_per_mm);
}
