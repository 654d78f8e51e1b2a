#include <gtest/gtest.h>

#include <Eigen/LU>
#include <cmath>
#include <numbers>

#include "mixture_sampler.hpp"
#include "sonospine/lfd/gmm.hpp"

using namespace sonospine::lfd;
using lfdtest::sampleMixture;

namespace {

Eigen::MatrixXd cov2(double sx, double sy, double rho) {
  Eigen::Matrix2d c;
  c << sx * sx, rho * sx * sy, rho * sx * sy, sy * sy;
  return c;
}

// Index of the fitted component whose mean is closest to mu.
int nearest(const Gmm& g, const Eigen::VectorXd& mu) {
  Eigen::Index k = 0;
  (g.means().colwise() - mu).colwise().squaredNorm().minCoeff(&k);
  return static_cast<int>(k);
}

// Fitted parameters within `z` standard errors of the true ones.
void expectRecovered(const Gmm& g, const std::vector<double>& pi, const std::vector<Eigen::VectorXd>& mu,
                     const std::vector<Eigen::MatrixXd>& cov, int n, double z = 4.0) {
  ASSERT_EQ(g.components(), static_cast<int>(pi.size()));
  std::vector<int> used;
  for (size_t t = 0; t < pi.size(); ++t) {
    const int k = nearest(g, mu[t]);
    used.push_back(k);
    const double nk = pi[t] * n;
    EXPECT_NEAR(g.priors()[k], pi[t], z * std::sqrt(pi[t] * (1 - pi[t]) / n)) << "component " << t;
    const Eigen::MatrixXd& S = cov[t];
    const Eigen::MatrixXd& Sh = g.covariances()[k];
    for (Eigen::Index i = 0; i < S.rows(); ++i) {
      EXPECT_NEAR(g.means()(i, k), mu[t][i], z * std::sqrt(S(i, i) / nk)) << "component " << t << " mean " << i;
      for (Eigen::Index j = 0; j < S.cols(); ++j) {
        const double se = std::sqrt((S(i, i) * S(j, j) + S(i, j) * S(i, j)) / nk);
        EXPECT_NEAR(Sh(i, j), S(i, j), z * se) << "component " << t << " cov " << i << "," << j;
      }
    }
  }
  std::sort(used.begin(), used.end());
  EXPECT_EQ(std::adjacent_find(used.begin(), used.end()), used.end()) << "two true components matched one fitted";
}

}  // namespace

TEST(Gmm, RecoversTwoDimensionalMixture) {
  const std::vector<double> pi = {0.5, 0.3, 0.2};
  const std::vector<Eigen::VectorXd> mu = {Eigen::Vector2d(0, 0), Eigen::Vector2d(6, 1), Eigen::Vector2d(2, 7)};
  const std::vector<Eigen::MatrixXd> cov = {cov2(1.0, 0.5, 0.3), cov2(0.7, 1.2, -0.6), cov2(1.5, 0.8, 0.0)};
  const int n = 6000;
  const auto s = sampleMixture(pi, mu, cov, n, 11);
  std::mt19937_64 rng(3);
  GmmFitReport rep;
  const Gmm g = fitGmm(s.X, 3, rng, {}, &rep);
  EXPECT_TRUE(rep.converged);
  expectRecovered(g, pi, mu, cov, n);
}

TEST(Gmm, RecoversThreeDimensionalMixture) {
  Eigen::Matrix3d A, B;
  A << 1.0, 0.4, -0.2, 0.4, 0.8, 0.1, -0.2, 0.1, 0.5;
  B << 0.3, -0.1, 0.0, -0.1, 1.5, 0.6, 0.0, 0.6, 0.9;
  const std::vector<double> pi = {0.35, 0.65};
  const std::vector<Eigen::VectorXd> mu = {Eigen::Vector3d(0, 0, 0), Eigen::Vector3d(5, -4, 3)};
  const std::vector<Eigen::MatrixXd> cov = {A, B};
  const int n = 5000;
  const auto s = sampleMixture(pi, mu, cov, n, 12);
  std::mt19937_64 rng(4);
  const Gmm g = fitGmm(s.X, 2, rng);
  expectRecovered(g, pi, mu, cov, n);
  // And the fit is (much closer than sampling error) the per-label sample estimate.
  for (int t = 0; t < 2; ++t) {
    Eigen::VectorXd m = Eigen::VectorXd::Zero(3);
    int c = 0;
    for (int i = 0; i < n; ++i)
      if (s.label[i] == t) m += s.X.row(i).transpose(), ++c;
    m /= c;
    EXPECT_LT((g.means().col(nearest(g, mu[t])) - m).norm(), 0.01);
  }
}

TEST(Gmm, SeparatedComponentsGiveTheirOwnSampleEstimates) {
  // 30 sigma apart, responsibilities are 0 or 1 to rounding: the EM fixed point
  // is each cluster's mean and its covariance plus prior * var_j / N_k on the diagonal.
  Eigen::Matrix3d A;
  A << 1.0, 0.4, -0.2, 0.4, 0.8, 0.1, -0.2, 0.1, 0.5;
  const std::vector<Eigen::VectorXd> mu = {Eigen::Vector3d(0, 0, 0), Eigen::Vector3d(30, -20, 25), Eigen::Vector3d(-30, 20, 10)};
  const auto s = sampleMixture({0.2, 0.5, 0.3}, mu, {A, 0.5 * A, 2.0 * A}, 2000, 13);
  GmmOptions opt;
  opt.tolerance = 1e-10;
  std::mt19937_64 rng(8);
  const Gmm g = fitGmm(s.X, 3, rng, opt);
  const Eigen::VectorXd var = (s.X.rowwise() - s.X.colwise().mean()).colwise().squaredNorm() / 2000.0;
  for (int t = 0; t < 3; ++t) {
    std::vector<int> rows;
    for (int i = 0; i < 2000; ++i)
      if (s.label[i] == t) rows.push_back(i);
    Eigen::MatrixXd Xt(rows.size(), 3);
    for (size_t i = 0; i < rows.size(); ++i) Xt.row(static_cast<Eigen::Index>(i)) = s.X.row(rows[i]);
    const double nk = static_cast<double>(rows.size());
    const Eigen::VectorXd m = Xt.colwise().mean().transpose();
    const Eigen::MatrixXd Xc = Xt.rowwise() - m.transpose();
    Eigen::MatrixXd C = Xc.transpose() * Xc / nk;
    C.diagonal() += opt.covariance_prior * var / nk;
    const int k = nearest(g, mu[t]);
    EXPECT_LT((g.means().col(k) - m).norm(), 1e-9) << t;
    EXPECT_LT((g.covariances()[k] - C).norm(), 1e-9) << t;
    EXPECT_NEAR(g.priors()[k], nk / 2000.0, 1e-12) << t;
  }
}

TEST(Gmm, PenalisedLogLikelihoodNeverDecreases) {
  // Overlapping components so that EM needs many iterations.
  const std::vector<double> pi = {0.25, 0.25, 0.25, 0.25};
  const std::vector<Eigen::VectorXd> mu = {Eigen::Vector2d(0, 0), Eigen::Vector2d(1.5, 0.5), Eigen::Vector2d(0.5, 2),
                                           Eigen::Vector2d(2.5, 2.5)};
  const std::vector<Eigen::MatrixXd> cov = {cov2(1, 1, 0.5), cov2(0.6, 1.1, -0.3), cov2(1.2, 0.5, 0.0), cov2(0.9, 0.9, 0.7)};
  const auto s = sampleMixture(pi, mu, cov, 1500, 21);
  GmmOptions opt;
  opt.restarts = 1;
  size_t longest = 0;
  for (unsigned seed = 0; seed < 6; ++seed) {
    for (int K : {2, 4, 6}) {
      std::mt19937_64 rng(seed);
      GmmFitReport rep;
      fitGmm(s.X, K, rng, opt, &rep);
      const auto& h = rep.objective_history;
      longest = std::max(longest, h.size());
      for (size_t i = 1; i < h.size(); ++i)
        ASSERT_GE(h[i], h[i - 1] - 1e-12 * std::abs(h[i - 1])) << "K " << K << " seed " << seed << " iteration " << i;
      if (rep.converged) {
        ASSERT_GE(h.size(), 2u);
        EXPECT_LT(h.back() - h[h.size() - 2], 1e-4);
        if (h.size() >= 3) {
          EXPECT_GE(h[h.size() - 2] - h[h.size() - 3], 1e-4);
        }
      }
    }
  }
  EXPECT_GE(longest, 15u) << "EM never ran long enough to test monotonicity";
}

TEST(Gmm, BicPicksTrueNumberOfComponents) {
  const std::vector<double> pi = {0.3, 0.3, 0.4};
  const std::vector<Eigen::VectorXd> mu = {Eigen::Vector2d(0, 0), Eigen::Vector2d(8, 0), Eigen::Vector2d(4, 8)};
  const std::vector<Eigen::MatrixXd> cov = {cov2(1, 0.7, 0.2), cov2(0.8, 1.1, -0.4), cov2(1.0, 1.0, 0.5)};
  const auto s = sampleMixture(pi, mu, cov, 1200, 31);
  std::mt19937_64 rng(5);
  const BicSelection sel = selectGmmByBic(s.X, 1, 8, static_cast<double>(s.X.rows()), rng);
  EXPECT_EQ(sel.best_k, 3);
  ASSERT_EQ(sel.bic.size(), 8u);
  for (int k = 1; k <= 8; ++k) EXPECT_TRUE(sel.bic.count(k));
  EXPECT_EQ(sel.best().components(), 3);
  for (const auto& [k, b] : sel.bic) EXPECT_GE(b, sel.bic.at(3));

  // Three dimensions, two components.
  Eigen::Matrix3d A = Eigen::Matrix3d::Identity(), B = 0.5 * Eigen::Matrix3d::Identity();
  const auto s3 = sampleMixture({0.5, 0.5}, {Eigen::Vector3d(0, 0, 0), Eigen::Vector3d(6, 6, -6)}, {A, B}, 800, 32);
  EXPECT_EQ(selectGmmByBic(s3.X, 1, 8, 800.0, rng).best_k, 2);
}

TEST(Gmm, SameSeedSameModel) {
  const auto s = sampleMixture({0.5, 0.5}, {Eigen::Vector2d(0, 0), Eigen::Vector2d(1, 1)}, {cov2(1, 1, 0), cov2(1, 1, 0.5)}, 500, 41);
  std::mt19937_64 a(9), b(9);
  const Gmm ga = fitGmm(s.X, 3, a), gb = fitGmm(s.X, 3, b);
  EXPECT_EQ(ga.means(), gb.means());
  EXPECT_EQ(ga.priors(), gb.priors());
}

TEST(Gmm, RegularisationTouchesTheDiagonalOnly) {
  // One component: Sigma = (S + prior diag(var)) / N, S the scatter about the mean.
  const auto s = sampleMixture({1.0}, {Eigen::Vector3d(1, 2, 3)}, {Eigen::Matrix3d(Eigen::Vector3d(1, 4, 0.25).asDiagonal())}, 400, 51);
  Eigen::MatrixXd X = s.X;
  X.col(2) = 2.0 * X.col(0) - X.col(1);  // exactly degenerate: the sample covariance is singular
  GmmOptions opt;
  opt.covariance_prior = 1e-2;
  std::mt19937_64 rng(1);
  const Gmm g = fitGmm(X, 1, rng, opt);
  const double n = static_cast<double>(X.rows());
  const Eigen::MatrixXd Xc = X.rowwise() - X.colwise().mean();
  const Eigen::MatrixXd S = Xc.transpose() * Xc / n;
  const Eigen::MatrixXd& C = g.covariances()[0];
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) {
      const double expect = i == j ? S(i, i) * (1.0 + opt.covariance_prior / n) : S(i, j);
      EXPECT_NEAR(C(i, j), expect, 1e-10 * S.cwiseAbs().maxCoeff()) << i << "," << j;
    }
  EXPECT_EQ(Eigen::LLT<Eigen::MatrixXd>(C).info(), Eigen::Success);
}

TEST(Gmm, ConstantDimensionGetsATinyVariance) {
  auto s = sampleMixture({0.5, 0.5}, {Eigen::Vector3d(0, 0, 0), Eigen::Vector3d(5, 5, 0)}, {Eigen::Matrix3d::Identity(), Eigen::Matrix3d::Identity()}, 300, 52);
  s.X.col(2).setConstant(0.0);
  std::mt19937_64 rng(2);
  const Gmm g = fitGmm(s.X, 2, rng);
  for (const auto& c : g.covariances()) {
    EXPECT_GT(c(2, 2), 0.0);
    EXPECT_LT(c(2, 2), 1e-20);
    EXPECT_GT(c(0, 0), 0.5);
  }
  EXPECT_TRUE(std::isfinite(g.averageLogLikelihood(s.X)));
}

TEST(Gmm, LogDensityMatchesAnalyticAndStaysFiniteFarAway) {
  Eigen::Matrix2d S;
  S << 2.0, 0.3, 0.3, 0.5;
  const Gmm one(Eigen::VectorXd::Ones(1), Eigen::Vector2d(1.0, -1.0), {S});
  Eigen::MatrixXd x(2, 2);
  x << 1.5, -0.2, 4000.0, -3000.0;
  const Eigen::VectorXd ld = one.logDensities(x);
  for (int i = 0; i < 2; ++i) {
    const Eigen::Vector2d e = x.row(i).transpose() - Eigen::Vector2d(1.0, -1.0);
    const double expect = -std::log(2 * std::numbers::pi) - 0.5 * std::log(S.determinant()) - 0.5 * e.dot(S.inverse() * e);
    EXPECT_NEAR(ld[i], expect, 1e-9 * std::abs(expect));
  }
  // Two components far from a point: exp() of each underflows, log-sum-exp does not.
  Eigen::MatrixXd mu(2, 2);
  mu << 0.0, 1.0, 0.0, 0.0;
  const Gmm two(Eigen::Vector2d(0.5, 0.5), mu, {Eigen::MatrixXd::Identity(2, 2), Eigen::MatrixXd::Identity(2, 2)});
  Eigen::MatrixXd far(1, 2);
  far << 100.0, 0.0;
  const double a = -std::log(2 * std::numbers::pi) - 0.5 * 100.0 * 100.0, b = -std::log(2 * std::numbers::pi) - 0.5 * 99.0 * 99.0;
  const double expect = b + std::log(0.5 + 0.5 * std::exp(a - b));
  EXPECT_NEAR(two.logDensities(far)[0], expect, 1e-9 * std::abs(expect));
  EXPECT_EQ(two.parameterCount(), 1 + 4 + 6);
}

TEST(Gmm, InvalidParametersAndArgumentsThrow) {
  Eigen::Matrix2d notPd;
  notPd << 1.0, 2.0, 2.0, 1.0;
  EXPECT_THROW(Gmm(Eigen::VectorXd::Ones(1), Eigen::Vector2d::Zero(), {notPd}), GmmError);
  EXPECT_THROW(Gmm(Eigen::Vector2d(0.5, 0.6), Eigen::MatrixXd::Zero(2, 2), {Eigen::MatrixXd::Identity(2, 2), Eigen::MatrixXd::Identity(2, 2)}), GmmError);
  EXPECT_THROW(Gmm(Eigen::VectorXd::Ones(1), Eigen::Vector2d::Zero(), {Eigen::MatrixXd::Identity(3, 3)}), GmmError);
  std::mt19937_64 rng(1);
  EXPECT_THROW(fitGmm(Eigen::MatrixXd::Zero(2, 2), 3, rng), std::invalid_argument);
  Eigen::MatrixXd bad = Eigen::MatrixXd::Zero(5, 2);
  bad(1, 1) = std::nan("");
  EXPECT_THROW(fitGmm(bad, 1, rng), std::invalid_argument);
}
