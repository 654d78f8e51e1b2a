#pragma once
// IgtlServer: live OpenIGTLink (protocol 2) output of a scan, for 3D Slicer,
// PLUS clients or any OpenIGTLink receiver. Per published frame, to the
// connected client:
//
//   IMAGE      device "Image": the B-mode frame (uint8, width x height x 1),
//              its pixel spacing (mm) and ImageToReference: the matrix's
//              columns are the unit directions of the image's i (columns), j
//              (rows) and k (normal) axes in the reference frame, its
//              translation the centre of the image in mm (OpenIGTLink's
//              convention for IMAGE origins).
//   TRANSFORM  device "ProbeToReference": the probe frame E in the reference
//              frame (the robot base I), translation in mm.
//
// publish() never blocks: frames go into a bounded queue that one sender
// thread drains; when the queue is full (a slow or stalled client) the oldest
// frame is dropped and counted. One client at a time; a client that goes
// away is closed and the server waits for the next. The sender never blocks
// on the network for more than a 50 ms slice, so stop() returns promptly even
// while a client holds its connection open without reading.
#include <Eigen/Core>
#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "sonospine/imaging/bmode_geometry.hpp"

namespace sonospine::stream {

/// One frame to serve; size and spacing default to the scanner's frames (imaging::kScannerGeometry).
struct IgtlFrame {
  double t_s = 0.0;  ///< time stamp (s, the scan clock)
  int width = imaging::kScannerGeometry.width_px, height = imaging::kScannerGeometry.height_px;
  std::vector<std::uint8_t> pixels;  ///< row-major, width x height
  double spacing_x_mm = imaging::kScannerGeometry.pixel_mm, spacing_y_mm = imaging::kScannerGeometry.pixel_mm;
  Eigen::Matrix4d image_to_reference = Eigen::Matrix4d::Identity();  ///< unit axes, translation = image centre (mm)
  Eigen::Matrix4d probe_to_reference = Eigen::Matrix4d::Identity();  ///< translation in mm
};

struct IgtlServerConfig {
  int port = 18944;              ///< 0: an ephemeral port (see port())
  std::size_t queue_capacity = 4;
  std::string image_device = "Image";
  std::string transform_device = "ProbeToReference";
};

struct IgtlCounters {
  std::uint64_t published = 0;
  std::uint64_t sent = 0;       ///< frames sent (IMAGE and TRANSFORM) to a client
  std::uint64_t dropped = 0;    ///< frames dropped: queue full, or no client connected
  std::uint64_t clients = 0;    ///< clients accepted so far
};

class IgtlServer {
 public:
  explicit IgtlServer(IgtlServerConfig cfg = {});
  ~IgtlServer();
  IgtlServer(const IgtlServer&) = delete;
  IgtlServer& operator=(const IgtlServer&) = delete;

  /// Binds the port and starts the sender thread. Throws std::runtime_error.
  void start();
  void stop();
  int port() const { return port_; }
  /// Queues a frame; returns false when it (or an older one) had to be dropped. Never blocks on the network.
  bool publish(IgtlFrame frame);
  bool clientConnected() const { return connected_.load(); }
  IgtlCounters counters() const;

 private:
  enum class Sent { Ok, Closed, Stopped };
  void loop();
  bool acceptClient();
  Sent sendAll(const void* data, std::size_t n);

  IgtlServerConfig cfg_;
  int port_ = 0;
  std::thread thread_;
  std::atomic<bool> running_{false};
  std::atomic<bool> connected_{false};
  int listen_fd_ = -1;  ///< owned by the sender thread while it runs
  int client_fd_ = -1;
  mutable std::mutex mutex_;
  std::condition_variable cv_;
  std::deque<IgtlFrame> queue_;
  IgtlCounters counters_;
};

/// The ImageToReference matrix of a frame from the probe pose, as the scan
/// uses it: image i along x_E, j (depth) along z_E, row 0 on the probe face
/// with column `centre_column` on the probe's centre line; R_E and p_E (m)
/// in the reference frame.
Eigen::Matrix4d imageToReference(const Eigen::Matrix3d& R_E, const Eigen::Vector3d& p_E_m, int width_px, int height_px,
                                 double spacing_x_mm, double spacing_y_mm, double centre_column);
Eigen::Matrix4d probeToReference(const Eigen::Matrix3d& R_E, const Eigen::Vector3d& p_E_m);

}  // namespace sonospine::stream
