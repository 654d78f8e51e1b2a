// Learning and querying the impedance model: GMM fit with BIC over K = 1..8
// (5 restarts each) on 5 x 200 samples of 12-D data, against a single-restart
// fit; batched GMR per query against the naive per-query conditional computed
// from the raw mixture.
#include <benchmark/benchmark.h>

#include <Eigen/Cholesky>
#include <cmath>
#include <numbers>
#include <random>

#include "sonospine/lfd/gmm.hpp"
#include "sonospine/lfd/gmr.hpp"

using namespace sonospine::lfd;

namespace {

constexpr int kDims = 12;  // progress + 11 outputs

// Five demonstrations of 200 samples: smooth outputs of the progress with a
// per-demonstration deviation that grows around mid-scan.
const Eigen::MatrixXd& demoData() {
  static const Eigen::MatrixXd X = [] {
    std::mt19937_64 g(17);
    std::normal_distribution<double> nd(0.0, 1.0);
    Eigen::MatrixXd X(1000, kDims);
    for (int m = 0; m < 5; ++m) {
      Eigen::VectorXd a(kDims), ph(kDims);
      for (int j = 0; j < kDims; ++j) a[j] = nd(g), ph[j] = 6.28 * std::abs(nd(g));
      for (int i = 0; i < 200; ++i) {
        const double d = i / 199.0, env = 1.0 + 4.0 * std::exp(-std::pow((d - 0.5) / 0.1, 2));
        X(m * 200 + i, 0) = d;
        for (int j = 1; j < kDims; ++j)
          X(m * 200 + i, j) = std::sin(3.0 * d + j) * (1.0 + 0.2 * j) + 0.05 * env * a[j] * std::sin(12.0 * d + ph[j]) +
                              0.01 * nd(g);
      }
    }
    return X;
  }();
  return X;
}

const Gmm& fittedModel() {
  static const Gmm g = [] {
    std::mt19937_64 rng(1);
    return fitGmm(demoData(), 4, rng);
  }();
  return g;
}

// Baseline GMR: for one query, partition and invert each component from the
// raw mixture parameters, as a direct reading of eq. (15-17) would.
void naiveGmr(const Gmm& g, double d, Eigen::VectorXd& mean, Eigen::MatrixXd& cov) {
  const int K = g.components(), O = g.dimension() - 1;
  Eigen::VectorXd w(K);
  std::vector<Eigen::VectorXd> mk(K);
  std::vector<Eigen::MatrixXd> ck(K);
  for (int k = 0; k < K; ++k) {
    const Eigen::MatrixXd& S = g.covariances()[k];
    const Eigen::VectorXd mu = g.means().col(k);
    const double sii = S(0, 0);
    const Eigen::VectorXd soi = S.col(0).tail(O);
    w[k] = g.priors()[k] * std::exp(-0.5 * (d - mu[0]) * (d - mu[0]) / sii) / std::sqrt(2.0 * std::numbers::pi * sii);
    mk[k] = mu.tail(O) + soi / sii * (d - mu[0]);
    ck[k] = S.bottomRightCorner(O, O) - soi * soi.transpose() / sii;
  }
  w /= w.sum();
  mean = Eigen::VectorXd::Zero(O);
  cov = Eigen::MatrixXd::Zero(O, O);
  for (int k = 0; k < K; ++k) mean += w[k] * mk[k];
  for (int k = 0; k < K; ++k) cov += w[k] * (ck[k] + (mk[k] - mean) * (mk[k] - mean).transpose());
}

std::vector<int> outputs() {
  std::vector<int> o;
  for (int j = 1; j < kDims; ++j) o.push_back(j);
  return o;
}

}  // namespace

static void BM_FitBicK1to8_5Restarts(benchmark::State& st) {
  const Eigen::MatrixXd& X = demoData();
  for (auto _ : st) {
    std::mt19937_64 rng(7);
    const BicSelection sel = selectGmmByBic(X, 1, 8, 60.0, rng);
    benchmark::DoNotOptimize(sel.best_k);
  }
}
BENCHMARK(BM_FitBicK1to8_5Restarts)->Unit(benchmark::kMillisecond);

// Baseline in the same run: the same BIC sweep with one EM run per K.
static void BM_FitBicK1to8_1Restart(benchmark::State& st) {
  const Eigen::MatrixXd& X = demoData();
  GmmOptions opt;
  opt.restarts = 1;
  for (auto _ : st) {
    std::mt19937_64 rng(7);
    const BicSelection sel = selectGmmByBic(X, 1, 8, 60.0, rng, opt);
    benchmark::DoNotOptimize(sel.best_k);
  }
}
BENCHMARK(BM_FitBicK1to8_1Restart)->Unit(benchmark::kMillisecond);

// Batched GMR over a grid of queries; reported per query.
static void BM_GmrBatched(benchmark::State& st) {
  const Gmr gmr(fittedModel(), {0}, outputs());
  const Eigen::VectorXd d = Eigen::VectorXd::LinSpaced(st.range(0), 0.0, 1.0);
  for (auto _ : st) {
    const GmrPrediction p = gmr.predict(d);
    benchmark::DoNotOptimize(p.cov.data());
  }
  st.SetItemsProcessed(st.iterations() * st.range(0));
}
BENCHMARK(BM_GmrBatched)->Arg(1)->Arg(201)->Arg(1000);

// One query at a time through the precomputed conditionals.
static void BM_GmrPerQuery(benchmark::State& st) {
  const Gmr gmr(fittedModel(), {0}, outputs());
  Eigen::VectorXd m, x(1);
  Eigen::MatrixXd c;
  double d = 0.0;
  for (auto _ : st) {
    x[0] = d;
    gmr.predict(x, m, c);
    benchmark::DoNotOptimize(c.data());
    d = d > 1.0 ? 0.0 : d + 0.001;
  }
  st.SetItemsProcessed(st.iterations());
}
BENCHMARK(BM_GmrPerQuery);

// Baseline: naive per-query conditional from the raw mixture.
static void BM_GmrNaiveBaseline(benchmark::State& st) {
  const Gmm& g = fittedModel();
  Eigen::VectorXd m;
  Eigen::MatrixXd c;
  double d = 0.0;
  for (auto _ : st) {
    naiveGmr(g, d, m, c);
    benchmark::DoNotOptimize(c.data());
    d = d > 1.0 ? 0.0 : d + 0.001;
  }
  st.SetItemsProcessed(st.iterations());
}
BENCHMARK(BM_GmrNaiveBaseline);
