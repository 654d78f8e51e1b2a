// ContactForceObserver against the twin's ground truth: the contact force the
// tissue model puts on the probe, with the torques the twin's motors applied.
#include <gtest/gtest.h>

#include <cmath>
#include <memory>
#include <numbers>

#include "sonospine/control/contact_force_observer.hpp"
#include "sonospine/math/so3.hpp"
#include "sonospine/sim/twin.hpp"
#include "sonospine/sim/world.hpp"

using namespace sonospine;
using Eigen::Matrix3d;
using Eigen::Vector3d;

namespace {

/// A twin over a flat 2 N/mm patch, probe on the skin, no joint friction
/// (the observer models viscous damping, not Coulomb friction).
std::unique_ptr<sim::Twin> twinOnPatch(double stiffness_N_per_mm = 2.0) {
  sim::TwinConfig cfg;
  cfg.torque_mode_friction_fraction = 0.0;
  auto patch = std::make_shared<const sim::FlatPatch>(sim::kSkinTopZ_m - 0.03, stiffness_N_per_mm);
  auto twin = std::make_unique<sim::Twin>(cfg, std::shared_ptr<const sim::TissueSurface>(patch));
  EXPECT_TRUE(twin->placeProbeOnSkin(sim::kMidlineX_m, 0.0, 0.0).converged);
  return twin;
}

/// Task-space hold of the lateral position and orientation, free along z_E
/// where it pushes with force_N (gravity and Coriolis compensated).
robot::VecN pressTorque(const robot::RobotTerms& t, const Vector3d& p0, const Matrix3d& R0, double force_N,
                        const robot::VecN& qd) {
  Vector3d dp = p0 - t.p_E;
  dp.z() = 0.0;
  Eigen::Matrix<double, 6, 1> wrench;
  wrench.head<3>() = 2000.0 * dp - 40.0 * t.twist.head<3>() + force_N * t.R_E.col(2);
  wrench.tail<3>() = 50.0 * math::logSO3(R0 * t.R_E.transpose()) - 2.0 * t.twist.tail<3>();
  return t.h + t.J.transpose() * wrench - 0.5 * qd;
}

}  // namespace

TEST(ContactForceObserver, ReadsZeroInFreeMotionAndTheAppliedForceInContact) {
  auto twin = twinOnPatch();
  const robot::RobotModel& model = twin->robotModel();
  robot::RobotWorkspace ws(model);
  robot::RobotTerms t;
  control::ContactForceObserver obs(model);
  Matrix3d R0;
  Vector3d p0;
  twin->probePose(R0, p0);
  p0.z() += 0.02;  // 2 cm above the skin: free motion first
  const double dt = twin->timestep();
  double worst_free = 0.0, worst_contact = 0.0;
  for (int i = 0; i < 4000; ++i) {
    const robot::RobotState s = twin->jointState();
    robot::updateRobotTerms(model, s, ws, t);
    if (i > 0) obs.update(t, s.qd, twin->appliedTorque(), dt);
    const double truth = twin->contact().force_along_minus_zE_N;
    // 0-1 s: swing in free space towards p0 (accelerations of ~1 m/s^2);
    // 1-4 s: push with a force stepping 5 -> 12 N.
    double push = 0.0;
    Vector3d target = p0;
    if (i < 1000) {
      target.z() += 0.01 * std::sin(2.0 * std::numbers::pi * i * dt);
    } else {
      push = i < 2500 ? 5.0 : 12.0;
    }
    robot::VecN tau = pressTorque(t, target, R0, push, s.qd);
    if (i < 1000) {
      Vector3d dz = Vector3d::Zero();
      dz.z() = 600.0 * (target.z() - t.p_E.z()) - 40.0 * t.twist[2];
      tau += t.J.topRows<3>().transpose() * dz;
    }
    twin->setTorque(tau);
    twin->step();
    if (i > 20 && i < 1000) {
      ASSERT_EQ(truth, 0.0) << "the probe touched the skin at step " << i;
      worst_free = std::max(worst_free, std::abs(obs.normalForce_N()));
    }
    // Settled in contact (away from the step at 2.5 s).
    if ((i > 2000 && i < 2500) || i > 3200) worst_contact = std::max(worst_contact, std::abs(obs.normalForce_N() - truth));
  }
  EXPECT_LT(worst_free, 0.05);
  EXPECT_LT(worst_contact, 0.1);
  EXPECT_GT(twin->contact().force_along_minus_zE_N, 10.0);
}

TEST(ContactForceObserver, FollowsAPushFromThePatientWithinTheObserverTimeConstant) {
  // The probe presses 10 N; the patch comes up 2 mm in 30 ms (a cough's
  // onset). The estimate must cross the middle of the rise within 2/K of the
  // true force.
  auto twin = twinOnPatch(4.0);
  const robot::RobotModel& model = twin->robotModel();
  robot::RobotWorkspace ws(model);
  robot::RobotTerms t;
  control::ContactForceObserverConfig oc;
  control::ContactForceObserver obs(model, oc);
  Matrix3d R0;
  Vector3d p0;
  twin->probePose(R0, p0);
  const double dt = twin->timestep();
  double f_before = 0.0, f_peak = 0.0;
  double t_truth_mid = -1.0, t_obs_mid = -1.0;
  const int push_step = 2000, push_steps = 30;
  std::vector<std::pair<double, double>> trace;  // (truth, estimate) from the push on
  for (int i = 0; i < 2200; ++i) {
    const robot::RobotState s = twin->jointState();
    robot::updateRobotTerms(model, s, ws, t);
    if (i > 0) obs.update(t, s.qd, twin->appliedTorque(), dt);
    if (i >= push_step) {
      const double u = std::min(1.0, (i - push_step) / static_cast<double>(push_steps));
      const double a = 0.5 * (1.0 - std::cos(std::numbers::pi * u));
      const double da = u < 1.0 ? 0.5 * std::numbers::pi * std::sin(std::numbers::pi * u) / (push_steps * dt) : 0.0;
      twin->setSurfaceOffset(Vector3d(0, 0, 0.002 * a), Vector3d(0, 0, 0.002 * da));
      trace.emplace_back(twin->contact().force_along_minus_zE_N, obs.normalForce_N());
    }
    if (i == push_step - 1) f_before = twin->contact().force_along_minus_zE_N;
    twin->setTorque(pressTorque(t, p0, R0, 10.0, s.qd));
    twin->step();
  }
  for (const auto& [truth, est] : trace) f_peak = std::max(f_peak, truth);
  ASSERT_GT(f_peak - f_before, 3.0) << "the push must raise the force clearly";
  const double mid = 0.5 * (f_before + f_peak);
  for (std::size_t k = 0; k < trace.size(); ++k) {
    if (t_truth_mid < 0.0 && trace[k].first >= mid) t_truth_mid = k * dt;
    if (t_obs_mid < 0.0 && trace[k].second >= mid) t_obs_mid = k * dt;
  }
  ASSERT_GE(t_truth_mid, 0.0);
  ASSERT_GE(t_obs_mid, 0.0) << "the estimate never reached the middle of the rise";
  EXPECT_LT(t_obs_mid - t_truth_mid, 2.0 / oc.bandwidth_per_s);
  EXPECT_NEAR(f_before, 10.0, 0.5);
}
