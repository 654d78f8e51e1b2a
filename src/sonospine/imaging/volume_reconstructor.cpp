#include "sonospine/imaging/volume_reconstructor.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <string>

#include <Eigen/Geometry>

namespace sonospine::imaging {

namespace {

constexpr std::uint16_t kMaxCount = std::numeric_limits<std::uint16_t>::max();

bool allFinite(const Eigen::Matrix4d& m) { return m.allFinite(); }

void validate(const ReconstructionConfig& c) {
  if (!(c.spacing_mm > 0.0) || !std::isfinite(c.spacing_mm))
    throw ReconstructionError("spacing must be a positive number of mm, got " + std::to_string(c.spacing_mm));
  if (!c.image_to_probe.allFinite()) throw ReconstructionError("ImageToProbe calibration has non-finite entries");
  if (c.hole_filling.max_radius_vox < 0) throw ReconstructionError("hole filling radius must be >= 0");
}

/// Clipped pixel rectangle [x0, x1) x [y0, y1) of an image.
void clipRect(const ClipRect& clip, int width, int height, int& x0, int& y0, int& x1, int& y1) {
  x0 = std::clamp(clip.x, 0, width);
  y0 = std::clamp(clip.y, 0, height);
  x1 = clip.width > 0 ? std::clamp(clip.x + clip.width, x0, width) : width;
  y1 = clip.height > 0 ? std::clamp(clip.y + clip.height, y0, height) : height;
}

std::string mmText(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.4g", v);
  return buf;
}

/// Bytes as whole megabytes (MiB) for a message.
std::string mbText(double bytes) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.0f", std::ceil(bytes / 1048576.0));
  return buf;
}

Eigen::Matrix3d scanAlignedAxes(std::span<const TrackedFrame> frames) {
  Eigen::Vector3d mx = Eigen::Vector3d::Zero();
  Eigen::Vector3d mz = Eigen::Vector3d::Zero();
  for (const TrackedFrame& f : frames) {
    if (!f.usable() || !allFinite(f.probe_to_tracker)) continue;
    mx += f.probe_to_tracker.block<3, 1>(0, 0).normalized();
    mz += f.probe_to_tracker.block<3, 1>(0, 2).normalized();
  }
  if (mz.norm() < 1e-9) return Eigen::Matrix3d::Identity();
  const Eigen::Vector3d z = mz.normalized();
  Eigen::Vector3d x = mx - mx.dot(z) * z;
  if (x.norm() < 1e-9) return Eigen::Matrix3d::Identity();
  x.normalize();
  Eigen::Matrix3d d;
  d.col(0) = x;
  d.col(1) = z.cross(x);
  d.col(2) = z;
  return d;
}

}  // namespace

VolumeGeometry volumeGeometryFromFrames(std::span<const TrackedFrame> frames, const ReconstructionConfig& config) {
  validate(config);
  VolumeGeometry g;
  g.spacing_mm = config.spacing_mm;
  g.directions = config.axes == VolumeAxes::ScanAligned ? scanAlignedAxes(frames) : Eigen::Matrix3d::Identity();
  Eigen::Vector3d lo = Eigen::Vector3d::Constant(std::numeric_limits<double>::infinity());
  Eigen::Vector3d hi = -lo;
  std::size_t used = 0;
  for (const TrackedFrame& f : frames) {
    if (!f.usable() || !allFinite(f.probe_to_tracker) || f.image.width <= 0 || f.image.height <= 0) continue;
    int x0, y0, x1, y1;
    clipRect(config.clip, f.image.width, f.image.height, x0, y0, x1, y1);
    if (x1 <= x0 || y1 <= y0) continue;
    const Eigen::Matrix4d t = f.probe_to_tracker * config.image_to_probe;
    for (int corner = 0; corner < 4; ++corner) {
      const double i = (corner & 1) ? x1 - 1 : x0;
      const double j = (corner & 2) ? y1 - 1 : y0;
      const Eigen::Vector3d p = (t * Eigen::Vector4d(i, j, 0.0, 1.0)).head<3>();
      const Eigen::Vector3d q = g.directions.transpose() * p;
      lo = lo.cwiseMin(q);
      hi = hi.cwiseMax(q);
    }
    ++used;
  }
  if (used == 0) throw ReconstructionError("no usable frame (every frame has a non-OK status, a non-finite pose or an empty image)");
  double voxels = 1.0;
  for (int k = 0; k < 3; ++k) {
    const double n = std::round((hi[k] - lo[k]) / g.spacing_mm) + 1.0;
    voxels *= n;
    if (!(n <= static_cast<double>(std::numeric_limits<int>::max()))) voxels = std::numeric_limits<double>::infinity();
    g.size[k] = std::isfinite(voxels) ? static_cast<int>(n) : 0;
  }
  const double bytes = voxels * static_cast<double>(reconstructionBytesPerVoxel(config));
  if (!(bytes <= static_cast<double>(config.max_memory_bytes)))
    throw ReconstructionError("the frames span " + mmText((hi - lo).x()) + " x " + mmText((hi - lo).y()) + " x " +
                              mmText((hi - lo).z()) + " mm, which at " + mmText(g.spacing_mm) + " mm spacing needs " +
                              mbText(bytes) + " MB, more than the cap of " +
                              mbText(static_cast<double>(config.max_memory_bytes)) +
                              " MB (check the transforms, raise the spacing or the memory cap)");
  g.origin_mm = g.directions * lo;
  return g;
}

std::uint64_t reconstructionBytesPerVoxel(const ReconstructionConfig& config) {
  const std::uint64_t accumulators = config.compounding == Compounding::Mean ? 6 : 3;
  const std::uint64_t holes = config.hole_filling.enabled && config.hole_filling.max_radius_vox > 0 ? 2 : 0;
  return accumulators + 2 + holes;
}

VolumeReconstructor::VolumeReconstructor(const ReconstructionConfig& config, const VolumeGeometry& geometry)
    : config_(config), geometry_(geometry) {
  validate(config_);
  if (!(geometry_.spacing_mm > 0.0)) throw ReconstructionError("volume spacing must be positive");
  double n = 1.0;
  for (int k = 0; k < 3; ++k) {
    if (geometry_.size[k] <= 0) throw ReconstructionError("volume size must be positive along every axis");
    n *= geometry_.size[k];
  }
  const double bytes = n * static_cast<double>(reconstructionBytesPerVoxel(config_));
  if (bytes > static_cast<double>(config_.max_memory_bytes))
    throw ReconstructionError("a volume of " + std::to_string(geometry_.size[0]) + " x " + std::to_string(geometry_.size[1]) +
                              " x " + std::to_string(geometry_.size[2]) + " voxels needs " + mbText(bytes) +
                              " MB, more than the cap of " + mbText(static_cast<double>(config_.max_memory_bytes)) +
                              " MB (raise the spacing or the memory cap)");
  const auto count = static_cast<std::size_t>(n);
  count_.assign(count, 0);
  if (config_.compounding == Compounding::Mean)
    sum_.assign(count, 0);
  else
    max_.assign(count, 0);
}

Eigen::Matrix<double, 3, 4> VolumeReconstructor::pixelToVoxel(const Eigen::Matrix4d& probe_to_tracker) const {
  const Eigen::Matrix4d t = probe_to_tracker * config_.image_to_probe;
  const Eigen::Matrix3d dt = geometry_.directions.transpose() / geometry_.spacing_mm;
  Eigen::Matrix<double, 3, 4> m;
  m.leftCols<3>() = dt * t.block<3, 3>(0, 0);
  m.col(3) = dt * (t.block<3, 1>(0, 3) - geometry_.origin_mm);
  return m;
}

void VolumeReconstructor::clipFor(const Image8& image, int& x0, int& y0, int& x1, int& y1) const {
  clipRect(config_.clip, image.width, image.height, x0, y0, x1, y1);
}

inline void VolumeReconstructor::insert(std::size_t idx, std::uint8_t v) {
  std::uint16_t& c = count_[idx];
  if (c == kMaxCount) return;
  ++c;
  if (!sum_.empty())
    sum_[idx] += v;
  else
    max_[idx] = std::max(max_[idx], v);
}

std::size_t VolumeReconstructor::addFrame(const Image8& image, const Eigen::Matrix4d& probe_to_tracker) {
  if (!allFinite(probe_to_tracker)) throw ReconstructionError("probe pose has non-finite entries");
  if (image.pixels.size() != static_cast<std::size_t>(image.width) * static_cast<std::size_t>(image.height))
    throw ReconstructionError("image buffer does not match its width x height");
  int x0, y0, x1, y1;
  clipFor(image, x0, y0, x1, y1);
  if (x1 <= x0 || y1 <= y0) return 0;
  const Eigen::Matrix<double, 3, 4> m = pixelToVoxel(probe_to_tracker);
  const int n[3] = {geometry_.size[0], geometry_.size[1], geometry_.size[2]};
  const std::size_t nx = static_cast<std::size_t>(n[0]);
  const std::size_t nxy = nx * static_cast<std::size_t>(n[1]);
  const double d[3] = {m(0, 0), m(1, 0), m(2, 0)};
  const int w = x1 - x0;
  // Margin that keeps the unchecked inner loop inside the grid despite the
  // rounding of the incremental sums (about 1e-13 voxel over a row).
  constexpr double kMargin = 1e-7;
  std::size_t inserted = 0;
  for (int j = y0; j < y1; ++j) {
    const std::uint8_t* row = image.pixels.data() + static_cast<std::size_t>(j) * image.width + x0;
    double s[3];
    for (int k = 0; k < 3; ++k) s[k] = m(k, 3) + m(k, 1) * j + m(k, 0) * x0;
    // Column range [ta, tb] (continuous) where every axis is inside [-0.5, n - 0.5).
    double ta = 0.0, tb = w - 1.0;
    bool empty = false;
    for (int k = 0; k < 3 && !empty; ++k) {
      const double lo = -0.5 + kMargin - s[k];
      const double hi = n[k] - 0.5 - kMargin - s[k];
      if (d[k] == 0.0) {
        if (lo > 0.0 || hi < 0.0) empty = true;
      } else {
        double a = lo / d[k], b = hi / d[k];
        if (a > b) std::swap(a, b);
        ta = std::max(ta, a);
        tb = std::min(tb, b);
      }
    }
    int lo = 0, hi = -1;  // fast range, inclusive
    if (!empty && ta <= tb) {
      lo = static_cast<int>(std::ceil(ta));
      hi = static_cast<int>(std::floor(tb));
    }
    // Checked path for the pixels just outside the fast range (rounding at the
    // grid boundary); the rest of the row is outside the volume.
    auto checked = [&](int t) {
      std::size_t idx = 0;
      std::size_t stride[3] = {1, nx, nxy};
      for (int k = 0; k < 3; ++k) {
        const double v = std::floor(s[k] + d[k] * t + 0.5);
        if (v < 0.0 || v >= n[k]) return;
        idx += static_cast<std::size_t>(v) * stride[k];
      }
      insert(idx, row[t]);
      ++inserted;
    };
    if (lo > hi) {
      // Nothing safely inside; the row may still graze the boundary.
      const int c0 = std::max(0, static_cast<int>(std::floor(ta)) - 1);
      const int c1 = std::min(w - 1, static_cast<int>(std::ceil(tb)) + 1);
      if (!empty)
        for (int t = c0; t <= c1; ++t) checked(t);
      continue;
    }
    for (int t = std::max(0, lo - 2); t < lo; ++t) checked(t);
    double x = s[0] + d[0] * lo, y = s[1] + d[1] * lo, z = s[2] + d[2] * lo;
    for (int t = lo; t <= hi; ++t) {
      // x, y, z >= -0.5, so truncation of (v + 0.5) is the floor: nearest voxel.
      const auto a = static_cast<std::size_t>(x + 0.5);
      const auto b = static_cast<std::size_t>(y + 0.5);
      const auto c = static_cast<std::size_t>(z + 0.5);
      insert(a + nx * b + nxy * c, row[t]);
      x += d[0];
      y += d[1];
      z += d[2];
    }
    inserted += static_cast<std::size_t>(hi - lo + 1);
    for (int t = hi + 1; t <= std::min(w - 1, hi + 2); ++t) checked(t);
  }
  return inserted;
}

std::size_t VolumeReconstructor::addFrameNaive(const Image8& image, const Eigen::Matrix4d& probe_to_tracker) {
  if (!allFinite(probe_to_tracker)) throw ReconstructionError("probe pose has non-finite entries");
  int x0, y0, x1, y1;
  clipFor(image, x0, y0, x1, y1);
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topRows<3>() = pixelToVoxel(probe_to_tracker);
  const std::array<int, 3>& n = geometry_.size;
  std::size_t inserted = 0;
  for (int j = y0; j < y1; ++j) {
    for (int i = x0; i < x1; ++i) {
      const Eigen::Vector4d v = m * Eigen::Vector4d(i, j, 0.0, 1.0);
      const double a = std::floor(v[0] + 0.5), b = std::floor(v[1] + 0.5), c = std::floor(v[2] + 0.5);
      if (a < 0 || b < 0 || c < 0 || a >= n[0] || b >= n[1] || c >= n[2]) continue;
      const std::size_t idx = static_cast<std::size_t>(a) +
                              static_cast<std::size_t>(n[0]) * (static_cast<std::size_t>(b) +
                                                                static_cast<std::size_t>(n[1]) * static_cast<std::size_t>(c));
      insert(idx, image.at(i, j));
      ++inserted;
    }
  }
  return inserted;
}

Volume VolumeReconstructor::finish() const {
  Volume vol;
  vol.size = geometry_.size;
  vol.spacing_mm = Eigen::Vector3d::Constant(geometry_.spacing_mm);
  vol.origin_mm = geometry_.origin_mm;
  vol.directions = geometry_.directions;
  const std::size_t n = count_.size();
  vol.voxels.assign(n, 0);
  std::vector<std::uint8_t> known(n, 0);
  const std::uint8_t floor_value = config_.mark_covered ? 1 : 0;
  for (std::size_t i = 0; i < n; ++i) {
    const std::uint32_t c = count_[i];
    if (c == 0) continue;
    known[i] = 1;
    const std::uint32_t v = sum_.empty() ? max_[i] : (sum_[i] + c / 2) / c;
    vol.voxels[i] = static_cast<std::uint8_t>(std::max<std::uint32_t>(v, floor_value));
  }
  holes_filled_ = 0;
  if (config_.hole_filling.enabled && config_.hole_filling.max_radius_vox > 0)
    holes_filled_ = fillHoles(vol.voxels, known, vol.size, config_.hole_filling.max_radius_vox);
  return vol;
}

namespace {

/// out = 1 where `in` has a non-zero voxel within +-r along `axis` (a sliding
/// window count). Along x each line is contiguous; along y and z the window
/// runs over whole x rows at once, so every access is sequential.
void dilateAxis(const std::vector<std::uint8_t>& in, std::vector<std::uint8_t>& out, const std::array<int, 3>& size,
                int axis, int r) {
  const std::size_t nx = static_cast<std::size_t>(size[0]);
  const std::size_t stride[3] = {1, nx, nx * static_cast<std::size_t>(size[1])};
  const int len = size[axis];
  if (axis == 0) {
    for (std::size_t line = 0; line < in.size() / nx; ++line) {
      const std::size_t base = line * nx;
      int count = 0;
      for (int t = 0; t < std::min(r, len); ++t) count += in[base + static_cast<std::size_t>(t)] != 0;
      for (int t = 0; t < len; ++t) {
        if (t + r < len) count += in[base + static_cast<std::size_t>(t + r)] != 0;
        if (t - r - 1 >= 0) count -= in[base + static_cast<std::size_t>(t - r - 1)] != 0;
        out[base + static_cast<std::size_t>(t)] = count > 0;
      }
    }
    return;
  }
  const int other = axis == 1 ? 2 : 1;
  const std::size_t st = stride[axis];
  std::vector<int> count(nx);
  const auto add = [&](std::size_t row, int sign) {
    for (std::size_t x = 0; x < nx; ++x) count[x] += sign * (in[row + x] != 0);
  };
  for (int v = 0; v < size[other]; ++v) {
    const std::size_t base = stride[other] * static_cast<std::size_t>(v);
    std::fill(count.begin(), count.end(), 0);
    for (int t = 0; t < std::min(r, len); ++t) add(base + st * static_cast<std::size_t>(t), 1);
    for (int t = 0; t < len; ++t) {
      if (t + r < len) add(base + st * static_cast<std::size_t>(t + r), 1);
      if (t - r - 1 >= 0) add(base + st * static_cast<std::size_t>(t - r - 1), -1);
      std::uint8_t* o = &out[base + st * static_cast<std::size_t>(t)];
      for (std::size_t x = 0; x < nx; ++x) o[x] = count[x] > 0;
    }
  }
}

}  // namespace

std::size_t fillHoles(std::vector<std::uint8_t>& values, const std::vector<std::uint8_t>& known,
                      const std::array<int, 3>& size, int max_radius_vox) {
  const std::size_t n = static_cast<std::size_t>(size[0]) * size[1] * size[2];
  if (values.size() != n || known.size() != n) throw ReconstructionError("fillHoles: buffer sizes do not match the grid");
  if (max_radius_vox <= 0 || n == 0) return 0;
  const int r = max_radius_vox;
  // Candidates: holes with a known voxel in their (2r+1)^3 cube.
  std::vector<std::uint8_t> near(n), tmp(n);
  dilateAxis(known, tmp, size, 0, r);
  dilateAxis(tmp, near, size, 1, r);
  dilateAxis(near, tmp, size, 2, r);
  near.swap(tmp);

  static constexpr int kDirs[13][3] = {{1, 0, 0},  {0, 1, 0},  {0, 0, 1},  {1, 1, 0},  {1, -1, 0},
                                       {1, 0, 1},  {1, 0, -1}, {0, 1, 1},  {0, 1, -1}, {1, 1, 1},
                                       {1, 1, -1}, {1, -1, 1}, {1, -1, -1}};
  const long sx = 1, sy = size[0], sz = static_cast<long>(size[0]) * size[1];
  std::vector<std::pair<std::size_t, std::uint8_t>> fills;
  for (int c = 0; c < size[2]; ++c) {
    for (int b = 0; b < size[1]; ++b) {
      for (int a = 0; a < size[0]; ++a) {
        const std::size_t idx = static_cast<std::size_t>(a) + sy * b + sz * c;
        if (known[idx] || !near[idx]) continue;
        bool bracketed = false;
        int best = std::numeric_limits<int>::max();  // squared distance in voxels
        unsigned sum = 0, cnt = 0;
        for (const auto& dir : kDirs) {
          const int len2 = dir[0] * dir[0] + dir[1] * dir[1] + dir[2] * dir[2];
          // Directions come in order of length; a longer one cannot beat (or tie) a nearer hit.
          if (bracketed && best < len2) break;
          int found[2] = {0, 0};
          for (int side = 0; side < 2; ++side) {
            const int sg = side == 0 ? 1 : -1;
            for (int s = 1; s <= r; ++s) {
              const int pa = a + sg * s * dir[0], pb = b + sg * s * dir[1], pc = c + sg * s * dir[2];
              if (pa < 0 || pb < 0 || pc < 0 || pa >= size[0] || pb >= size[1] || pc >= size[2]) break;
              const std::size_t q = static_cast<std::size_t>(pa * sx + pb * sy + pc * sz);
              if (known[q]) {
                found[side] = s;
                const int dist2 = s * s * len2;
                if (dist2 < best) {
                  best = dist2;
                  sum = values[q];
                  cnt = 1;
                } else if (dist2 == best) {
                  sum += values[q];
                  ++cnt;
                }
                break;
              }
            }
          }
          if (found[0] && found[1]) bracketed = true;
        }
        if (bracketed) fills.emplace_back(idx, static_cast<std::uint8_t>((sum + cnt / 2) / cnt));
      }
    }
  }
  for (const auto& [idx, v] : fills) values[idx] = v;
  return fills.size();
}

ReconstructionResult reconstructVolume(std::span<const TrackedFrame> frames, const ReconstructionConfig& config) {
  ReconstructionResult res;
  const VolumeGeometry g = volumeGeometryFromFrames(frames, config);
  VolumeReconstructor rec(config, g);
  for (const TrackedFrame& f : frames) {
    if (!f.usable() || !allFinite(f.probe_to_tracker) || f.image.empty()) {
      ++res.frames_skipped;
      continue;
    }
    res.pixels_inserted += rec.addFrame(f.image, f.probe_to_tracker);
    ++res.frames_used;
  }
  res.volume = rec.finish();
  res.holes_filled = rec.holesFilled();
  res.voxels_empty = static_cast<std::size_t>(std::count(res.volume.voxels.begin(), res.volume.voxels.end(), 0));
  if (!config.mark_covered) {
    // Zero-valued covered voxels are not "empty": count from the hit counts.
    res.voxels_empty = 0;
    const auto& counts = rec.hitCounts();
    for (std::size_t i = 0; i < counts.size(); ++i) res.voxels_empty += counts[i] == 0;
    res.voxels_empty -= std::min(res.voxels_empty, res.holes_filled);
  }
  return res;
}

}  // namespace sonospine::imaging
