#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>
#include <Eigen/LU>
#include <random>

#include "sonospine/lfd/gmr.hpp"

using namespace sonospine::lfd;

namespace {

Eigen::MatrixXd randomSpd(int n, std::mt19937& g, double ridge = 0.2) {
  std::normal_distribution<double> nd(0.0, 1.0);
  Eigen::MatrixXd A(n, n);
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j) A(i, j) = nd(g);
  return A * A.transpose() / n + ridge * Eigen::MatrixXd::Identity(n, n);
}

Gmm randomMixture(int K, int D, unsigned seed) {
  std::mt19937 g(seed);
  std::normal_distribution<double> nd(0.0, 1.0);
  Eigen::VectorXd pi(K);
  Eigen::MatrixXd mu(D, K);
  std::vector<Eigen::MatrixXd> cov;
  for (int k = 0; k < K; ++k) {
    pi[k] = 0.5 + std::abs(nd(g));
    for (int d = 0; d < D; ++d) mu(d, k) = 2.0 * nd(g);
    cov.push_back(randomSpd(D, g));
  }
  return Gmm(pi / pi.sum(), mu, cov);
}

}  // namespace

TEST(Gmr, SingleGaussianEqualsAnalyticConditional) {
  std::mt19937 g(1);
  const Eigen::MatrixXd S = randomSpd(5, g);
  Eigen::VectorXd mu(5);
  mu << 0.3, -1.0, 2.0, 0.5, -0.7;
  const Gmm one(Eigen::VectorXd::Ones(1), mu, {S});
  // Inputs {0, 3}, outputs {4, 1, 2} (any order).
  const std::vector<int> in = {0, 3}, out = {4, 1, 2};
  const Gmr gmr(one, in, out);
  auto pick = [](const Eigen::MatrixXd& A, const std::vector<int>& r, const std::vector<int>& c) {
    Eigen::MatrixXd B(r.size(), c.size());
    for (size_t i = 0; i < r.size(); ++i)
      for (size_t j = 0; j < c.size(); ++j) B(i, j) = A(r[i], c[j]);
    return B;
  };
  const Eigen::MatrixXd Sii = pick(S, in, in), Soi = pick(S, out, in), Soo = pick(S, out, out);
  const Eigen::MatrixXd cond = Soo - Soi * Sii.inverse() * Soi.transpose();
  Eigen::MatrixXd X(3, 2);
  X << 0.0, 0.0, 1.0, -2.0, 5.0, 3.0;
  const GmrPrediction p = gmr.predict(X);
  for (int q = 0; q < 3; ++q) {
    Eigen::VectorXd x = X.row(q).transpose() - Eigen::Vector2d(mu[0], mu[3]);
    Eigen::VectorXd expect = Eigen::Vector3d(mu[4], mu[1], mu[2]) + Soi * Sii.inverse() * x;
    EXPECT_TRUE(p.mean.row(q).transpose().isApprox(expect, 1e-12)) << q;
    EXPECT_TRUE(p.covAt(q).isApprox(cond, 1e-12)) << q;
    EXPECT_NEAR(p.responsibility(q, 0), 1.0, 1e-15);
  }
}

TEST(Gmr, BatchedEqualsPerQuery) {
  const Gmm g = randomMixture(4, 6, 7);
  const Gmr gmr(g, {0}, {1, 2, 3, 4, 5});
  Eigen::VectorXd d = Eigen::VectorXd::LinSpaced(301, -8.0, 8.0);
  d[0] = -1e3;  // far from every component: responsibilities by log-sum-exp
  d[300] = 1e3;
  const GmrPrediction p = gmr.predict(d);
  ASSERT_EQ(p.queries(), 301);
  ASSERT_EQ(p.outputs(), 5);
  for (int q = 0; q < 301; ++q) {
    Eigen::VectorXd m;
    Eigen::MatrixXd c;
    gmr.predict(d.segment(q, 1), m, c);
    ASSERT_TRUE(m.allFinite() && c.allFinite()) << q;
    EXPECT_LT((p.mean.row(q).transpose() - m).norm(), 1e-10 * (1.0 + m.norm())) << q;
    EXPECT_LT((p.covAt(q) - c).norm(), 1e-9 * (1.0 + c.norm())) << q;
    EXPECT_NEAR(p.responsibility.row(q).sum(), 1.0, 1e-12);
    EXPECT_TRUE(p.covAt(q).isApprox(p.covAt(q).transpose()));
    EXPECT_GT(Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd>(p.covAt(q)).eigenvalues().minCoeff(), 0.0) << q;
  }
}

TEST(Gmr, MixtureCovarianceIncludesSpreadOfMeans) {
  // Two components with the same input distribution (so eta = prior at every d),
  // output independent of input, means 0 and 2: Sigma = Sigma_c + pi1 pi2 (2)^2.
  Eigen::MatrixXd mu(2, 2);
  mu << 0.0, 0.0, 0.0, 2.0;
  Eigen::Matrix2d c;
  c << 1.0, 0.0, 0.0, 0.09;
  const Gmm g(Eigen::Vector2d(0.25, 0.75), mu, {c, c});
  const GmrPrediction p = Gmr(g, {0}, {1}).predict(Eigen::Vector3d(-1.0, 0.0, 0.7));
  for (int q = 0; q < 3; ++q) {
    EXPECT_NEAR(p.mean(q, 0), 1.5, 1e-12);
    EXPECT_NEAR(p.cov(0, q), 0.09 + 0.25 * 0.75 * 4.0, 1e-12);
    EXPECT_NEAR(p.responsibility(q, 0), 0.25, 1e-12);
  }
}

TEST(Gmr, ResponsibilitiesFollowTheInput) {
  // Components at d = 0 and d = 1 with outputs 10 and 20: the mean moves between them.
  Eigen::MatrixXd mu(2, 2);
  mu << 0.0, 1.0, 10.0, 20.0;
  const Eigen::Matrix2d c = Eigen::Vector2d(0.01, 0.04).asDiagonal();
  const Gmm g(Eigen::Vector2d(0.5, 0.5), mu, {c, c});
  const GmrPrediction p = Gmr(g, {0}, {1}).predict(Eigen::Vector3d(0.0, 0.5, 1.0));
  EXPECT_NEAR(p.mean(0, 0), 10.0, 1e-6);
  EXPECT_NEAR(p.mean(1, 0), 15.0, 1e-12);
  EXPECT_NEAR(p.mean(2, 0), 20.0, 1e-6);
  EXPECT_NEAR(p.cov(0, 1), 0.04 + 25.0, 1e-9);  // largest where the components disagree
}

TEST(Gmr, RejectsBadDimensions) {
  const Gmm g = randomMixture(2, 3, 1);
  EXPECT_THROW(Gmr(g, {0}, {0, 1}), GmmError);
  EXPECT_THROW(Gmr(g, {0}, {3}), GmmError);
  EXPECT_THROW(Gmr(g, {}, {1}), GmmError);
  const Gmr ok(g, {0}, {1, 2});
  EXPECT_THROW(ok.predict(Eigen::MatrixXd::Zero(4, 2)), GmmError);
}

TEST(Gmr, ConditionalLogDensityIsTheJointMinusTheMarginal) {
  // log p(y | x) = log p(x, y) - log p(x), both from Gmm itself (the marginal
  // of a mixture over x is the mixture of the components' x blocks).
  const Gmm joint = randomMixture(3, 5, 11);
  const std::vector<int> in{0, 2}, out{1, 3, 4};
  Eigen::MatrixXd mu_x(2, 3);
  std::vector<Eigen::MatrixXd> cov_x;
  for (int k = 0; k < 3; ++k) {
    Eigen::MatrixXd c(2, 2);
    for (int a = 0; a < 2; ++a) {
      mu_x(a, k) = joint.means()(in[a], k);
      for (int b = 0; b < 2; ++b) c(a, b) = joint.covariances()[k](in[a], in[b]);
    }
    cov_x.push_back(c);
  }
  const Gmm marginal(joint.priors(), mu_x, cov_x);
  std::mt19937 g(5);
  std::normal_distribution<double> nd(0.0, 2.0);
  Eigen::MatrixXd Z(40, 5);
  for (int i = 0; i < Z.rows(); ++i)
    for (int j = 0; j < 5; ++j) Z(i, j) = nd(g);
  Eigen::MatrixXd X(40, 2), Y(40, 3);
  for (int i = 0; i < 40; ++i) {
    for (int a = 0; a < 2; ++a) X(i, a) = Z(i, in[a]);
    for (int a = 0; a < 3; ++a) Y(i, a) = Z(i, out[a]);
  }
  const Eigen::VectorXd want = joint.logDensities(Z) - marginal.logDensities(X);
  const Eigen::VectorXd got = Gmr(joint, in, out).conditionalLogDensities(X, Y);
  for (int i = 0; i < 40; ++i) EXPECT_NEAR(got[i], want[i], 1e-9 * std::max(1.0, std::abs(want[i]))) << i;
  EXPECT_THROW(Gmr(joint, in, out).conditionalLogDensities(X, X), GmmError);
}
