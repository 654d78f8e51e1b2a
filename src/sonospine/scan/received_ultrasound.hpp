#pragma once
// Ultrasound frames received over OpenIGTLink (stream::IgtlClient, e.g. from
// a PLUS server) as the scan's image input, instead of the twin's simulated
// B-mode: each image period the newest received frame is put on the
// scanner's image grid, recorded with the received probe pose (ProbeToReference,
// mm -> m) and given to the spinous-process detector. A period without a new
// frame reports the frame as missing, so the safety supervisor's image
// watchdog sees a stream that stops.
//
// Frames of another size or spacing are resampled (bilinear) onto the
// scanner's grid (imaging::kImageWidth x kImageHeight at kPixelSpacing_mm):
// the received frame's middle column (width / 2) on the probe's centre line
// (kCentreColumn), its row 0 on the probe face, the same physical mm per
// pixel; what the received frame does not cover is black. This assumes the
// sender's image has the scanner's layout (no crop offset, depth downwards).
#include <cstdint>
#include <optional>
#include <string>

#include "sonospine/imaging/tracked_frame.hpp"
#include "sonospine/scan/scan_imaging.hpp"
#include "sonospine/scan/scan_session.hpp"
#include "sonospine/stream/igtl_client.hpp"

namespace sonospine::scan {

/// True when the frame already is on the scanner's grid (size and spacing).
bool onScannerGrid(const stream::ReceivedFrame& f);
/// The frame on the scanner's grid: its pixels unchanged when onScannerGrid, else resampled as described above.
imaging::Image8 toScannerImage(const stream::ReceivedFrame& f);

struct ReceivedUltrasoundConfig {
  /// How long one image period waits (wall time) for a frame: 0 on hardware
  /// (the control loop never waits); on the twin, whose clock is simulated,
  /// a short wait paces the simulation to the received stream.
  double frame_wait_s = 0.0;
};

struct ReceivedUltrasoundCounters {
  std::uint64_t recorded = 0;   ///< frames recorded (and detected)
  std::uint64_t resampled = 0;  ///< of which resampled onto the scanner's grid
  std::uint64_t missing = 0;    ///< image periods without a new frame
  std::uint64_t image_posed = 0;  ///< frames posed from the IMAGE matrix (no probe TRANSFORM near in time)
};

class ReceivedUltrasound {
 public:
  ReceivedUltrasound(stream::IgtlClient& client, ScanImaging& recorder, ReceivedUltrasoundConfig cfg = {});
  /// The session's image callback; the probe pose passed in (the robot's) is not used: the received one is recorded.
  std::optional<FrameObservation> onFrame(double t, double force_N);
  ImageCallback callback();
  const ReceivedUltrasoundCounters& counters() const { return counters_; }

 private:
  stream::IgtlClient& client_;
  ScanImaging& recorder_;
  const ReceivedUltrasoundConfig cfg_;
  ReceivedUltrasoundCounters counters_;
};

}  // namespace sonospine::scan
