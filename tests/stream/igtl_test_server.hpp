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

}  // namespace igtl_test
