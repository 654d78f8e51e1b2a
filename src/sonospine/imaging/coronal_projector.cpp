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

void writeCoronalPng(const std::filesystem::path& path, const CoronalImage& coronal, const CoronalPngOptions& options) {
  const Image8& im = coronal.image;
  if (im.empty()) throw std::runtime_error(path.string() + ": empty coronal image");
  cv::Mat src(im.height, im.width, CV_8UC1, const_cast<std::uint8_t*>(im.pixels.data()));
  int scale = options.upscale;
  if (scale <= 0) scale = std::max(1, (400 + im.width - 1) / im.width);
  cv::Mat img;
  cv::resize(src, img, cv::Size(im.width * scale, im.height * scale), 0, 0, cv::INTER_NEAREST);
  if (options.scale_bar && coronal.column_spacing_mm > 0.0) {
    const double px_per_mm = scale / coronal.column_spacing_mm;
    double bar_mm = 5.0;
    for (double cand : {10.0, 20.0, 50.0, 100.0})
      if (cand * px_per_mm <= img.cols / 3.0) bar_mm = cand;
    const int len = static_cast<int>(std::lround(bar_mm * px_per_mm));
    const int x0 = 10, y0 = img.rows - 12;
    if (len > 0 && y0 > 20 && x0 + len < img.cols) {
      cv::line(img, {x0, y0}, {x0 + len, y0}, cv::Scalar(0), 5);
      cv::line(img, {x0, y0}, {x0 + len, y0}, cv::Scalar(255), 2);
      const std::string label = std::to_string(static_cast<int>(bar_mm)) + " mm";
      cv::putText(img, label, {x0, y0 - 8}, cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(0), 3, cv::LINE_AA);
      cv::putText(img, label, {x0, y0 - 8}, cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(255), 1, cv::LINE_AA);
    }
  }
  bool ok = false;
  try {
    ok = cv::imwrite(path.string(), img);
  } catch (const cv::Exception& e) {
    throw std::runtime_error(path.string() + ": cannot write PNG: " + e.what());
  }
  if (!ok) throw std::runtime_error(path.string() + ": cannot write PNG");
}

}  // namespace sonospine::imaging
