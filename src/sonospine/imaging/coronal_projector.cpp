#include "sonospine/imaging/coronal_projector.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

#include <Eigen/Geometry>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

namespace sonospine::imaging {

CoronalImage projectCoronal(const Volume& vol, const CoronalConfig& cfg) {
  if (cfg.depth_axis < 0 || cfg.depth_axis > 2) throw std::invalid_argument("coronal: depth axis must be 0, 1 or 2");
  if (!(cfg.band_start_mm >= 0.0) || !(cfg.band_end_mm >= cfg.band_start_mm))
    throw std::invalid_argument("coronal: the band must satisfy 0 <= start <= end (mm below the skin)");
  if (vol.voxels.size() != vol.voxelCount() || vol.voxels.empty())
    throw std::invalid_argument("coronal: empty volume or voxel buffer size mismatch");
  const int d = cfg.depth_axis;
  const int lat = d == 0 ? 1 : 0;
  const int sw = d == 2 ? 1 : 2;
  const std::size_t stride[3] = {1, static_cast<std::size_t>(vol.size[0]),
                                 static_cast<std::size_t>(vol.size[0]) * static_cast<std::size_t>(vol.size[1])};
  const int nl = vol.size[lat], ns = vol.size[sw], nd = vol.size[d];
  const double sd = vol.spacing_mm[d];

  CoronalImage out;
  out.band_start_mm = cfg.band_start_mm;
  out.band_end_mm = cfg.band_end_mm;
  out.column_spacing_mm = vol.spacing_mm[lat];
  out.row_spacing_mm = vol.spacing_mm[sw];
  const Eigen::Vector3d lat_dir = vol.directions.col(lat);
  const Eigen::Vector3d sw_dir = vol.directions.col(sw) * (cfg.neck_towards_positive ? 1.0 : -1.0);
  out.depth_direction = vol.directions.col(d) * (cfg.depth_increasing ? 1.0 : -1.0);
  out.row_direction = -sw_dir;  // row 0 at the neck
  Eigen::Vector3d want_col = out.row_direction.cross(out.depth_direction);  // right x down = into the screen
  if (!cfg.posterior_view) want_col = -want_col;
  const bool lat_reversed = want_col.dot(lat_dir) < 0.0;
  const bool sw_reversed = cfg.neck_towards_positive;  // row 0 = largest sweep index when the neck is at +
  out.column_direction = lat_reversed ? -lat_dir : lat_dir;

  // Index of the voxel column behind pixel (c, r).
  const auto latIndex = [&](int c) { return lat_reversed ? nl - 1 - c : c; };
  const auto swIndex = [&](int r) { return sw_reversed ? ns - 1 - r : r; };
  Eigen::Vector3d first = Eigen::Vector3d::Zero();
  first[lat] = latIndex(0);
  first[sw] = swIndex(0);
  first[d] = cfg.depth_increasing ? 0 : nd - 1;
  out.origin_mm = vol.indexToPoint(first);

  const int b0 = static_cast<int>(std::lround(cfg.band_start_mm / sd));
  const int b1 = static_cast<int>(std::lround(cfg.band_end_mm / sd));
  const std::size_t npix = static_cast<std::size_t>(nl) * static_cast<std::size_t>(ns);
  std::vector<int> skin(npix, -1);
  std::vector<std::uint32_t> acc(npix, 0), cnt(npix, 0);
  // Depth layers in order, pixels inside: contiguous when depth is the slowest axis.
  for (int k = 0; k < nd; ++k) {
    const int layer = cfg.depth_increasing ? k : nd - 1 - k;
    for (int r = 0; r < ns; ++r) {
      const std::size_t row_base = stride[d] * layer + stride[sw] * swIndex(r);
      for (int c = 0; c < nl; ++c) {
        const std::size_t p = static_cast<std::size_t>(r) * nl + c;
        const std::uint8_t v = vol.voxels[row_base + stride[lat] * latIndex(c)];
        int& s = skin[p];
        if (s < 0) {
          if (v < cfg.skin_threshold || v == 0) continue;
          s = k;
        }
        const int rel = k - s;
        if (rel < b0 || rel > b1 || v == 0) continue;
        if (cfg.projection == Projection::Max) {
          acc[p] = std::max<std::uint32_t>(acc[p], v);
          cnt[p] = 1;
        } else {
          acc[p] += v;
          ++cnt[p];
        }
      }
    }
  }
  out.image = Image8(nl, ns);
  out.skin_depth_mm.assign(npix, std::numeric_limits<float>::quiet_NaN());
  for (std::size_t p = 0; p < npix; ++p) {
    if (skin[p] >= 0) out.skin_depth_mm[p] = static_cast<float>(skin[p] * sd);
    if (cnt[p] == 0) continue;
    out.image.pixels[p] = static_cast<std::uint8_t>((acc[p] + cnt[p] / 2) / cnt[p]);
    ++out.pixels_with_data;
  }
  return out;
}

BoneSurface boneSurface(const Volume& vol, const CoronalImage& cor, const BoneSurfaceConfig& cfg) {
  if (vol.voxels.empty() || vol.voxels.size() != vol.voxelCount())
    throw std::invalid_argument("bone surface: empty volume or voxel buffer size mismatch");
  if (cor.image.empty()) throw std::invalid_argument("bone surface: empty coronal image");
  int d = 0;
  for (int k = 1; k < 3; ++k)
    if (std::abs(vol.directions.col(k).dot(cor.depth_direction)) > std::abs(vol.directions.col(d).dot(cor.depth_direction)))
      d = k;
  const double align = vol.directions.col(d).dot(cor.depth_direction);
  if (std::abs(align) < 0.999) throw std::invalid_argument("bone surface: the coronal depth is not along a volume axis");
  const int step = align > 0 ? 1 : -1;
  const int nd = vol.size[static_cast<std::size_t>(d)];
  const double sd = vol.spacing_mm[d];
  const int w = cor.image.width, h = cor.image.height;
  BoneSurface out;
  out.width = w;
  out.height = h;
  out.depth_mm.assign(static_cast<std::size_t>(w) * static_cast<std::size_t>(h), std::numeric_limits<float>::quiet_NaN());
  out.echo.assign(out.depth_mm.size(), 0);
  const Eigen::Vector3d i00 = vol.pointToIndex(cor.pixelToPoint(0, 0));
  const Eigen::Vector3d dc = vol.pointToIndex(cor.pixelToPoint(1, 0)) - i00;
  const Eigen::Vector3d dr = vol.pointToIndex(cor.pixelToPoint(0, 1)) - i00;
  const int k0 = step > 0 ? 0 : nd - 1;
  const int shadow_n = std::max(2, static_cast<int>(std::lround(cfg.shadow_length_mm / sd)));
  const int echo_n = std::max(1, static_cast<int>(std::lround(cfg.echo_search_mm / sd)));
  const int skin_gap = std::max(1, static_cast<int>(std::lround(cfg.min_below_skin_mm / sd)));
  const double shadow_sum_max = cfg.shadow_max_level * shadow_n;
  std::vector<std::uint8_t> col(static_cast<std::size_t>(nd));
  for (int r = 0; r < h; ++r) {
    for (int c = 0; c < w; ++c) {
      const Eigen::Vector3d idx = i00 + c * dc + r * dr;
      int ia[3];
      bool inside = true;
      for (int k = 0; k < 3; ++k) {
        ia[k] = static_cast<int>(std::lround(idx[k]));
        if (k != d && (ia[k] < 0 || ia[k] >= vol.size[static_cast<std::size_t>(k)])) inside = false;
      }
      if (!inside) continue;
      int skin = -1;
      for (int k = 0; k < nd; ++k) {
        ia[d] = k0 + step * k;
        col[static_cast<std::size_t>(k)] = vol.at(ia[0], ia[1], ia[2]);
        if (skin < 0 && col[static_cast<std::size_t>(k)] != 0) skin = k;
      }
      if (skin < 0) continue;
      // First shadow onset below the skin with a bright echo just above it.
      int sum = 0, zeros = 0;
      const int first = skin + skin_gap;
      for (int k = first; k < std::min(nd, first + shadow_n); ++k) {
        sum += col[static_cast<std::size_t>(k)];
        zeros += col[static_cast<std::size_t>(k)] == 0;
      }
      for (int k = first; k + shadow_n <= nd; ++k) {
        if (k > first) {  // slide the window [k, k + shadow_n)
          const std::uint8_t gone = col[static_cast<std::size_t>(k - 1)], come = col[static_cast<std::size_t>(k + shadow_n - 1)];
          sum += come - gone;
          zeros += (come == 0) - (gone == 0);
        }
        if (zeros > 0 || sum > shadow_sum_max) continue;
        int best = -1;
        for (int q = std::max(skin + skin_gap, k - echo_n); q < k; ++q)
          if (best < 0 || col[static_cast<std::size_t>(q)] > col[static_cast<std::size_t>(best)]) best = q;
        if (best < 0 || col[static_cast<std::size_t>(best)] < cfg.min_echo) continue;
        double pos = best;
        if (best > 0 && best + 1 < nd) {
          const double a = col[static_cast<std::size_t>(best - 1)], b = col[static_cast<std::size_t>(best)],
                       e = col[static_cast<std::size_t>(best + 1)];
          const double den = a - 2 * b + e;
          if (den < 0.0) pos += std::clamp(0.5 * (a - e) / den, -0.5, 0.5);
        }
        const std::size_t p = static_cast<std::size_t>(r) * static_cast<std::size_t>(w) + static_cast<std::size_t>(c);
        out.depth_mm[p] = static_cast<float>(pos * sd);
        out.echo[p] = col[static_cast<std::size_t>(best)];
        break;
      }
    }
  }
  return out;
}

CoronalImage projectFirstBone(const Volume& vol, const CoronalConfig& cfg, const BoneSurfaceConfig& bone_cfg,
                              BoneSurface* surface) {
  CoronalConfig mean_cfg = cfg;
  mean_cfg.projection = Projection::Mean;
  CoronalImage out = projectCoronal(vol, mean_cfg);
  BoneSurface bone = boneSurface(vol, out, bone_cfg);
  for (std::size_t p = 0; p < out.image.pixels.size(); ++p) {
    const double rel = static_cast<double>(bone.depth_mm[p]) - static_cast<double>(out.skin_depth_mm[p]);
    if (!(rel >= cfg.band_start_mm && rel <= cfg.band_end_mm)) continue;
    if (out.image.pixels[p] == 0) ++out.pixels_with_data;
    out.image.pixels[p] = std::max<std::uint8_t>(1, bone.echo[p]);
  }
  if (surface) *surface = std::move(bone);
  return out;
}

namespace {

/// The magnification of the PNG: options.upscale, or the smallest that makes it >= 400 px wide.
int pngScale(const Image8& im, const CoronalPngOptions& options) {
  return options.upscale > 0 ? options.upscale : std::max(1, (400 + im.width - 1) / im.width);
}

/// The labelled scale bar in the bottom left (white on a dark outline).
void drawScaleBar(cv::Mat& img, const CoronalImage& coronal, int scale) {
  if (!(coronal.column_spacing_mm > 0.0)) return;
  const double px_per_mm = scale / coronal.column_spacing_mm;
  double bar_mm = 5.0;
  for (double cand : {10.0, 20.0, 50.0, 100.0})
    if (cand * px_per_mm <= img.cols / 3.0) bar_mm = cand;
  const int len = static_cast<int>(std::lround(bar_mm * px_per_mm));
  const int x0 = 10, y0 = img.rows - 12;
  if (len > 0 && y0 > 20 && x0 + len < img.cols) {
    const cv::Scalar dark = img.channels() == 3 ? cv::Scalar(0, 0, 0) : cv::Scalar(0);
    const cv::Scalar light = img.channels() == 3 ? cv::Scalar(255, 255, 255) : cv::Scalar(255);
    cv::line(img, {x0, y0}, {x0 + len, y0}, dark, 5);
    cv::line(img, {x0, y0}, {x0 + len, y0}, light, 2);
    const std::string label = std::to_string(static_cast<int>(bar_mm)) + " mm";
    cv::putText(img, label, {x0, y0 - 8}, cv::FONT_HERSHEY_SIMPLEX, 0.5, dark, 3, cv::LINE_AA);
    cv::putText(img, label, {x0, y0 - 8}, cv::FONT_HERSHEY_SIMPLEX, 0.5, light, 1, cv::LINE_AA);
  }
}

void writePng(const std::filesystem::path& path, const cv::Mat& img) {
  bool ok = false;
  try {
    ok = cv::imwrite(path.string(), img);
  } catch (const cv::Exception& e) {
    throw std::runtime_error(path.string() + ": cannot write PNG: " + e.what());
  }
  if (!ok) throw std::runtime_error(path.string() + ": cannot write PNG");
}

cv::Mat magnified(const Image8& im, int scale) {
  cv::Mat src(im.height, im.width, CV_8UC1, const_cast<std::uint8_t*>(im.pixels.data()));
  cv::Mat img;
  cv::resize(src, img, cv::Size(im.width * scale, im.height * scale), 0, 0, cv::INTER_NEAREST);
  return img;
}

}  // namespace

void writeCoronalPng(const std::filesystem::path& path, const CoronalImage& coronal, const CoronalPngOptions& options) {
  const Image8& im = coronal.image;
  if (im.empty()) throw std::runtime_error(path.string() + ": empty coronal image");
  const int scale = pngScale(im, options);
  cv::Mat img = magnified(im, scale);
  if (options.scale_bar) drawScaleBar(img, coronal, scale);
  writePng(path, img);
}

void writeCoronalPng(const std::filesystem::path& path, const CoronalImage& coronal, const CoronalOverlay& overlay,
                     const CoronalPngOptions& options) {
  const Image8& im = coronal.image;
  if (im.empty()) throw std::runtime_error(path.string() + ": empty coronal image");
  const int scale = pngScale(im, options);
  cv::Mat img;
  cv::cvtColor(magnified(im, scale), img, cv::COLOR_GRAY2BGR);
  // Continuous pixel coordinates to the magnified image (pixel centres at integers).
  const auto toPng = [&](const Eigen::Vector2d& p) {
    return cv::Point(static_cast<int>(std::lround((p.x() + 0.5) * scale)), static_cast<int>(std::lround((p.y() + 0.5) * scale)));
  };
  const auto finite = [](const Eigen::Vector2d& p) { return std::isfinite(p.x()) && std::isfinite(p.y()) && std::abs(p.x()) < 1e6 && std::abs(p.y()) < 1e6; };
  const auto bgr = [](const std::array<std::uint8_t, 3>& c) { return cv::Scalar(c[2], c[1], c[0]); };
  for (const OverlayPolyline& pl : overlay.lines) {
    const int th = std::clamp(pl.thickness, 1, 20);
    std::vector<cv::Point> run;
    const auto flush = [&] {
      if (run.size() >= 2) cv::polylines(img, run, false, bgr(pl.rgb), th, cv::LINE_AA);
      run.clear();
    };
    for (const Eigen::Vector2d& p : pl.points) {
      if (!finite(p)) {
        flush();
        continue;
      }
      run.push_back(toPng(p));
    }
    flush();
  }
  for (const OverlayLabel& lb : overlay.labels) {
    if (!finite(lb.at) || lb.text.empty()) continue;
    const cv::Point at = toPng(lb.at);
    cv::putText(img, lb.text, at, cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(0, 0, 0), 3, cv::LINE_AA);
    cv::putText(img, lb.text, at, cv::FONT_HERSHEY_SIMPLEX, 0.5, bgr(lb.rgb), 1, cv::LINE_AA);
  }
  if (options.scale_bar) drawScaleBar(img, coronal, scale);
  writePng(path, img);
}

}  // namespace sonospine::imaging
