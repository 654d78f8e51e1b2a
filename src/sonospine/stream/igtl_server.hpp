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
// thread drains. Up to max_clients clients are served independently: each
// frame is packed once and queued for every client, each client's queue is
// bounded (queue_capacity frames; when full the oldest frame not yet begun is
// dropped and counted), and the sender writes to a socket only when it takes
// data (non-blocking sockets, one poll over all of them). A client that does
// not read therefore loses frames, never delays another; one that has taken
// no byte for stall_timeout_s while frames wait is closed. Clients that go
// away are closed; connections beyond max_clients are refused (closed at
// once). The sender waits on the network at most a 50 ms slice, so stop()
// returns promptly even while clients hold their connections open without reading.
#include <Eigen/Core>
#include <atomic>
#include <chrono>
#include <cstdint>
#include <deque>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "sonospine/imaging/bmode_geometry.hpp"

namespace igtl {
class ImageMessage;
class TransformMessage;
}  // namespace igtl

namespace sonospine::stream {

/// One frame to serve; size and spacing default to the scanner's frames (imaging::kScannerGeometry).
/// OpenIGTLink's coordinates are RAS (3D Slicer's world). This project writes
/// the tracker frame's coordinates to files declared LPS (sequence files and
/// volumes, as PLUS and ITK read them), so a message carries
/// rasFromLps() * (tracker pose): x and y negated, a rotation by 180 degrees
/// about z (docs/hardware.md, "Coordinates in 3D Slicer").
inline Eigen::Matrix4d rasFromLps() { return Eigen::Vector4d(-1.0, -1.0, 1.0, 1.0).asDiagonal(); }

struct IgtlFrame {
  double t_s = 0.0;  ///< time stamp (s, the scan clock)
  int width = imaging::kScannerGeometry.width_px, height = imaging::kScannerGeometry.height_px;
  std::vector<std::uint8_t> pixels;  ///< row-major, width x height
  double spacing_x_mm = imaging::kScannerGeometry.pixel_mm, spacing_y_mm = imaging::kScannerGeometry.pixel_mm;
  /// In the receiver's frame (RAS for 3D Slicer): unit axes, translation = image centre (mm).
  Eigen::Matrix4d image_to_reference = Eigen::Matrix4d::Identity();
  Eigen::Matrix4d probe_to_reference = Eigen::Matrix4d::Identity();  ///< translation in mm
};

struct IgtlServerConfig {
  int port = 18944;              ///< 0: an ephemeral port (see port())
  /// IPv4 address to listen on: this machine only by default; "0.0.0.0" for
  /// every interface (3D Slicer on another computer).
  std::string bind_address = "127.0.0.1";
  std::size_t queue_capacity = 4;   ///< frames waiting, for the publisher and for each client
  std::size_t max_clients = 8;
  double stall_timeout_s = 10.0;    ///< a client that takes no data this long while frames wait is closed
  std::string image_device = "Image";
  std::string transform_device = "ProbeToReference";
};

struct IgtlCounters {
  std::uint64_t published = 0;
  std::uint64_t sent = 0;       ///< frames sent (IMAGE and TRANSFORM), counted once per client that received one
  std::uint64_t dropped = 0;    ///< frames dropped: no client connected, or a queue full (once per client)
  std::uint64_t clients = 0;    ///< clients accepted so far
  std::uint64_t stalled = 0;    ///< clients closed for not reading within stall_timeout_s
  std::uint64_t refused = 0;    ///< connections closed at once: max_clients already served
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
  bool clientConnected() const { return client_count_.load() > 0; }
  std::size_t clientCount() const { return client_count_.load(); }
  IgtlCounters counters() const;

 private:
  using Packed = std::shared_ptr<const std::vector<std::uint8_t>>;  ///< one frame's IMAGE and TRANSFORM, packed
  struct Client {
    int fd = -1;
    std::deque<Packed> queue;
    std::size_t offset = 0;  ///< bytes of queue.front() already sent
    std::chrono::steady_clock::time_point progress;  ///< last byte taken, or the connection
  };
  void loop();
  void acceptClients();
  void distribute(std::deque<IgtlFrame> frames, igtl::ImageMessage* image, igtl::TransformMessage* transform);
  void enqueue(Client& c, const Packed& p);
  bool flush(Client& c);
  bool drainIncoming(Client& c);
  void closeStalledAndGone(std::vector<bool>& gone);
  void wake();

  IgtlServerConfig cfg_;
  int port_ = 0;
  std::thread thread_;
  std::atomic<bool> running_{false};
  std::atomic<std::size_t> client_count_{0};
  int listen_fd_ = -1;  ///< owned by the sender thread while it runs
  int wake_fd_ = -1;    ///< eventfd: publish() and stop() wake the sender
  std::vector<Client> clients_;  ///< the sender thread's
  mutable std::mutex mutex_;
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
