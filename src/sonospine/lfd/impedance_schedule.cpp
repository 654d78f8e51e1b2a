#include "sonospine/lfd/impedance_schedule.hpp"

#include "sonospine/io/input_file.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <numeric>
#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>

#include "sonospine/lfd/demonstration.hpp"
#include "sonospine/lfd/gmr.hpp"

namespace sonospine::lfd {

using nlohmann::json;

const char* toString(DampingMode m) {
  switch (m) {
    case DampingMode::Critical: return "critical";
    case DampingMode::Velocity: return "velocity";
    case DampingMode::Automatic: return "automatic";
  }
  return "?";
}

DampingMode dampingModeFromString(const std::string& s) {
  if (s == "critical") return DampingMode::Critical;
  if (s == "velocity") return DampingMode::Velocity;
  if (s == "automatic" || s == "auto") return DampingMode::Automatic;
  throw std::invalid_argument("damping must be critical, velocity or automatic, not '" + s + "'");
}

namespace {

double quantile(std::vector<double> v, double q) {
  std::sort(v.begin(), v.end());
  const double pos = std::clamp(q, 0.0, 1.0) * static_cast<double>(v.size() - 1);
  const size_t i = static_cast<size_t>(std::floor(pos));
  if (i + 1 >= v.size()) return v.back();
  return v[i] + (pos - static_cast<double>(i)) * (v[i + 1] - v[i]);
}

// Gaussian-kernel weights of grid point i over all points (normalised).
Eigen::VectorXd kernelWeights(const Eigen::VectorXd& x, Eigen::Index i, double sigma) {
  Eigen::VectorXd w = Eigen::VectorXd::Zero(x.size());
  for (Eigen::Index j = 0; j < x.size(); ++j) {
    const double u = (x[j] - x[i]) / sigma;
    if (std::abs(u) <= 4.0) w[j] = std::exp(-0.5 * u * u);
  }
  return w / w.sum();
}

template <typename T>
std::vector<T> smoothAlong(const Eigen::VectorXd& x, const std::vector<T>& values, double sigma) {
  if (!(sigma > 0.0)) return values;
  std::vector<T> out(values.size());
  for (Eigen::Index i = 0; i < x.size(); ++i) {
    const Eigen::VectorXd w = kernelWeights(x, i, sigma);
    T acc = w[0] * values[0];
    for (Eigen::Index j = 1; j < x.size(); ++j)
      if (w[j] != 0.0) acc = acc + w[j] * values[j];
    out[i] = acc;
  }
  return out;
}

Eigen::MatrixXd symmetric(const Eigen::MatrixXd& M) { return 0.5 * (M + M.transpose()); }

void checkProgress(const Eigen::VectorXd& progress, size_t n, const char* who) {
  if (progress.size() < 1 || static_cast<size_t>(progress.size()) != n)
    throw std::invalid_argument(std::string(who) + ": need one matrix per progress value");
  if (!progress.allFinite()) throw std::invalid_argument(std::string(who) + ": progress not finite");
  for (Eigen::Index i = 1; i < progress.size(); ++i)
    if (!(progress[i] > progress[i - 1])) throw std::invalid_argument(std::string(who) + ": progress must increase");
}

void checkCovariances(const std::vector<Eigen::MatrixXd>& cov, const char* who) {
  const Eigen::Index n = cov.front().rows();
  for (const auto& c : cov) {
    if (c.rows() != n || c.cols() != n || n < 1)
      throw std::invalid_argument(std::string(who) + ": covariances must all be square of the same size");
    if (!c.allFinite()) throw std::invalid_argument(std::string(who) + ": covariance not finite");
  }
}

// Reference variance per axis: the quantile over the scan of Sigma_aa(d).
Eigen::VectorXd referenceVariance(const std::vector<Eigen::MatrixXd>& cov, double q) {
  const Eigen::Index n = cov.front().rows();
  Eigen::VectorXd ref(n);
  for (Eigen::Index a = 0; a < n; ++a) {
    std::vector<double> v;
    for (const auto& c : cov) v.push_back(c(a, a));
    ref[a] = quantile(v, q);
    if (!(ref[a] > 0.0)) throw std::invalid_argument("stiffness: reference variance of an axis is not positive");
  }
  return ref;
}

}  // namespace

std::vector<Eigen::MatrixXd> stiffnessFromCovariance(const Eigen::VectorXd& progress,
                                                     const std::vector<Eigen::MatrixXd>& cov,
                                                     const StiffnessMapping& m) {
  checkProgress(progress, cov.size(), "stiffnessFromCovariance");
  checkCovariances(cov, "stiffnessFromCovariance");
  if (!(m.kp_min > 0.0) || !(m.kp_max >= m.kp_min))
    throw std::invalid_argument("stiffnessFromCovariance: need 0 < kp_min <= kp_max");
  const Eigen::Index n = cov.front().rows();
  // K_raw = g N^-1 with N the (normalised) covariance; eigenvalues g / mu clamped.
  Eigen::VectorXd inv_sqrt_ref = Eigen::VectorXd::Ones(n);
  double g = m.scale;
  if (!(m.scale > 0.0)) {
    inv_sqrt_ref = referenceVariance(cov, m.reference_quantile).cwiseSqrt().cwiseInverse();
    g = std::sqrt(m.kp_min * m.kp_max);
  }
  std::vector<Eigen::MatrixXd> K;
  K.reserve(cov.size());
  for (const auto& c : cov) {
    const Eigen::MatrixXd N = inv_sqrt_ref.asDiagonal() * symmetric(c) * inv_sqrt_ref.asDiagonal();
    const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(N);
    Eigen::VectorXd k(n);
    for (Eigen::Index j = 0; j < n; ++j) {
      const double mu = es.eigenvalues()[j];
      k[j] = mu > 0.0 ? std::clamp(g / mu, m.kp_min, m.kp_max) : m.kp_max;
    }
    // K_raw = g N^-1 has N's eigenvectors, so clamping its eigenvalues is clamping K.
    Eigen::MatrixXd Kn = es.eigenvectors() * k.asDiagonal() * es.eigenvectors().transpose();
    K.push_back(symmetric(Kn));
  }
  return smoothAlong(progress, K, m.smoothing);
}

VelocityCertainty velocityCertainty(const Eigen::VectorXd& progress, const std::vector<Eigen::MatrixXd>& vel_cov,
                                    double smoothing, double informative_ratio) {
  checkProgress(progress, vel_cov.size(), "velocityCertainty");
  checkCovariances(vel_cov, "velocityCertainty");
  const Eigen::Index n = vel_cov.front().rows();
  const Eigen::VectorXd inv_sqrt_ref = referenceVariance(vel_cov, 0.5).cwiseSqrt().cwiseInverse();
  std::vector<double> logp;
  for (const auto& c : vel_cov) {
    const Eigen::MatrixXd N = inv_sqrt_ref.asDiagonal() * symmetric(c) * inv_sqrt_ref.asDiagonal();
    const Eigen::VectorXd mu = Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd>(N, Eigen::EigenvaluesOnly).eigenvalues();
    logp.push_back(-mu.cwiseMax(1e-300).array().log().sum() / static_cast<double>(n));
  }
  logp = smoothAlong(progress, logp, smoothing);
  VelocityCertainty out;
  const double lo = quantile(logp, 0.1), hi = quantile(logp, 0.9);
  out.ratio = std::exp(hi - lo);
  out.informative = out.ratio > informative_ratio;
  out.certainty.resize(static_cast<Eigen::Index>(logp.size()));
  for (size_t i = 0; i < logp.size(); ++i)
    out.certainty[static_cast<Eigen::Index>(i)] = hi > lo ? std::clamp((logp[i] - lo) / (hi - lo), 0.0, 1.0) : 0.5;
  return out;
}

Eigen::MatrixXd dampingFromStiffness(const Eigen::MatrixXd& kp, double zeta) {
  const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(symmetric(kp));
  const Eigen::VectorXd d = 2.0 * zeta * es.eigenvalues().cwiseMax(0.0).cwiseSqrt();
  return symmetric(es.eigenvectors() * d.asDiagonal() * es.eigenvectors().transpose());
}

// ---------------------------------------------------------------------------

std::vector<int> jointColumns(const std::vector<std::string>& groups) {
  std::vector<int> cols{0};
  for (const OutputGroup& g : kOutputGroups) {
    const auto n = std::count(groups.begin(), groups.end(), g.name);
    if (n > 1) throw std::invalid_argument("impedance model: output group '" + std::string(g.name) + "' listed twice");
    for (int a = 0; n == 1 && a < g.size; ++a) cols.push_back(g.first + a);
  }
  for (const std::string& name : groups)
    if (std::none_of(kOutputGroups.begin(), kOutputGroups.end(), [&](const OutputGroup& g) { return g.name == name; }))
      throw std::invalid_argument("impedance model: unknown output group '" + name + "' (expected p_u, p_u_dot, w_E or r)");
  return cols;
}

ImpedanceSchedule ImpedanceSchedule::fromGmm(const Gmm& joint, const ScheduleOptions& opt, ComponentChoice choice) {
  std::vector<std::string> all;
  for (const OutputGroup& g : kOutputGroups) all.emplace_back(g.name);
  return fromModels({GroupModel{all, joint, std::move(choice)}}, opt);
}

ImpedanceSchedule ImpedanceSchedule::fromModels(std::vector<GroupModel> models, const ScheduleOptions& opt) {
  if (opt.grid_points < 2) throw std::invalid_argument("ImpedanceSchedule: grid_points must be at least 2");
  ImpedanceSchedule s;
  const int P = opt.grid_points;
  s.progress_ = Eigen::VectorXd::LinSpaced(P, 0.0, 1.0);

  // GMR of each model; its groups' bands from the blocks of the prediction.
  std::map<std::string, OutputBand> bands;
  for (const GroupModel& m : models) {
    const std::vector<int> cols = jointColumns(m.groups);
    if (m.gmm.dimension() != static_cast<int>(cols.size()))
      throw std::invalid_argument("ImpedanceSchedule: a model of the groups it lists has " + std::to_string(cols.size()) +
                                  " dimensions (d first), its GMM has " + std::to_string(m.gmm.dimension()));
    std::vector<int> out_dims(cols.size() - 1);
    std::iota(out_dims.begin(), out_dims.end(), 1);
    const GmrPrediction pred = Gmr(m.gmm, {0}, out_dims).predict(s.progress_);
    int a = 0;  // offset among the model's outputs
    for (const OutputGroup& grp : kOutputGroups) {
      if (std::find(m.groups.begin(), m.groups.end(), grp.name) == m.groups.end()) continue;
      OutputBand band;
      band.name = std::string(grp.name);
      band.mean = pred.mean.middleCols(a, grp.size);
      for (int q = 0; q < P; ++q) band.cov.push_back(pred.covAt(q).block(a, a, grp.size, grp.size));
      if (!bands.emplace(band.name, std::move(band)).second)
        throw std::invalid_argument("ImpedanceSchedule: output group '" + std::string(grp.name) + "' is in two models");
      a += grp.size;
    }
  }
  for (const OutputGroup& grp : kOutputGroups) {
    const auto it = bands.find(std::string(grp.name));
    if (it == bands.end())
      throw std::invalid_argument("ImpedanceSchedule: no model for output group '" + std::string(grp.name) + "'");
    s.outputs_.push_back(std::move(it->second));
  }
  s.models_ = std::move(models);

  auto group = [&](std::string_view name) -> const OutputBand& {
    for (const auto& b : s.outputs_)
      if (b.name == name) return b;
    throw std::logic_error("missing output group");
  };
  auto gains = [&](const OutputBand& pos, const OutputBand& vel, const StiffnessMapping& map, DampingMode& used,
                   auto& kp_out, auto& kd_out) {
    const auto kp = stiffnessFromCovariance(s.progress_, pos.cov, map);
    const VelocityCertainty vc = velocityCertainty(s.progress_, vel.cov, map.smoothing, opt.velocity_informative_ratio);
    const bool use_velocity = opt.damping == DampingMode::Velocity || (opt.damping == DampingMode::Automatic && vc.informative);
    used = use_velocity ? DampingMode::Velocity : DampingMode::Critical;
    using M = typename std::decay_t<decltype(kp_out)>::value_type;
    for (int i = 0; i < P; ++i) {
      const double zeta = use_velocity ? opt.zeta_min + (opt.zeta_max - opt.zeta_min) * vc.certainty[i] : 1.0;
      kp_out.push_back(M(kp[i]));
      kd_out.push_back(M(dampingFromStiffness(kp[i], zeta)));
    }
  };
  gains(group("p_u"), group("p_u_dot"), opt.position, s.damping_pos_, s.kp_pos_, s.kd_pos_);
  gains(group("r"), group("w_E"), opt.orientation, s.damping_ori_, s.kp_ori_, s.kd_ori_);
  return s;
}

ImpedanceSchedule ImpedanceSchedule::constant(const Eigen::Matrix2d& kp_position, const Eigen::Matrix3d& kp_orientation) {
  auto check = [](const Eigen::MatrixXd& K, const char* what) {
    const Eigen::LLT<Eigen::MatrixXd> llt(K);
    if (!K.allFinite() || !K.isApprox(K.transpose()) || llt.info() != Eigen::Success)
      throw std::invalid_argument(std::string("constant impedance: ") + what + " stiffness must be symmetric positive definite");
  };
  check(kp_position, "position");
  check(kp_orientation, "orientation");
  ImpedanceSchedule s;
  s.progress_ = Eigen::Vector2d(0.0, 1.0);
  const Eigen::Matrix2d kdp = dampingFromStiffness(kp_position);
  const Eigen::Matrix3d kdo = dampingFromStiffness(kp_orientation);
  s.kp_pos_ = {kp_position, kp_position};
  s.kd_pos_ = {kdp, kdp};
  s.kp_ori_ = {kp_orientation, kp_orientation};
  s.kd_ori_ = {kdo, kdo};
  return s;
}

ImpedanceSchedule ImpedanceSchedule::constant(double kp_position, double kp_orientation) {
  return constant(Eigen::Matrix2d::Identity() * kp_position, Eigen::Matrix3d::Identity() * kp_orientation);
}

ImpedanceGains ImpedanceSchedule::at(double progress) const {
  const double d = std::isfinite(progress) ? std::clamp(progress, progress_[0], progress_[progress_.size() - 1]) : progress_[0];
  const double* begin = progress_.data();
  const double* end = begin + progress_.size();
  Eigen::Index hi = std::upper_bound(begin, end, d) - begin;
  hi = std::clamp<Eigen::Index>(hi, 1, progress_.size() - 1);
  const Eigen::Index lo = hi - 1;
  const double u = (d - progress_[lo]) / (progress_[hi] - progress_[lo]);
  ImpedanceGains g;
  g.kp_position = (1.0 - u) * kp_pos_[lo] + u * kp_pos_[hi];
  g.kd_position = (1.0 - u) * kd_pos_[lo] + u * kd_pos_[hi];
  g.kp_orientation = (1.0 - u) * kp_ori_[lo] + u * kp_ori_[hi];
  g.kd_orientation = (1.0 - u) * kd_ori_[lo] + u * kd_ori_[hi];
  return g;
}

// ---------------------------------------------------------------------------
// JSON

namespace {

template <typename M>
json matrixJson(const M& m) {
  json out = json::array();
  for (Eigen::Index r = 0; r < m.rows(); ++r) {
    json row = json::array();
    for (Eigen::Index c = 0; c < m.cols(); ++c) row.push_back(m(r, c));
    out.push_back(std::move(row));
  }
  return out;
}

json vectorJson(const Eigen::VectorXd& v) {
  json out = json::array();
  for (Eigen::Index i = 0; i < v.size(); ++i) out.push_back(v[i]);
  return out;
}

const char* typeName(const json& v) { return v.type_name(); }

struct Reader {
  std::string source;

  [[noreturn]] void fail(const std::string& key, const std::string& expected) const {
    throw ImpedanceFileError(io::printable(source, 300) + ": key '" + io::printable(key, 120) + "': expected " +
                             io::printable(expected, 300));
  }
  [[noreturn]] void fail(const std::string& key, const std::string& expected, const json& got) const {
    fail(key, expected + ", got " + (got.is_array() ? "an array of " + std::to_string(got.size()) : std::string(typeName(got))));
  }
  const json& member(const json& obj, const std::string& parent, const std::string& name, const std::string& expected) const {
    const std::string key = parent.empty() ? name : parent + "." + name;
    if (!obj.is_object()) fail(parent.empty() ? "(top level)" : parent, "an object", obj);
    const auto it = obj.find(name);
    if (it == obj.end()) fail(key, expected + " (key missing)");
    return *it;
  }
  double number(const json& v, const std::string& key) const {
    if (!v.is_number()) fail(key, "a number", v);
    const double x = v.get<double>();
    if (!std::isfinite(x)) fail(key, "a finite number");
    return x;
  }
  const json& array(const json& v, const std::string& key, long n, const std::string& what) const {
    if (!v.is_array() || (n >= 0 && static_cast<long>(v.size()) != n))
      fail(key, (n >= 0 ? "an array of " + std::to_string(n) + " " : "an array of ") + what, v);
    return v;
  }
  Eigen::VectorXd vector(const json& v, const std::string& key, long n) const {
    array(v, key, n, "numbers");
    Eigen::VectorXd out(static_cast<Eigen::Index>(v.size()));
    for (size_t i = 0; i < v.size(); ++i) out[static_cast<Eigen::Index>(i)] = number(v[i], key + "[" + std::to_string(i) + "]");
    return out;
  }
  Eigen::MatrixXd matrix(const json& v, const std::string& key, long rows, long cols) const {
    const std::string shape = std::to_string(rows) + "x" + std::to_string(cols) + " matrix (array of " +
                              std::to_string(rows) + " rows of " + std::to_string(cols) + " numbers)";
    if (!v.is_array() || static_cast<long>(v.size()) != rows) fail(key, "a " + shape, v);
    Eigen::MatrixXd m(rows, cols);
    for (long r = 0; r < rows; ++r) {
      const json& row = v[static_cast<size_t>(r)];
      if (!row.is_array() || static_cast<long>(row.size()) != cols) fail(key + "[" + std::to_string(r) + "]", "a row of " + std::to_string(cols) + " numbers of a " + shape, row);
      for (long c = 0; c < cols; ++c)
        m(r, c) = number(row[static_cast<size_t>(c)], key + "[" + std::to_string(r) + "][" + std::to_string(c) + "]");
    }
    return m;
  }
  Eigen::MatrixXd spd(const json& v, const std::string& key, long n) const {
    Eigen::MatrixXd m = matrix(v, key, n, n);
    const double asym = (m - m.transpose()).cwiseAbs().maxCoeff();
    if (asym > 1e-9 * std::max(1e-300, m.cwiseAbs().maxCoeff())) fail(key, "a symmetric matrix");
    m = symmetric(m);
    if (Eigen::LLT<Eigen::MatrixXd>(m).info() != Eigen::Success) fail(key, "a positive definite matrix");
    return m;
  }
  std::vector<Eigen::MatrixXd> spdArray(const json& v, const std::string& key, long count, long n) const {
    array(v, key, count, std::to_string(n) + "x" + std::to_string(n) + " matrices");
    std::vector<Eigen::MatrixXd> out;
    for (size_t i = 0; i < v.size(); ++i) out.push_back(spd(v[i], key + "[" + std::to_string(i) + "]", n));
    return out;
  }
};

}  // namespace

json ImpedanceSchedule::toJson() const {
  json j;
  j["type"] = isConstant() ? "constant" : "gmr";
  auto perK = [](const std::map<int, double>& m) {
    json o = json::object();
    for (const auto& [k, v] : m) o[std::to_string(k)] = v;
    return o;
  };
  if (!models_.empty()) {
    json list = json::array();
    for (const GroupModel& m : models_) {
      json g;
      g["groups"] = m.groups;
      json dims = json::array();
      for (int c : jointColumns(m.groups)) dims.push_back(std::string(kJointNames[static_cast<size_t>(c)]));
      g["dimensions"] = dims;
      g["k"] = m.gmm.components();
      g["selection"] = m.choice.criterion;
      g["bic"] = perK(m.choice.bic);
      g["bic_samples"] = m.choice.bic_samples;
      if (!m.choice.held_out_score.empty()) g["held_out_score"] = perK(m.choice.held_out_score);
      g["priors"] = vectorJson(m.gmm.priors());
      json means = json::array(), covs = json::array();
      for (int k = 0; k < m.gmm.components(); ++k) {
        means.push_back(vectorJson(m.gmm.means().col(k)));
        covs.push_back(matrixJson(m.gmm.covariances()[k]));
      }
      g["means"] = means;
      g["covariances"] = covs;
      list.push_back(std::move(g));
    }
    j["models"] = list;
  }
  json s;
  s["progress"] = vectorJson(progress_);
  auto list = [](const auto& v) {
    json a = json::array();
    for (const auto& m : v) a.push_back(matrixJson(m));
    return a;
  };
  s["kp_position"] = list(kp_pos_);
  s["kd_position"] = list(kd_pos_);
  s["kp_orientation"] = list(kp_ori_);
  s["kd_orientation"] = list(kd_ori_);
  s["damping"] = {{"position", toString(damping_pos_)}, {"orientation", toString(damping_ori_)}};
  s["units"] = {{"kp", "1/s^2"}, {"kd", "1/s"}, {"p_u", "m"}, {"p_u_dot", "m/s"}, {"w_E", "rad/s"}, {"r", "rad"}};
  if (!outputs_.empty()) {
    json mean = json::object(), cov = json::object();
    for (const auto& b : outputs_) {
      mean[b.name] = matrixJson(b.mean);
      cov[b.name] = list(b.cov);
    }
    s["mean"] = mean;
    s["cov"] = cov;
  }
  j["schedule"] = s;
  return j;
}

namespace {

std::string numberText(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%g", v);
  return buf;
}

/// Every matrix's eigenvalues within [lo, hi]; fails naming the first one outside.
template <typename M>
void checkGainRange(const Reader& rd, const std::vector<M>& mats, const std::string& key, double lo, double hi,
                    const char* unit) {
  for (std::size_t i = 0; i < mats.size(); ++i) {
    const auto e = Eigen::SelfAdjointEigenSolver<M>(mats[i], Eigen::EigenvaluesOnly).eigenvalues();
    if (e.minCoeff() >= lo && e.maxCoeff() <= hi) continue;
    const double bad = e.minCoeff() < lo ? e.minCoeff() : e.maxCoeff();
    rd.fail(key + "[" + std::to_string(i) + "]",
            "gains (eigenvalues) within the safe range " + numberText(lo) + ".." + numberText(hi) + " " + unit + ", got " +
                numberText(bad) + " (docs/impedance.md, \"Safe gain range\")");
  }
}

}  // namespace

ImpedanceSchedule ImpedanceSchedule::fromJson(const json& j, const std::string& source, const SafeGainRanges& safe) {
  const Reader rd{source};
  if (!j.is_object()) rd.fail("(top level)", "an object", j);
  std::string type = "gmr";
  if (j.contains("type")) {
    if (!j["type"].is_string()) rd.fail("type", "the string \"gmr\" or \"constant\"", j["type"]);
    type = j["type"].get<std::string>();
    if (type != "gmr" && type != "constant") rd.fail("type", "\"gmr\" or \"constant\", got \"" + type + "\"");
  }
  ImpedanceSchedule s;

  const json& sch = rd.member(j, "", "schedule", "an object");
  if (!sch.is_object()) rd.fail("schedule", "an object", sch);
  const json& pj = rd.member(sch, "schedule", "progress", "an array of progress values");
  s.progress_ = rd.vector(pj, "schedule.progress", -1);
  const long P = static_cast<long>(s.progress_.size());
  if (P < 2) rd.fail("schedule.progress", "at least 2 values");
  if (std::abs(s.progress_[0]) > 1e-9 || std::abs(s.progress_[P - 1] - 1.0) > 1e-9)
    rd.fail("schedule.progress", "values from 0 to 1");
  for (long i = 1; i < P; ++i)
    if (!(s.progress_[i] > s.progress_[i - 1])) rd.fail("schedule.progress[" + std::to_string(i) + "]", "a value larger than the one before");

  auto gains = [&](const char* name, long n, auto& out) {
    const std::string key = std::string("schedule.") + name;
    const auto mats = rd.spdArray(rd.member(sch, "schedule", name, "an array of gain matrices"), key, P, n);
    using M = typename std::decay_t<decltype(out)>::value_type;
    for (const auto& m : mats) out.push_back(M(m));
  };
  gains("kp_position", 2, s.kp_pos_);
  gains("kd_position", 2, s.kd_pos_);
  gains("kp_orientation", 3, s.kp_ori_);
  gains("kd_orientation", 3, s.kd_ori_);
  checkGainRange(rd, s.kp_pos_, "schedule.kp_position", safe.position.kp_min_per_s2, safe.position.kp_max_per_s2, "1/s^2");
  checkGainRange(rd, s.kd_pos_, "schedule.kd_position", safe.position.kd_min_per_s, safe.position.kd_max_per_s, "1/s");
  checkGainRange(rd, s.kp_ori_, "schedule.kp_orientation", safe.orientation.kp_min_per_s2, safe.orientation.kp_max_per_s2,
                 "1/s^2");
  checkGainRange(rd, s.kd_ori_, "schedule.kd_orientation", safe.orientation.kd_min_per_s, safe.orientation.kd_max_per_s,
                 "1/s");
  if (sch.contains("damping")) {
    const json& d = sch["damping"];
    for (const char* g : {"position", "orientation"}) {
      const json& v = rd.member(d, "schedule.damping", g, "\"critical\" or \"velocity\"");
      const std::string key = std::string("schedule.damping.") + g;
      if (!v.is_string() || (v.get<std::string>() != "critical" && v.get<std::string>() != "velocity"))
        rd.fail(key, "\"critical\" or \"velocity\"");
      (std::string(g) == "position" ? s.damping_pos_ : s.damping_ori_) = dampingModeFromString(v.get<std::string>());
    }
  }
  if (type == "constant") return s;

  // Learned schedule: the models and the learned output distribution.
  // A per-K table: object "K" -> number, K a positive integer.
  auto perK = [&](const json& o, const std::string& key, const char* what) {
    if (!o.is_object()) rd.fail(key, std::string("an object \"K\" -> ") + what, o);
    std::map<int, double> m;
    for (const auto& [name, val] : o.items()) {
      int kk = 0;
      try {
        size_t used = 0;
        kk = std::stoi(name, &used);
        if (used != name.size()) kk = 0;
      } catch (const std::exception&) {
        kk = 0;
      }
      if (kk < 1) rd.fail(key + "." + name, "a key that is a positive integer K");
      m[kk] = rd.number(val, key + "." + name);
    }
    return m;
  };
  // One model: k, selection, bic, bic_samples, held_out_score in `top` (key
  // prefix `at`), priors, means, covariances in `mix` (prefix `mix_at`).
  auto readModel = [&](const json& top, const std::string& at, const json& mix, const std::string& mix_at,
                       std::vector<std::string> groups) {
    auto key = [](const std::string& parent, const char* name) { return parent.empty() ? std::string(name) : parent + "." + name; };
    const json& kj = rd.member(top, at, "k", "the number of GMM components");
    if (!kj.is_number_integer() || kj.get<long long>() < 1 || kj.get<long long>() > 1000)
      rd.fail(key(at, "k"), "a whole number of components from 1 to 1000", kj);
    const int K = kj.get<int>();
    ComponentChoice c;
    c.bic = perK(rd.member(top, at, "bic", "an object \"K\" -> BIC"), key(at, "bic"), "BIC");
    if (!c.bic.empty() && !c.bic.count(K)) rd.fail(key(at, "bic"), "an entry for the chosen k = " + std::to_string(K));
    if (top.contains("bic_samples")) c.bic_samples = rd.number(top["bic_samples"], key(at, "bic_samples"));
    if (top.contains("held_out_score")) c.held_out_score = perK(top["held_out_score"], key(at, "held_out_score"), "score");
    c.criterion = c.bic.size() > 1 ? "bic" : "given";  // files written before "selection" existed
    if (top.contains("selection")) {
      const json& v = top["selection"];
      if (!v.is_string() || (v != "held_out" && v != "bic" && v != "given"))
        rd.fail(key(at, "selection"), "\"held_out\", \"bic\" or \"given\"", v);
      c.criterion = v.get<std::string>();
    }
    const long D = static_cast<long>(jointColumns(groups).size());
    const Eigen::VectorXd priors = rd.vector(rd.member(mix, mix_at, "priors", "an array of K numbers"), key(mix_at, "priors"), K);
    const json& mj = rd.array(rd.member(mix, mix_at, "means", "an array of K means"), key(mix_at, "means"), K, "means");
    const json& cj =
        rd.array(rd.member(mix, mix_at, "covariances", "an array of K covariances"), key(mix_at, "covariances"), K, "covariances");
    Eigen::MatrixXd means(D, K);
    std::vector<Eigen::MatrixXd> covs;
    for (int k = 0; k < K; ++k) {
      const std::string ks = "[" + std::to_string(k) + "]";
      means.col(k) = rd.vector(mj[static_cast<size_t>(k)], key(mix_at, "means") + ks, D);
      covs.push_back(rd.spd(cj[static_cast<size_t>(k)], key(mix_at, "covariances") + ks, D));
    }
    try {
      return GroupModel{std::move(groups), Gmm(priors, means, covs), std::move(c)};
    } catch (const GmmError& e) {
      rd.fail(mix_at.empty() ? "(top level)" : mix_at, std::string("a valid mixture (") + e.what() + ")");
    }
  };
  const char* kGroupsExpected = "an array of output group names (p_u, p_u_dot, w_E, r), each in exactly one model";
  if (j.contains("models")) {
    const json& list = j["models"];
    if (!list.is_array() || list.empty() || list.size() > kOutputGroups.size()) rd.fail("models", "an array of 1 to 4 models", list);
    std::vector<std::vector<std::string>> groups_of(list.size());
    size_t seen = 0;
    for (size_t i = 0; i < list.size(); ++i) {
      const std::string at = "models[" + std::to_string(i) + "]";
      const json& gj = rd.member(list[i], at, "groups", kGroupsExpected);
      if (!gj.is_array() || gj.empty()) rd.fail(at + ".groups", kGroupsExpected, gj);
      for (const json& g : gj) {
        if (!g.is_string()) rd.fail(at + ".groups", kGroupsExpected, g);
        const std::string name = g.get<std::string>();
        bool again = false;
        for (const auto& earlier : groups_of) again = again || std::find(earlier.begin(), earlier.end(), name) != earlier.end();
        if (again || std::none_of(kOutputGroups.begin(), kOutputGroups.end(), [&](const OutputGroup& o) { return o.name == name; }))
          rd.fail(at + ".groups", std::string(kGroupsExpected) + ", got '" + io::printable(name, 40) + "'");
        groups_of[i].push_back(name);
        ++seen;
      }
    }
    if (seen != kOutputGroups.size()) rd.fail("models", std::string(kGroupsExpected) + " (a group has no model)");
    for (size_t i = 0; i < list.size(); ++i) {
      const std::string at = "models[" + std::to_string(i) + "]";
      s.models_.push_back(readModel(list[i], at, list[i], at, std::move(groups_of[i])));
    }
  } else {  // one joint model, as files before per-group models
    std::vector<std::string> all;
    for (const OutputGroup& g : kOutputGroups) all.emplace_back(g.name);
    s.models_.push_back(readModel(j, "", rd.member(j, "", "gmm", "an object {priors, means, covariances}"), "gmm", all));
  }

  const json& mean = rd.member(sch, "schedule", "mean", "an object with the GMR mean of each output");
  const json& cov = rd.member(sch, "schedule", "cov", "an object with the GMR covariance of each output");
  for (const auto& grp : kOutputGroups) {
    const std::string name(grp.name);
    OutputBand b;
    b.name = name;
    b.mean = rd.matrix(rd.member(mean, "schedule.mean", name, "a P x n array"), "schedule.mean." + name, P, grp.size);
    b.cov = rd.spdArray(rd.member(cov, "schedule.cov", name, "an array of P covariances"), "schedule.cov." + name, P, grp.size);
    s.outputs_.push_back(std::move(b));
  }
  return s;
}

void ImpedanceSchedule::save(const std::filesystem::path& file) const {
  std::ofstream out(file);
  if (!out) throw std::runtime_error(file.string() + ": cannot write file");
  out << toJson().dump(1) << "\n";
  out.flush();
  if (!out) throw std::runtime_error(file.string() + ": write failed");
}

ImpedanceSchedule ImpedanceSchedule::load(const std::filesystem::path& file, const SafeGainRanges& safe) {
  std::string text;
  try {
    text = io::readInputText(file, kMaxImpedanceFileBytes);
  } catch (const io::FileError& e) {
    throw ImpedanceFileError(e.what());
  }
  json j;
  try {
    j = json::parse(text);
  } catch (const json::exception& e) {  // parse_error, and out_of_range for a number overflow (1e999)
    throw ImpedanceFileError(io::printable(file.string(), 300) + ": not valid JSON (" + io::printable(e.what(), 300) + ")");
  }
  return fromJson(j, file.string(), safe);
}

}  // namespace sonospine::lfd
