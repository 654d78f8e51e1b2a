#pragma once
// Spinous-process detection in transverse B-mode frames (DESIGN section 6;
// method, training and figures: docs/ultrasound.md).
//
//   HeatmapDetector net(defaultDetectorModelPath());   // ONNX through OpenCV DNN
//   ClassicalDetector classical;                       // bone echo + shadow baseline
//   SpinousDetection d = net.detect(image);            // image: 640x480 CV_8UC1
//   if (d.detected) steer_x(d.lateral_offset_mm);      // else hold the last estimate
//
// The lateral offset is measured from the probe centre line (column 320),
// positive towards +x_E, in millimetres (0.125 mm per pixel): the frames have
// the scanner's geometry (imaging::kScannerGeometry) unless the options say otherwise.
#include <opencv2/core.hpp>
#include <opencv2/dnn.hpp>

#include <filesystem>
#include <limits>
#include <stdexcept>
#include <string>
#include <vector>

#include "sonospine/imaging/bmode_geometry.hpp"

namespace sonospine::perception {

/// A model file that cannot be used, or an image the detector cannot take.
/// what() is one line: "FILE: reason" (or "image: reason").
class DetectorError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct SpinousDetection {
  static constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
  bool detected = false;           ///< confidence >= the detector's threshold
  double u = kNaN, v = kNaN;       ///< pixel of the spinous-process echo (sub-pixel), also when not detected
  double lateral_offset_mm = kNaN; ///< (u - 320) * 0.125, positive towards +x_E
  double depth_mm = kNaN;          ///< v * 0.125
  double confidence = 0.0;         ///< 0..1
};

class SpinousDetector {
 public:
  virtual ~SpinousDetector() = default;
  /// Detects the spinous process in a grey frame (CV_8UC1, geometry size);
  /// throws DetectorError for another type or size.
  virtual SpinousDetection detect(const cv::Mat& image) = 0;
  virtual std::string name() const = 0;
  virtual const imaging::BModeGeometry& geometry() const = 0;
};

/// models/detector/spinous_heatmap.onnx (its settings: spinous_heatmap.json).
std::filesystem::path defaultDetectorModelPath();

struct HeatmapDetectorOptions {
  /// Detection threshold on the heatmap peak; NaN: from the settings file
  /// next to the model (<model>.json, key "threshold"), else 0.5.
  double threshold = std::numeric_limits<double>::quiet_NaN();
  imaging::BModeGeometry geometry = imaging::kScannerGeometry;  ///< of the frames the detector takes
};

/// A fully convolutional heatmap network from an ONNX file (DESIGN section 6):
/// input 1x1xHxW float (the grey frame resized with area interpolation,
/// scaled to 0..1), output 1x1xhxw heatmap covering the frame. The detection
/// is the arg-max refined to sub-cell precision (parabola through the log of
/// the 3 x 3 neighbourhood), the confidence the peak value.
/// H and W come from the model's declared input shape, or, when the model
/// leaves them free, from the settings file ("input_width", "input_height").
class HeatmapDetector final : public SpinousDetector {
 public:
  /// Throws DetectorError ("FILE: reason") for a missing or malformed model,
  /// an input that is not 1x1xHxW, an output that is not 1x1xhxw, or settings
  /// that disagree with the model.
  explicit HeatmapDetector(const std::filesystem::path& onnx, const HeatmapDetectorOptions& options = {});

  SpinousDetection detect(const cv::Mat& image) override;
  std::string name() const override { return "heatmap"; }
  const imaging::BModeGeometry& geometry() const override { return options_.geometry; }

  int inputWidth() const { return in_w_; }
  int inputHeight() const { return in_h_; }
  int heatmapWidth() const { return out_w_; }
  int heatmapHeight() const { return out_h_; }
  double threshold() const { return options_.threshold; }
  /// The heatmap of the last detect() call (CV_32F, h x w).
  const cv::Mat& lastHeatmap() const { return heatmap_; }

 private:
  cv::Mat forward(const cv::Mat& image);
  /// Runs a blank frame: the output must be 1x1xhxw (sets the heatmap size); throws DetectorError.
  void checkOutputContract(const std::string& file);

  std::filesystem::path path_;
  HeatmapDetectorOptions options_;
  cv::dnn::Net net_;
  int in_w_ = 0, in_h_ = 0, out_w_ = 0, out_h_ = 0;
  cv::Mat resized_, input_, heatmap_;
};

struct ClassicalDetectorOptions {
  imaging::BModeGeometry geometry = imaging::kScannerGeometry;  ///< of the frames the detector takes
  int downsample = 4;              ///< works on the frame reduced by this factor (area)
  double min_depth_mm = 0.0;       ///< ignore echoes above this depth
  double ridge_min_grey = 140.0;   ///< brightness of a bone echo
  double contrast_min_grey = 100.0; ///< echo minus the mean 1.5..7 mm below it
  double shadow_max_grey = 35.0;   ///< mean 1.5..7 mm below the echo
  double min_width_mm = 1.5;       ///< narrowest echo segment
  double max_width_mm = 16.0;      ///< widest echo segment taken for a spinous process
  double cap_min_drop_mm = 0.5;    ///< a full cap: one end of the segment this much deeper than the summit ...
  double cap_max_drop_mm = 1.5;    ///< ... and the other this much
  // Segment score = w_cap cap + w_prominence prominence_mm + w_strength (contrast - 100)
  //                 - w_lateral |lateral_mm| - w_depth depth_mm; confidence = logistic.
  double w_cap = 1.0, w_prominence = 0.2, w_strength = 0.01, w_lateral = 0.01, w_depth = 0.03;
  double confidence_gain = 2.0, score_offset = 2.5;
  double threshold = 0.5;          ///< on the confidence
};

/// Baseline and fallback: per scan line, the top-most bright ridge with a dark
/// acoustic shadow below it; adjacent lines form echo segments; the spinous
/// process is the segment whose summit is shallowest, most prominent over its
/// neighbours and nearest the centre line. The summit is refined on the full
/// frame (peak row of the echo, parabolic).
class ClassicalDetector final : public SpinousDetector {
 public:
  explicit ClassicalDetector(const ClassicalDetectorOptions& options = {});
  SpinousDetection detect(const cv::Mat& image) override;
  std::string name() const override { return "classical"; }
  const imaging::BModeGeometry& geometry() const override { return options_.geometry; }

 private:
  ClassicalDetectorOptions options_;
};

/// Accuracy of a detector over labelled frames (docs/ultrasound.md, "Evaluation").
struct DetectionStats {
  std::string detector;
  int frames = 0;
  int visible = 0, invisible = 0;     ///< frames with / without a visible spinous process
  int detected_visible = 0;           ///< visible frames with detected = true
  int false_positives = 0;            ///< invisible frames with detected = true
  double detection_rate = 0.0;        ///< detected_visible / visible
  double false_positive_rate = 0.0;   ///< false_positives / invisible
  /// Distance between detection and truth over the detected visible frames (mm).
  double median_error_mm = std::numeric_limits<double>::quiet_NaN();
  double p95_error_mm = std::numeric_limits<double>::quiet_NaN();
  double median_lateral_error_mm = std::numeric_limits<double>::quiet_NaN();  ///< |u error| only
  double p95_lateral_error_mm = std::numeric_limits<double>::quiet_NaN();
  double mean_ms = 0.0;               ///< detect() time per frame
};

class DetectionEvaluator {
 public:
  explicit DetectionEvaluator(const imaging::BModeGeometry& geometry = imaging::kScannerGeometry)
      : geometry_(geometry) {}
  /// One frame: the truth (visible, pixel) and the detection with its time.
  /// Returns the frame's error in mm (NaN unless visible and detected).
  double add(bool visible, double u, double v, const SpinousDetection& d, double ms);
  DetectionStats stats(const std::string& detector) const;

 private:
  imaging::BModeGeometry geometry_;
  int frames_ = 0, visible_ = 0, invisible_ = 0, hits_ = 0, false_positives_ = 0;
  double ms_ = 0.0;
  std::vector<double> errors_, lateral_errors_;
};

}  // namespace sonospine::perception
