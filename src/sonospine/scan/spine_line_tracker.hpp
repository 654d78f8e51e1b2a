#pragma once
// The spinous-process line ahead of the probe, from the detections behind it
// (docs/ultrasound.md, "Steering"). Each accepted detection is a world point;
// in body coordinates (v along the body, u across it) a straight line
// u = a + b v through the detections of the last window_m gives the line at
// the probe, also over the gaps between detections (lumbar interspaces, lost
// coupling). A severe curve bends the line enough that a straight one leaves
// it by millimetres over a gap (1.35 mm 20 mm ahead on a 150 mm radius), so
// the line also carries a bend u'' from a quadratic through the detections of
// the longer curve_window_m, held to a prior (ridge) where they do not show
// one. In the body's frame, not relative to the path: the path follows
// the back's surface midline, which scoliosis and the rib hump move several
// millimetres off the spine, and the probe's lateral axis turns with it.
#include <Eigen/Core>
#include <algorithm>
#include <deque>
#include <optional>

namespace sonospine::scan {

struct SpineLineTrackerConfig {
  double window_m = 0.040;            ///< detections this far (along the body) behind the farthest one form the line
  double min_span_m = 0.006;          ///< a slope needs detections spread over this much (else: their mean)
  double max_slope = 0.5;             ///< |du / dv| of the line
  double max_extrapolation_m = 0.020; ///< beyond the farthest detection the line is followed this far, then held
  double curve_window_m = 0.080;      ///< the bend is fitted over this much (0: a straight line)
  double curvature_prior_per_m = 4.0; ///< prior spread of u'' (1/m; a 58 deg curve bends its line about 1/150 mm)
  double detection_noise_m = 0.001;   ///< spread of a detection across the body (weighs the data against the prior)
  double max_curvature_per_m = 10.0;  ///< |u''| cap
};

class SpineLineTracker {
 public:
  /// `along` and `across` (unit, perpendicular): the body's axes, e.g.
  /// ScanPath::alongBody() and acrossBody().
  SpineLineTracker(const Eigen::Vector3d& along, const Eigen::Vector3d& across, const SpineLineTrackerConfig& config = {});
  const SpineLineTrackerConfig& config() const { return config_; }

  /// A detected spinous process at world point `process` (in sweep order).
  void add(const Eigen::Vector3d& process);
  /// The offset d along `axis` from `origin` that puts origin + d axis on the
  /// line across the body, with |axis . across| taken as at least 0.5;
  /// nothing before the first detection. The line is followed up to
  /// max_extrapolation_m past the farthest detection, then held.
  std::optional<double> offsetAt(const Eigen::Vector3d& origin, const Eigen::Vector3d& axis) const;
  int size() const { return static_cast<int>(points_.size()); }

 private:
  struct Point {
    double v, u;
  };
  void fit();
  void fitBend();
  double keptWindow() const { return std::max(config_.window_m, config_.curve_window_m); }

  Eigen::Vector3d along_, across_;
  SpineLineTrackerConfig config_;
  std::deque<Point> points_;
  double v_newest_ = 0.0;                             // the largest v seen
  double v_mean_ = 0.0, u_mean_ = 0.0, slope_ = 0.0;  // the line: u = u_mean + slope (v - v_mean) + the bend
  double bend_ = 0.0;                                 // u'' (1/m)
  double d2_mean_ = 0.0, d3_over_d2_ = 0.0;           // moments of d = v - v_mean over the line's window, for the bend's zero mean and slope there
};

}  // namespace sonospine::scan
