#pragma once
// Cobb angles from a sequence of vertebral tilts, as a radiologist measures
// them: the end vertebrae of a curve are the most tilted ones (turning points
// of the tilt sequence), the Cobb angle is the difference of their tilts.
#include <vector>

namespace sonospine::sim {

struct CobbCurve {
  int upper_end = 0;   ///< index (cranial end vertebra)
  int lower_end = 0;   ///< index (caudal end vertebra)
  int apex = 0;        ///< vertebra furthest from the chord of the end vertebrae
  double cobb_deg = 0.0;
  bool convex_right = true;  ///< tilt increases caudally: the curve bulges to +x
};

/// Splits the sequence (ordered cranial to caudal, degrees, positive when the
/// vertebra's cranial axis leans to +x) at its turning points, ignoring
/// reversals smaller than `hysteresis_deg`, and returns one curve per span
/// between consecutive turning points. `lateral` (same length, or empty) is
/// the coronal offset of each vertebra, used to pick the apex.
std::vector<CobbCurve> measureCobb(const std::vector<double>& tilt_deg, const std::vector<double>& lateral = {},
                                   const std::vector<double>& height = {}, double hysteresis_deg = 0.05);

/// The curve containing `level` strictly between its end vertebrae (or at an
/// end when no curve contains it); -1 when `curves` is empty.
int curveContaining(const std::vector<CobbCurve>& curves, int level);

}  // namespace sonospine::sim
