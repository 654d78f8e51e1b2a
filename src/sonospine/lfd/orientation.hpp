#pragma once
// Orientation as exponential coordinates (paper eq. 18): a rotation R is encoded
// relative to a reference R_ref (the probe orientation at the start of a
// demonstration) as r = w*theta = log(R_ref^T R), the rotation from the
// reference frame to R expressed in the reference frame, so R = R_ref exp(r).
// Built on math::expSO3/logSO3, which are accurate near theta = 0 and pi.
#include <vector>

#include "sonospine/math/so3.hpp"

namespace sonospine::lfd {

/// r = log(R_ref^T R), |r| = theta in [0, pi].
math::Vec3 toExpCoordinates(const math::Mat3& R, const math::Mat3& R_ref);
/// R = R_ref exp(r); any |r| (also beyond pi).
math::Mat3 fromExpCoordinates(const math::Vec3& r, const math::Mat3& R_ref);

/// Of the rotation vectors that encode the same rotation as r (theta n with
/// theta + 2 pi k), the one closest to `near`. Keeps a trajectory continuous
/// where the principal log jumps from pi n to -pi n.
math::Vec3 closestEquivalent(const math::Vec3& r, const math::Vec3& near);

/// Exponential coordinates of a trajectory of rotations relative to R_ref,
/// continuous along the trajectory: the first sample takes the principal value,
/// each following one the representative closest to its predecessor, so a
/// demonstration passing through theta = pi is not cut in two.
std::vector<math::Vec3> toExpCoordinates(const std::vector<math::Mat3>& Rs, const math::Mat3& R_ref);

}  // namespace sonospine::lfd
