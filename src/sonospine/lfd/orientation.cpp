#include "sonospine/lfd/orientation.hpp"

#include <cmath>
#include <numbers>

namespace sonospine::lfd {

math::Vec3 toExpCoordinates(const math::Mat3& R, const math::Mat3& R_ref) {
  return math::logSO3(R_ref.transpose() * R);
}

math::Mat3 fromExpCoordinates(const math::Vec3& r, const math::Mat3& R_ref) { return R_ref * math::expSO3(r); }

math::Vec3 closestEquivalent(const math::Vec3& r, const math::Vec3& near) {
  const double theta = r.norm();
  math::Vec3 n;
  if (theta > 1e-12) {
    n = r / theta;
  } else if (near.norm() > 1e-12) {
    n = near.normalized();  // identity: only multiples of 2 pi along near's axis compete
  } else {
    return r;
  }
  // Candidates (theta + 2 pi k) n: the best k minimises |(theta + 2 pi k) n - near|,
  // i.e. theta + 2 pi k closest to n . near.
  const double target = n.dot(near);
  const double k = std::round((target - theta) / (2.0 * std::numbers::pi));
  return (theta + 2.0 * std::numbers::pi * k) * n;
}

std::vector<math::Vec3> toExpCoordinates(const std::vector<math::Mat3>& Rs, const math::Mat3& R_ref) {
  std::vector<math::Vec3> out;
  out.reserve(Rs.size());
  for (size_t i = 0; i < Rs.size(); ++i) {
    const math::Vec3 r = toExpCoordinates(Rs[i], R_ref);
    out.push_back(i == 0 ? r : closestEquivalent(r, out.back()));
  }
  return out;
}

}  // namespace sonospine::lfd
