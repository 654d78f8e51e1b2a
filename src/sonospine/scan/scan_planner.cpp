#include "sonospine/scan/scan_planner.hpp"

#include <algorithm>

#include "sonospine/sim/ik.hpp"

namespace sonospine::scan {

double defaultForceN(double bmi, bool phantom) {
  if (phantom) return 15.0;
  if (bmi < 18.5) return 7.0;
  if (bmi >= 30.0) return 15.0;
  return 10.0;
}

ScanPlanner::ScanPlanner(ScanPath path, const SweepConfig& cfg) : path_(std::move(path)), cfg_(cfg) {}

double ScanPlanner::progress(double t_s) const {
  return std::clamp(t_s / sweepDuration_s(), 0.0, 1.0);
}

control::TaskReferences ScanPlanner::sweepReference(double t_s, double lateral_offset_m) const {
  const double s = cfg_.speed_m_per_s * std::clamp(t_s, 0.0, sweepDuration_s());
  const PathStation st = path_.at(s);
  control::TaskReferences r;
  r.R = sim::probeOrientationOnSkin(st.normal_out, st.tangent);
  r.p = st.point + lateral_offset_m * r.R.col(0);
  const bool moving = t_s >= 0.0 && t_s < sweepDuration_s();
  r.pd = moving ? Eigen::Vector3d(cfg_.speed_m_per_s * st.tangent) : Eigen::Vector3d::Zero();
  r.force_N = cfg_.force_N;
  return r;
}

control::TaskReferences ScanPlanner::approachReference(double hover_m) const {
  const PathStation st = path_.at(0.0);
  control::TaskReferences r;
  r.R = sim::probeOrientationOnSkin(st.normal_out, st.tangent);
  r.p = st.point + hover_m * st.normal_out;
  r.force_N = 0.0;
  return r;
}

}  // namespace sonospine::scan
