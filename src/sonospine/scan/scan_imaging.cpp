#include "sonospine/scan/scan_imaging.hpp"

#include <chrono>
#include <cstring>
#include <fstream>

#include "sonospine/imaging/volume_reconstructor.hpp"
#include "sonospine/io/volume_file.hpp"

namespace sonospine::scan {

namespace {
using Clock = std::chrono::steady_clock;
double secondsSince(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }
// The volume of a recording in two passes over its file, so that its frames are
// never all in memory (490 MB for the default scan): their poses for the grid,
// then the pixels frame by frame (the same volume as reconstructVolume of all frames).
imaging::Volume reconstructStreaming(const std::filesystem::path& sequence, const imaging::ReconstructionConfig& config) {
  io::SequenceReadOptions poses;
  poses.read_pixels = false;
  const io::SequenceReadResult placed = io::readSequenceFile(sequence, poses);
  imaging::VolumeReconstructor rec(config, imaging::volumeGeometryFromFrames(placed.frames, config));
  io::SequenceReadOptions pixels;
  pixels.on_frame = [&](const imaging::TrackedFrame& f) {
    if (f.usable() && f.probe_to_tracker.allFinite() && !f.image.empty()) rec.addFrame(f.image, f.probe_to_tracker);
  };
  io::readSequenceFile(sequence, pixels);
  return rec.finish();
}

}  // namespace

ScanImaging::ScanImaging(const sim::Anatomy& anatomy, const std::filesystem::path& out_dir, const ScanImagingConfig& cfg)
    : ScanImaging(out_dir, cfg) {
  anatomy_ = &anatomy;
}

ScanImaging::ScanImaging(const std::filesystem::path& out_dir, const ScanImagingConfig& cfg)
    : anatomy_(nullptr), compress_sequence_(cfg.compress_sequence), out_(out_dir), workspace_(cfg.seed) {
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
  frame_.image = imaging::Image8(imaging::kScannerGeometry.width_px, imaging::kScannerGeometry.height_px);
}

std::optional<FrameObservation> ScanImaging::onFrame(double t, const Eigen::Matrix3d& R_E, const Eigen::Vector3d& p_E,
                                                     double force_N) {
  if (!anatomy_) throw std::logic_error("ScanImaging::onFrame simulates frames: it needs a subject");
  const auto t0 = Clock::now();
  const sim::UltrasoundFrame f = simulator_.render(*anatomy_, R_E, p_E, t, force_N, workspace_);
  imaging::Image8 image(f.image.cols, f.image.rows);
  for (int r = 0; r < f.image.rows; ++r) {
    std::memcpy(&image.at(0, r), f.image.ptr<std::uint8_t>(r), static_cast<std::size_t>(f.image.cols));
  }
  times_.render_s += secondsSince(t0);
  return recordFrame(t, image, R_E, p_E, force_N);
}

std::optional<FrameObservation> ScanImaging::recordFrame(double t, const imaging::Image8& image, const Eigen::Matrix3d& R_E,
                                                         const Eigen::Vector3d& p_E, double force_N,
                                                         const std::map<std::string, std::string>& fields) {
  const imaging::BModeGeometry& g = imaging::kScannerGeometry;
  if (image.width != g.width_px || image.height != g.height_px) {
    throw std::invalid_argument("ScanImaging::recordFrame: a " + std::to_string(image.width) + " x " +
                                std::to_string(image.height) + " frame; the recorder takes " +
                                std::to_string(g.width_px) + " x " + std::to_string(g.height_px));
  }
  // Tracked frame: ProbeToTracker in mm, the tracker being the robot base.
  frame_.probe_to_tracker.setIdentity();
  frame_.probe_to_tracker.topLeftCorner<3, 3>() = R_E;
  frame_.probe_to_tracker.topRightCorner<3, 1>() = p_E * 1000.0;
  frame_.transform_ok = R_E.allFinite() && p_E.allFinite() &&
                        (R_E.transpose() * R_E - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() < 1e-3;
  frame_.timestamp_s = t;
  frame_.image = image;
  frame_.fields = fields;
  frame_.fields["ContactForce"] = std::to_string(force_N);
  const auto t0 = Clock::now();
  writer_->append(frame_);
  times_.record_s += secondsSince(t0);
  if (!detector_) return std::nullopt;
  const auto t1 = Clock::now();
  const cv::Mat view(image.height, image.width, CV_8UC1, const_cast<std::uint8_t*>(image.pixels.data()));
  const perception::SpinousDetection d = detector_->detect(view);
  times_.detect_s += secondsSince(t1);
  FrameObservation o;
  o.detected = d.detected;
  o.lateral_offset_m = d.detected ? d.lateral_offset_mm * 1e-3 : 0.0;
  o.confidence = d.confidence;
  return o;
}

namespace {

nlohmann::json optional(bool ok, double v) { return ok ? nlohmann::json(v) : nlohmann::json(nullptr); }

}  // namespace

CurvatureOptions curvatureOptionsForHeight(double height_m) {
  CurvatureOptions o;
  o.cobb = imaging::scaledToHeight(o.cobb, height_m);  // the anatomical lengths scale with the patient's height
  return o;
}

CurvatureMeasurement measureCurvature(const imaging::Volume& volume, const CurvatureOptions& o) {
  CurvatureMeasurement m;
  imaging::CoronalConfig cc = o.coronal;
  m.coronal = imaging::projectCoronal(volume, cc);
  m.bone = imaging::boneSurface(volume, m.coronal, o.bone);  // the grid does not depend on the band
  if (o.auto_band) {
    const auto [a, b] = o.first_bone ? imaging::spinousBand(m.bone, m.coronal, 1e3, 10.0, 0.0)
                                     : imaging::spinousBand(m.bone, m.coronal, 3.0, 12.0, 2.0);
    cc.band_start_mm = a;
    cc.band_end_mm = b;
  }
  if (o.first_bone) m.coronal = imaging::projectFirstBone(volume, cc, o.bone);
  else if (o.auto_band) m.coronal = imaging::projectCoronal(volume, cc);
  m.spinous = imaging::keepTipDetections(imaging::measureCurve(m.coronal, o.curve), m.bone, m.coronal, o.curve);
  m.estimate = imaging::estimateCobb(m.coronal, m.bone, m.spinous, o.cobb);

  nlohmann::json& j = m.json;
  j = nlohmann::json::object();
  const imaging::CurveResult& sp = m.spinous;
  const imaging::CurveResult& body = m.estimate.body;
  if (m.estimate.valid) {
    m.primary = body.primary;
    m.secondary = body.secondary;
    if (sp.valid) {
      m.spinous_primary = imaging::curveContaining(sp, body.curves[static_cast<std::size_t>(m.primary)].apex_row);
      if (m.secondary >= 0)
        m.spinous_secondary = imaging::curveContaining(sp, body.curves[static_cast<std::size_t>(m.secondary)].apex_row);
    }
  } else if (sp.valid) {  // no estimate: the spinous line's own curves
    m.spinous_primary = sp.primary;
    m.spinous_secondary = sp.secondary;
  }
  const auto spa = [&](int k) { return k >= 0 ? sp.curves[static_cast<std::size_t>(k)].angle_deg : 0.0; };
  const auto est = [&](int k) { return k >= 0 ? body.curves[static_cast<std::size_t>(k)].angle_deg : 0.0; };
  const bool two = m.estimate.valid ? m.secondary >= 0 : m.spinous_secondary >= 0;
  j["curve_type"] = (m.estimate.valid || sp.valid) ? nlohmann::json(two ? "double" : "single") : nlohmann::json(nullptr);
  j["spinous_process_angle_deg"] = optional(m.spinous_primary >= 0, spa(m.spinous_primary));
  j["estimated_deg"] = optional(m.primary >= 0, est(m.primary));
  j["secondary_spinous_process_angle_deg"] = optional(two && m.spinous_secondary >= 0, spa(m.spinous_secondary));
  j["secondary_estimated_deg"] = optional(two && m.secondary >= 0, est(m.secondary));
  j["max_axial_rotation_deg"] = optional(m.estimate.valid, m.estimate.max_abs_rotation_deg);
  j["band_below_skin_mm"] = {m.coronal.band_start_mm, m.coronal.band_end_mm};
  j["detected_fraction"] = sp.detected_fraction;
  j["line_contrast"] = optional(sp.detected_fraction > 0.0, sp.line_contrast);  // also when no curve was found
  j["process_length_mm"] = o.cobb.process_length_mm;
  nlohmann::json curves = nlohmann::json::array();
  const imaging::CurveResult& ref = m.estimate.valid ? body : sp;
  if (m.estimate.valid || sp.valid) {
    for (std::size_t k = 0; k < ref.curves.size(); ++k) {
      const imaging::CurveSegment& c = ref.curves[k];
      const int ik = static_cast<int>(k);
      const int sk = m.estimate.valid ? (sp.valid ? imaging::curveContaining(sp, c.apex_row) : -1) : ik;
      const int prim = m.estimate.valid ? m.primary : m.spinous_primary;
      const int sec = m.estimate.valid ? m.secondary : m.spinous_secondary;
      const std::string role = ik == prim ? (two ? "thoracic" : "primary") : ik == sec ? "lumbar" : "compensatory";
      curves.push_back({{"role", role},
                        {"upper_row", c.upper_row},
                        {"lower_row", c.lower_row},
                        {"apex_row", c.apex_row},
                        {"bulges_to", c.convex_to_positive_columns ? "+columns" : "-columns"},  // posterior view: + = the patient's right
                        {"estimated_deg", optional(m.estimate.valid, c.angle_deg)},
                        {"spinous_process_angle_deg", optional(sk >= 0, sk >= 0 ? sp.curves[static_cast<std::size_t>(sk)].angle_deg : 0.0)}});
    }
  }
  j["curves"] = curves;
  if (!sp.valid) j["note"] = "spinous-process line: " + sp.reason;
  else if (!m.estimate.valid) j["note"] = "Cobb estimate: " + m.estimate.reason;
  return m;
}

void writeCurvatureImages(const CurvatureMeasurement& m, const std::filesystem::path& overlay_png,
                          const std::filesystem::path& raw_png) {
  imaging::writeCoronalPng(raw_png, m.coronal);
  const imaging::CoronalOverlay ov =
      imaging::curveOverlay(m.coronal, m.spinous, m.estimate.valid ? &m.estimate.body : nullptr);
  imaging::writeCoronalPng(overlay_png, m.coronal, ov);
}

ImagingOutputs ScanImaging::finish() {
  ImagingOutputs out = reconstructAndMeasure();
  if (compress_sequence_) {
    const auto t0 = Clock::now();
    try {
      out.sequence_compression = io::compressSequenceFile(out.sequence);
    } catch (const io::FileError& e) {
      out.sequence_compression_error = e.what();
    }
    times_.compression_s = secondsSince(t0);
  }
  return out;
}

ImagingOutputs ScanImaging::reconstructAndMeasure() {
  ImagingOutputs out;
  out.frames = writer_->frameCount();
  out.sequence = writer_->path();
  writer_->close();
  if (anatomy_) {
    out.true_cobb_deg = anatomy_->trueCobb_deg();
    out.true_secondary_cobb_deg = anatomy_->trueSecondaryCobb_deg();
    out.curvature["true_deg"] = out.true_cobb_deg;
    if (anatomy_->subject().spine.curve == sim::CurveType::Double) out.curvature["secondary_true_deg"] = out.true_secondary_cobb_deg;
  }
  if (out.frames < 2) {
    out.curve_note = "fewer than two frames";
    out.curvature["note"] = out.curve_note;
    return out;
  }
  const auto t0 = Clock::now();
  out.volume = out_ / "volume.nrrd";
  io::writeVolume(out.volume, reconstructStreaming(out.sequence, imaging::ReconstructionConfig{}));
  // What is measured is the volume as saved (read back: its text header rounds the
  // spacing in the last bit), so `sonospine measure volume.nrrd --height H` gives the same numbers.
  const imaging::Volume saved = io::readVolume(out.volume);
  times_.reconstruction_s = secondsSince(t0);
  const auto t1 = Clock::now();
  CurvatureOptions co = curvatureOptionsForHeight(anatomy_ ? anatomy_->subject().height_m : kDefaultHeight_m);
  const CurvatureMeasurement m = measureCurvature(saved, co);
  out.coronal = out_ / "coronal.png";
  out.coronal_raw = out_ / "coronal_raw.png";
  writeCurvatureImages(m, out.coronal, out.coronal_raw);
  out.curvature.update(m.json);
  if (m.json["spinous_process_angle_deg"].is_number()) out.spa_deg = m.json["spinous_process_angle_deg"].get<double>();
  if (m.json["estimated_deg"].is_number()) out.estimated_deg = m.json["estimated_deg"].get<double>();
  if (m.json.contains("note")) out.curve_note = m.json["note"].get<std::string>();
  out.curvature_json = out_ / "curvature.json";
  {
    std::ofstream f(out.curvature_json);
    f << out.curvature.dump(2) << "\n";
    if (!f) throw std::runtime_error(out.curvature_json.string() + ": write failed");
  }
  times_.measurement_s = secondsSince(t1);
  return out;
}

}  // namespace sonospine::scan
