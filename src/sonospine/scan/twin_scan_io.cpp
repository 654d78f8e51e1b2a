#include "sonospine/scan/twin_scan_io.hpp"

namespace sonospine::scan {

std::optional<ForceSample> TwinScanIo::takeForceSample() {
  sim::FtSample s;
  if (!twin_.takeFtSample(s)) return std::nullopt;
  ForceSample f;
  f.arrival_s = s.arrival_s;
  // The sensor's bias is not known to the controller: only the tool's weight
  // is removed here; the session tares the remaining offset in free space.
  f.force_N = sim::contactForceEstimate_N(s.wrench, twin_.sensorRotation(), twin_.toolLoad());
  f.valid = s.wrench.allFinite();
  return f;
}

void TwinScanIo::setMode(control::ActuationMode mode) {
  twin_.setMode(mode == control::ActuationMode::Torque ? sim::ActuationMode::Torque : sim::ActuationMode::Velocity);
}

std::optional<TruthSample> TwinScanIo::truth() const {
  TruthSample t;
  t.contact_force_N = twin_.contact().force_along_minus_zE_N;
  Eigen::Matrix3d R;
  Eigen::Vector3d p;
  twin_.probePose(R, p);
  if (const sim::Anatomy* a = twin_.anatomy()) t.spine_line_x_m = a->midline(p.y()).x();
  // The skin normal under the probe face (force-weighted over the face in
  // contact): what "normal to the skin" means for an 80 x 15 mm probe.
  t.skin_normal_out = twin_.contact().in_contact ? twin_.contact().normal
                                                 : twin_.surface().skin(p.x(), p.y(), twin_.time()).normal();
  return t;
}

}  // namespace sonospine::scan
