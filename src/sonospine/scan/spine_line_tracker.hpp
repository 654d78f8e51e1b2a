#pragma once
// Where the spinous process is, from the detections behind the probe
// (docs/ultrasound.md, "Steering"): the detected processes as points in the
// world, averaged with weights that decay with the path length travelled
// since each was seen. Over a gap between detections (a lumbar interspace,
// lost coupling) the estimate stays where the spine was last seen, in the
// world: a lateral offset held relative to the back's surface midline would
// drift with the difference between that midline and the spine, which
// scoliosis and the rib hump make several millimetres.
#include <Eigen/Core>
#include <optional>

namespace sonospine::scan {

struct SpineLineTrackerConfig {
  double decay_m = 0.004;  ///< weight exp(-distance / decay_m) along the path
};

class SpineLineTracker {
 public:
  explicit SpineLineTracker(const SpineLineTrackerConfig& config = {});
  const SpineLineTrackerConfig& config() const { return config_; }

  /// A detected spinous process at world point `process` with the probe at
  /// path position s_m (non-decreasing over calls).
  void add(double s_m, const Eigen::Vector3d& process);
  /// The estimate; nothing before the first detection.
  std::optional<Eigen::Vector3d> process() const;

 private:
  SpineLineTrackerConfig config_;
  double s_last_ = 0.0, weight_ = 0.0;
  Eigen::Vector3d sum_ = Eigen::Vector3d::Zero();
};

/// The offset d along `across` from `origin` at which the point origin + d
/// across is level with `process` across the body: (process - origin) . b /
/// (across . b) for b = across_body, with |across . b| taken as at least 0.5.
/// The probe's lateral axis turns with the path, so the plain projection
/// (process - origin) . across of a process seen some way back would pick up
/// the distance along the body.
double offsetLevelWith(const Eigen::Vector3d& process, const Eigen::Vector3d& origin, const Eigen::Vector3d& across,
                       const Eigen::Vector3d& across_body);

}  // namespace sonospine::scan
