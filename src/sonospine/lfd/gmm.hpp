#pragma once
// Gaussian mixture model with full covariances (paper eq. 14), fitted by EM
// from k-means++ starts, and the number of components chosen by BIC.
//
// Samples are the rows of an N x D matrix. fitGmm() works on the data
// standardised per dimension (so that k-means and the regularisation do not
// depend on units) and returns the model in the original units. The
// regularisation is a prior on each covariance that adds
//   Psi = covariance_prior * diag(var_1 .. var_D)      (var_j: data variance of dimension j)
// to the component's scatter matrix, so Sigma_k = (S_k + Psi) / N_k: it touches
// the diagonal only, keeps every Sigma_k positive definite, and makes EM a
// maximiser of the penalised log-likelihood
//   F = sum_n log p(x_n) - 1/2 sum_k tr(Psi Sigma_k^-1),
// which therefore never decreases from one iteration to the next. EM stops when
// F / N improves by less than `tolerance` (1e-4).
#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <map>
#include <random>
#include <stdexcept>
#include <vector>

namespace sonospine::lfd {

/// A mixture whose parameters are invalid (sizes, non-positive-definite covariance, priors).
class GmmError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

class Gmm {
 public:
  /// priors (K, positive, summing to 1 within 1e-6; renormalised), means (D x K,
  /// one column per component), covariances (K of D x D, symmetric positive
  /// definite). Throws GmmError.
  Gmm(Eigen::VectorXd priors, Eigen::MatrixXd means, std::vector<Eigen::MatrixXd> covariances);

  int components() const { return static_cast<int>(priors_.size()); }
  int dimension() const { return static_cast<int>(means_.rows()); }
  const Eigen::VectorXd& priors() const { return priors_; }
  const Eigen::MatrixXd& means() const { return means_; }
  const std::vector<Eigen::MatrixXd>& covariances() const { return covs_; }

  /// log N(x_n | mu_k, Sigma_k) for every sample (rows of X) and component: N x K.
  Eigen::MatrixXd componentLogDensities(const Eigen::MatrixXd& X) const;
  /// log p(x_n) for every sample, by log-sum-exp over the components.
  Eigen::VectorXd logDensities(const Eigen::MatrixXd& X) const;
  /// Mean of log p(x_n) over the rows of X.
  double averageLogLikelihood(const Eigen::MatrixXd& X) const;
  /// Free parameters: (K - 1) + K D + K D (D + 1) / 2.
  int parameterCount() const;
  /// BIC = -2 (n_eff / N) sum_n log p(x_n) + parameterCount() ln(n_eff): the
  /// log-likelihood of N correlated samples counted as n_eff independent ones
  /// (n_eff = N for independent samples).
  double bic(const Eigen::MatrixXd& X, double n_eff) const;

 private:
  Eigen::VectorXd priors_;
  Eigen::MatrixXd means_;
  std::vector<Eigen::MatrixXd> covs_;
  std::vector<Eigen::LLT<Eigen::MatrixXd>> chol_;
  Eigen::VectorXd log_norm_;  // log of the normalising constant of each component
};

struct GmmOptions {
  int restarts = 5;               ///< EM runs from different k-means++ starts; the best F wins
  int max_iterations = 500;       ///< per run
  double tolerance = 1e-4;        ///< stop when F / N improves by less than this
  double covariance_prior = 1e-3; ///< Psi = covariance_prior * diag(data variance), see above
  int kmeans_iterations = 10;     ///< Lloyd iterations after the k-means++ seeding
};

struct GmmFitReport {
  int best_restart = 0;                 ///< which run won
  int iterations = 0;                   ///< EM iterations of the winning run
  bool converged = false;               ///< the winning run met the tolerance
  double average_log_likelihood = 0.0;  ///< mean log p(x_n) of the result
  double average_objective = 0.0;       ///< F / N of the result (original units)
  std::vector<double> objective_history;  ///< F / N after each E-step of the winning run
  std::vector<double> restart_objectives; ///< final F / N of every run
};

/// Fits K components to the rows of X (N x D, N >= K, finite). The generator
/// seeds the k-means++ starts; the same generator state gives the same model.
/// Throws std::invalid_argument on bad arguments.
Gmm fitGmm(const Eigen::MatrixXd& X, int K, std::mt19937_64& rng, const GmmOptions& options = {},
           GmmFitReport* report = nullptr);

struct BicSelection {
  int best_k = 0;
  std::map<int, double> bic;        ///< K -> BIC for every K tried
  std::vector<Gmm> models;          ///< the fitted model for each K, in order of K
  std::vector<GmmFitReport> reports;
  const Gmm& best() const;
};

/// Fits K = k_min .. k_max and keeps the one with the lowest BIC (n_eff as in
/// Gmm::bic). K larger than the number of samples are skipped.
BicSelection selectGmmByBic(const Eigen::MatrixXd& X, int k_min, int k_max, double n_eff, std::mt19937_64& rng,
                            const GmmOptions& options = {});

}  // namespace sonospine::lfd
