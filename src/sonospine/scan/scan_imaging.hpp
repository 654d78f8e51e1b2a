#pragma once
// The imaging side of a scan: every frame is simulated from the probe pose
// and force (onFrame, on the twin) or comes from elsewhere (recordFrame, e.g.
// received over OpenIGTLink), the spinous process is detected (steering the
// probe), and the tracked frame appended to the crash-safe sequence file; at
// the end the frames are reconstructed into a volume, projected to a coronal
// image and the curve measured.
#include <filesystem>
#include <map>
#include <memory>
#include <optional>
#include <string>

#include <nlohmann/json.hpp>

#include "sonospine/imaging/cobb_estimate.hpp"
#include "sonospine/imaging/curve_measure.hpp"
#include "sonospine/io/sequence_file.hpp"
#include "sonospine/perception/spinous_detector.hpp"
#include "sonospine/scan/scan_session.hpp"
#include "sonospine/sim/ultrasound_simulator.hpp"

namespace sonospine::scan {

struct ScanImagingConfig {
  std::string detector = "heatmap";  ///< heatmap | classical | none
  std::filesystem::path detector_model = perception::defaultDetectorModelPath();
  std::uint64_t seed = 1;
  /// zlib-compress scan.seq.mha once the volume is reconstructed
  /// (io::compressSequenceFile: the default scan's 490 MB to 210 MB). While
  /// frames are appended the file stays uncompressed, and so crash-safe.
  bool compress_sequence = false;
};

/// How a volume is turned into the curvature figures (docs/imaging.md "Curvature").
struct CurvatureOptions {
  imaging::CoronalConfig coronal;  ///< projection (its band is replaced when auto_band)
  /// The coronal image shows the first bone within the band
  /// (imaging::projectFirstBone); false: coronal.projection over the band.
  bool first_bone = true;
  /// The band follows the spinous-process tips (imaging::spinousBand): from the
  /// skin to 10 mm below the tips for the first-bone image, from 3 mm above
  /// to 12 mm below them otherwise; false: coronal.band_start_mm .. band_end_mm.
  bool auto_band = true;
  imaging::BoneSurfaceConfig bone;
  imaging::CurveConfig curve;
  imaging::CobbEstimateConfig cobb;
};

/// The height assumed when the patient's is not known (an adult; `measure --height`'s default).
inline constexpr double kDefaultHeight_m = 1.70;
/// The default options with the anatomical lengths scaled to a patient of this
/// height: what the scan and `sonospine measure --height` use.
CurvatureOptions curvatureOptionsForHeight(double height_m);

/// Everything measured on one volume.
struct CurvatureMeasurement {
  imaging::CoronalImage coronal;
  imaging::BoneSurface bone;
  imaging::CurveResult spinous;     ///< the spinous-process line and its curves
  imaging::CobbEstimate estimate;   ///< rotation and the vertebral-body line
  /// The reported curves: indices into estimate.body.curves (the estimate's
  /// primary and, for a double curve, secondary curve) and the spinous-line
  /// curve holding each one's apex (-1: none).
  int primary = -1, secondary = -1;
  int spinous_primary = -1, spinous_secondary = -1;
  /// The curvature keys of summary.json: spinous_process_angle_deg,
  /// estimated_deg, curve_type, secondary_* (double curves), rotation, band,
  /// line contrast, the curves' rows, and a note when something is missing.
  nlohmann::json json;
};

/// Coronal projection, bone surface, spinous-process line and Cobb estimate of a volume.
CurvatureMeasurement measureCurvature(const imaging::Volume& volume, const CurvatureOptions& options = {});

/// Writes `raw_png` (the projection with its scale bar) and `overlay_png`
/// (the same with the lines, end tangents and angles drawn on it).
void writeCurvatureImages(const CurvatureMeasurement& m, const std::filesystem::path& overlay_png,
                          const std::filesystem::path& raw_png);

/// Wall time (s) of each imaging part over the scan.
struct ImagingTimes {
  double render_s = 0;          ///< simulating the B-mode frames (the twin only)
  double detect_s = 0;          ///< the spinous-process detector
  double record_s = 0;          ///< appending the frames to scan.seq.mha
  double reconstruction_s = 0;  ///< reading the sequence back, the volume, volume.nrrd
  double measurement_s = 0;     ///< the coronal image, the curvature, its files
  double compression_s = 0;     ///< compressing scan.seq.mha (--compress-frames)
};

struct ImagingOutputs {
  std::size_t frames = 0;
  std::optional<double> spa_deg;        ///< spinous-process angle from the coronal image (primary curve)
  std::optional<double> estimated_deg;  ///< Cobb estimate of the vertebral bodies (primary curve)
  std::string curve_note;               ///< why no angle, if none
  double true_cobb_deg = 0.0;
  double true_secondary_cobb_deg = 0.0;  ///< double curves, else 0
  /// The curvature keys for summary.json (CurvatureMeasurement::json plus true_deg and secondary_true_deg).
  nlohmann::json curvature = nlohmann::json::object();
  std::filesystem::path sequence, volume, coronal, coronal_raw, curvature_json;
  /// Set when the sequence was compressed at the end (ScanImagingConfig::compress_sequence);
  /// when that failed, why (the file is then left uncompressed, as recorded).
  std::optional<io::SequenceCompression> sequence_compression;
  std::string sequence_compression_error;
};

class ScanImaging {
 public:
  /// Opens DIR/scan.seq.mha for writing; throws on a bad detector model.
  ScanImaging(const sim::Anatomy& anatomy, const std::filesystem::path& out_dir, const ScanImagingConfig& cfg);
  /// Without a simulated subject (hardware): frames only through recordFrame(),
  /// no ground truth in finish(), the anatomical lengths of a 1.70 m adult.
  ScanImaging(const std::filesystem::path& out_dir, const ScanImagingConfig& cfg);
  /// The session's image callback on the twin: simulates the frame, then recordFrame().
  std::optional<FrameObservation> onFrame(double t, const Eigen::Matrix3d& R_E, const Eigen::Vector3d& p_E,
                                          double force_N);
  /// Records a frame of the scanner's geometry (imaging::kScannerGeometry:
  /// 640 x 480 pixels at 0.125 mm, the simulator's) taken at scan time `t` with the probe at
  /// R_E, p_E (m) in the tracker frame, and detects the spinous process in it.
  /// A pose whose rotation is not orthonormal is recorded as INVALID (not reconstructed).
  std::optional<FrameObservation> recordFrame(double t, const imaging::Image8& image, const Eigen::Matrix3d& R_E,
                                              const Eigen::Vector3d& p_E, double force_N,
                                              const std::map<std::string, std::string>& fields = {});
  /// Closes the sequence, reconstructs DIR/volume.nrrd, measures the curvature
  /// (measureCurvature; the process length scaled with the subject's height)
  /// and writes DIR/coronal.png (with the overlay), DIR/coronal_raw.png and
  /// DIR/curvature.json (`curvature` of the outputs).
  /// With compress_sequence, scan.seq.mha is then compressed in place; a
  /// failure there is reported in the outputs, never thrown (the scan's
  /// results are all written by then).
  ImagingOutputs finish();
  const std::string& detectorName() const { return detector_name_; }
  const ImagingTimes& times() const { return times_; }
  /// The frame of the last onFrame() call (its image and probe pose), e.g. for live streaming.
  const imaging::TrackedFrame& lastFrame() const { return frame_; }

 private:
  ImagingOutputs reconstructAndMeasure();

  const sim::Anatomy* anatomy_;  // null: no simulator, no truth
  bool compress_sequence_ = false;
  std::filesystem::path out_;
  sim::UltrasoundSimulator simulator_;
  sim::UltrasoundWorkspace workspace_;
  std::unique_ptr<perception::SpinousDetector> detector_;
  std::string detector_name_ = "none";
  std::unique_ptr<io::SequenceFileWriter> writer_;
  imaging::TrackedFrame frame_;
  ImagingTimes times_;
};

}  // namespace sonospine::scan
