#include "sonospine/lfd/gmr.hpp"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <string>

namespace sonospine::lfd {

namespace {
constexpr double kLog2Pi = 1.8378770664093454835606594728112;

Eigen::MatrixXd select(const Eigen::MatrixXd& A, const std::vector<int>& rows, const std::vector<int>& cols) {
  Eigen::MatrixXd out(rows.size(), cols.size());
  for (size_t i = 0; i < rows.size(); ++i)
    for (size_t j = 0; j < cols.size(); ++j) out(i, j) = A(rows[i], cols[j]);
  return out;
}
Eigen::VectorXd select(const Eigen::VectorXd& v, const std::vector<int>& idx) {
  Eigen::VectorXd out(idx.size());
  for (size_t i = 0; i < idx.size(); ++i) out[i] = v[idx[i]];
  return out;
}
}  // namespace

Eigen::MatrixXd GmrPrediction::covAt(int q) const {
  const int O = outputs();
  return Eigen::Map<const Eigen::MatrixXd>(cov.col(q).data(), O, O);
}

Gmr::Gmr(const Gmm& gmm, std::vector<int> input, std::vector<int> output) : in_(std::move(input)), out_(std::move(output)) {
  const int D = gmm.dimension();
  if (in_.empty() || out_.empty()) throw GmmError("GMR: needs at least one input and one output dimension");
  std::vector<int> all = in_;
  all.insert(all.end(), out_.begin(), out_.end());
  for (int i : all)
    if (i < 0 || i >= D) throw GmmError("GMR: dimension " + std::to_string(i) + " outside the model's 0.." + std::to_string(D - 1));
  std::sort(all.begin(), all.end());
  if (std::adjacent_find(all.begin(), all.end()) != all.end()) throw GmmError("GMR: a dimension is listed twice");

  const int I = inputs(), O = outputs(), K = gmm.components();
  cond_cov_flat_.resize(O * O, K);
  for (int k = 0; k < K; ++k) {
    const Eigen::MatrixXd& S = gmm.covariances()[k];
    const Eigen::VectorXd mu = gmm.means().col(k);
    Component c;
    c.mu_in = select(mu, in_);
    c.mu_out = select(mu, out_);
    const Eigen::MatrixXd Sii = select(S, in_, in_);
    const Eigen::MatrixXd Soi = select(S, out_, in_);
    const Eigen::MatrixXd Soo = select(S, out_, out_);
    const Eigen::LLT<Eigen::MatrixXd> llt(Sii);
    if (llt.info() != Eigen::Success) throw GmmError("GMR: input covariance of component " + std::to_string(k) + " is not positive definite");
    const Eigen::MatrixXd L = llt.matrixL();
    c.L_in_inv = Eigen::MatrixXd::Identity(I, I);
    llt.matrixL().solveInPlace(c.L_in_inv);
    c.gain = llt.solve(Soi.transpose()).transpose();
    c.cond_cov = Soo - c.gain * Soi.transpose();
    c.cond_cov = 0.5 * (c.cond_cov + c.cond_cov.transpose()).eval();
    // The factor for conditionalLogDensities(); predict() does not need it, so a
    // Schur complement that is not numerically positive definite only stops the former.
    const Eigen::LLT<Eigen::MatrixXd> llt_cond(c.cond_cov);
    if (llt_cond.info() == Eigen::Success) {
      c.L_cond_inv = Eigen::MatrixXd::Identity(O, O);
      llt_cond.matrixL().solveInPlace(c.L_cond_inv);
      c.log_norm_cond = -0.5 * O * kLog2Pi + c.L_cond_inv.diagonal().array().log().sum();
    }
    c.log_weight = std::log(gmm.priors()[k]) - 0.5 * I * kLog2Pi - L.diagonal().array().log().sum();
    cond_cov_flat_.col(k) = Eigen::Map<const Eigen::VectorXd>(c.cond_cov.data(), O * O);
    comps_.push_back(std::move(c));
  }
}

GmrPrediction Gmr::predict(const Eigen::MatrixXd& X) const {
  const int I = inputs(), O = outputs(), K = static_cast<int>(comps_.size());
  if (X.cols() != I)
    throw GmmError("GMR: queries have " + std::to_string(X.cols()) + " columns, expected " + std::to_string(I));
  const Eigen::Index Q = X.rows();
  GmrPrediction p;
  const Eigen::MatrixXd eta = logResponsibilities(X).array().exp().matrix();
  p.responsibility = eta;

  // Conditional means of each component (O x Q, one column per query) and their mixture.
  const Eigen::MatrixXd Xt = X.transpose();  // I x Q
  std::vector<Eigen::MatrixXd> mk(K);
  Eigen::MatrixXd mean_t = Eigen::MatrixXd::Zero(O, Q);
  for (int k = 0; k < K; ++k) {
    const Component& c = comps_[k];
    mk[k] = (c.gain * (Xt.colwise() - c.mu_in)).colwise() + c.mu_out;
    mean_t.array() += mk[k].array().rowwise() * eta.col(k).transpose().array();
  }
  p.mean = mean_t.transpose();

  // Covariance, one column per query: the weighted conditional covariances (one
  // product for all queries) plus the spread of the means, D D^T with
  // D = [sqrt(eta_k) (mu_k|d - mu)]_k.
  p.cov.noalias() = cond_cov_flat_ * eta.transpose();  // (O*O) x Q
  Eigen::MatrixXd Dq(O, K);
  for (Eigen::Index q = 0; q < Q; ++q) {
    for (int k = 0; k < K; ++k) Dq.col(k) = std::sqrt(eta(q, k)) * (mk[k].col(q) - mean_t.col(q));
    Eigen::Map<Eigen::MatrixXd> C(p.cov.col(q).data(), O, O);
    C.noalias() += Dq * Dq.transpose();
  }
  return p;
}

Eigen::MatrixXd Gmr::logResponsibilities(const Eigen::MatrixXd& X) const {
  const int K = static_cast<int>(comps_.size());
  Eigen::MatrixXd logw(X.rows(), K);
  for (int k = 0; k < K; ++k) {
    const Component& c = comps_[k];
    const Eigen::MatrixXd Z = c.L_in_inv * (X.rowwise() - c.mu_in.transpose()).transpose();  // I x Q
    logw.col(k) = (c.log_weight - 0.5 * Z.colwise().squaredNorm().array()).matrix().transpose();
  }
  // Normalise by log-sum-exp over the components.
  const Eigen::VectorXd m = logw.rowwise().maxCoeff();
  const Eigen::VectorXd lse = m.array() + (logw.colwise() - m).array().exp().rowwise().sum().log();
  return logw.colwise() - lse;
}

Eigen::VectorXd Gmr::conditionalLogDensities(const Eigen::MatrixXd& X, const Eigen::MatrixXd& Y) const {
  const int I = inputs(), O = outputs(), K = static_cast<int>(comps_.size());
  if (X.cols() != I || Y.cols() != O || X.rows() != Y.rows())
    throw GmmError("GMR: conditional density needs Q x " + std::to_string(I) + " inputs and Q x " + std::to_string(O) +
                   " outputs, got " + std::to_string(X.rows()) + " x " + std::to_string(X.cols()) + " and " +
                   std::to_string(Y.rows()) + " x " + std::to_string(Y.cols()));
  Eigen::MatrixXd logp = logResponsibilities(X);  // Q x K, then + log N(y | mu_k|x, Sigma_k|x)
  const Eigen::MatrixXd Xt = X.transpose(), Yt = Y.transpose();
  for (int k = 0; k < K; ++k) {
    const Component& c = comps_[k];
    if (c.L_cond_inv.size() == 0)
      throw GmmError("GMR: the conditional covariance of component " + std::to_string(k) + " is not positive definite");
    const Eigen::MatrixXd r = Yt - ((c.gain * (Xt.colwise() - c.mu_in)).colwise() + c.mu_out);  // O x Q
    logp.col(k).array() += c.log_norm_cond - 0.5 * (c.L_cond_inv * r).colwise().squaredNorm().transpose().array();
  }
  const Eigen::VectorXd m = logp.rowwise().maxCoeff();
  return m.array() + (logp.colwise() - m).array().exp().rowwise().sum().log();
}

void Gmr::predict(const Eigen::VectorXd& x, Eigen::VectorXd& mean, Eigen::MatrixXd& cov) const {
  // Per-query form of eq. (15-17), written out directly (the batched predict()
  // is checked against it).
  const int I = inputs(), O = outputs(), K = static_cast<int>(comps_.size());
  if (x.size() != I) throw GmmError("GMR: query has " + std::to_string(x.size()) + " values, expected " + std::to_string(I));
  Eigen::VectorXd logw(K);
  for (int k = 0; k < K; ++k) {
    const Component& c = comps_[k];
    logw[k] = c.log_weight - 0.5 * (c.L_in_inv * (x - c.mu_in)).squaredNorm();
  }
  Eigen::VectorXd eta = (logw.array() - logw.maxCoeff()).exp().matrix();
  eta /= eta.sum();
  mean = Eigen::VectorXd::Zero(O);
  Eigen::MatrixXd second = Eigen::MatrixXd::Zero(O, O);
  for (int k = 0; k < K; ++k) {
    const Component& c = comps_[k];
    const Eigen::VectorXd mk = c.mu_out + c.gain * (x - c.mu_in);
    mean += eta[k] * mk;
    second += eta[k] * (c.cond_cov + mk * mk.transpose());
  }
  cov = second - mean * mean.transpose();
}

}  // namespace sonospine::lfd
