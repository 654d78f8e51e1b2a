#pragma once
// A minimal OpenIGTLink sender for the client tests, written only with the
// library's API (igtl::ServerSocket, igtl::ImageMessage, igtl::TransformMessage),
// independent of sonospine's IgtlServer.
#include <igtlImageMessage.h>
#include <igtlServerSocket.h>
#include <igtlTransformMessage.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <atomic>
#include <chrono>
#include <functional>
#include <thread>
#include <csignal>
#include <cstdint>
#include <cstring>
#include <stdexcept>
#include <string>
#include <vector>

namespace igtl_test {

inline void toIgtl(const Eigen::Matrix4d& m, igtl::Matrix4x4& out) {
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) out[r][c] = static_cast<float>(m(r, c));
}

inline void stamp(igtl::MessageBase* msg, double t_s) {
  igtl::TimeStamp::Pointer ts = igtl::TimeStamp::New();
  ts->SetTime(t_s);
  msg->SetTimeStamp(ts);
}

/// A TCP port on the loopback that was free a moment ago.
inline int freePort() {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  ::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a);
  socklen_t n = sizeof a;
  ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &n);
  ::close(fd);
  return ntohs(a.sin_port);
}

/// A packed IMAGE: width x height x 1, `scalar_type` (igtl::ImageMessage::TYPE_*), pixels copied as bytes.
inline igtl::ImageMessage::Pointer imageMessage(const std::string& device, int width, int height, const std::vector<std::uint8_t>& bytes,
                                                double spacing_x_mm, double spacing_y_mm, const Eigen::Matrix4d& image_to_reference,
                                                double t_s, int scalar_type = igtl::ImageMessage::TYPE_UINT8) {
  igtl::ImageMessage::Pointer msg = igtl::ImageMessage::New();
  msg->SetDeviceName(device.c_str());
  msg->SetDimensions(width, height, 1);
  msg->SetSpacing(static_cast<float>(spacing_x_mm), static_cast<float>(spacing_y_mm), 1.0f);
  msg->SetScalarType(scalar_type);
  msg->SetNumComponents(1);
  igtl::Matrix4x4 m;
  toIgtl(image_to_reference, m);
  msg->SetMatrix(m);
  stamp(msg, t_s);
  msg->AllocateScalars();
  std::memcpy(msg->GetScalarPointer(), bytes.data(), std::min<std::size_t>(bytes.size(), static_cast<std::size_t>(msg->GetImageSize())));
  msg->Pack();
  return msg;
}

inline igtl::TransformMessage::Pointer transformMessage(const std::string& device, const Eigen::Matrix4d& matrix, double t_s) {
  igtl::TransformMessage::Pointer msg = igtl::TransformMessage::New();
  msg->SetDeviceName(device.c_str());
  igtl::Matrix4x4 m;
  toIgtl(matrix, m);
  msg->SetMatrix(m);
  stamp(msg, t_s);
  msg->Pack();
  return msg;
}

/// Listens on `port` (0: ephemeral); one client at a time.
class TestServer {
 public:
  explicit TestServer(int port = 0) : server_(igtl::ServerSocket::New()) {
    std::signal(SIGPIPE, SIG_IGN);  // a client that went away must not end the test
    if (server_->CreateServer(port) < 0) throw std::runtime_error("test server: cannot listen on " + std::to_string(port));
    port_ = server_->GetServerPort();
  }
  ~TestServer() {
    dropClient();
    server_->CloseSocket();
  }
  int port() const { return port_; }
  bool accept(unsigned long timeout_ms = 5000) {
    client_ = server_->WaitForConnection(timeout_ms);
    return client_.IsNotNull();
  }
  bool sendRaw(const void* data, std::size_t n) {
    return client_.IsNotNull() && client_->Send(data, static_cast<int>(n)) != 0;
  }
  bool send(igtl::MessageBase* msg) { return sendRaw(msg->GetPackPointer(), static_cast<std::size_t>(msg->GetPackSize())); }
  void dropClient() {
    if (client_.IsNotNull()) client_->CloseSocket();
    client_ = nullptr;
  }

 private:
  igtl::ServerSocket::Pointer server_;
  igtl::ClientSocket::Pointer client_;
  int port_ = 0;
};

// ---- a stream of numbered frames for the end-to-end tests -------------------

constexpr int kW = 640, kH = 480;

/// Frame n: its number in the first two pixels, a pattern that changes with n elsewhere.
inline std::vector<std::uint8_t> servedPixels(int n) {
  std::vector<std::uint8_t> px(kW * kH);
  for (std::size_t i = 0; i < px.size(); ++i) px[i] = static_cast<std::uint8_t>((i % kW + 3 * (i / kW) + 5 * static_cast<std::size_t>(n)) % 251);
  px[0] = static_cast<std::uint8_t>(n & 0xff);
  px[1] = static_cast<std::uint8_t>(n >> 8);
  return px;
}

inline int frameNumber(const std::vector<std::uint8_t>& px) { return px[0] | (px[1] << 8); }

/// Probe down (z_E = -z), moving along +y by 0.5 mm a frame, tilted a little (mm).
inline Eigen::Matrix4d servedPose(int n) {
  Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
  const Eigen::Matrix3d down = Eigen::Vector3d(1.0, -1.0, -1.0).asDiagonal();
  T.topLeftCorner<3, 3>() = Eigen::AngleAxisd(0.05 + 0.001 * n, Eigen::Vector3d::UnitY()).toRotationMatrix() * down;
  T.topRightCorner<3, 1>() = Eigen::Vector3d(400.0, -150.0 + 0.5 * n, 110.0);
  return T;
}

inline double servedTime(int n) { return 5000.0 + 0.05 * n; }

/// Sends frame pairs (IMAGE Image_Reference, TRANSFORM ProbeToReference) every 50 ms
/// until stopped, or until `stop_after` says so (then it disconnects).
class Sender {
 public:
  explicit Sender(std::function<bool()> stop_after = {}) : stop_after_(std::move(stop_after)) {
    thread_ = std::thread([this] { run(); });
  }
  ~Sender() {
    stop_ = true;
    thread_.join();
  }
  int port() const { return server_.port(); }
  int sent() const { return sent_; }
  bool stoppedEarly() const { return stopped_early_; }

 private:
  void run() {
    while (!stop_ && !server_.accept(100)) {
    }
    for (int n = 1; !stop_ && n < 60000; ++n) {
      if (stop_after_ && stop_after_()) {
        stopped_early_ = true;
        server_.dropClient();
        return;
      }
      auto image = igtl_test::imageMessage("Image_Reference", kW, kH, servedPixels(n), 0.125, 0.125, Eigen::Matrix4d::Identity(), servedTime(n));
      auto probe = igtl_test::transformMessage("ProbeToReference", servedPose(n), servedTime(n));
      if (!server_.send(image) || !server_.send(probe)) return;
      sent_ = n;
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
  }
  igtl_test::TestServer server_;
  std::function<bool()> stop_after_;
  std::thread thread_;
  std::atomic<bool> stop_{false}, stopped_early_{false};
  std::atomic<int> sent_{0};
};

}  // namespace igtl_test
