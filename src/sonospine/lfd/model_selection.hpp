#pragma once
// The number of mixture components, chosen by how well a model learned from
// the other demonstrations predicts a demonstration it has not seen
// (leave-one-demonstration-out cross-validation, docs/impedance.md section 3).
//
// For each K and each demonstration m, a GMM is fitted to the samples of all
// demonstrations but m, and scored by the average conditional log-likelihood,
// under GMR, of m's scored outputs given its progress,
//   s_m(K) = 1/N_m sum_i sum_g log p(y_mi,g | d_mi),
// summed over the scored groups g (each output group of the model, e.g. p_u and
// p_u'): the distributions the stiffness and damping are built from. A model that fits the slow,
// demonstration-specific deviations of the training demonstrations (what an
// effective sample count in BIC protects against) predicts the held-out one
// badly; a model too simple to let the variance change along the scan does too.
// The K with the highest mean score is chosen. (The "one-standard-error rule",
// the smallest K within one standard error of it, was tried and chose K = 1 on
// 7 of 10 synthetic sets whose spread changes six-fold: with five folds the
// standard error is too coarse to separate models; docs/impedance.md.)
#include <Eigen/Core>
#include <map>
#include <random>
#include <vector>

#include "sonospine/lfd/gmm.hpp"

namespace sonospine::lfd {

struct HeldOutSelection {
  int best_k = 0;                        ///< the K of the highest mean score
  std::map<int, double> score;           ///< K -> mean over held-out demonstrations of s_m(K)
  std::map<int, double> standard_error;  ///< K -> standard error of mean_m(s_m(K) - s_m(best_k))
};

/// Columns [first, first + size) of the samples scored together.
struct ScoredColumns {
  int first;
  int size;
};

/// `per_demo`: the samples of each demonstration, rows [d, outputs...] (d in
/// column 0). Needs at least two demonstrations; K for which a training set has
/// fewer samples than components are not tried. Throws std::invalid_argument.
HeldOutSelection selectKByHeldOutDemonstrations(const std::vector<Eigen::MatrixXd>& per_demo,
                                                const std::vector<ScoredColumns>& scored, int k_min, int k_max,
                                                std::mt19937_64& rng, const GmmOptions& options = {});

}  // namespace sonospine::lfd
