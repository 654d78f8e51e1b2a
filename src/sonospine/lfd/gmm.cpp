#include "sonospine/lfd/gmm.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>

namespace sonospine::lfd {

namespace {

constexpr double kLog2Pi = 1.8378770664093454835606594728112;

bool allFinite(const Eigen::MatrixXd& m) { return m.allFinite(); }

// Row-wise log-sum-exp of an N x K matrix.
Eigen::VectorXd rowLogSumExp(const Eigen::MatrixXd& A) {
  Eigen::VectorXd out(A.rows());
  for (Eigen::Index n = 0; n < A.rows(); ++n) {
    const double m = A.row(n).maxCoeff();
    if (!std::isfinite(m)) {
      out[n] = m;
      continue;
    }
    out[n] = m + std::log((A.row(n).array() - m).exp().sum());
  }
  return out;
}

}  // namespace

Gmm::Gmm(Eigen::VectorXd priors, Eigen::MatrixXd means, std::vector<Eigen::MatrixXd> covariances)
    : priors_(std::move(priors)), means_(std::move(means)), covs_(std::move(covariances)) {
  const int K = static_cast<int>(priors_.size());
  const int D = static_cast<int>(means_.rows());
  if (K < 1) throw GmmError("GMM: no component");
  if (D < 1) throw GmmError("GMM: dimension 0");
  if (means_.cols() != K)
    throw GmmError("GMM: " + std::to_string(means_.cols()) + " means for " + std::to_string(K) + " priors");
  if (static_cast<int>(covs_.size()) != K)
    throw GmmError("GMM: " + std::to_string(covs_.size()) + " covariances for " + std::to_string(K) + " priors");
  if (!allFinite(priors_) || !allFinite(means_)) throw GmmError("GMM: priors or means not finite");
  if ((priors_.array() <= 0.0).any()) throw GmmError("GMM: priors must be positive");
  const double sum = priors_.sum();
  if (std::abs(sum - 1.0) > 1e-6) throw GmmError("GMM: priors sum to " + std::to_string(sum) + ", not 1");
  priors_ /= sum;
  chol_.reserve(K);
  log_norm_.resize(K);
  for (int k = 0; k < K; ++k) {
    Eigen::MatrixXd& S = covs_[k];
    if (S.rows() != D || S.cols() != D)
      throw GmmError("GMM: covariance " + std::to_string(k) + " is " + std::to_string(S.rows()) + "x" +
                     std::to_string(S.cols()) + ", expected " + std::to_string(D) + "x" + std::to_string(D));
    if (!allFinite(S)) throw GmmError("GMM: covariance " + std::to_string(k) + " not finite");
    const double asym = (S - S.transpose()).cwiseAbs().maxCoeff();
    if (asym > 1e-9 * std::max(S.cwiseAbs().maxCoeff(), 1e-300))
      throw GmmError("GMM: covariance " + std::to_string(k) + " is not symmetric");
    S = 0.5 * (S + S.transpose()).eval();
    chol_.emplace_back(S);
    const Eigen::VectorXd diag = chol_.back().matrixL().toDenseMatrix().diagonal();
    if (chol_.back().info() != Eigen::Success || !(diag.array() > 0.0).all() || !diag.allFinite())
      throw GmmError("GMM: covariance " + std::to_string(k) + " is not positive definite");
    log_norm_[k] = -0.5 * D * kLog2Pi - diag.array().log().sum();
  }
}

Eigen::MatrixXd Gmm::componentLogDensities(const Eigen::MatrixXd& X) const {
  if (X.cols() != dimension())
    throw GmmError("GMM: samples have " + std::to_string(X.cols()) + " columns, the model " +
                   std::to_string(dimension()) + " dimensions");
  const int K = components();
  Eigen::MatrixXd out(X.rows(), K);
  for (int k = 0; k < K; ++k) {
    Eigen::MatrixXd Z = (X.transpose().colwise() - means_.col(k));  // D x N
    chol_[k].matrixL().solveInPlace(Z);
    out.col(k) = (log_norm_[k] - 0.5 * Z.colwise().squaredNorm().array()).matrix().transpose();
  }
  return out;
}

Eigen::VectorXd Gmm::logDensities(const Eigen::MatrixXd& X) const {
  Eigen::MatrixXd L = componentLogDensities(X);
  L.rowwise() += priors_.array().log().matrix().transpose();
  return rowLogSumExp(L);
}

double Gmm::averageLogLikelihood(const Eigen::MatrixXd& X) const {
  if (X.rows() == 0) throw GmmError("GMM: no sample");
  return logDensities(X).mean();
}

int Gmm::parameterCount() const {
  const int K = components(), D = dimension();
  return (K - 1) + K * D + K * D * (D + 1) / 2;
}

double Gmm::bic(const Eigen::MatrixXd& X, double n_eff) const {
  if (!(n_eff > 1.0)) throw GmmError("GMM: BIC needs more than one effective sample");
  const double ll = logDensities(X).sum();
  return -2.0 * (n_eff / static_cast<double>(X.rows())) * ll + parameterCount() * std::log(n_eff);
}

namespace {

struct Params {
  Eigen::VectorXd pi;
  Eigen::MatrixXd mu;  // D x K
  std::vector<Eigen::MatrixXd> cov;
};

// k-means++ seeding followed by a few Lloyd iterations on the (standardised)
// samples Z (N x D); the clusters give the first EM parameters.
Params kmeansStart(const Eigen::MatrixXd& Z, int K, double prior, int lloyd, std::mt19937_64& rng) {
  const Eigen::Index N = Z.rows(), D = Z.cols();
  Eigen::MatrixXd C(D, K);
  std::uniform_int_distribution<Eigen::Index> pick(0, N - 1);
  C.col(0) = Z.row(pick(rng)).transpose();
  Eigen::VectorXd d2 = (Z.rowwise() - C.col(0).transpose()).rowwise().squaredNorm();
  for (int k = 1; k < K; ++k) {
    const double total = d2.sum();
    Eigen::Index chosen = 0;
    if (total > 0.0) {
      double u = std::uniform_real_distribution<double>(0.0, total)(rng);
      chosen = N - 1;
      for (Eigen::Index n = 0; n < N; ++n) {
        u -= d2[n];
        if (u < 0.0) {
          chosen = n;
          break;
        }
      }
    } else {
      chosen = pick(rng);
    }
    C.col(k) = Z.row(chosen).transpose();
    d2 = d2.cwiseMin((Z.rowwise() - C.col(k).transpose()).rowwise().squaredNorm());
  }

  std::vector<int> label(N, 0);
  const Eigen::VectorXd z2 = Z.rowwise().squaredNorm();
  Eigen::MatrixXd dist(N, K);
  auto assign = [&] {
    // Squared distances to every centre at once: |z|^2 + |c|^2 - 2 z.c
    dist.noalias() = -2.0 * Z * C;
    dist.colwise() += z2;
    dist.rowwise() += C.colwise().squaredNorm();
    bool changed = false;
    for (Eigen::Index n = 0; n < N; ++n) {
      Eigen::Index best = 0;
      dist.row(n).minCoeff(&best);
      if (label[n] != best) changed = true;
      label[n] = static_cast<int>(best);
    }
    return changed;
  };
  assign();
  for (int it = 0; it < lloyd; ++it) {
    Eigen::MatrixXd sum = Eigen::MatrixXd::Zero(D, K);
    Eigen::VectorXd count = Eigen::VectorXd::Zero(K);
    for (Eigen::Index n = 0; n < N; ++n) {
      sum.col(label[n]) += Z.row(n).transpose();
      count[label[n]] += 1.0;
    }
    for (int k = 0; k < K; ++k)
      if (count[k] > 0.0) C.col(k) = sum.col(k) / count[k];
    if (!assign()) break;
  }

  Params p;
  p.pi = Eigen::VectorXd::Zero(K);
  p.mu = C;
  p.cov.assign(K, Eigen::MatrixXd::Zero(D, D));
  for (Eigen::Index n = 0; n < N; ++n) {
    const Eigen::VectorXd e = Z.row(n).transpose() - C.col(label[n]);
    p.cov[label[n]] += e * e.transpose();
    p.pi[label[n]] += 1.0;
  }
  for (int k = 0; k < K; ++k) {
    const double nk = std::max(p.pi[k], 1.0);
    p.cov[k] = (p.cov[k] + prior * Eigen::MatrixXd::Identity(D, D)) / nk;
    p.pi[k] = nk;
  }
  p.pi /= p.pi.sum();
  return p;
}

struct RunResult {
  Params params;
  double objective = -std::numeric_limits<double>::infinity();  // F / N in standardised units
  double log_likelihood = 0.0;                                   // LL / N in standardised units
  int iterations = 0;
  bool converged = false;
  std::vector<double> history;
};

RunResult runEm(const Eigen::MatrixXd& Z, Params p, const GmmOptions& opt) {
  const Eigen::Index N = Z.rows(), D = Z.cols();
  const int K = static_cast<int>(p.pi.size());
  const double lambda = opt.covariance_prior;
  // Buffers reused across iterations (the samples as columns, scratch, N x K).
  const Eigen::MatrixXd Zt = Z.transpose();
  Eigen::MatrixXd Y(D, N), logR(N, K), R(N, K);
  Eigen::VectorXd lse(N), Nk(K);
  Eigen::MatrixXd Linv(D, D);
  RunResult res;
  double prev = -std::numeric_limits<double>::infinity();
  for (int it = 0;; ++it) {
    // E-step (and the objective of the current parameters).
    double penalty = 0.0;
    for (int k = 0; k < K; ++k) {
      const Eigen::LLT<Eigen::MatrixXd> llt(p.cov[k]);
      if (llt.info() != Eigen::Success) throw std::runtime_error("GMM: EM produced a covariance that is not positive definite");
      Y = Zt.colwise() - p.mu.col(k);
      llt.matrixL().solveInPlace(Y);
      Linv.setIdentity();
      llt.matrixL().solveInPlace(Linv);
      penalty += 0.5 * lambda * Linv.squaredNorm();  // tr(Sigma^-1) = ||L^-1||_F^2
      const double log_norm = std::log(p.pi[k]) - 0.5 * static_cast<double>(D) * kLog2Pi -
                              Eigen::MatrixXd(llt.matrixL()).diagonal().array().log().sum();
      logR.col(k) = (log_norm - 0.5 * Y.colwise().squaredNorm().array()).matrix().transpose();
    }
    lse = rowLogSumExp(logR);
    const double ll = lse.sum();
    const double f = (ll - penalty) / static_cast<double>(N);
    if (!std::isfinite(f)) throw std::runtime_error("GMM: EM objective is not finite");
    res.history.push_back(f);
    res.params = p;
    res.objective = f;
    res.log_likelihood = ll / static_cast<double>(N);
    res.iterations = it;
    if (it > 0 && f - prev < opt.tolerance) {
      res.converged = true;
      break;
    }
    if (it >= opt.max_iterations) break;
    prev = f;

    // M-step: MAP update with the diagonal covariance prior.
    R = (logR.colwise() - lse).array().exp().matrix();  // responsibilities
    Nk = R.colwise().sum().transpose();
    const double floor = 1e-10 * static_cast<double>(N);
    for (int k = 0; k < K; ++k) {
      if (Nk[k] < floor) {
        // Empty component: restart it at the worst-explained sample.
        Eigen::Index worst = 0;
        lse.minCoeff(&worst);
        p.mu.col(k) = Z.row(worst).transpose();
        p.cov[k] = Eigen::MatrixXd::Identity(D, D);
        p.pi[k] = 1.0 / static_cast<double>(N);
        continue;
      }
      p.pi[k] = Nk[k] / static_cast<double>(N);
      p.mu.col(k).noalias() = Zt * R.col(k);
      p.mu.col(k) /= Nk[k];
      Y = Zt.colwise() - p.mu.col(k);
      Y.array().rowwise() *= R.col(k).transpose().array().sqrt();
      Eigen::MatrixXd S = Eigen::MatrixXd::Zero(D, D);
      S.selfadjointView<Eigen::Lower>().rankUpdate(Y);
      S = S.selfadjointView<Eigen::Lower>();
      S.diagonal().array() += lambda;
      p.cov[k] = S / Nk[k];
    }
    p.pi /= p.pi.sum();
  }
  return res;
}

}  // namespace

Gmm fitGmm(const Eigen::MatrixXd& X, int K, std::mt19937_64& rng, const GmmOptions& opt, GmmFitReport* report) {
  const Eigen::Index N = X.rows(), D = X.cols();
  if (K < 1) throw std::invalid_argument("fitGmm: K must be at least 1");
  if (D < 1) throw std::invalid_argument("fitGmm: samples have no dimension");
  if (N < K) throw std::invalid_argument("fitGmm: " + std::to_string(N) + " samples for " + std::to_string(K) + " components");
  if (!X.allFinite()) throw std::invalid_argument("fitGmm: samples are not finite");
  if (opt.restarts < 1 || opt.max_iterations < 1 || !(opt.tolerance > 0.0) || !(opt.covariance_prior > 0.0))
    throw std::invalid_argument("fitGmm: restarts, max_iterations, tolerance and covariance_prior must be positive");

  // Standardise each dimension. A constant dimension gets a tiny scale, so its
  // fitted variance (from the prior alone) is tiny in the original units too.
  const Eigen::VectorXd centre = X.colwise().mean().transpose();
  Eigen::VectorXd scale = ((X.rowwise() - centre.transpose()).colwise().squaredNorm() / static_cast<double>(N))
                              .cwiseSqrt()
                              .transpose();
  for (Eigen::Index j = 0; j < D; ++j) {
    const double floor = 1e-12 * std::max(1.0, std::abs(centre[j]));
    if (!(scale[j] > floor)) scale[j] = floor;
  }
  const Eigen::MatrixXd Z =
      ((X.rowwise() - centre.transpose()).array().rowwise() / scale.transpose().array()).matrix();
  const double log_jacobian = scale.array().log().sum();  // log p_x = log p_z - log_jacobian

  RunResult best;
  int best_run = -1;
  std::vector<double> finals;
  for (int r = 0; r < opt.restarts; ++r) {
    Params start = kmeansStart(Z, K, opt.covariance_prior, opt.kmeans_iterations, rng);
    RunResult run = runEm(Z, std::move(start), opt);
    finals.push_back(run.objective - log_jacobian);
    if (best_run < 0 || run.objective > best.objective) {
      best = std::move(run);
      best_run = r;
    }
  }

  // Back to the original units.
  const Eigen::MatrixXd Sd = scale.asDiagonal();
  Eigen::MatrixXd mu = (Sd * best.params.mu).colwise() + centre;
  std::vector<Eigen::MatrixXd> cov;
  for (const auto& c : best.params.cov) cov.push_back(Sd * c * Sd);
  Gmm model(best.params.pi, std::move(mu), std::move(cov));
  if (report) {
    report->best_restart = best_run;
    report->iterations = best.iterations;
    report->converged = best.converged;
    report->average_log_likelihood = best.log_likelihood - log_jacobian;
    report->average_objective = best.objective - log_jacobian;
    report->objective_history = best.history;
    for (double& h : report->objective_history) h -= log_jacobian;
    report->restart_objectives = finals;
  }
  return model;
}

const Gmm& BicSelection::best() const {
  for (size_t i = 0; i < models.size(); ++i)
    if (models[i].components() == best_k) return models[i];
  throw std::logic_error("BicSelection: no model");
}

BicSelection selectGmmByBic(const Eigen::MatrixXd& X, int k_min, int k_max, double n_eff, std::mt19937_64& rng,
                            const GmmOptions& options) {
  if (k_min < 1 || k_max < k_min) throw std::invalid_argument("selectGmmByBic: need 1 <= k_min <= k_max");
  BicSelection sel;
  double best = std::numeric_limits<double>::infinity();
  for (int K = k_min; K <= k_max && K <= X.rows(); ++K) {
    GmmFitReport rep;
    Gmm g = fitGmm(X, K, rng, options, &rep);
    const double b = g.bic(X, n_eff);
    sel.bic[K] = b;
    if (b < best) {
      best = b;
      sel.best_k = K;
    }
    sel.models.push_back(std::move(g));
    sel.reports.push_back(std::move(rep));
  }
  if (sel.models.empty()) throw std::invalid_argument("selectGmmByBic: fewer samples than k_min");
  return sel;
}

}  // namespace sonospine::lfd
