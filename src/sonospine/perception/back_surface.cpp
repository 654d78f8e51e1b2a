#include "sonospine/perception/back_surface.hpp"

#include <pcl/features/normal_3d.h>
#include <pcl/filters/statistical_outlier_removal.h>
#include <pcl/kdtree/kdtree_flann.h>
#include <pcl/point_types.h>

#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <sstream>
#include <string>
#include <unordered_map>

namespace sonospine::perception {

struct BackSurface::Impl {
  std::vector<Eigen::Vector3d> points, normals;
  pcl::PointCloud<pcl::PointXYZ>::Ptr cloud;       // filtered cloud (kd-tree input)
  pcl::PointCloud<pcl::PointXY>::Ptr cloud_xy;     // its horizontal projection
  pcl::KdTreeFLANN<pcl::PointXYZ> tree;
  pcl::KdTreeFLANN<pcl::PointXY> tree_xy;
};

namespace {

/// The points that are finite in single precision (PCL's): a double beyond
/// float's range (a pose 1e308 m away) would become infinite in the kd-tree.
pcl::PointCloud<pcl::PointXYZ>::Ptr finitePoints(const std::vector<Eigen::Vector3d>& points) {
  auto raw = pcl::make_shared<pcl::PointCloud<pcl::PointXYZ>>();
  raw->reserve(points.size());
  for (const auto& p : points) {
    const pcl::PointXYZ q(static_cast<float>(p.x()), static_cast<float>(p.y()), static_cast<float>(p.z()));
    if (std::isfinite(q.x) && std::isfinite(q.y) && std::isfinite(q.z)) raw->push_back(q);
  }
  return raw;
}

/// One point per occupied voxel of side leaf_m (the mean of its points), in
/// the order the voxels were first met. Voxels are keyed by their 64-bit
/// indices in a hash map, so any extent works: PCL's VoxelGrid indexes with
/// 32 bits and passes a cloud larger than 2^31 voxels (a camera frame that
/// sees the room: about 58 m^3 at 3 mm) through unfiltered.
pcl::PointCloud<pcl::PointXYZ>::Ptr voxelMeans(const pcl::PointCloud<pcl::PointXYZ>& cloud, double leaf_m) {
  struct Cell {
    double x = 0, y = 0, z = 0;
    int n = 0;
  };
  struct KeyHash {
    std::size_t operator()(const std::array<std::int64_t, 3>& k) const {
      std::uint64_t h = 1469598103934665603ULL;
      for (const std::int64_t v : k) h = (h ^ static_cast<std::uint64_t>(v)) * 1099511628211ULL;
      return static_cast<std::size_t>(h);
    }
  };
  std::unordered_map<std::array<std::int64_t, 3>, std::size_t, KeyHash> index;
  std::vector<Cell> cells;
  index.reserve(cloud.size());
  constexpr double kMaxIndex = 4.0e18;  // inside int64 (9.2e18): a point beyond has no voxel and is dropped
  for (const auto& p : cloud) {
    const double ix = std::floor(p.x / leaf_m), iy = std::floor(p.y / leaf_m), iz = std::floor(p.z / leaf_m);
    if (!(std::abs(ix) < kMaxIndex && std::abs(iy) < kMaxIndex && std::abs(iz) < kMaxIndex)) continue;
    const std::array<std::int64_t, 3> key{static_cast<std::int64_t>(ix), static_cast<std::int64_t>(iy),
                                          static_cast<std::int64_t>(iz)};
    const auto [it, added] = index.try_emplace(key, cells.size());
    if (added) cells.emplace_back();
    Cell& c = cells[it->second];
    c.x += p.x;
    c.y += p.y;
    c.z += p.z;
    ++c.n;
  }
  auto out = pcl::make_shared<pcl::PointCloud<pcl::PointXYZ>>();
  out->reserve(cells.size());
  for (const Cell& c : cells)
    out->push_back(pcl::PointXYZ(static_cast<float>(c.x / c.n), static_cast<float>(c.y / c.n), static_cast<float>(c.z / c.n)));
  return out;
}

}  // namespace

BackSurface BackSurface::fromCloud(const std::vector<Eigen::Vector3d>& points, const BackSurfaceConfig& cfg) {
  const auto raw = finitePoints(points);
  if (raw->size() < 50) throw SurfaceError("point cloud has " + std::to_string(raw->size()) + " finite points; need at least 50");
  if (!(cfg.voxel_size_m > 0.0)) throw SurfaceError("voxel size must be positive");
  const auto voxel = voxelMeans(*raw, cfg.voxel_size_m);

  auto clean = pcl::make_shared<pcl::PointCloud<pcl::PointXYZ>>();
  pcl::StatisticalOutlierRemoval<pcl::PointXYZ> sor;
  sor.setInputCloud(voxel);
  sor.setMeanK(cfg.outlier_neighbours);
  sor.setStddevMulThresh(cfg.outlier_std_ratio);
  sor.filter(*clean);
  if (clean->size() < 20) throw SurfaceError("point cloud has " + std::to_string(clean->size()) + " points after filtering; need at least 20");

  pcl::PointCloud<pcl::Normal> normals;
  pcl::NormalEstimation<pcl::PointXYZ, pcl::Normal> ne;
  auto search = pcl::make_shared<pcl::search::KdTree<pcl::PointXYZ>>();
  ne.setInputCloud(clean);
  ne.setSearchMethod(search);
  ne.setRadiusSearch(cfg.normal_radius_m);
  ne.setViewPoint(static_cast<float>(cfg.viewpoint.x()), static_cast<float>(cfg.viewpoint.y()), static_cast<float>(cfg.viewpoint.z()));
  ne.compute(normals);

  auto impl = std::make_shared<Impl>();
  impl->cloud = pcl::make_shared<pcl::PointCloud<pcl::PointXYZ>>();
  impl->cloud_xy = pcl::make_shared<pcl::PointCloud<pcl::PointXY>>();
  for (std::size_t i = 0; i < clean->size(); ++i) {
    const auto& n = normals[i];
    if (!std::isfinite(n.normal_x) || !std::isfinite(n.normal_y) || !std::isfinite(n.normal_z)) continue;
    const auto& p = (*clean)[i];
    Eigen::Vector3d nn(n.normal_x, n.normal_y, n.normal_z);
    const Eigen::Vector3d pp(p.x, p.y, p.z);
    if (nn.dot(cfg.viewpoint - pp) < 0) nn = -nn;  // towards the camera
    impl->points.push_back(pp);
    impl->normals.push_back(nn.normalized());
    impl->cloud->push_back(p);
    pcl::PointXY q;
    q.x = p.x;
    q.y = p.y;
    impl->cloud_xy->push_back(q);
  }
  if (impl->points.size() < 20) throw SurfaceError("too few points with a valid normal (" + std::to_string(impl->points.size()) + ")");
  impl->tree.setInputCloud(impl->cloud);
  impl->tree_xy.setInputCloud(impl->cloud_xy);

  BackSurface s;
  s.impl_ = impl;
  s.input_size_ = points.size();
  return s;
}

std::size_t BackSurface::size() const { return impl_->points.size(); }
const std::vector<Eigen::Vector3d>& BackSurface::points() const { return impl_->points; }
const std::vector<Eigen::Vector3d>& BackSurface::normals() const { return impl_->normals; }

SurfaceSample BackSurface::nearest(const Eigen::Vector3d& p) const {
  std::vector<int> idx(1);
  std::vector<float> d2(1);
  const pcl::PointXYZ q(static_cast<float>(p.x()), static_cast<float>(p.y()), static_cast<float>(p.z()));
  impl_->tree.nearestKSearch(q, 1, idx, d2);
  SurfaceSample s;
  s.point = impl_->points[idx[0]];
  s.normal_out = impl_->normals[idx[0]];
  s.distance_m = (s.point - p).norm();
  return s;
}

namespace {
SurfaceSample average(const std::vector<Eigen::Vector3d>& P, const std::vector<Eigen::Vector3d>& N,
                      const std::vector<int>& idx, const Eigen::Vector3d& query) {
  SurfaceSample s;
  Eigen::Vector3d sp = Eigen::Vector3d::Zero(), sn = Eigen::Vector3d::Zero();
  for (int i : idx) {
    sp += P[i];
    sn += N[i];
  }
  s.point = sp / static_cast<double>(idx.size());
  s.normal_out = sn.normalized();
  s.distance_m = (s.point - query).norm();
  return s;
}
}  // namespace

SurfaceSample BackSurface::smoothed(const Eigen::Vector3d& p, double radius_m) const {
  std::vector<int> idx;
  std::vector<float> d2;
  const pcl::PointXYZ q(static_cast<float>(p.x()), static_cast<float>(p.y()), static_cast<float>(p.z()));
  if (impl_->tree.radiusSearch(q, radius_m, idx, d2) == 0) return nearest(p);
  return average(impl_->points, impl_->normals, idx, p);
}

SurfaceSample BackSurface::below(double x, double y, double radius_m) const {
  std::vector<int> idx;
  std::vector<float> d2;
  pcl::PointXY q;
  q.x = static_cast<float>(x);
  q.y = static_cast<float>(y);
  if (impl_->tree_xy.radiusSearch(q, radius_m, idx, d2) == 0) {
    idx.assign(1, 0);
    d2.assign(1, 0.f);
    impl_->tree_xy.nearestKSearch(q, 1, idx, d2);
  }
  SurfaceSample s = average(impl_->points, impl_->normals, idx, Eigen::Vector3d(x, y, 0.0));
  s.distance_m = std::hypot(s.point.x() - x, s.point.y() - y);
  return s;
}

}  // namespace sonospine::perception
