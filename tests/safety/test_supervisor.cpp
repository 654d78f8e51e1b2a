// The safety supervisor on its own: every watchdog trips where it should and
// not before, ride-through glitches stay notices, commands never carry a NaN
// and the retract plan only ever lowers the force and moves away.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <limits>

#include "sonospine/control/supervisor.hpp"

using namespace sonospine;
using control::Fault;
using control::Supervisor;
using control::SupervisorConfig;
using robot::VecN;

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

const robot::JointLimits& limits() {
  static const robot::RobotModel m = robot::RobotModel::load(robot::defaultRobotModelPath());
  return m.limits();
}

robot::RobotState still() {
  robot::RobotState s;
  s.q << 0.0, -0.5, -0.8, 0.0, 1.2, 0.0;
  return s;
}

/// Feeds F/T samples at 100 Hz (arriving 1 ms before they are taken) with
/// the joint state and period checks of a 1 kHz loop, from t0 for `seconds`.
/// force(t) gives each sample; returns the time reached.
template <class F>
double feed(Supervisor& s, double t0, double seconds, F force, double ref = 10.0) {
  const robot::RobotState q = still();
  const long n = std::lround(seconds / 0.001);
  double t = t0;
  for (long k = 0; k < n; ++k) {
    t = t0 + 0.001 * static_cast<double>(k);
    s.screenJointState(t, q);
    if (k % 10 == 0) {
      const double f = force(t);
      s.screenForceSample(t, t - 0.001, f, true, ref);
    }
    s.checkPeriod(t, Eigen::Vector3d::Zero());
  }
  return t;
}

Supervisor fresh(SupervisorConfig cfg = {}) {
  Supervisor s(limits(), cfg);
  s.expectForce(true);
  return s;
}

}  // namespace

TEST(Supervisor, SteadyStreamsRaiseNothing) {
  Supervisor s = fresh();
  feed(s, 0.0, 2.0, [](double t) { return 10.0 + 0.5 * std::sin(7.0 * t); });
  EXPECT_FALSE(s.faulted());
  EXPECT_TRUE(s.events().empty());
}

TEST(Supervisor, TwoLostForceSamplesRideThroughThreeDoNot) {
  // The last sample is taken at 0.99 s; `lost` samples are then missing.
  for (int lost : {1, 2, 3}) {
    Supervisor s = fresh();
    feed(s, 0.0, 1.0, [](double) { return 10.0; });
    const double resume = 0.99 + 0.01 * (lost + 1);
    for (double t = 1.0; t < resume - 1e-9; t += 0.001) s.checkPeriod(t, Eigen::Vector3d::Zero());
    feed(s, resume, 0.5, [](double) { return 10.0; });
    EXPECT_EQ(s.faulted(), lost == 3) << lost << " lost samples";
    if (lost == 3) {
      EXPECT_EQ(s.fault(), Fault::ForceStream);
      EXPECT_FALSE(s.forceTrusted());
      EXPECT_NEAR(s.faultTime(), 0.99 + 0.036, 1.5e-3);  // more than 3 periods after the last sample
    }
  }
}

TEST(Supervisor, NanImplausibleRepeatedAndJumpingSamplesAreRejected) {
  Supervisor s = fresh();
  feed(s, 0.0, 0.5, [](double) { return 10.0; });
  const double t = 0.5;
  EXPECT_FALSE(s.screenForceSample(t, t - 0.001, kNaN, true, 10.0));
  EXPECT_FALSE(s.screenForceSample(t + 0.01, t + 0.009, 10.0, false, 10.0));       // flagged invalid
  EXPECT_FALSE(s.screenForceSample(t + 0.02, t + 0.019, 210.0, true, 10.0));       // the 200 N spike
  EXPECT_FALSE(s.screenForceSample(t + 0.03, t + 0.029, 45.0, true, 10.0));        // +35 N in one sample
  EXPECT_TRUE(s.screenForceSample(t + 0.031, t + 0.030, 10.2, true, 10.0));
  EXPECT_FALSE(s.screenForceSample(t + 0.04, t + 0.030, 10.2, true, 10.0));        // same time stamp again
  EXPECT_FALSE(s.screenForceSample(t + 0.09, t + 0.031, 10.2, true, 10.0));        // 59 ms old
  EXPECT_EQ(s.rejectedForceSamples(), 6);
  EXPECT_DOUBLE_EQ(s.lastForce(), 10.2);
  // None of them is a force to obey: no force fault, only notices.
  EXPECT_FALSE(s.faulted());
  EXPECT_FALSE(s.events().empty());
  for (const auto& e : s.events()) EXPECT_EQ(e.fault, Fault::None);
}

TEST(Supervisor, HardForceLimitNeedsTwoSamplesAndCanBeLowered) {
  {
    Supervisor s = fresh();
    feed(s, 0.0, 0.3, [](double) { return 24.0; }, 24.0);
    EXPECT_TRUE(s.screenForceSample(0.31, 0.309, 25.5, true, 25.5));
    EXPECT_FALSE(s.faulted());
    EXPECT_TRUE(s.screenForceSample(0.32, 0.319, 25.6, true, 25.5));
    EXPECT_EQ(s.fault(), Fault::ForceLimit);
  }
  {
    SupervisorConfig c;
    c.force_limit_N = 15.0;
    Supervisor s = fresh(c);
    feed(s, 0.0, 0.3, [](double t) { return t < 0.2 ? 14.0 : 15.5; }, 15.5);
    EXPECT_EQ(s.fault(), Fault::ForceLimit);
    EXPECT_LE(s.limitForceReference(0.4, 20.0, 20.0), 15.0);
  }
}

TEST(Supervisor, FastRiseAboveTheReferenceTripsTheRateWatchdog) {
  // 200 N/s from 10 N: trips once 2.5 N above the reference (about 13 ms later).
  Supervisor s = fresh();
  feed(s, 0.0, 1.0, [](double) { return 10.0; });
  feed(s, 1.0, 0.2, [](double t) { return 10.0 + 200.0 * (t - 1.0); });
  ASSERT_TRUE(s.faulted());
  EXPECT_EQ(s.fault(), Fault::ForceRate);
  EXPECT_LT(s.faultTime(), 1.05);
  // The same rise below the margin, or a slow one, does not.
  Supervisor slow = fresh();
  feed(slow, 0.0, 1.0, [](double) { return 10.0; });
  feed(slow, 1.0, 0.5, [](double t) { return 10.0 + 8.0 * (t - 1.0); });  // 8 N/s to 14 N
  EXPECT_FALSE(slow.faulted());
}

TEST(Supervisor, RateWatchdogIsTighterDuringTheSweep) {
  // 60 N/s from the reference: between a tighter sweep limit (50 N/s, 1.5 N)
  // and the one outside the sweep. It trips while sweeping (once 1.5 N above
  // the reference), not at contact onset, where such rises are normal.
  SupervisorConfig cfg;
  cfg.force_rate_limit_sweep_N_per_s = 50.0;
  cfg.force_rate_above_ref_sweep_N = 1.5;
  ASSERT_GT(cfg.force_rate_limit_N_per_s, 60.0);
  auto rise = [](double t) { return t < 1.0 ? 10.0 : std::min(16.0, 10.0 + 60.0 * (t - 1.0)); };
  Supervisor sweep = fresh(cfg);
  sweep.checkContact(0.0, 10.0, 10.0, true);
  feed(sweep, 0.0, 1.2, rise);
  ASSERT_TRUE(sweep.faulted());
  EXPECT_EQ(sweep.fault(), Fault::ForceRate);
  EXPECT_LT(sweep.faultTime(), 1.0 + (cfg.force_rate_above_ref_sweep_N + 1.0) / 60.0);
  Supervisor onset = fresh(cfg);
  onset.checkContact(0.0, 10.0, 10.0, false);
  feed(onset, 0.0, 1.08, rise);  // to 14.8 N: under reference + 5 N, so only the rate watchdog could trip
  EXPECT_FALSE(onset.faulted()) << (onset.events().empty() ? "" : onset.events().front().cause);
}

/// Like feed(), with the F/T late by `ft_lag_s` and the fast channel (the
/// joint-torque estimate) late by 4 ms and off by `estimate_offset_N`.
template <class F>
double feedWithEstimate(Supervisor& s, double t0, double seconds, F truth, double ref = 10.0, double ft_lag_s = 0.02,
                        double estimate_offset_N = -2.0) {
  const robot::RobotState q = still();
  const long n = std::lround(seconds / 0.001);
  double t = t0;
  for (long k = 0; k < n; ++k) {
    t = t0 + 0.001 * static_cast<double>(k);
    s.screenJointState(t, q);
    if (k % 10 == 0) s.screenForceSample(t, t - 0.001, truth(t - ft_lag_s), true, ref);
    s.checkPeriod(t, Eigen::Vector3d::Zero());
    s.checkForceEstimate(t, truth(t - 0.004) + estimate_offset_N, ref);
  }
  return t;
}

TEST(Supervisor, FastChannelTakesTheSensorLevelAndTripsBeforeTheSensor) {
  // A cough on a stiff back: +300 N/s from the 10 N reference at t = 1 s.
  auto cough = [](double t) { return t < 1.0 ? 10.0 : 10.0 + 300.0 * (t - 1.0); };
  Supervisor fast = fresh();
  feedWithEstimate(fast, 0.0, 1.0, cough);
  EXPECT_FALSE(fast.faulted());
  EXPECT_NEAR(fast.fastForce(), 10.0, 0.05) << "the offset brings the estimate to the F/T's level";
  feedWithEstimate(fast, 1.0, 0.2, cough);
  SupervisorConfig no_estimate;
  no_estimate.check_force_estimate = false;
  Supervisor sensor_only = fresh(no_estimate);
  feedWithEstimate(sensor_only, 0.0, 1.2, cough);
  ASSERT_TRUE(fast.faulted());
  ASSERT_TRUE(sensor_only.faulted());
  EXPECT_EQ(fast.fault(), Fault::ForceRate);
  EXPECT_NE(fast.events().front().cause.find("joint torques"), std::string::npos) << fast.events().front().cause;
  // The margin above the reference is reached after margin / 300 N/s, seen 4 ms late, plus 3 ms.
  EXPECT_LT(fast.faultTime(), 1.0 + SupervisorConfig{}.estimate_rate_above_ref_N / 300.0 + 0.004 + 0.003);
  EXPECT_LT(fast.faultTime(), sensor_only.faultTime() - 0.015);
  EXPECT_TRUE(std::isnan(sensor_only.fastForce())) << "switched off: no channel";
}

TEST(Supervisor, FastChannelIgnoresSlowChangesAndNaNAndHoldsTheHardLimit) {
  // Breathing-like change of 8 N/s up to 14 N: no fault.
  Supervisor slow = fresh();
  feedWithEstimate(slow, 0.0, 1.5, [](double t) { return t < 1.0 ? 10.0 : std::min(14.0, 10.0 + 8.0 * (t - 1.0)); });
  EXPECT_FALSE(slow.faulted()) << (slow.events().empty() ? "" : slow.events().front().cause);
  // No estimate this period: no value, no check.
  slow.checkForceEstimate(1.5, kNaN, 10.0);
  EXPECT_TRUE(std::isnan(slow.fastForce()));
  EXPECT_FALSE(slow.faulted());
  // Above the hard limit for the 3 ms it takes, with the rate watchdogs
  // out of the way: ForceLimit from the fast channel, 15 ms or more before
  // the F/T's two samples above it.
  SupervisorConfig cfg;
  cfg.force_above_ref_N = 50.0;
  cfg.force_rate_limit_N_per_s = cfg.force_rate_limit_sweep_N_per_s = cfg.estimate_rate_limit_N_per_s = 1e6;
  auto ramp = [](double t) { return t < 1.0 ? 10.0 : 10.0 + 200.0 * (t - 1.0); };  // 25 N at 1.075 s
  Supervisor limit = fresh(cfg);
  feedWithEstimate(limit, 0.0, 1.2, ramp);
  cfg.check_force_estimate = false;
  Supervisor limit_sensor = fresh(cfg);
  feedWithEstimate(limit_sensor, 0.0, 1.2, ramp);
  ASSERT_TRUE(limit.faulted());
  ASSERT_TRUE(limit_sensor.faulted());
  EXPECT_EQ(limit.fault(), Fault::ForceLimit);
  EXPECT_NE(limit.events().front().cause.find("joint torques"), std::string::npos) << limit.events().front().cause;
  EXPECT_LT(limit.faultTime(), 1.075 + 0.004 + 0.006);
  EXPECT_LT(limit.faultTime(), limit_sensor.faultTime() - 0.015);
}

TEST(Supervisor, ForceAboveTheReferenceForTooLong) {
  // A slow rise (20 N/s, under the rate limit) past reference + 5 N at 0.75 s.
  Supervisor s = fresh();
  feed(s, 0.0, 0.5, [](double) { return 10.0; });
  auto rise = [](double t) { return std::min(15.5, 10.0 + 20.0 * (t - 0.5)); };
  feed(s, 0.5, 0.29, rise);
  EXPECT_FALSE(s.faulted());  // above the margin for less than 50 ms
  feed(s, 0.79, 0.03, rise);
  EXPECT_EQ(s.fault(), Fault::ForceAboveReference);
}

TEST(Supervisor, JointStateScreening) {
  Supervisor s(limits());
  robot::RobotState q = still();
  q.qd.setConstant(0.1);
  double t = 0.0;
  for (int k = 0; k < 100; ++k, t += 0.001) {
    s.screenJointState(t, q);
    q.q += q.qd * 0.001;
  }
  EXPECT_FALSE(s.faulted());
  // One NaN sample: rejected, the last good state handed on.
  robot::RobotState bad = q;
  bad.q[2] = kNaN;
  const robot::RobotState& used = s.screenJointState(t, bad);
  EXPECT_TRUE(used.q.allFinite());
  EXPECT_FALSE(s.faulted());
  t += 0.001;
  q.q += q.qd * 0.002;
  s.screenJointState(t, q);  // consistent again with the last good one
  EXPECT_FALSE(s.faulted());
  EXPECT_EQ(s.rejectedJointStates(), 1);
  // Noise of 2 mrad: inconsistent with the velocities; more than 3 periods -> fault.
  robot::RobotState noisy = q;
  for (int k = 0; k < 5; ++k) {
    t += 0.001;
    noisy.q = q.q + q.qd * 0.001 * (k + 1) + VecN::Constant((k % 2 ? 1 : -1) * 0.002);
    s.screenJointState(t, noisy);
  }
  EXPECT_EQ(s.fault(), Fault::JointStream);
}

TEST(Supervisor, FrozenJointStateIsStaleOnlyWhileMoving) {
  Supervisor still_arm(limits());
  robot::RobotState q = still();
  for (int k = 0; k < 50; ++k) still_arm.screenJointState(0.001 * k, q);
  EXPECT_FALSE(still_arm.faulted());  // a still arm may repeat its state
  Supervisor moving(limits());
  q.qd.setConstant(0.05);
  for (int k = 0; k < 3; ++k) {
    moving.screenJointState(0.001 * k, q);
    q.q += q.qd * 0.001;
  }
  for (int k = 3; k < 10; ++k) moving.screenJointState(0.001 * k, q);  // frozen while qd says it moves
  EXPECT_EQ(moving.fault(), Fault::JointStream);
}

TEST(Supervisor, JointLimitAndSpeed) {
  {
    Supervisor s(limits());
    robot::RobotState q = still();
    q.q[1] = limits().q_max_rad[1] - 0.02;
    s.screenJointState(0.0, q);
    s.checkPeriod(0.0, Eigen::Vector3d::Zero());
    EXPECT_EQ(s.fault(), Fault::JointLimit);
  }
  {
    Supervisor s(limits());
    robot::RobotState q = still();
    q.qd[0] = 0.6 * limits().qd_max_rad_per_s[0];
    s.screenJointState(0.0, q);
    s.checkPeriod(0.0, Eigen::Vector3d::Zero());
    EXPECT_EQ(s.fault(), Fault::JointSpeed);
  }
}

TEST(Supervisor, WorkspaceBox) {
  SupervisorConfig c;
  c.workspace_min = Eigen::Vector3d(-0.1, -0.2, 0.0);
  c.workspace_max = Eigen::Vector3d(0.1, 0.2, 0.3);
  Supervisor s(limits(), c);
  s.checkPeriod(0.0, Eigen::Vector3d(0.0, 0.1, 0.1));
  EXPECT_FALSE(s.faulted());
  s.checkPeriod(0.001, Eigen::Vector3d(0.0, 0.1, -0.01));
  EXPECT_EQ(s.fault(), Fault::Workspace);
}

TEST(Supervisor, ImageStreamToleratesTwoDroppedFramesNotThree) {
  for (int dropped : {1, 2, 3}) {
    Supervisor s(limits());
    s.expectImages(true, 0.0);
    double t = 0.0;
    int frame = 0;
    for (int k = 0; k <= 1500; ++k, t = 0.001 * k) {
      if (k % 100 == 0) {
        const bool lost = frame >= 5 && frame < 5 + dropped;
        s.screenImage(t, !lost, true, 0.002, 0.8);
        ++frame;
      }
      s.checkPeriod(t, Eigen::Vector3d::Zero());
    }
    EXPECT_EQ(s.faulted(), dropped == 3) << dropped << " dropped frames";
    if (dropped == 3) {
      EXPECT_EQ(s.fault(), Fault::ImageStream);
    }
  }
  Supervisor s(limits());
  EXPECT_FALSE(s.screenImage(0.0, true, true, kNaN, 0.8));
  EXPECT_FALSE(s.screenImage(0.1, true, true, 0.05, 0.8));  // beyond half the image width
  EXPECT_TRUE(s.screenImage(0.2, true, false, 0.0, 0.0));
}

TEST(Supervisor, QpFailuresRideThroughThreeStepsThenFault) {
  Supervisor s(limits());
  for (int k = 0; k < 3; ++k) EXPECT_FALSE(s.checkQp(0.001 * k, control::QpStatus::MaxIterations));
  EXPECT_TRUE(s.checkQp(0.003, control::QpStatus::Optimal));
  EXPECT_FALSE(s.faulted());
  for (int k = 0; k < 4; ++k) s.checkQp(0.004 + 0.001 * k, control::QpStatus::Infeasible);
  EXPECT_EQ(s.fault(), Fault::QpFailure);
}

TEST(Supervisor, LostContactOnlyDuringTheSweep) {
  Supervisor s(limits());
  for (int k = 0; k < 500; ++k) s.checkContact(0.001 * k, 0.2, 10.0, false);
  EXPECT_FALSE(s.faulted());
  for (int k = 0; k < 150; ++k) s.checkContact(0.5 + 0.001 * k, 0.2, 10.0, true);
  EXPECT_FALSE(s.faulted());  // 150 ms
  for (int k = 150; k < 260; ++k) s.checkContact(0.5 + 0.001 * k, 0.2, 10.0, true);
  EXPECT_EQ(s.fault(), Fault::LostContact);
}

TEST(Supervisor, SensorDisagreeingWithTheAppliedForceIsABiasFault) {
  Supervisor s(limits());
  double t = 0.0;
  // Baseline: the arm applies 0.8 N more than the sensor reads (model error).
  for (; t < 0.5; t += 0.001) s.checkForceConsistency(t, 10.0, 10.8, true, false);
  for (; t < 1.5; t += 0.001) s.checkForceConsistency(t, 10.0 + 0.3 * std::sin(20 * t), 10.8, false, true);
  EXPECT_FALSE(s.faulted());
  // The sensor drifts 5 N low over 1 s while the arm pushes to keep it at 10 N.
  for (double t1 = t; t < t1 + 2.0; t += 0.001) {
    const double drift = std::min(5.0, 5.0 * (t - t1));
    s.checkForceConsistency(t, 10.0, 10.8 + drift, false, true);
    if (s.faulted()) break;
  }
  ASSERT_EQ(s.fault(), Fault::ForceInconsistent);
  EXPECT_FALSE(s.forceTrusted());
}

TEST(Supervisor, FirstFaultDecidesLaterOnesAreLogged) {
  Supervisor s(limits());
  s.operatorStop(1.0, "test");
  s.checkQp(1.1, control::QpStatus::Infeasible);
  for (int k = 0; k < 5; ++k) s.checkQp(1.101 + 0.001 * k, control::QpStatus::Infeasible);
  s.operatorStop(1.2, "again");
  EXPECT_EQ(s.fault(), Fault::OperatorStop);
  EXPECT_DOUBLE_EQ(s.faultTime(), 1.0);
  int faults = 0;
  for (const auto& e : s.events()) faults += e.fault != Fault::None;
  EXPECT_EQ(faults, 2);  // the stop and the QP failure, each once
  s.describeAction("retract");
  EXPECT_EQ(s.events().front().action, "retract");
}

TEST(Supervisor, CommandsNeverCarryNanAndStayInsideTheLimits) {
  Supervisor s(limits());
  const VecN& tau_max = limits().tau_max_Nm;
  const VecN hold = VecN::Constant(1.0);
  VecN tau = VecN::Constant(2.0);
  tau[3] = kNaN;
  VecN out = s.sanitizeTorque(0.0, tau, hold);
  EXPECT_TRUE(out.allFinite());
  EXPECT_TRUE(out.isApprox(hold));
  EXPECT_EQ(s.fault(), Fault::NonFiniteCommand);
  // Even with a non-finite hold command: the last good command.
  out = s.sanitizeTorque(0.001, VecN::Constant(kNaN), VecN::Constant(kNaN));
  EXPECT_TRUE(out.isApprox(hold));
  out = s.sanitizeTorque(0.002, 10.0 * tau_max, hold);
  EXPECT_TRUE(out.isApprox(tau_max));
  out = s.sanitizeTorque(0.003, VecN::Constant(std::numeric_limits<double>::infinity()), VecN::Constant(kNaN));
  EXPECT_TRUE(out.allFinite());
  EXPECT_EQ(s.sanitizedCommands(), 3);

  Supervisor v(limits());
  robot::RobotState q = still();
  VecN qd = VecN::Constant(0.1);
  qd[0] = kNaN;
  EXPECT_TRUE(v.sanitizeVelocity(0.0, qd, q.q).isZero());
  EXPECT_TRUE(v.sanitizeVelocity(0.0, VecN::Constant(100.0), q.q).isApprox(limits().qd_max_rad_per_s));
  q.q[4] = limits().q_min_rad[4] + 0.01;  // inside the margin: no further towards the limit
  const VecN cmd = v.sanitizeVelocity(0.0, VecN::Constant(-0.2), q.q);
  EXPECT_EQ(cmd[4], 0.0);
  EXPECT_EQ(cmd[3], -0.2);
  EXPECT_EQ(v.sanitizeVelocity(0.0, VecN::Constant(0.2), q.q)[4], 0.2);  // away from it: allowed
}

TEST(Supervisor, ForceReferenceIsCappedAndSlewLimitedUpwards) {
  Supervisor s(limits());
  double f = 0.0;
  for (int k = 0; k <= 100; ++k) f = s.limitForceReference(0.001 * k, 10.0, 0.0);
  EXPECT_NEAR(f, 2.0, 1e-9);  // 20 N/s for 0.1 s
  // Up to the force already sensed at once (no harder push than now).
  EXPECT_NEAR(s.limitForceReference(0.101, 10.0, 8.0), 8.0, 1e-9);
  // Down: at once.
  EXPECT_NEAR(s.limitForceReference(0.102, 1.0, 8.0), 1.0, 1e-12);
  EXPECT_LE(s.limitForceReference(10.0, 80.0, 80.0), 25.0);
  EXPECT_EQ(s.limitForceReference(10.001, kNaN, 0.0), 0.0);
}

TEST(Supervisor, RetractPlanOnlyLowersTheForceAndMovesAway) {
  Supervisor s(limits());
  s.operatorStop(2.0, "test");
  Eigen::Matrix3d R = Eigen::AngleAxisd(0.3, Eigen::Vector3d(1, 1, 0).normalized()).toRotationMatrix();
  const Eigen::Vector3d p0(0.3, 0.1, 0.2);
  const control::RetractPlan plan = s.planRetract(2.0, p0, R, 12.0, true);
  EXPECT_NEAR(plan.f0_N, 12.0, 1e-12);
  EXPECT_NEAR(plan.ramp_s, 12.0 / s.config().retract_force_rate_N_per_s, 1e-12);
  double f_prev = 1e9, out_prev = -1e9;
  for (double t = 1.9; t < 5.0; t += 0.001) {
    const double f = plan.forceAt(t);
    EXPECT_LE(f, f_prev + 1e-12);
    EXPECT_GE(f, 0.0);
    f_prev = f;
    Eigen::Vector3d p, v;
    plan.liftAt(std::max(t, 2.0), p, v);
    const double out = (p - p0).dot(-R.col(2));
    EXPECT_GE(out, out_prev - 1e-12);
    EXPECT_NEAR((p - p0 - out * -R.col(2)).norm(), 0.0, 1e-12);  // straight along -z_E
    out_prev = out;
  }
  EXPECT_NEAR(out_prev, s.config().retract_m, 1e-9);
  EXPECT_NEAR(plan.forceAt(2.0 + plan.ramp_s), 0.0, 1e-9);
  // A push by the patient ramps faster; out of contact there is no force phase.
  Supervisor o(limits());
  o.raise(0.0, Fault::ForceLimit, "test");
  EXPECT_LT(o.planRetract(0.0, p0, R, 12.0, true).ramp_s, plan.ramp_s);
  EXPECT_EQ(o.planRetract(0.0, p0, R, 12.0, false).ramp_s, 0.0);
}

TEST(Supervisor, QpFreeLiftMovesAlongTheGivenDirection) {
  static const robot::RobotModel m = robot::RobotModel::load(robot::defaultRobotModelPath());
  robot::RobotWorkspace ws(m);
  robot::RobotTerms terms;
  robot::RobotState st = still();
  robot::updateRobotTerms(m, st, ws, terms);
  const Eigen::Vector3d v = -terms.R_E.col(2) * 0.02;
  const VecN qd = Supervisor::liftVelocity(terms.J, v);
  const Eigen::Matrix<double, 6, 1> twist = terms.J * qd;
  EXPECT_NEAR((twist.head<3>() - v).norm(), 0.0, 1e-4);
  EXPECT_NEAR(twist.tail<3>().norm(), 0.0, 1e-3);
}
