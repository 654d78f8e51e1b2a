#pragma once
// Bone as simple solids (capsules and oriented boxes) with exact ray
// intersection and signed distance, for the ultrasound simulator.
#include <Eigen/Core>
#include <limits>

namespace sonospine::sim {

enum class BonePart { Body, Lamina, TransverseProcess, SpinousProcess, Sacrum };
const char* bonePartName(BonePart p);

struct Solid {
  enum class Shape { Capsule, Box };
  Shape shape = Shape::Capsule;
  BonePart part = BonePart::Body;
  int level = 0;  ///< vertebral level index (subject.hpp)
  // Capsule: segment a-b, radius.
  Eigen::Vector3d a = Eigen::Vector3d::Zero(), b = Eigen::Vector3d::Zero();
  double radius = 0.0;
  // Box: centre, axes (columns of R, world frame), half extents along them.
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  Eigen::Vector3d half = Eigen::Vector3d::Zero();
};

struct RayHit {
  bool hit = false;
  double t = std::numeric_limits<double>::infinity();  ///< distance along the unit direction (m)
  Eigen::Vector3d point = Eigen::Vector3d::Zero();
  Eigen::Vector3d normal = Eigen::Vector3d::Zero();   ///< outward unit normal at the hit
  int solid = -1;                                     ///< index into the solid list
};

struct SurfaceDistance {
  double distance = std::numeric_limits<double>::infinity();  ///< signed: negative inside the solid
  Eigen::Vector3d normal = Eigen::Vector3d::Zero();           ///< outward unit normal of the closest surface point
  int solid = -1;
};

/// First entry of the ray origin + t dir (dir unit, 0 <= t <= t_max) into the solid;
/// a ray starting inside reports no hit.
RayHit intersect(const Solid& s, const Eigen::Vector3d& origin, const Eigen::Vector3d& dir, double t_max);
/// Exact signed distance from p to the solid's surface.
SurfaceDistance signedDistance(const Solid& s, const Eigen::Vector3d& p);
/// Centre and radius of a sphere enclosing the solid.
void boundingSphere(const Solid& s, Eigen::Vector3d& centre, double& radius);

}  // namespace sonospine::sim
