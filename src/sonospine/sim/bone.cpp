#include "sonospine/sim/bone.hpp"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>

namespace sonospine::sim {

using Eigen::Vector3d;

const char* bonePartName(BonePart p) {
  switch (p) {
    case BonePart::Body: return "body";
    case BonePart::Lamina: return "lamina";
    case BonePart::TransverseProcess: return "transverse_process";
    case BonePart::SpinousProcess: return "spinous_process";
    case BonePart::Sacrum: return "sacrum";
  }
  return "?";
}

namespace {

/// Entry distance of a ray into a sphere, or -1.
double sphereEntry(const Vector3d& o, const Vector3d& d, const Vector3d& c, double r) {
  const Vector3d oc = o - c;
  const double b = d.dot(oc);
  const double cc = oc.squaredNorm() - r * r;
  if (cc <= 0.0) return -1.0;  // inside
  const double disc = b * b - cc;
  if (disc < 0.0) return -1.0;
  const double t = -b - std::sqrt(disc);
  return t >= 0.0 ? t : -1.0;
}

RayHit capsuleHit(const Solid& s, const Vector3d& o, const Vector3d& d, double t_max) {
  RayHit best;
  const Vector3d ba = s.b - s.a;
  const double baba = ba.squaredNorm();
  const double r = s.radius;
  if (signedDistance(s, o).distance <= 0.0) return best;
  auto consider = [&](double t, const Vector3d& n) {
    if (t >= 0.0 && t <= t_max && t < best.t) {
      best.hit = true;
      best.t = t;
      best.point = o + t * d;
      best.normal = n;
    }
  };
  // Cylindrical side.
  if (baba > 0.0) {
    const Vector3d oa = o - s.a;
    const double bard = ba.dot(d), baoa = ba.dot(oa);
    const double qa = baba - bard * bard;
    const double qb = baba * d.dot(oa) - baoa * bard;
    const double qc = baba * oa.squaredNorm() - baoa * baoa - r * r * baba;
    if (qa > 1e-12 * baba) {
      const double disc = qb * qb - qa * qc;
      if (disc >= 0.0) {
        const double t = (-qb - std::sqrt(disc)) / qa;
        const double y = baoa + t * bard;
        if (y > 0.0 && y < baba) {
          const Vector3d p = o + t * d;
          consider(t, (p - s.a - ba * (y / baba)) / r);
        }
      }
    }
  }
  for (const Vector3d* c : {&s.a, &s.b}) {
    const double t = sphereEntry(o, d, *c, r);
    if (t >= 0.0) consider(t, (o + t * d - *c) / r);
  }
  return best;
}

RayHit boxHit(const Solid& s, const Vector3d& o, const Vector3d& d, double t_max) {
  RayHit out;
  const Vector3d ol = s.R.transpose() * (o - s.centre);
  const Vector3d dl = s.R.transpose() * d;
  double t_near = -std::numeric_limits<double>::infinity(), t_far = std::numeric_limits<double>::infinity();
  int axis = -1;
  for (int i = 0; i < 3; ++i) {
    if (std::abs(dl[i]) < 1e-15) {
      if (std::abs(ol[i]) > s.half[i]) return out;
      continue;
    }
    double t1 = (-s.half[i] - ol[i]) / dl[i], t2 = (s.half[i] - ol[i]) / dl[i];
    if (t1 > t2) std::swap(t1, t2);
    if (t1 > t_near) {
      t_near = t1;
      axis = i;
    }
    t_far = std::min(t_far, t2);
  }
  if (axis < 0 || t_near > t_far || t_near < 0.0 || t_near > t_max) return out;  // miss, or starts inside
  out.hit = true;
  out.t = t_near;
  out.point = o + t_near * d;
  Vector3d nl = Vector3d::Zero();
  nl[axis] = dl[axis] > 0.0 ? -1.0 : 1.0;
  out.normal = s.R * nl;
  return out;
}

}  // namespace

RayHit intersect(const Solid& s, const Vector3d& origin, const Vector3d& dir, double t_max) {
  return s.shape == Solid::Shape::Capsule ? capsuleHit(s, origin, dir, t_max) : boxHit(s, origin, dir, t_max);
}

SurfaceDistance signedDistance(const Solid& s, const Vector3d& p) {
  SurfaceDistance out;
  if (s.shape == Solid::Shape::Capsule) {
    const Vector3d ba = s.b - s.a;
    const double baba = ba.squaredNorm();
    const double h = baba > 0.0 ? std::clamp((p - s.a).dot(ba) / baba, 0.0, 1.0) : 0.0;
    const Vector3d v = p - s.a - h * ba;
    const double n = v.norm();
    out.distance = n - s.radius;
    if (n > 1e-15) {
      out.normal = v / n;
    } else {  // on the axis: any direction perpendicular to it
      const Vector3d axis = baba > 0.0 ? Vector3d(ba / std::sqrt(baba)) : Vector3d::UnitZ();
      out.normal = axis.unitOrthogonal();
    }
    return out;
  }
  const Vector3d pl = s.R.transpose() * (p - s.centre);
  const Vector3d q = pl.cwiseAbs() - s.half;
  const Vector3d qpos = q.cwiseMax(0.0);
  const double outside = qpos.norm();
  if (outside > 0.0) {
    out.distance = outside;
    Vector3d nl;
    for (int i = 0; i < 3; ++i) nl[i] = (pl[i] < 0.0 ? -1.0 : 1.0) * qpos[i];
    out.normal = s.R * (nl / outside);
  } else {
    int axis = 0;
    q.maxCoeff(&axis);
    out.distance = q[axis];
    Vector3d nl = Vector3d::Zero();
    nl[axis] = pl[axis] < 0.0 ? -1.0 : 1.0;
    out.normal = s.R * nl;
  }
  return out;
}

void boundingSphere(const Solid& s, Vector3d& centre, double& radius) {
  if (s.shape == Solid::Shape::Capsule) {
    centre = 0.5 * (s.a + s.b);
    radius = 0.5 * (s.b - s.a).norm() + s.radius;
  } else {
    centre = s.centre;
    radius = s.half.norm();
  }
}

}  // namespace sonospine::sim
