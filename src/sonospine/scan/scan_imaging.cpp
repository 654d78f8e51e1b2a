#include "sonospine/scan/scan_imaging.hpp"

#include <chrono>
#include <cstring>

#include "sonospine/imaging/volume_reconstructor.hpp"
#include "sonospine/io/volume_file.hpp"

namespace sonospine::scan {

ScanImaging::ScanImaging(const sim::Anatomy& anatomy, const std::filesystem::path& out_dir, const ScanImagingConfig& cfg)
    : anatomy_(anatomy), out_(out_dir), workspace_(cfg.seed) {
  if (cfg.detector == "heatmap") {
    detector_ = std::make_unique<perception::HeatmapDetector>(cfg.detector_model);
  } else if (cfg.detector == "classical") {
    detector_ = std::make_unique<perception::ClassicalDetector>();
  } else if (cfg.detector != "none") {
    throw std::runtime_error("unknown detector '" + cfg.detector + "' (heatmap, classical or none)");
  }
  if (detector_) detector_name_ = detector_->name();
  std::filesystem::create_directories(out_);
  writer_ = std::make_unique<io::SequenceFileWriter>(out_ / "scan.seq.mha");
  frame_.image = imaging::Image8(imaging::kImageWidth, imaging::kImageHeight);
}

std::optional<FrameObservation> ScanImaging::onFrame(double t, const Eigen::Matrix3d& R_E, const Eigen::Vector3d& p_E,
                                                     double force_N) {
  const sim::UltrasoundFrame f = simulator_.render(anatomy_, R_E, p_E, t, force_N, workspace_);
  // Tracked frame: ProbeToTracker in mm, the tracker being the robot base.
  frame_.probe_to_tracker.setIdentity();
  frame_.probe_to_tracker.topLeftCorner<3, 3>() = R_E;
  frame_.probe_to_tracker.topRightCorner<3, 1>() = p_E * 1000.0;
  frame_.timestamp_s = t;
  for (int r = 0; r < f.image.rows; ++r) {
    std::memcpy(&frame_.image.at(0, r), f.image.ptr<std::uint8_t>(r), static_cast<std::size_t>(f.image.cols));
  }
  frame_.fields["ContactForce"] = std::to_string(force_N);
  writer_->append(frame_);
  if (!detector_) return std::nullopt;
  const perception::SpinousDetection d = detector_->detect(f.image);
  FrameObservation o;
  o.detected = d.detected;
  o.lateral_offset_m = d.detected ? d.lateral_offset_mm * 1e-3 : 0.0;
  o.confidence = d.confidence;
  return o;
}

ImagingOutputs ScanImaging::finish() {
  ImagingOutputs out;
  out.frames = writer_->frameCount();
  out.sequence = writer_->path();
  writer_->close();
  out.true_cobb_deg = anatomy_.trueCobb_deg();
  if (out.frames < 2) {
    out.curve_note = "fewer than two frames";
    return out;
  }
  const auto t0 = std::chrono::steady_clock::now();
  const io::SequenceReadResult seq = io::readSequenceFile(out.sequence);
  const imaging::ReconstructionResult rec = imaging::reconstructVolume(seq.frames, imaging::ReconstructionConfig{});
  out.volume = out_ / "volume.nrrd";
  io::writeVolume(out.volume, rec.volume);
  const imaging::CoronalImage coronal = imaging::projectCoronal(rec.volume);
  out.coronal = out_ / "coronal.png";
  imaging::writeCoronalPng(out.coronal, coronal);
  const imaging::CurveResult curve = imaging::measureCurve(coronal);
  if (curve.valid) {
    out.spa_deg = curve.spa_deg;
  } else {
    out.curve_note = curve.reason;
  }
  out.reconstruction_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return out;
}

}  // namespace sonospine::scan
