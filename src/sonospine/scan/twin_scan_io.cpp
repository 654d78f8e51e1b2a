#include "sonospine/scan/twin_scan_io.hpp"

#include <stdexcept>

#include "sonospine/perception/back_surface.hpp"
#include "sonospine/scan/cloud_input.hpp"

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
  const Eigen::Vector3d& o = twin_.surfaceOffset();  // a displaced patient (fault injection)
  if (const sim::Anatomy* a = twin_.anatomy()) t.spine_line_x_m = a->midline(p.y() - o.y()).x() + o.x();
  // The skin normal under the probe face (force-weighted over the face in
  // contact): what "normal to the skin" means for an 80 x 15 mm probe.
  t.skin_normal_out = twin_.contact().in_contact ? twin_.contact().normal
                                                 : twin_.surface().skin(p.x() - o.x(), p.y() - o.y(), twin_.time()).normal();
  return t;
}

ScanPath planPathOnTwin(sim::Twin& twin) {
  const sim::Anatomy* anatomy = twin.anatomy();
  if (anatomy == nullptr) throw std::runtime_error("scan path: the twin has no subject");
  return planPathOnTwin(twin, pathRangeFromAnatomy(*anatomy));
}

ScanPath planPathOnTwin(sim::Twin& twin, const ScanPathConfig& range) {
  sim::DepthCameraConfig camera = twin.config().camera;
  camera.width = 424;
  camera.height = 240;
  const sim::PointCloud cloud = twin.captureDepth(camera);
  perception::BackSurfaceConfig bc;
  bc.viewpoint = cloud.camera_position;
  const perception::BackSurface surface = perception::BackSurface::fromCloud(cloud.points, bc);
  return ScanPath::fromSurface(surface, range);
}

void placeProbeAboveStart(sim::Twin& twin, const ScanPath& path, double height_m) {
  const PathStation st = path.at(0.0);
  const sim::IkResult ik = twin.placeProbeOnSkin(st.point.x(), st.point.y(), -height_m);
  if (!ik.converged) throw std::runtime_error("cannot place the probe above the start of the scan (IK did not converge)");
}

}  // namespace sonospine::scan
