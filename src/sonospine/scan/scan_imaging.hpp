#pragma once
// The imaging side of a scan on the twin: every frame is simulated from the
// probe pose and force, the spinous process detected (steering the probe),
// and the tracked frame appended to the crash-safe sequence file; at the end
// the frames are reconstructed into a volume, projected to a coronal image
// and the curve measured.
#include <filesystem>
#include <memory>
#include <optional>
#include <string>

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
};

struct ImagingOutputs {
  std::size_t frames = 0;
  std::optional<double> spa_deg;        ///< spinous-process angle from the coronal image
  std::string curve_note;               ///< why no angle, if none
  double true_cobb_deg = 0.0;
  std::filesystem::path sequence, volume, coronal;
  double reconstruction_s = 0.0;
};

class ScanImaging {
 public:
  /// Opens DIR/scan.seq.mha for writing; throws on a bad detector model.
  ScanImaging(const sim::Anatomy& anatomy, const std::filesystem::path& out_dir, const ScanImagingConfig& cfg);
  /// The session's image callback.
  std::optional<FrameObservation> onFrame(double t, const Eigen::Matrix3d& R_E, const Eigen::Vector3d& p_E,
                                          double force_N);
  /// Closes the sequence, reconstructs DIR/volume.nrrd, writes DIR/coronal.png and measures the curve.
  ImagingOutputs finish();
  const std::string& detectorName() const { return detector_name_; }

 private:
  const sim::Anatomy& anatomy_;
  std::filesystem::path out_;
  sim::UltrasoundSimulator simulator_;
  sim::UltrasoundWorkspace workspace_;
  std::unique_ptr<perception::SpinousDetector> detector_;
  std::string detector_name_ = "none";
  std::unique_ptr<io::SequenceFileWriter> writer_;
  imaging::TrackedFrame frame_;
};

}  // namespace sonospine::scan
