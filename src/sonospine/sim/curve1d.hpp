#pragma once
// One-dimensional interpolants used to build the anatomy.
#include <vector>

namespace sonospine::sim {

/// Value and first derivative of an interpolant at one abscissa.
struct Sample1d {
  double value = 0.0;
  double slope = 0.0;
};

/// Piecewise cubic Hermite interpolant through (x_i, y_i) with Fritsch-Carlson
/// slopes: monotone between knots, so it never leaves [min(y_i, y_i+1),
/// max(y_i, y_i+1)] on a knot interval. Constant beyond the end knots.
class MonotoneCubic {
 public:
  MonotoneCubic() = default;
  /// x strictly increasing, at least one knot; throws std::invalid_argument.
  MonotoneCubic(std::vector<double> x, std::vector<double> y);
  Sample1d operator()(double x) const;

 private:
  std::vector<double> x_, y_, m_;
};

/// Natural cubic spline through (x_i, y_i), extrapolated linearly beyond the
/// end knots (C1 at the ends).
class CubicSpline {
 public:
  CubicSpline() = default;
  /// x strictly increasing, at least two knots; throws std::invalid_argument.
  CubicSpline(std::vector<double> x, std::vector<double> y);
  Sample1d operator()(double x) const;
  double front() const { return x_.front(); }
  double back() const { return x_.back(); }

 private:
  std::vector<double> x_, y_, m2_;  // m2_: second derivatives at the knots
};

}  // namespace sonospine::sim
