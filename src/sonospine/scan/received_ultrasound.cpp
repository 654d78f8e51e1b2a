#include "sonospine/scan/received_ultrasound.hpp"

#include <opencv2/imgproc.hpp>

#include <cmath>
#include <cstdio>

namespace sonospine::scan {

namespace {

bool sameSpacing(double a_mm, double b_mm) { return std::abs(a_mm - b_mm) <= 1e-6; }  // float on the wire

std::string format(const char* fmt, double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, fmt, v);
  return buf;
}

}  // namespace

bool onScannerGrid(const stream::ReceivedFrame& f) {
  return f.width == imaging::kImageWidth && f.height == imaging::kImageHeight &&
         sameSpacing(f.spacing_x_mm, imaging::kPixelSpacing_mm) && sameSpacing(f.spacing_y_mm, imaging::kPixelSpacing_mm);
}

imaging::Image8 toScannerImage(const stream::ReceivedFrame& f) {
  imaging::Image8 out(imaging::kImageWidth, imaging::kImageHeight);
  if (onScannerGrid(f)) {
    out.pixels = f.pixels;
    return out;
  }
  // Scanner pixel (u, v) -> received pixel (x, y): the same point in mm from the centre line and the probe face.
  const double ax = imaging::kPixelSpacing_mm / f.spacing_x_mm, ay = imaging::kPixelSpacing_mm / f.spacing_y_mm;
  const cv::Matx23d scanner_to_received(ax, 0.0, 0.5 * f.width - ax * imaging::kCentreColumn, 0.0, ay, 0.0);
  const cv::Mat src(f.height, f.width, CV_8UC1, const_cast<std::uint8_t*>(f.pixels.data()));
  cv::Mat dst(out.height, out.width, CV_8UC1, out.pixels.data());
  cv::warpAffine(src, dst, scanner_to_received, dst.size(), cv::INTER_LINEAR | cv::WARP_INVERSE_MAP, cv::BORDER_CONSTANT, 0);
  return out;
}

ReceivedUltrasound::ReceivedUltrasound(stream::IgtlClient& client, ScanImaging& recorder, ReceivedUltrasoundConfig cfg)
    : client_(client), recorder_(recorder), cfg_(cfg) {}

std::optional<FrameObservation> ReceivedUltrasound::onFrame(double t, double force_N) {
  const std::optional<stream::ReceivedFrame> f = cfg_.frame_wait_s > 0.0 ? client_.waitFrame(cfg_.frame_wait_s) : client_.takeFrame();
  if (!f) {
    ++counters_.missing;
    FrameObservation missing;
    missing.received = false;
    return missing;
  }
  const Eigen::Matrix3d R_E = f->probe_to_reference.topLeftCorner<3, 3>();
  const Eigen::Vector3d p_E_m = f->probe_to_reference.topRightCorner<3, 1>() * 1e-3;
  const bool resample = !onScannerGrid(*f);
  if (resample) ++counters_.resampled;
  if (f->pose_source == stream::PoseSource::ImageMatrix) ++counters_.image_posed;
  ++counters_.recorded;
  const std::map<std::string, std::string> fields{
      {"SourceTimestamp", format("%.6f", f->t_s)},  // the sender's clock; Timestamp is the scan clock
      {"PoseSource", f->pose_source == stream::PoseSource::Transform ? "ProbeToReference" : "ImageToReference"}};
  std::optional<FrameObservation> obs = recorder_.recordFrame(t, toScannerImage(*f), R_E, p_E_m, force_N, fields);
  return obs;
}

ImageCallback ReceivedUltrasound::callback() {
  return [this](double t, const Eigen::Matrix3d&, const Eigen::Vector3d&, double force_N) { return onFrame(t, force_N); };
}

}  // namespace sonospine::scan
