#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>
#include <fstream>
#include <numbers>
#include <nlohmann/json.hpp>
#include <random>
#include <unistd.h>

#include "sonospine/lfd/demonstration.hpp"
#include "sonospine/lfd/impedance_schedule.hpp"

using namespace sonospine::lfd;
using nlohmann::json;

namespace {

Eigen::VectorXd eig(const Eigen::MatrixXd& M) { return Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd>(M).eigenvalues(); }

// Isotropic covariances sigma(d)^2 I on a grid.
std::vector<Eigen::MatrixXd> isotropic(const Eigen::VectorXd& sigma, int n) {
  std::vector<Eigen::MatrixXd> c;
  for (Eigen::Index i = 0; i < sigma.size(); ++i) c.push_back(sigma[i] * sigma[i] * Eigen::MatrixXd::Identity(n, n));
  return c;
}

// A joint GMM over [d, p_u, p_u', w_E, r] with three components along d, the
// middle one with a much wider spread of every output.
Gmm threeStageModel() {
  const int D = kJointDim;
  Eigen::MatrixXd mu = Eigen::MatrixXd::Zero(D, 3);
  std::vector<Eigen::MatrixXd> cov;
  const double spread[3] = {1.0, 4.0, 1.0};
  for (int k = 0; k < 3; ++k) {
    mu(0, k) = (k + 0.5) / 3.0;
    Eigen::VectorXd sd(D);
    sd << 0.1, 1e-3, 2e-3, 5e-3, 5e-3, 0.02, 0.02, 0.02, 0.01, 0.01, 0.01;
    sd.tail(D - 1) *= spread[k];
    cov.push_back(Eigen::MatrixXd(sd.cwiseAbs2().asDiagonal()));
    mu(1, k) = 0.002 * k;
    mu(2, k) = 0.1 * k;
  }
  return Gmm(Eigen::Vector3d::Constant(1.0 / 3.0), mu, cov);
}

std::string tempFile(const std::string& name) {
  return (std::filesystem::temp_directory_path() / ("sonospine_sched_" + std::to_string(::getpid()) + "_" + name)).string();
}

template <typename F>
std::string fileError(F&& f) {
  try {
    f();
  } catch (const ImpedanceFileError& e) {
    return e.what();
  }
  ADD_FAILURE() << "no ImpedanceFileError";
  return "";
}

}  // namespace

TEST(Schedule, LowerCovarianceGivesHigherStiffnessWithinBounds) {
  const int P = 101;
  const Eigen::VectorXd d = Eigen::VectorXd::LinSpaced(P, 0, 1);
  // sigma from 0.2 mm to 20 mm and back: spans beyond the clamping range.
  Eigen::VectorXd sigma(P);
  for (int i = 0; i < P; ++i) sigma[i] = 1e-3 * std::pow(10.0, 2.0 * std::sin(std::numbers::pi * d[i]) - 0.7);
  StiffnessMapping m;
  m.smoothing = 0.0;
  const auto K = stiffnessFromCovariance(d, isotropic(sigma, 2), m);
  ASSERT_EQ(K.size(), static_cast<size_t>(P));
  int at_min = 0, at_max = 0;
  for (int i = 0; i < P; ++i) {
    const Eigen::VectorXd e = eig(K[i]);
    EXPECT_GE(e.minCoeff(), m.kp_min - 1e-9);
    EXPECT_LE(e.maxCoeff(), m.kp_max + 1e-9);
    at_min += std::abs(e[0] - m.kp_min) < 1e-6;
    at_max += std::abs(e[0] - m.kp_max) < 1e-6;
    for (int j = 0; j < P; ++j)
      if (sigma[j] < sigma[i]) {
        EXPECT_GE(K[j](0, 0), K[i](0, 0) - 1e-9) << i << " " << j;
      }
  }
  EXPECT_GT(at_min, 5);  // both bounds are reached
  EXPECT_GT(at_max, 5);
  // Unclamped points follow K = g sigma_ref^2 / sigma^2 with the median as reference.
  std::vector<double> s2(sigma.data(), sigma.data() + P);
  for (double& x : s2) x *= x;
  std::nth_element(s2.begin(), s2.begin() + P / 2, s2.end());
  const double ref = s2[P / 2], g = std::sqrt(m.kp_min * m.kp_max);
  for (int i = 0; i < P; ++i) {
    const double expect = g * ref / (sigma[i] * sigma[i]);
    if (expect > m.kp_min * 1.01 && expect < m.kp_max * 0.99) {
      EXPECT_NEAR(K[i](0, 0), expect, 1e-9 * expect);
    }
  }

  // Smoothing keeps the bounds and the ordering of the well-separated ends and middle.
  m.smoothing = 0.03;
  const auto Ks = stiffnessFromCovariance(d, isotropic(sigma, 2), m);
  for (const auto& k : Ks) {
    EXPECT_GE(eig(k).minCoeff(), m.kp_min - 1e-9);
    EXPECT_LE(eig(k).maxCoeff(), m.kp_max + 1e-9);
  }
  EXPECT_GT(Ks[5](0, 0), Ks[50](0, 0));
  EXPECT_GT(Ks[95](0, 0), Ks[50](0, 0));
}

TEST(Schedule, AnisotropicCovarianceAndLiteralScale) {
  const Eigen::VectorXd d = Eigen::VectorXd::LinSpaced(3, 0, 1);
  std::vector<Eigen::MatrixXd> c(3, Eigen::MatrixXd(Eigen::Vector2d(1e-6, 4e-6).asDiagonal()));
  StiffnessMapping m;
  m.smoothing = 0.0;
  m.scale = 1e-3;  // K = 1e-3 / sigma^2
  const auto K = stiffnessFromCovariance(d, c, m);
  EXPECT_NEAR(K[0](0, 0), 1000.0, 1e-9);
  EXPECT_NEAR(K[0](1, 1), 250.0, 1e-9);
  EXPECT_NEAR(K[0](0, 1), 0.0, 1e-9);
  // Correlated: the stiff direction is the one of least variance.
  Eigen::Matrix2d R;
  R << std::cos(0.5), -std::sin(0.5), std::sin(0.5), std::cos(0.5);
  std::vector<Eigen::MatrixXd> cr(3, Eigen::MatrixXd(R * Eigen::Vector2d(1e-6, 4e-6).asDiagonal() * R.transpose()));
  const auto Kr = stiffnessFromCovariance(d, cr, m);
  EXPECT_LT((Kr[1] - R * Eigen::Vector2d(1000.0, 250.0).asDiagonal() * R.transpose()).norm(), 1e-9);
  m.kp_max = 800.0;  // clamps the stiff direction only
  const auto Kc = stiffnessFromCovariance(d, cr, m);
  EXPECT_LT((Kc[1] - R * Eigen::Vector2d(800.0, 250.0).asDiagonal() * R.transpose()).norm(), 1e-9);
  EXPECT_THROW(stiffnessFromCovariance(d, std::vector<Eigen::MatrixXd>(2, Eigen::MatrixXd::Identity(2, 2)), m), std::invalid_argument);
}

TEST(Schedule, CriticalDampingIsTwiceTheSquareRoot) {
  Eigen::Matrix3d K;
  K << 400, 50, 0, 50, 300, -20, 0, -20, 150;
  const Eigen::MatrixXd D = dampingFromStiffness(K);
  EXPECT_LT((D * D - 4.0 * K).norm(), 1e-9 * K.norm());
  EXPECT_LT((D - D.transpose()).norm(), 1e-12);
  const Eigen::MatrixXd D2 = dampingFromStiffness(K, 0.7);
  EXPECT_LT((D2 * D2 - 4.0 * 0.49 * K).norm(), 1e-9 * K.norm());
}

TEST(Schedule, VelocityCertaintyIsInformativeOnlyWhenItVaries) {
  const Eigen::VectorXd d = Eigen::VectorXd::LinSpaced(101, 0, 1);
  Eigen::VectorXd flat = Eigen::VectorXd::Constant(101, 0.01);
  const VelocityCertainty a = velocityCertainty(d, isotropic(flat, 2), 0.02, 2.0);
  EXPECT_FALSE(a.informative);
  Eigen::VectorXd bump(101);
  for (int i = 0; i < 101; ++i) bump[i] = 0.01 * (1.0 + 5.0 * std::exp(-std::pow((d[i] - 0.5) / 0.1, 2)));
  const VelocityCertainty b = velocityCertainty(d, isotropic(bump, 2), 0.02, 2.0);
  EXPECT_TRUE(b.informative);
  EXPECT_GT(b.ratio, 10.0);
  EXPECT_LT(b.certainty[50], 0.05);  // velocities vary most in the middle
  EXPECT_GT(b.certainty[2], 0.95);
}

TEST(Schedule, FromGmmIsSofterWhereTheModelSpreadsAndRoundTripsThroughJson) {
  const Gmm g = threeStageModel();
  ScheduleOptions opt;
  opt.damping = DampingMode::Critical;
  const ImpedanceSchedule s = ImpedanceSchedule::fromGmm(g, opt, {"bic", {{1, -10.0}, {3, -20.0}}, 42.0, {}});
  EXPECT_FALSE(s.isConstant());
  ASSERT_EQ(s.models().size(), 1u);
  EXPECT_EQ(s.models()[0].gmm.components(), 3);
  EXPECT_EQ(s.models()[0].groups, (std::vector<std::string>{"p_u", "p_u_dot", "w_E", "r"}));
  ASSERT_EQ(s.progress().size(), opt.grid_points);
  ASSERT_EQ(s.outputs().size(), 4u);
  const ImpedanceGains ends = s.at(0.1), mid = s.at(0.5);
  EXPECT_GT(ends.kp_position(0, 0), 2.0 * mid.kp_position(0, 0));
  EXPECT_GT(ends.kp_orientation.trace(), 2.0 * mid.kp_orientation.trace());
  for (size_t i = 0; i < s.kpPosition().size(); ++i) {
    EXPECT_GE(eig(s.kpPosition()[i]).minCoeff(), opt.position.kp_min - 1e-9);
    EXPECT_LE(eig(s.kpPosition()[i]).maxCoeff(), opt.position.kp_max + 1e-9);
    EXPECT_GE(eig(s.kpOrientation()[i]).minCoeff(), opt.orientation.kp_min - 1e-9);
    EXPECT_LE(eig(s.kpOrientation()[i]).maxCoeff(), opt.orientation.kp_max + 1e-9);
    EXPECT_LT((s.kdPosition()[i] * s.kdPosition()[i] - 4.0 * s.kpPosition()[i]).norm(), 1e-6 * s.kpPosition()[i].norm());
  }
  // GMR band: the mean follows the components, the covariance is widest mid-scan.
  EXPECT_GT(s.outputs()[0].cov[100](0, 0), 4.0 * s.outputs()[0].cov[10](0, 0));

  const std::string file = tempFile("roundtrip.json");
  s.save(file);
  const ImpedanceSchedule back = ImpedanceSchedule::load(file);
  ASSERT_EQ(back.models().size(), 1u);
  const GroupModel& m = back.models()[0];
  EXPECT_EQ(m.gmm.components(), 3);
  EXPECT_EQ(m.groups, s.models()[0].groups);
  EXPECT_EQ(m.choice.criterion, "bic");
  EXPECT_EQ(m.choice.bic, s.models()[0].choice.bic);
  EXPECT_DOUBLE_EQ(m.choice.bic_samples, 42.0);
  EXPECT_EQ(back.progress(), s.progress());
  EXPECT_EQ(m.gmm.means(), g.means());
  EXPECT_EQ(m.gmm.covariances()[1], g.covariances()[1]);
  for (size_t i = 0; i < s.kpPosition().size(); ++i) {
    EXPECT_EQ(back.kpPosition()[i], s.kpPosition()[i]);
    EXPECT_EQ(back.kdOrientation()[i], s.kdOrientation()[i]);
  }
  EXPECT_EQ(back.outputs()[3].mean, s.outputs()[3].mean);
  EXPECT_EQ(back.outputs()[2].cov[7], s.outputs()[2].cov[7]);
  for (double q : {0.0, 0.123, 0.5, 0.77, 1.0}) EXPECT_EQ(back.at(q).kp_orientation, s.at(q).kp_orientation);
  const json j = s.toJson();
  for (const char* key : {"models", "schedule"}) EXPECT_TRUE(j.contains(key)) << key;
  for (const char* key : {"progress", "kp_position", "kd_position", "kp_orientation", "kd_orientation", "mean", "cov"})
    EXPECT_TRUE(j["schedule"].contains(key)) << key;
  for (const char* key : {"groups", "dimensions", "k", "selection", "bic", "priors", "means", "covariances"})
    EXPECT_TRUE(j["models"][0].contains(key)) << key;
  EXPECT_TRUE(j["models"][0]["bic"].contains("3"));

  // A file of the earlier layout (one joint model as top-level k, bic, gmm) still loads.
  json legacy = j;
  const json& m0 = j["models"][0];
  legacy.erase("models");
  legacy["k"] = m0["k"];
  legacy["bic"] = m0["bic"];
  legacy["bic_samples"] = m0["bic_samples"];
  legacy["gmm"] = {{"priors", m0["priors"]}, {"means", m0["means"]}, {"covariances", m0["covariances"]}};
  const ImpedanceSchedule old = ImpedanceSchedule::fromJson(legacy);
  ASSERT_EQ(old.models().size(), 1u);
  EXPECT_EQ(old.models()[0].gmm.means(), g.means());
  EXPECT_EQ(old.models()[0].choice.criterion, "bic");  // more than one K in its BIC table
  EXPECT_EQ(old.at(0.3).kp_position, s.at(0.3).kp_position);
  std::filesystem::remove(file);
}

TEST(Schedule, QueriesInterpolateAndClamp) {
  const ImpedanceSchedule s = ImpedanceSchedule::fromGmm(threeStageModel());
  const auto& P = s.progress();
  EXPECT_EQ(s.at(P[10]).kp_position, s.kpPosition()[10]);
  const double mid = 0.5 * (P[10] + P[11]);
  EXPECT_LT((s.at(mid).kp_orientation - 0.5 * (s.kpOrientation()[10] + s.kpOrientation()[11])).norm(), 1e-9);
  EXPECT_EQ(s.at(-0.5).kp_position, s.kpPosition().front());
  EXPECT_EQ(s.at(7.0).kd_orientation, s.kdOrientation().back());
  EXPECT_EQ(s.at(std::nan("")).kp_position, s.kpPosition().front());
}

TEST(Schedule, ConstantScheduleHasFixedGainsAndRoundTrips) {
  const ImpedanceSchedule c = ImpedanceSchedule::constant(400.0, 200.0);
  EXPECT_TRUE(c.isConstant());
  EXPECT_TRUE(c.models().empty());
  for (double d : {0.0, 0.3, 1.0}) {
    const ImpedanceGains g = c.at(d);
    EXPECT_EQ(g.kp_position, 400.0 * Eigen::Matrix2d::Identity());
    EXPECT_LT((g.kd_position - 40.0 * Eigen::Matrix2d::Identity()).norm(), 1e-12);
    EXPECT_LT((g.kd_orientation - 2.0 * std::sqrt(200.0) * Eigen::Matrix3d::Identity()).norm(), 1e-12);
  }
  const ImpedanceSchedule back = ImpedanceSchedule::fromJson(c.toJson());
  EXPECT_TRUE(back.isConstant());
  EXPECT_EQ(back.at(0.4).kp_orientation, c.at(0.4).kp_orientation);
  EXPECT_EQ(c.toJson()["type"], "constant");
  Eigen::Matrix2d bad;
  bad << 1, 2, 2, 1;
  EXPECT_THROW(ImpedanceSchedule::constant(bad, Eigen::Matrix3d::Identity()), std::invalid_argument);
}

TEST(Schedule, MalformedJsonNamesTheKey) {
  const json good = ImpedanceSchedule::fromGmm(threeStageModel()).toJson();
  auto err = [](const json& j) { return fileError([&] { ImpedanceSchedule::fromJson(j, "imp.json"); }); };

  json j = good;
  j["models"][0].erase("priors");
  std::string e = err(j);
  EXPECT_NE(e.find("imp.json: key 'models[0].priors'"), std::string::npos) << e;
  EXPECT_NE(e.find("missing"), std::string::npos) << e;

  j = good;
  j.erase("models");  // then the earlier layout's top-level gmm is expected
  e = err(j);
  EXPECT_NE(e.find("imp.json: key 'gmm'"), std::string::npos) << e;

  j = good;
  j["models"][0]["groups"] = {"p_u", "p_u_dot", "w_E"};
  e = err(j);
  EXPECT_NE(e.find("key 'models': expected an array of output group names"), std::string::npos) << e;

  j = good;
  j["models"][0]["groups"][3] = "p_u";
  e = err(j);
  EXPECT_NE(e.find("key 'models[0].groups'"), std::string::npos) << e;
  EXPECT_NE(e.find("got 'p_u'"), std::string::npos) << e;

  j = good;
  j["models"][0]["selection"] = "guess";
  EXPECT_NE(err(j).find("models[0].selection"), std::string::npos);

  j = good;
  j["schedule"]["kp_position"][3] = "stiff";
  e = err(j);
  EXPECT_NE(e.find("key 'schedule.kp_position[3]': expected a 2x2 matrix"), std::string::npos) << e;

  j = good;
  j["schedule"]["kp_orientation"][0][1][2] = -1e9;  // not symmetric
  e = err(j);
  EXPECT_NE(e.find("schedule.kp_orientation[0]"), std::string::npos) << e;

  j = good;
  j["schedule"]["kd_position"].erase(5);
  e = err(j);
  EXPECT_NE(e.find("schedule.kd_position"), std::string::npos) << e;
  EXPECT_NE(e.find("201"), std::string::npos) << e;

  j = good;
  j["schedule"]["progress"][4] = j["schedule"]["progress"][3];
  EXPECT_NE(err(j).find("schedule.progress[4]"), std::string::npos);

  j = good;
  j["models"][0]["k"] = 2;
  EXPECT_NE(err(j).find("models[0].priors"), std::string::npos);

  j = good;
  j["models"][0]["bic"] = json::object({{"x", 1.0}});
  EXPECT_NE(err(j).find("models[0].bic.x"), std::string::npos);

  j = good;
  j["models"][0]["covariances"][1][0][0] = -1.0;
  EXPECT_NE(err(j).find("models[0].covariances[1]"), std::string::npos);

  j = good;
  j["schedule"]["mean"].erase("r");
  EXPECT_NE(err(j).find("schedule.mean.r"), std::string::npos);

  j = good;
  j["schedule"]["cov"]["p_u"][0] = nullptr;
  EXPECT_NE(err(j).find("schedule.cov.p_u[0]"), std::string::npos);

  j = good;
  j["type"] = "magic";
  EXPECT_NE(err(j).find("key 'type'"), std::string::npos);

  EXPECT_NE(err(json::array()).find("(top level)"), std::string::npos);

  const std::string file = tempFile("broken.json");
  std::ofstream(file) << "{\"k\": 3, ";
  e = fileError([&] { ImpedanceSchedule::load(file); });
  EXPECT_NE(e.find("not valid JSON"), std::string::npos) << e;
  EXPECT_EQ(e.find('\n'), std::string::npos);
  // A number too large for a double is an out_of_range in the parser, not a parse_error.
  std::ofstream(file) << "{\"type\": \"constant\", \"schedule\": {\"kp_position\": [476e2076e200]}}";
  e = fileError([&] { ImpedanceSchedule::load(file); });
  EXPECT_NE(e.find("not valid JSON"), std::string::npos) << e;
  std::filesystem::remove(file);
  EXPECT_NE(fileError([&] { ImpedanceSchedule::load(tempFile("none.json")); }).find("no such file"), std::string::npos);
}
