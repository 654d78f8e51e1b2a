#include "sonospine/imaging/plus_reconstruction.hpp"

#include <algorithm>
#include <cmath>
#include <string>

#include "sonospine/imaging/volume_reconstructor.hpp"

namespace sonospine::imaging {

namespace {

constexpr double kFullPixel = 256.0;       // accumulation of one whole pixel
constexpr std::uint16_t kAccMax = 65535;   // accumulation saturates here
constexpr std::uint16_t kAccMeanLimit = 65279;

double roundHalfUp(double x) { return std::floor(x + 0.5); }

// Pixels of an image used for reconstruction: clip origin .. origin + size
// inclusive (PLUS's clip extent), within the image.
struct PixelRange {
  int x0, x1, y0, y1;
  bool empty() const { return x1 < x0 || y1 < y0; }
};
PixelRange pixelRange(const Image8& im, const PlusStyleConfig& c) {
  PixelRange r{0, im.width - 1, 0, im.height - 1};
  if (c.clip_size) {
    r.x0 = std::max(0, c.clip_origin[0]);
    r.y0 = std::max(0, c.clip_origin[1]);
    r.x1 = std::min(im.width - 1, c.clip_origin[0] + (*c.clip_size)[0]);
    r.y1 = std::min(im.height - 1, c.clip_origin[1] + (*c.clip_size)[1]);
  }
  return r;
}

struct Grid {
  std::array<int, 3> size{0, 0, 0};
  Eigen::Vector3d origin = Eigen::Vector3d::Zero();
};

Grid gridFromFrames(std::span<const ReferencedImage> frames, const PlusStyleConfig& c) {
  Grid g;
  const Eigen::Vector3d& s = c.spacing_mm;
  if (c.origin_mm && c.extent) {
    const auto& e = *c.extent;
    for (int a = 0; a < 3; ++a) {
      g.size[static_cast<std::size_t>(a)] = e[static_cast<std::size_t>(2 * a + 1)] - e[static_cast<std::size_t>(2 * a)] + 1;
      g.origin[a] = (*c.origin_mm)[a] + e[static_cast<std::size_t>(2 * a)] * s[a];
    }
    return g;
  }
  Eigen::Vector3d lo = Eigen::Vector3d::Constant(1e300), hi = Eigen::Vector3d::Constant(-1e300);
  for (const ReferencedImage& f : frames) {
    const PixelRange r = pixelRange(*f.image, c);
    if (r.empty()) continue;
    for (int x : {r.x0, r.x1})
      for (int y : {r.y0, r.y1}) {
        const Eigen::Vector3d p = (f.image_to_reference * Eigen::Vector4d(x, y, 0, 1)).head<3>();
        lo = lo.cwiseMin(p);
        hi = hi.cwiseMax(p);
      }
  }
  if (!(lo.array() <= hi.array()).all()) throw ReconstructionError("no frame has pixels inside its clip rectangle");
  for (int a = 0; a < 3; ++a) {
    g.origin[a] = std::floor(lo[a] / s[a]) * s[a];
    const double n = std::ceil((hi[a] - g.origin[a]) / s[a]);
    if (!(n < 1e6)) throw ReconstructionError("the frames span " + std::to_string(hi[a] - lo[a]) + " mm along axis " + std::to_string(a));
    g.size[static_cast<std::size_t>(a)] = static_cast<int>(n) + 1;
  }
  return g;
}

class Paster {
 public:
  Paster(const Grid& g, const PlusStyleConfig& c, std::vector<std::uint8_t>& out, std::vector<std::uint16_t>& acc)
      : g_(g), c_(c), out_(out), acc_(acc) {}

  void paste(const ReferencedImage& f) {
    const Image8& im = *f.image;
    const PixelRange r = pixelRange(im, c_);
    // Pixel -> continuous voxel index.
    Eigen::Matrix<double, 3, 4> M = f.image_to_reference.topRows<3>();
    M.col(3) -= g_.origin;
    for (int a = 0; a < 3; ++a) M.row(a) /= c_.spacing_mm[a];
    for (int y = r.y0; y <= r.y1; ++y)
      for (int x = r.x0; x <= r.x1; ++x) {
        const Eigen::Vector3d p = M * Eigen::Vector4d(x, y, 0, 1);
        const std::uint8_t v = im.at(x, y);
        if (c_.interpolation == PasteInterpolation::NearestNeighbor)
          nearest(p, v);
        else
          linear(p, v);
      }
  }

 private:
  std::size_t index(long i, long j, long k) const {
    return static_cast<std::size_t>(i) +
           static_cast<std::size_t>(g_.size[0]) * (static_cast<std::size_t>(j) + static_cast<std::size_t>(g_.size[1]) * static_cast<std::size_t>(k));
  }

  // Whether a voxel index (a whole number as a double) lies in the grid: checked
  // before any cast, so a huge or non-finite coordinate is simply outside.
  bool insideIndex(double v, int axis) const { return v >= 0.0 && v <= g_.size[static_cast<std::size_t>(axis)] - 1.0; }

  void nearest(const Eigen::Vector3d& p, std::uint8_t in) {
    const Eigen::Vector3d r(std::floor(p[0] + 0.5), std::floor(p[1] + 0.5), std::floor(p[2] + 0.5));
    if (!insideIndex(r[0], 0) || !insideIndex(r[1], 1) || !insideIndex(r[2], 2)) return;  // NaN is outside too
    const long i = static_cast<long>(r[0]), j = static_cast<long>(r[1]), k = static_cast<long>(r[2]);
    const std::size_t n = index(i, j, k);
    std::uint8_t& out = out_[n];
    std::uint16_t& acc = acc_[n];
    switch (c_.compounding) {
      case PasteCompounding::Mean:
        if (acc <= kAccMeanLimit) {
          out = static_cast<std::uint8_t>((256u * in + static_cast<unsigned>(out) * acc) / (acc + 256u));
          acc = static_cast<std::uint16_t>(acc + 256);
        } else {
          out = static_cast<std::uint8_t>(in / 256.0 + out * 255.0 / 256.0);
        }
        break;
      case PasteCompounding::Latest:
        out = in;
        acc = 256;
        break;
      case PasteCompounding::Max:
        out = std::max(out, in);
        acc = 256;
        break;
    }
  }

  void linear(const Eigen::Vector3d& p, std::uint8_t in) {
    long i0[3], i1[3];
    double f[3];
    for (int a = 0; a < 3; ++a) {
      const double fl = std::floor(p[a]);
      f[a] = p[a] - fl;
      const double up = fl + (f[a] != 0.0 ? 1.0 : 0.0);
      if (!insideIndex(fl, a) || !insideIndex(up, a)) return;  // all 8 voxels inside, or none (NaN: none)
      i0[a] = static_cast<long>(fl);
      i1[a] = static_cast<long>(up);
    }
    for (int corner = 0; corner < 8; ++corner) {
      double w = 1.0;
      long ix[3];
      for (int a = 0; a < 3; ++a) {
        const bool up = (corner >> a) & 1;
        w *= up ? f[a] : 1.0 - f[a];
        ix[a] = up ? i1[a] : i0[a];
      }
      if (w == 0.0) continue;
      const std::size_t n = index(ix[0], ix[1], ix[2]);
      std::uint8_t& out = out_[n];
      std::uint16_t& acc = acc_[n];
      if (c_.compounding == PasteCompounding::Mean) {
        const double rr = acc / kFullPixel, a = w + rr;
        out = static_cast<std::uint8_t>(std::min(255.0, roundHalfUp((w * in + rr * out) / a)));
        acc = static_cast<std::uint16_t>(std::min<double>(kAccMax, roundHalfUp(kFullPixel * a)));
      } else if (w >= 0.125 && (c_.compounding == PasteCompounding::Latest || in > out)) {
        out = in;
        acc = static_cast<std::uint16_t>(roundHalfUp(kFullPixel * w));
      }
    }
  }

  const Grid& g_;
  const PlusStyleConfig& c_;
  std::vector<std::uint8_t>& out_;
  std::vector<std::uint16_t>& acc_;
};

// ---------------------------------------------------------------------------
// Hole filling: each voxel no pixel reached, from the known voxels around it.

class HoleFiller {
 public:
  HoleFiller(const Grid& g, const std::vector<std::uint8_t>& value, const std::vector<std::uint16_t>& acc)
      : g_(g), value_(value), acc_(acc) {}

  /// The filled value of unknown voxel (i, j, k) by `kernel`, or -1.
  int fill(int i, int j, int k, const HoleFillingKernel& kernel) const {
    return kernel.type == HoleFillingKernel::Type::Stick ? stick(i, j, k, kernel) : window(i, j, k, kernel);
  }

 private:
  bool known(long i, long j, long k, std::size_t& n) const {
    if (i < 0 || j < 0 || k < 0 || i >= g_.size[0] || j >= g_.size[1] || k >= g_.size[2]) return false;
    n = static_cast<std::size_t>(i) +
        static_cast<std::size_t>(g_.size[0]) * (static_cast<std::size_t>(j) + static_cast<std::size_t>(g_.size[1]) * static_cast<std::size_t>(k));
    return acc_[n] != 0;
  }

  int window(int i, int j, int k, const HoleFillingKernel& h) const {
    using T = HoleFillingKernel::Type;
    const int r = (h.size - 1) / 2;
    double sw = 0, swv = 0, best_d = 1e300, best_v = 0;
    int count = 0;
    for (int dk = -r; dk <= r; ++dk)
      for (int dj = -r; dj <= r; ++dj)
        for (int di = -r; di <= r; ++di) {
          std::size_t n = 0;
          if (!known(i + di, j + dj, k + dk, n)) continue;
          ++count;
          const double d2 = di * di + dj * dj + dk * dk;
          double w = 0;
          switch (h.type) {
            case T::Gaussian: w = std::exp(-d2 / (2 * h.stdev_vox * h.stdev_vox)); break;
            case T::GaussianAccumulation: w = std::exp(-d2 / (2 * h.stdev_vox * h.stdev_vox)) * acc_[n]; break;
            case T::DistanceWeightInverse: w = 1.0 / std::sqrt(d2); break;
            case T::NearestNeighbor:
              if (d2 < best_d) best_d = d2, best_v = value_[n];
              break;
            case T::Stick: break;
          }
          sw += w;
          swv += w * value_[n];
        }
    const double window_voxels = std::pow(2.0 * r + 1.0, 3);  // the window searched (an even Size is taken as Size - 1)
    if (count == 0 || !(count / window_voxels > h.minimum_known_ratio)) return -1;
    if (h.type == T::NearestNeighbor) return static_cast<int>(best_v);
    return sw > 0 ? static_cast<int>(std::min(255.0, roundHalfUp(swv / sw))) : -1;
  }

  int stick(int i, int j, int k, const HoleFillingKernel& h) const {
    static constexpr int kDirs[13][3] = {{1, 0, 0}, {0, 1, 0},  {0, 0, 1},  {1, 1, 0},  {1, -1, 0}, {1, 0, 1},  {1, 0, -1},
                                         {0, 1, 1}, {0, 1, -1}, {1, 1, 1},  {1, 1, -1}, {1, -1, 1}, {1, -1, -1}};
    struct Stick {
      double score, value;
    };
    std::vector<Stick> sticks;
    for (const auto& d : kDirs) {
      std::size_t nf = 0, nb = 0;
      int kf = 0, kb = 0;
      for (int s = 1; s < h.stick_length_limit && !kf; ++s)
        if (known(i + s * d[0], j + s * d[1], k + s * d[2], nf)) kf = s;
      if (!kf) continue;
      for (int s = 1; s + kf <= h.stick_length_limit && !kb; ++s)
        if (known(i - s * d[0], j - s * d[1], k - s * d[2], nb)) kb = s;
      if (!kb) continue;
      const double length = kf + kb;
      const double norm = std::sqrt(static_cast<double>(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]));
      sticks.push_back({1.0 / (length * norm), (value_[nf] * kb + value_[nb] * kf) / length});
    }
    if (sticks.empty()) return -1;
    std::sort(sticks.begin(), sticks.end(), [](const Stick& a, const Stick& b) { return a.score > b.score; });
    const std::size_t use = std::min(sticks.size(), static_cast<std::size_t>(std::max(1, h.number_of_sticks)));
    const double cut = sticks[use - 1].score;
    double sw = 0, swv = 0;
    for (const Stick& s : sticks)
      if (s.score >= cut) sw += s.score, swv += s.score * s.value;
    return static_cast<int>(std::min(255.0, roundHalfUp(swv / sw)));
  }

  const Grid& g_;
  const std::vector<std::uint8_t>& value_;
  const std::vector<std::uint16_t>& acc_;
};

}  // namespace

PlusStyleResult reconstructAsPlus(std::span<const ReferencedImage> frames, const PlusStyleConfig& c) {
  if (frames.empty()) throw ReconstructionError("no usable frame (every transform chain to the reference frame is invalid)");
  if (!(c.spacing_mm.array() > 0).all() || !c.spacing_mm.allFinite())
    throw ReconstructionError("the output spacing must be three positive numbers (mm)");
  for (const ReferencedImage& f : frames)
    if (!f.image || !f.image_to_reference.allFinite()) throw ReconstructionError("a frame has no image or a non-finite transform");
  const Grid g = gridFromFrames(frames, c);
  const double voxels = static_cast<double>(g.size[0]) * g.size[1] * g.size[2];
  const double bytes = voxels * (c.hole_filling.empty() ? 3.0 : 4.0);
  if (bytes > static_cast<double>(c.max_memory_bytes))
    throw ReconstructionError("the volume of " + std::to_string(g.size[0]) + " x " + std::to_string(g.size[1]) + " x " +
                              std::to_string(g.size[2]) + " voxels needs " + std::to_string(static_cast<long long>(bytes / 1048576.0)) +
                              " MiB, more than the cap of " + std::to_string(c.max_memory_bytes / 1048576) + " MiB");

  PlusStyleResult res;
  Volume& v = res.volume;
  v.size = g.size;
  v.spacing_mm = c.spacing_mm;
  v.origin_mm = g.origin;
  v.voxels.assign(v.voxelCount(), 0);
  res.accumulation.assign(v.voxelCount(), 0);
  Paster paster(g, c, v.voxels, res.accumulation);
  for (const ReferencedImage& f : frames) {
    paster.paste(f);
    ++res.frames_used;
  }
  res.voxels_filled = static_cast<std::size_t>(std::count_if(res.accumulation.begin(), res.accumulation.end(), [](std::uint16_t a) { return a != 0; }));
  if (c.hole_filling.empty()) return res;

  const std::vector<std::uint8_t> pasted = v.voxels;  // holes are filled from the pasted voxels only
  const HoleFiller filler(g, pasted, res.accumulation);
  for (int k = 0; k < g.size[2]; ++k)
    for (int j = 0; j < g.size[1]; ++j)
      for (int i = 0; i < g.size[0]; ++i) {
        const std::size_t n = v.index(i, j, k);
        if (res.accumulation[n] != 0) continue;
        for (const HoleFillingKernel& h : c.hole_filling)
          if (const int value = filler.fill(i, j, k, h); value >= 0) {
            v.voxels[n] = static_cast<std::uint8_t>(value);
            ++res.holes_filled;
            break;
          }
      }
  return res;
}

}  // namespace sonospine::imaging
