#pragma once
// The sweep path over the back, found from the back surface: for stations
// from the waist to the neck, the midline groove of the back (the skin over
// the spinous processes: the deepest local depression of the kernel-smoothed
// height profile, chosen over all stations at once by dynamic programming),
// with the skin point, outward normal and sweep tangent at each station.
// Immutable.
#include <Eigen/Core>
#include <vector>

#include "sonospine/perception/back_surface.hpp"

namespace sonospine::scan {

struct ScanPathConfig {
  double start_y_m = -0.22;              ///< lower end (about L5 on the twin's adult; the twin's scans start midway between L5 and S1, pathRangeFromAnatomy), world y
  double end_y_m = 0.22;                 ///< neck end (about T1), world y
  double midline_guess_x_m = 0.40;       ///< where to start looking for the midline at the waist
  /// Lateral search range around the guess: the whole back of the twin's
  /// torso (half-width 0.16 m) but a margin. The spine of an 80 deg curve
  /// (the schema's largest) runs up to 0.12 m from its waist end.
  double search_halfwidth_m = 0.13;
  /// Largest lateral slope of the midline (m per m along y) the search follows:
  /// the spinous line of an 80 deg curve leans by up to 0.85 (40 deg).
  double max_midline_slope = 1.2;
  /// Only the top of the back is searched: points more than this below the
  /// highest point of their slice (the flanks, where the torso falls off to
  /// the table) cannot be the midline groove, however concave they are.
  double crest_band_m = 0.025;
  double station_spacing_m = 0.004;
  double smoothing_window_m = 0.02;      ///< moving average of the midline along y
  double normal_radius_m = 0.02;         ///< neighbourhood of the smoothed normal
};

struct PathStation {
  double s_m = 0.0;                  ///< arc length from the start
  Eigen::Vector3d point = Eigen::Vector3d::Zero();       ///< skin point on the midline
  Eigen::Vector3d normal_out = Eigen::Vector3d::UnitZ(); ///< outward skin normal
  Eigen::Vector3d tangent = Eigen::Vector3d::UnitY();    ///< unit sweep direction, in the tangent plane
};

class ScanPath {
 public:
  /// Finds the midline path on the surface; throws std::runtime_error when
  /// the surface does not cover the requested range.
  static ScanPath fromSurface(const perception::BackSurface& surface, const ScanPathConfig& cfg = {});
  /// A path through given stations (points and normals), e.g. from a file or a test.
  static ScanPath fromStations(std::vector<Eigen::Vector3d> points, std::vector<Eigen::Vector3d> normals);

  double length_m() const { return stations_.back().s_m; }
  const std::vector<PathStation>& stations() const { return stations_; }
  /// Linearly interpolated station at arc length s (clamped to the path).
  PathStation at(double s_m) const;
  /// Unit vector along the body: from the first to the last station.
  Eigen::Vector3d alongBody() const;
  /// Unit vector across the body: perpendicular to alongBody() and to the
  /// stations' mean outward normal.
  Eigen::Vector3d acrossBody() const;

 private:
  std::vector<PathStation> stations_;
};


}  // namespace sonospine::scan
