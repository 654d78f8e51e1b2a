#include "sonospine/sim/curve1d.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace sonospine::sim {

namespace {
void checkKnots(const std::vector<double>& x, const std::vector<double>& y, size_t min_count) {
  if (x.size() != y.size() || x.size() < min_count) throw std::invalid_argument("interpolant: bad knot count");
  for (size_t i = 1; i < x.size(); ++i) {
    if (!(x[i] > x[i - 1])) throw std::invalid_argument("interpolant: abscissas must increase strictly");
  }
}
/// Index i of the interval [x_i, x_i+1] holding t (t inside the knot range).
size_t interval(const std::vector<double>& x, double t) {
  const auto it = std::upper_bound(x.begin(), x.end(), t);
  const size_t i = static_cast<size_t>(std::max<std::ptrdiff_t>(it - x.begin() - 1, 0));
  return std::min(i, x.size() - 2);
}
}  // namespace

MonotoneCubic::MonotoneCubic(std::vector<double> x, std::vector<double> y) : x_(std::move(x)), y_(std::move(y)) {
  checkKnots(x_, y_, 1);
  const size_t n = x_.size();
  m_.assign(n, 0.0);
  if (n < 2) return;
  std::vector<double> d(n - 1);
  for (size_t i = 0; i + 1 < n; ++i) d[i] = (y_[i + 1] - y_[i]) / (x_[i + 1] - x_[i]);
  if (n == 2) {
    m_[0] = m_[1] = d[0];
    return;
  }
  // Interior slopes: weighted harmonic mean (Fritsch-Butland), zero at local extrema.
  for (size_t i = 1; i + 1 < n; ++i) {
    if (d[i - 1] * d[i] <= 0.0) {
      m_[i] = 0.0;
    } else {
      const double h0 = x_[i] - x_[i - 1], h1 = x_[i + 1] - x_[i];
      const double w1 = 2.0 * h1 + h0, w2 = h1 + 2.0 * h0;
      m_[i] = (w1 + w2) / (w1 / d[i - 1] + w2 / d[i]);
    }
  }
  // End slopes: one-sided three-point estimate, limited to keep monotonicity.
  auto endSlope = [](double h0, double h1, double d0, double d1) {
    double m = ((2.0 * h0 + h1) * d0 - h0 * d1) / (h0 + h1);
    if (m * d0 <= 0.0) m = 0.0;
    else if (d0 * d1 <= 0.0 && std::abs(m) > std::abs(3.0 * d0)) m = 3.0 * d0;
    return m;
  };
  m_[0] = endSlope(x_[1] - x_[0], x_[2] - x_[1], d[0], d[1]);
  m_[n - 1] = endSlope(x_[n - 1] - x_[n - 2], x_[n - 2] - x_[n - 3], d[n - 2], d[n - 3]);
}

Sample1d MonotoneCubic::operator()(double t) const {
  if (x_.empty()) return {};
  if (x_.size() == 1 || t <= x_.front()) return {y_.front(), 0.0};
  if (t >= x_.back()) return {y_.back(), 0.0};
  const size_t i = interval(x_, t);
  const double h = x_[i + 1] - x_[i];
  const double s = (t - x_[i]) / h;
  const double s2 = s * s, s3 = s2 * s;
  const double h00 = 2 * s3 - 3 * s2 + 1, h10 = s3 - 2 * s2 + s, h01 = -2 * s3 + 3 * s2, h11 = s3 - s2;
  const double d00 = 6 * s2 - 6 * s, d10 = 3 * s2 - 4 * s + 1, d01 = -6 * s2 + 6 * s, d11 = 3 * s2 - 2 * s;
  Sample1d out;
  out.value = h00 * y_[i] + h10 * h * m_[i] + h01 * y_[i + 1] + h11 * h * m_[i + 1];
  out.slope = (d00 * y_[i] + d01 * y_[i + 1]) / h + d10 * m_[i] + d11 * m_[i + 1];
  return out;
}

CubicSpline::CubicSpline(std::vector<double> x, std::vector<double> y) : x_(std::move(x)), y_(std::move(y)) {
  checkKnots(x_, y_, 2);
  const size_t n = x_.size();
  m2_.assign(n, 0.0);
  if (n < 3) return;
  // Tridiagonal system for the natural spline (m2 = 0 at both ends).
  std::vector<double> c(n, 0.0), r(n, 0.0);
  for (size_t i = 1; i + 1 < n; ++i) {
    const double h0 = x_[i] - x_[i - 1], h1 = x_[i + 1] - x_[i];
    const double a = h0 / 6.0, b = (h0 + h1) / 3.0, cc = h1 / 6.0;
    const double rhs = (y_[i + 1] - y_[i]) / h1 - (y_[i] - y_[i - 1]) / h0;
    const double denom = b - a * c[i - 1];
    c[i] = cc / denom;
    r[i] = (rhs - a * r[i - 1]) / denom;
  }
  for (size_t i = n - 2; i >= 1; --i) {
    m2_[i] = r[i] - c[i] * m2_[i + 1];
    if (i == 1) break;
  }
}

Sample1d CubicSpline::operator()(double t) const {
  const size_t n = x_.size();
  if (n == 0) return {};
  auto eval = [&](size_t i, double tt) {
    const double h = x_[i + 1] - x_[i];
    const double a = (x_[i + 1] - tt) / h, b = (tt - x_[i]) / h;
    Sample1d s;
    s.value = a * y_[i] + b * y_[i + 1] + ((a * a * a - a) * m2_[i] + (b * b * b - b) * m2_[i + 1]) * h * h / 6.0;
    s.slope = (y_[i + 1] - y_[i]) / h + (-(3 * a * a - 1) * m2_[i] + (3 * b * b - 1) * m2_[i + 1]) * h / 6.0;
    return s;
  };
  if (t < x_.front()) {
    const Sample1d e = eval(0, x_.front());
    return {e.value + e.slope * (t - x_.front()), e.slope};
  }
  if (t > x_.back()) {
    const Sample1d e = eval(n - 2, x_.back());
    return {e.value + e.slope * (t - x_.back()), e.slope};
  }
  return eval(interval(x_, t), t);
}

}  // namespace sonospine::sim
