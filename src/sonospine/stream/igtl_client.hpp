#pragma once
// IgtlClient: ultrasound frames from an OpenIGTLink (protocol 2) server, such
// as PLUS's PlusServer, instead of the simulator. One receiver thread
// connects to HOST:PORT and reads messages: the 58-byte header, then the body,
// unpacked by OpenIGTLink with its CRC check.
//
//   IMAGE      device `image_device` (PLUS: "Image_Reference"): uint8, one
//              component, a 2D frame (width x height x 1). The newest one is
//              kept with its size, spacing (mm), ImageToReference matrix and
//              time stamp. Other pixel types, volumes and sub-volumes are
//              rejected (counted, lastError() says why); other devices skipped.
//   TRANSFORM  the newest of every device is kept; the probe device
//              (`probe_device`, PLUS: "ProbeToReference", translation in mm)
//              also in a short history, to pose each image by time stamp.
//   others     skipped (body read and discarded), counted.
//
// Header version 1 (OpenIGTLink protocol 2) and 2 (OpenIGTLink 3: the
// extended header and meta data around the content are checked and dropped)
// are read. A message whose header or body does not make sense (a body too short for
// its content, a failed CRC, an absurd size) is counted as bad and dropped;
// where the stream cannot be resynchronised (absurd body size) the
// connection is closed. A lost connection is reported by state() and
// counters(); with `reconnect` the thread connects again. Nothing here blocks
// the caller: takeFrame() only copies under a mutex.
#include <Eigen/Core>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <map>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

namespace sonospine::stream {

struct IgtlClientConfig {
  std::string host = "127.0.0.1";
  int port = 18944;                            ///< OpenIGTLink's (and PlusServer's) default
  std::string image_device = "Image_Reference";   ///< PLUS: image "Image" in frame "Reference"
  std::string probe_device = "ProbeToReference";  ///< the probe pose, translation in mm
  bool reconnect = true;                       ///< connect again after a lost connection
  double reconnect_interval_s = 0.5;
  double connect_timeout_s = 2.0;
  std::size_t probe_history = 64;              ///< probe transforms kept for matching time stamps
  /// The probe transform nearest in time to an image poses it when within
  /// this of the image's time stamp; otherwise the image's own matrix does.
  double max_pose_offset_s = 0.2;
  /// A new image waits this long (wall time) at most for a probe transform
  /// with a time stamp at or after its own (senders send IMAGE first).
  double pose_wait_s = 0.05;
  std::size_t max_body_bytes = std::size_t{64} << 20;  ///< larger bodies: bad, the connection is closed
};

enum class IgtlLinkState { Connecting, Connected, Lost, Stopped };
const char* linkStateName(IgtlLinkState s);

enum class PoseSource { Transform, ImageMatrix };

struct ReceivedTransform {
  double t_s = 0.0;                                   ///< the sender's time stamp
  Eigen::Matrix4d matrix = Eigen::Matrix4d::Identity();  ///< translation in mm
};

struct ReceivedFrame {
  std::uint64_t index = 0;  ///< 1, 2, ...: the accepted images in order of arrival
  std::string device;
  double t_s = 0.0;         ///< the sender's time stamp
  int width = 0, height = 0;
  std::vector<std::uint8_t> pixels;  ///< row-major, width x height
  double spacing_x_mm = 0.0, spacing_y_mm = 0.0;
  Eigen::Matrix4d image_to_reference = Eigen::Matrix4d::Identity();  ///< unit axes, translation = image centre (mm)
  Eigen::Matrix4d probe_to_reference = Eigen::Matrix4d::Identity();  ///< translation in mm
  PoseSource pose_source = PoseSource::ImageMatrix;
  double pose_offset_s = 0.0;  ///< the probe transform's time stamp minus the image's (0 from the image matrix)
};

struct IgtlClientCounters {
  std::uint64_t messages = 0;     ///< headers read
  std::uint64_t images = 0;       ///< accepted IMAGE messages of the image device
  std::uint64_t transforms = 0;   ///< accepted TRANSFORM messages (any device)
  std::uint64_t taken = 0;        ///< frames handed out by takeFrame()
  std::uint64_t dropped = 0;      ///< accepted images replaced by a newer one before being taken
  std::uint64_t bad = 0;          ///< malformed, short or CRC-broken messages
  std::uint64_t rejected = 0;     ///< images of an unsupported kind (pixel type, components, volume)
  std::uint64_t skipped = 0;      ///< other message types and devices
  std::uint64_t connections = 0;  ///< successful connects
  std::uint64_t disconnects = 0;  ///< connections lost (closed by the server, errors)
};

class IgtlClient {
 public:
  explicit IgtlClient(IgtlClientConfig cfg = {});
  ~IgtlClient();
  IgtlClient(const IgtlClient&) = delete;
  IgtlClient& operator=(const IgtlClient&) = delete;

  /// Starts the receiver thread, which connects (network errors are states, not exceptions).
  void start();
  void stop();
  const IgtlClientConfig& config() const { return cfg_; }

  /// The newest frame not taken before, posed by the probe transform nearest
  /// in time (or the image matrix); nothing when there is none (yet). Never blocks.
  std::optional<ReceivedFrame> takeFrame();
  /// takeFrame(), waiting up to `timeout_s` for a frame (pacing a simulated clock; not for a real-time loop).
  std::optional<ReceivedFrame> waitFrame(double timeout_s);
  /// Waits up to `timeout_s` for the connection; true when connected.
  bool waitConnected(double timeout_s) const;
  std::optional<ReceivedTransform> latestTransform(const std::string& device) const;
  IgtlLinkState state() const;
  IgtlClientCounters counters() const;
  /// The last problem seen (connect failure, lost connection, bad or rejected message); empty if none.
  std::string lastError() const;

 private:
  using Clock = std::chrono::steady_clock;
  struct Pending {
    ReceivedFrame frame;
    Clock::time_point arrival;
  };
  enum class Read { Ok, Closed, Stopped };

  void loop();
  bool connectOnce();
  void closeSocket();
  Read readFully(void* data, std::size_t n);
  Read skipBytes(std::size_t n);
  /// Reads and handles one message; false when the connection is to be closed.
  bool handleMessage();
  void acceptImage(ReceivedFrame f);
  void acceptTransform(const std::string& device, const ReceivedTransform& t);
  void countBad(const std::string& why);
  void countRejected(const std::string& why);
  void setError(const std::string& why);
  std::optional<ReceivedFrame> takeFrameLocked(Clock::time_point now);
  void setPose(ReceivedFrame& f) const;

  const IgtlClientConfig cfg_;
  std::thread thread_;
  std::atomic<bool> running_{false};
  int fd_ = -1;  // owned by the receiver thread

  mutable std::mutex mutex_;
  mutable std::condition_variable changed_;
  IgtlLinkState state_ = IgtlLinkState::Stopped;
  std::optional<Pending> newest_;  // the newest accepted image
  std::uint64_t taken_index_ = 0;  // index of the last frame handed out
  std::deque<ReceivedTransform> probe_history_;
  std::map<std::string, ReceivedTransform> latest_transforms_;
  IgtlClientCounters counters_;
  std::string last_error_;
};

/// igtl://HOST[:PORT][?image=DEVICE&transform=DEVICE] -> the client's
/// settings over `defaults` (port 18944, PLUS's device names). Throws
/// std::invalid_argument naming what is wrong.
IgtlClientConfig parseIgtlUrl(const std::string& url, IgtlClientConfig defaults = {});

/// ProbeToReference (mm) from an IMAGE's ImageToReference, inverting
/// stream::imageToReference: i = x_E, j = z_E (depth), row 0 on the probe
/// face, column `centre_column` on the probe's centre line.
Eigen::Matrix4d probeToReferenceFromImage(const Eigen::Matrix4d& image_to_reference, int width_px, int height_px,
                                          double spacing_x_mm, double spacing_y_mm, double centre_column);

}  // namespace sonospine::stream
