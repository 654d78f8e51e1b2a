#include <gtest/gtest.h>

#include <cmath>
#include <map>
#include <random>

#include "sonospine/math/so3.hpp"
#include "sonospine/sim/twin.hpp"
#include "sonospine/sim/world.hpp"

using namespace sonospine;
using namespace sonospine::sim;
using Eigen::Matrix3d;
using Eigen::Vector3d;

namespace {

std::shared_ptr<const Anatomy> anatomyOf(const std::string& name) {
  return std::make_shared<const Anatomy>(builtinSubject(name));
}

/// Joint-space PD around q0 with gravity and Coriolis compensation.
robot::VecN holdTorque(const Twin& twin, robot::RobotWorkspace& ws, const robot::VecN& q0, double kp = 300.0,
                       double kd = 20.0) {
  robot::RobotTerms t;
  const robot::RobotState s = twin.jointState();
  robot::updateRobotTerms(twin.robotModel(), s, ws, t);
  return t.h + kp * (q0 - s.q) - kd * s.qd;
}

}  // namespace

TEST(Twin, WholeSpineIsReachableWithTheProbeNormalToTheSkin) {
  const robot::RobotModel model = robot::RobotModel::load(robot::defaultRobotModelPath());
  robot::RobotWorkspace ws(model);
  std::vector<Subject> subjects;
  for (const auto& n : builtinSubjectNames()) subjects.push_back(builtinSubject(n));
  // The extremes of the schema: tallest and shortest, heaviest, largest curves.
  subjects.push_back(parseSubject("height_m: 2.1\nbmi: 45\nspine: {curve: double, cobb_deg: 80, secondary_cobb_deg: 80,"
                                  " kyphosis_deg: 80, lordosis_deg: 80}\nbreathing: {amplitude_mm: 20}", "tall.yaml"));
  subjects.push_back(parseSubject("height_m: 1.4\nbmi: 15\nspine: {curve: lumbar, cobb_deg: 80, apex_level: L4}", "short.yaml"));
  const auto& lim = model.limits();
  const size_t builtins = subjects.size() - 2;
  for (size_t si = 0; si < subjects.size(); ++si) {
    const Subject& s = subjects[si];
    const Anatomy a(s);
    // The skin over every tip T1..L5, and midway between the L5 and S1 tips (where the sweep starts).
    const auto& vs = a.vertebrae();
    std::vector<Vector3d> over;
    for (int i = 0; i < kNumVertebrae; ++i) over.push_back(vs[static_cast<size_t>(i)].skin_above_tip);
    over.push_back(0.5 * (vs[static_cast<size_t>(levelIndex("L5"))].skin_above_tip + vs[static_cast<size_t>(levelIndex("S1"))].skin_above_tip));
    for (size_t i = 0; i < over.size(); ++i) {
      for (double dx : {-0.03, 0.0, 0.03}) {
        for (double depth : {0.0, 0.015}) {
          const Vector3d& p = over[i];
          const SkinSample sk = a.skin(p.x() + dx, p.y(), 0.0);
          const Vector3d target = Vector3d(p.x() + dx, p.y(), sk.z) - depth * sk.normal();
          const Matrix3d R = probeOrientationOnSkin(sk.normal());
          const IkResult r = solveProbeIk(model, ws, R, target, probeDownSeed());
          ASSERT_TRUE(r.converged) << s.name << " " << (i < kNumVertebrae ? levelName(static_cast<int>(i)) : "L5/S1")
                                   << " dx " << dx << ": " << r.position_error_m
                                   << " m, " << r.orientation_error_rad << " rad";
          Matrix3d R_E;
          Vector3d p_E;
          robot::probePose(model, r.q, ws, R_E, p_E);
          EXPECT_LT((p_E - target).norm(), 1e-5);
          EXPECT_LT((R_E - R).norm(), 1e-4);
          if (si < builtins) {
            EXPECT_LT(R_E.col(2).z(), -0.7);  // pointing down into the back
          }
          for (int j = 0; j < robot::kDof; ++j) {
            EXPECT_GE(r.q[j], lim.q_min_rad[j]);
            EXPECT_LE(r.q[j], lim.q_max_rad[j]);
          }
        }
      }
    }
  }
}

TEST(Twin, PlacesTheProbeOnTheSkin) {
  Twin twin(TwinConfig{}, anatomyOf("subject-2"));
  const Vector3d p = twin.anatomy()->vertebrae()[10].skin_above_tip;
  const IkResult r = twin.placeProbeOnSkin(p.x(), p.y(), 0.003);
  ASSERT_TRUE(r.converged);
  Matrix3d R;
  Vector3d pe;
  twin.probePose(R, pe);
  const SkinSample sk = twin.surface().skin(p.x(), p.y(), 0.0);
  EXPECT_LT((pe - (Vector3d(p.x(), p.y(), sk.z) - 0.003 * sk.normal())).norm(), 1e-5);
  EXPECT_LT((R.col(2) + sk.normal()).norm(), 1e-4);
  EXPECT_DOUBLE_EQ(twin.time(), 0.0);
  twin.step();  // the first step sees the indentation
  EXPECT_TRUE(twin.contact().in_contact);
  EXPECT_NEAR(twin.contact().penetration_m, 0.003, 0.0015);
}

TEST(Twin, ForceSensorReadsTheContactForceWithinItsNoise) {
  TwinConfig cfg;
  cfg.seed = 42;
  Twin twin(cfg, anatomyOf("subject-1"));
  const Vector3d p = twin.anatomy()->vertebrae()[7].skin_above_tip;
  ASSERT_TRUE(twin.placeProbeOnSkin(p.x(), p.y(), 0.006).converged);
  const robot::VecN q0 = twin.jointState().q;
  robot::RobotWorkspace ws(twin.robotModel());
  const ToolLoad tool = twin.toolLoad();
  EXPECT_NEAR(tool.mass_kg, 0.25, 1e-12);
  EXPECT_NEAR(tool.com_m.z(), 0.06, 1e-12);
  const Vector3d g(0, 0, -9.81);
  // Expected noise-free reading at each step: the tool's weight plus the true
  // contact wrench, in the sensor frame.
  std::map<long, Wrench> expected;
  std::map<long, double> fc_true;
  std::vector<Wrench> residual;
  std::vector<double> fc_error;
  FtSample sample;
  for (int i = 0; i < 3500; ++i) {
    const Matrix3d R_S = twin.sensorRotation();
    Matrix3d R_E;
    Vector3d p_E;
    twin.probePose(R_E, p_E);
    const long key = std::lround(twin.time() * 1e6);
    twin.setTorque(holdTorque(twin, ws, q0));
    twin.step();
    const ContactState& c = twin.contact();
    const Vector3d p_S = p_E - 0.12 * R_E.col(2);
    Wrench w;
    w.head<3>() = R_S.transpose() * (tool.mass_kg * g + c.force_N);
    w.tail<3>() = R_S.transpose() * (tool.com_m.z() * R_S.col(2).cross(tool.mass_kg * g) + c.torque_Nm +
                                     (p_E - p_S).cross(c.force_N));
    expected[key] = w;
    fc_true[key] = c.force_along_minus_zE_N;
    if (twin.takeFtSample(sample) && twin.time() > 1.5) {
      EXPECT_NEAR(sample.arrival_s - sample.measured_s, cfg.ft.latency_s, 1e-9);
      const long mk = std::lround(sample.measured_s * 1e6);
      ASSERT_EQ(expected.count(mk), 1u);
      residual.push_back(sample.wrench - twin.ftSensor().bias() - expected[mk]);
      fc_error.push_back(contactForceEstimate_N(sample.wrench, R_S, tool, twin.ftSensor().bias()) - fc_true[mk]);
    }
  }
  EXPECT_TRUE(twin.contact().in_contact);
  EXPECT_GT(twin.contact().force_along_minus_zE_N, 3.0);
  ASSERT_NEAR(static_cast<double>(residual.size()), 200.0, 1.0);  // 100 Hz over 2 s
  Wrench mean = Wrench::Zero(), sq = Wrench::Zero();
  for (const Wrench& r : residual) mean += r;
  mean /= static_cast<double>(residual.size());
  for (const Wrench& r : residual) sq += (r - mean).cwiseAbs2();
  const Wrench stdv = (sq / static_cast<double>(residual.size() - 1)).cwiseSqrt();
  const double n = std::sqrt(static_cast<double>(residual.size()));
  Wrench noise;
  noise << cfg.ft.force_noise_std_N, cfg.ft.torque_noise_std_Nm;
  for (int i = 0; i < 6; ++i) {
    EXPECT_LT(std::abs(mean[i]), 4.0 * noise[i] / n + 0.02 * (i < 3 ? 1.0 : 0.01)) << "axis " << i;
    EXPECT_NEAR(stdv[i], noise[i], 0.2 * noise[i]) << "axis " << i;
  }
  double fc_mean = 0.0;
  for (double e : fc_error) fc_mean += e;
  fc_mean /= static_cast<double>(fc_error.size());
  // The sensor orientation used for the estimate is that of the arrival, 10 ms
  // after the measured state; the arm is still.
  EXPECT_LT(std::abs(fc_mean), 4.0 * cfg.ft.force_noise_std_N.z() / n + 0.02);
}

TEST(Twin, ForceSensorInFreeAirReadsTheProbeWeight) {
  TwinConfig cfg;
  cfg.ft.force_bias_std_N.setZero();
  cfg.ft.torque_bias_std_Nm.setZero();
  Twin twin(cfg, anatomyOf("phantom"));
  const Vector3d p = twin.anatomy()->vertebrae()[7].skin_above_tip;
  ASSERT_TRUE(twin.placeProbeOnSkin(p.x(), p.y(), -0.05).converged);  // 5 cm above the skin
  const robot::VecN q0 = twin.jointState().q;
  robot::RobotWorkspace ws(twin.robotModel());
  Eigen::Vector3d sum = Eigen::Vector3d::Zero();
  int count = 0;
  FtSample s;
  for (int i = 0; i < 2000; ++i) {
    twin.setTorque(holdTorque(twin, ws, q0));
    twin.step();
    EXPECT_FALSE(twin.contact().in_contact);
    if (twin.takeFtSample(s) && twin.time() > 1.0) {
      sum += s.wrench.head<3>();
      ++count;
    }
  }
  const Vector3d weight = 0.25 * 9.81 * (twin.sensorRotation().transpose() * -Vector3d::UnitZ());
  EXPECT_NEAR(weight.z(), 2.4525, 0.01);  // the probe points down
  EXPECT_LT((sum / count - weight).norm(), 4.0 * 1.2 / std::sqrt(count) + 0.02);
}

TEST(Twin, RobotPressingAFlatPatchSinksByForceOverStiffness) {
  // A "rigid table" patch of 5 N/mm; the arm pushes along z_E with J^T f on
  // top of gravity compensation, joint damping, and a stiff hold of the
  // orientation and of the lateral position.
  for (double force : {7.0, 10.0, 15.0}) {
    const double k = 5.0;
    auto patch = std::make_shared<const FlatPatch>(kSkinTopZ_m - 0.03, k);
    Twin twin(TwinConfig{}, std::shared_ptr<const TissueSurface>(patch));
    ASSERT_TRUE(twin.placeProbeOnSkin(kMidlineX_m, 0.0, 0.0).converged);
    robot::RobotWorkspace ws(twin.robotModel());
    Matrix3d R0;
    Vector3d p0;
    twin.probePose(R0, p0);
    robot::RobotTerms t;
    for (int i = 0; i < 3000; ++i) {
      const robot::RobotState s = twin.jointState();
      robot::updateRobotTerms(twin.robotModel(), s, ws, t);
      Eigen::Matrix<double, 6, 1> wrench;
      Vector3d dp = p0 - t.p_E;
      dp.z() = 0.0;  // free along the normal
      wrench.head<3>() = 2000.0 * dp - 40.0 * t.twist.head<3>() + force * t.R_E.col(2);
      wrench.tail<3>() = 50.0 * math::logSO3(R0 * t.R_E.transpose()) - 2.0 * t.twist.tail<3>();
      twin.setTorque(t.h + t.J.transpose() * wrench - 0.5 * s.qd);
      twin.step();
    }
    const double sink = twin.contact().mean_penetration_m;
    const double expect = force / (1000.0 * k);
    EXPECT_NEAR(sink, expect, 0.10 * expect) << force << " N";
    EXPECT_NEAR(twin.contact().force_along_minus_zE_N, force, 0.10 * force);
  }
}

TEST(Twin, VelocityModeTracksTheCommandAfterTheLatency) {
  TwinConfig cfg;
  cfg.mode = ActuationMode::Velocity;
  Twin twin(cfg, anatomyOf("phantom"));
  const Vector3d p = twin.anatomy()->vertebrae()[8].skin_above_tip;
  ASSERT_TRUE(twin.placeProbeOnSkin(p.x(), p.y(), -0.05).converged);
  const robot::VecN q0 = twin.jointState().q;
  // Zero command: the servo holds the arm against gravity.
  twin.setJointVelocityCommand(robot::VecN::Zero());
  twin.advance(0.5);
  EXPECT_LT((twin.jointState().q - q0).cwiseAbs().maxCoeff(), 2e-3);
  // A step in the command is invisible for the latency, then tracked.
  robot::VecN cmd;
  cmd << 0.2, -0.1, 0.1, 0.3, -0.2, 0.5;
  const double t_cmd = twin.time();
  twin.setJointVelocityCommand(cmd);
  while (twin.time() < t_cmd + cfg.velocity.latency_s - 1e-9) {
    twin.step();
    EXPECT_LT(twin.jointState().qd.cwiseAbs().maxCoeff(), 0.01) << twin.time() - t_cmd;
  }
  twin.advance(0.2);
  EXPECT_LT((twin.jointState().qd - cmd).cwiseAbs().maxCoeff(), 0.01);
  const auto& lim = twin.robotModel().limits();
  EXPECT_TRUE((twin.appliedTorque().cwiseAbs().array() <= lim.tau_max_Nm.array() + 1e-9).all());
  // The joints travel what the command integrates to: the servo latches the
  // stop command after the same latency as the start.
  const double t_stop = twin.time();
  twin.setJointVelocityCommand(robot::VecN::Zero());
  twin.advance(0.3);
  EXPECT_LT((twin.jointState().q - q0 - cmd * (t_stop - t_cmd)).cwiseAbs().maxCoeff(), 0.005);
  EXPECT_LT(twin.jointState().qd.cwiseAbs().maxCoeff(), 0.01);
}

TEST(Twin, VelocityModeIsTorqueLimited) {
  TwinConfig cfg;
  cfg.mode = ActuationMode::Velocity;
  Twin twin(cfg, anatomyOf("phantom"));
  robot::VecN cmd = robot::VecN::Constant(3.0);  // large: saturates the actuators at first
  twin.setJointVelocityCommand(cmd);
  const auto& lim = twin.robotModel().limits();
  bool saturated = false;
  for (int i = 0; i < 100; ++i) {
    twin.step();
    const robot::VecN tau = twin.appliedTorque();
    EXPECT_TRUE((tau.cwiseAbs().array() <= lim.tau_max_Nm.array() + 1e-9).all());
    saturated = saturated || ((tau.cwiseAbs() - lim.tau_max_Nm).array().abs() < 1e-9).any();
  }
  EXPECT_TRUE(saturated);
}

TEST(Twin, DeterministicForASeed) {
  auto run = [](std::uint64_t seed) {
    TwinConfig cfg;
    cfg.seed = seed;
    cfg.camera.width = 40;
    cfg.camera.height = 24;
    Twin twin(cfg, anatomyOf("subject-4"));
    std::vector<double> out;
    robot::RobotWorkspace ws(twin.robotModel());
    const robot::VecN q0 = twin.jointState().q;
    FtSample s;
    for (int i = 0; i < 300; ++i) {
      twin.setTorque(holdTorque(twin, ws, q0));
      twin.step();
      if (twin.takeFtSample(s)) out.push_back(s.wrench[2]);
    }
    for (const auto& p : twin.captureDepth().points) out.push_back(p.z());
    out.push_back(twin.jointState().q[1]);
    return out;
  };
  const auto a = run(5), b = run(5), c = run(6);
  EXPECT_EQ(a, b);
  EXPECT_NE(a, c);
}

TEST(Twin, DepthCloudLiesOnTheSkinWithinItsNoiseModel) {
  TwinConfig cfg;
  cfg.camera.width = 160;
  cfg.camera.height = 90;
  Twin twin(cfg, anatomyOf("subject-2"));
  const PointCloud pc = twin.captureDepth();
  const size_t pixels = static_cast<size_t>(cfg.camera.width * cfg.camera.height);
  ASSERT_GT(pc.points.size(), pixels / 2);
  // Residual along each pixel's ray, normalised by the model's sigma.
  double sum = 0, sum2 = 0;
  int n = 0, near_back = 0;
  for (size_t i = 0; i < pc.points.size(); ++i) {
    const Vector3d d = (pc.points[i] - pc.camera_position).normalized();
    const double cos_axis = d.dot(pc.camera_R.col(2));
    const auto s = raycastSurface(twin.surface(), pc.camera_position, d, 5.0, 0.0);
    ASSERT_TRUE(s.has_value());
    const double z_true = *s * cos_axis;
    const double z_meas = (pc.points[i] - pc.camera_position).norm() * cos_axis;
    EXPECT_NEAR(pc.depth_std_m[i], depthNoiseStd_m(cfg.camera, z_true), 1e-9);
    const double r = (z_meas - z_true) / pc.depth_std_m[i];
    sum += r;
    sum2 += r * r;
    ++n;
    EXPECT_NEAR(pc.depth_image_m[static_cast<size_t>(pc.pixel[i])], z_meas, 1e-5);
    if (std::abs(pc.points[i].x() - kMidlineX_m) < 0.08 && std::abs(pc.points[i].y()) < 0.2) ++near_back;
  }
  const double mean = sum / n, stdv = std::sqrt(sum2 / n - mean * mean);
  EXPECT_LT(std::abs(mean), 0.05);
  EXPECT_NEAR(stdv, 1.0, 0.05);
  EXPECT_GT(near_back, 800);
  // Holes: about the configured fraction of the pixels that see the surface.
  int holes = 0;
  for (float z : pc.depth_image_m) holes += z == 0.0f ? 1 : 0;
  const double hole_fraction = static_cast<double>(holes) / static_cast<double>(pixels);
  EXPECT_GT(hole_fraction, 0.01);
  EXPECT_LT(hole_fraction, 0.05);
  // sigma ~ Z^2: 0.65 m -> about 1.6 mm for the default camera.
  EXPECT_NEAR(depthNoiseStd_m(cfg.camera, 0.65), 0.65 * 0.65 * 0.08 / (425.0 * 0.05), 1e-12);
}

TEST(Twin, DepthCameraSeesTheBreathing) {
  TwinConfig cfg;
  cfg.camera.width = 120;
  cfg.camera.height = 68;
  cfg.camera.subpixel = 0.0;  // noise-free, to see the motion
  cfg.camera.hole_probability = 0.0;
  const auto anatomy = anatomyOf("subject-5");  // 6 mm
  Twin twin(cfg, anatomy);
  const PointCloud exhaled = twin.captureDepth();
  twin.advance(0.5 / anatomy->subject().breathing.rate_hz);
  const PointCloud inhaled = twin.captureDepth();
  // Compare the skin seen at thoracic midline points.
  const Vector3d t6 = anatomy->vertebrae()[5].skin_above_tip;
  auto heightNear = [&](const PointCloud& pc) {
    double z = 0;
    int n = 0;
    for (const Vector3d& p : pc.points) {
      if (std::abs(p.x() - t6.x()) < 0.01 && std::abs(p.y() - t6.y()) < 0.01) {
        z += p.z() - anatomy->skin(p.x(), p.y(), 0.0).z;
        ++n;
      }
    }
    EXPECT_GT(n, 0);
    return z / n;
  };
  EXPECT_NEAR(heightNear(exhaled), 0.0, 1e-6);
  EXPECT_NEAR(heightNear(inhaled), 0.006, 0.0003);
}

TEST(Twin, PhantomDoesNotBreatheAndBreathingChangesTheForce) {
  auto forceSpread = [](const std::string& name) {
    Twin twin(TwinConfig{}, anatomyOf(name));
    const Vector3d p = twin.anatomy()->vertebrae()[6].skin_above_tip;
    EXPECT_TRUE(twin.placeProbeOnSkin(p.x(), p.y(), 0.004).converged);
    robot::RobotWorkspace ws(twin.robotModel());
    const robot::VecN q0 = twin.jointState().q;
    double lo = 1e9, hi = -1e9;
    for (int i = 0; i < 4500; ++i) {
      twin.setTorque(holdTorque(twin, ws, q0, 2000.0, 60.0));
      twin.step();
      if (twin.time() > 0.5) {
        lo = std::min(lo, twin.contact().normal_force_N);
        hi = std::max(hi, twin.contact().normal_force_N);
      }
    }
    return hi - lo;
  };
  EXPECT_LT(forceSpread("phantom"), 0.05);
  EXPECT_GT(forceSpread("subject-2"), 1.0);  // 3 mm of breathing against ~2 N/mm
}
