#pragma once
// Samples of a known Gaussian mixture, for the GMM/GMR tests.
#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <random>
#include <vector>

namespace sonospine::lfd::lfdtest {

struct MixtureSample {
  Eigen::MatrixXd X;        ///< N x D
  std::vector<int> label;   ///< true component of each row
};

inline MixtureSample sampleMixture(const std::vector<double>& priors, const std::vector<Eigen::VectorXd>& means,
                                   const std::vector<Eigen::MatrixXd>& covs, int n, unsigned seed) {
  std::mt19937_64 g(seed);
  std::normal_distribution<double> nd(0.0, 1.0);
  std::discrete_distribution<int> pick(priors.begin(), priors.end());
  const Eigen::Index D = means.front().size();
  MixtureSample s;
  s.X.resize(n, D);
  s.label.resize(n);
  std::vector<Eigen::MatrixXd> L;
  for (const auto& c : covs) L.push_back(Eigen::LLT<Eigen::MatrixXd>(c).matrixL());
  for (int i = 0; i < n; ++i) {
    const int k = pick(g);
    Eigen::VectorXd z(D);
    for (Eigen::Index j = 0; j < D; ++j) z[j] = nd(g);
    s.X.row(i) = (means[k] + L[k] * z).transpose();
    s.label[i] = k;
  }
  return s;
}

}  // namespace sonospine::lfd::lfdtest
