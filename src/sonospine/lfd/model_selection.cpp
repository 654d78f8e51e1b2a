#include "sonospine/lfd/model_selection.hpp"

#include <cmath>
#include <limits>
#include <numeric>
#include <stdexcept>

#include "sonospine/lfd/gmr.hpp"

namespace sonospine::lfd {

namespace {

// Joint samples of every demonstration except `left_out`.
Eigen::MatrixXd trainingSamples(const std::vector<Eigen::MatrixXd>& per_demo, size_t left_out) {
  Eigen::Index rows = 0;
  for (size_t m = 0; m < per_demo.size(); ++m)
    if (m != left_out) rows += per_demo[m].rows();
  Eigen::MatrixXd X(rows, per_demo.front().cols());
  Eigen::Index r = 0;
  for (size_t m = 0; m < per_demo.size(); ++m) {
    if (m == left_out) continue;
    X.middleRows(r, per_demo[m].rows()) = per_demo[m];
    r += per_demo[m].rows();
  }
  return X;
}

// s_m(K): the held-out samples' average conditional log-likelihood of each
// scored group under GMR of `model`, summed over the groups.
double heldOutScore(const Gmm& model, const Eigen::MatrixXd& held_out, const std::vector<ScoredColumns>& scored) {
  double score = 0.0;
  for (const ScoredColumns& g : scored) {
    std::vector<int> outputs(static_cast<size_t>(g.size));
    std::iota(outputs.begin(), outputs.end(), g.first);
    const Gmr gmr(model, {0}, outputs);
    score += gmr.conditionalLogDensities(held_out.leftCols(1), held_out.middleCols(g.first, g.size)).mean();
  }
  return score;
}

}  // namespace

HeldOutSelection selectKByHeldOutDemonstrations(const std::vector<Eigen::MatrixXd>& per_demo,
                                                const std::vector<ScoredColumns>& scored, int k_min, int k_max,
                                                std::mt19937_64& rng, const GmmOptions& options) {
  if (per_demo.size() < 2) throw std::invalid_argument("held-out selection: needs at least two demonstrations");
  if (k_min < 1 || k_max < k_min) throw std::invalid_argument("held-out selection: need 1 <= k_min <= k_max");
  const Eigen::Index D = per_demo.front().cols();
  for (const Eigen::MatrixXd& X : per_demo)
    if (X.cols() != D || X.rows() < 1) throw std::invalid_argument("held-out selection: demonstrations of different dimensions");
  if (scored.empty()) throw std::invalid_argument("held-out selection: nothing to score");
  for (const ScoredColumns& g : scored)
    if (g.first < 1 || g.size < 1 || g.first + g.size > D)
      throw std::invalid_argument("held-out selection: scored columns outside the outputs");
  const size_t M = per_demo.size();
  std::map<int, std::vector<double>> fold_scores;  // K -> s_m(K), m = 0 .. M-1
  for (int K = k_min; K <= k_max; ++K) {
    std::vector<double> s;
    for (size_t m = 0; m < M; ++m) {
      const Eigen::MatrixXd X = trainingSamples(per_demo, m);
      if (X.rows() < K) break;
      try {
        s.push_back(heldOutScore(fitGmm(X, K, rng, options), per_demo[m], scored));
      } catch (const GmmError&) {  // a degenerate fit predicts nothing: the worst score
        s.push_back(-std::numeric_limits<double>::infinity());
      }
    }
    if (s.size() < M) break;
    fold_scores[K] = std::move(s);
  }
  if (fold_scores.empty()) throw std::invalid_argument("held-out selection: fewer samples than k_min");

  HeldOutSelection sel;
  double highest = -std::numeric_limits<double>::infinity();
  for (const auto& [K, s] : fold_scores) {
    sel.score[K] = std::accumulate(s.begin(), s.end(), 0.0) / static_cast<double>(M);
    if (sel.score[K] > highest) highest = sel.score[K], sel.best_k = K;
  }
  if (sel.best_k == 0) throw std::invalid_argument("held-out selection: no number of components gave a finite score");
  const std::vector<double>& top = fold_scores.at(sel.best_k);
  for (const auto& [K, s] : fold_scores) {
    const double mean_diff = sel.score[K] - highest;
    double q = 0.0;
    for (size_t m = 0; m < M; ++m) q += std::pow(s[m] - top[m] - mean_diff, 2);
    sel.standard_error[K] = std::sqrt(q / static_cast<double>(M - 1) / static_cast<double>(M));
  }
  return sel;
}

}  // namespace sonospine::lfd
