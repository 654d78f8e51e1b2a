#pragma once
// Gaussian mixture regression (paper eq. 15-17): the distribution of the output
// dimensions of a joint GMM given its input dimensions. For a query d,
//   eta_k(d)     = pi_k N(d | mu_k^I, Sigma_k^II) / sum_j pi_j N(d | mu_j^I, Sigma_j^II)
//   mu_k|d       = mu_k^O + Sigma_k^OI (Sigma_k^II)^-1 (d - mu_k^I)
//   Sigma_k|d    = Sigma_k^OO - Sigma_k^OI (Sigma_k^II)^-1 Sigma_k^IO
//   mu(d)        = sum_k eta_k mu_k|d
//   Sigma(d)     = sum_k eta_k (Sigma_k|d + mu_k|d mu_k|d^T) - mu mu^T
// The last line is evaluated in the equivalent form
//   sum_k eta_k (Sigma_k|d + (mu_k|d - mu)(mu_k|d - mu)^T),
// which has no cancellation. eta uses log-sum-exp, so far queries stay finite.
#include <Eigen/Core>
#include <vector>

#include "sonospine/lfd/gmm.hpp"

namespace sonospine::lfd {

/// Predictions for Q queries with O outputs.
struct GmrPrediction {
  Eigen::MatrixXd mean;           ///< Q x O
  Eigen::MatrixXd cov;            ///< (O*O) x Q: column q is Sigma(d_q), column-major flattened
  Eigen::MatrixXd responsibility; ///< Q x K: eta_k(d_q)
  int outputs() const { return static_cast<int>(mean.cols()); }
  int queries() const { return static_cast<int>(mean.rows()); }
  /// Sigma(d_q) as an O x O matrix.
  Eigen::MatrixXd covAt(int q) const;
};

class Gmr {
 public:
  /// Conditions `gmm` on the dimensions `input` to predict the dimensions
  /// `output` (disjoint, in range). Throws GmmError.
  Gmr(const Gmm& gmm, std::vector<int> input, std::vector<int> output);

  int inputs() const { return static_cast<int>(in_.size()); }
  int outputs() const { return static_cast<int>(out_.size()); }
  const std::vector<int>& inputDims() const { return in_; }
  const std::vector<int>& outputDims() const { return out_; }

  /// All queries at once: rows of X (Q x inputs()), e.g. a vector of progress values.
  GmrPrediction predict(const Eigen::MatrixXd& X) const;
  /// One query; same numbers as the batched form.
  void predict(const Eigen::VectorXd& x, Eigen::VectorXd& mean, Eigen::MatrixXd& cov) const;
  /// log p(y_q | x_q) of the conditional mixture
  ///   p(y | x) = sum_k eta_k(x) N(y | mu_k|x, Sigma_k|x)
  /// for the rows of X (Q x inputs()) and Y (Q x outputs()), by log-sum-exp.
  /// Throws GmmError when a component's Sigma_k|x is not numerically positive definite.
  Eigen::VectorXd conditionalLogDensities(const Eigen::MatrixXd& X, const Eigen::MatrixXd& Y) const;

 private:
  struct Component {
    double log_weight;         // log pi_k + normalising constant of N(. | mu^I, Sigma^II)
    Eigen::VectorXd mu_in;     // I
    Eigen::VectorXd mu_out;    // O
    Eigen::MatrixXd L_in_inv;  // I x I, inverse Cholesky factor of Sigma^II
    Eigen::MatrixXd gain;      // O x I, Sigma^OI (Sigma^II)^-1
    Eigen::MatrixXd cond_cov;  // O x O, Sigma_k|d
    Eigen::MatrixXd L_cond_inv;  // O x O, inverse Cholesky factor of Sigma_k|d (empty: not positive definite)
    double log_norm_cond = 0.0;  // log of N(.|., Sigma_k|d)'s normalising constant
  };
  Eigen::MatrixXd logResponsibilities(const Eigen::MatrixXd& X) const;  // Q x K, log eta_k(x_q)
  std::vector<int> in_, out_;
  std::vector<Component> comps_;
  Eigen::MatrixXd cond_cov_flat_;  // (O*O) x K
};

}  // namespace sonospine::lfd
