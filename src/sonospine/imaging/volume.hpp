#pragma once
// A scalar 8-bit volume with its placement in the tracker frame.
#include <array>
#include <cstdint>
#include <vector>

#include <Eigen/Core>

namespace sonospine::imaging {

/// Voxel (a, b, c) has its centre at `origin_mm + directions * (spacing_mm .* (a, b, c))`
/// in the tracker frame; `directions` has orthonormal columns (the volume axes).
/// Voxels are stored x fastest: `voxels[a + size[0] * (b + size[1] * c)]`.
/// Value 0 means "no data" in reconstructed volumes.
struct Volume {
  std::array<int, 3> size{0, 0, 0};
  Eigen::Vector3d spacing_mm = Eigen::Vector3d::Ones();
  Eigen::Vector3d origin_mm = Eigen::Vector3d::Zero();
  Eigen::Matrix3d directions = Eigen::Matrix3d::Identity();
  std::vector<std::uint8_t> voxels;

  std::size_t voxelCount() const {
    return static_cast<std::size_t>(size[0]) * static_cast<std::size_t>(size[1]) * static_cast<std::size_t>(size[2]);
  }
  std::size_t index(int a, int b, int c) const {
    return static_cast<std::size_t>(a) +
           static_cast<std::size_t>(size[0]) * (static_cast<std::size_t>(b) + static_cast<std::size_t>(size[1]) * c);
  }
  std::uint8_t at(int a, int b, int c) const { return voxels[index(a, b, c)]; }
  std::uint8_t& at(int a, int b, int c) { return voxels[index(a, b, c)]; }
  /// Tracker-frame position (mm) of a (possibly fractional) voxel index.
  Eigen::Vector3d indexToPoint(const Eigen::Vector3d& abc) const {
    return origin_mm + directions * spacing_mm.cwiseProduct(abc);
  }
  /// Continuous voxel index of a tracker-frame point (mm).
  Eigen::Vector3d pointToIndex(const Eigen::Vector3d& p) const {
    return (directions.transpose() * (p - origin_mm)).cwiseQuotient(spacing_mm);
  }
  friend bool operator==(const Volume& a, const Volume& b) {
    return a.size == b.size && a.spacing_mm == b.spacing_mm && a.origin_mm == b.origin_mm &&
           a.directions == b.directions && a.voxels == b.voxels;
  }
};

}  // namespace sonospine::imaging
