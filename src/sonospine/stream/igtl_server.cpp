#include "sonospine/stream/igtl_server.hpp"
#include "sonospine/stream/igtl_once.hpp"

#include <Eigen/Geometry>
#include <arpa/inet.h>
#include <igtlImageMessage.h>
#include <igtlTransformMessage.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cerrno>
#include <cmath>
#include <cstring>
#include <stdexcept>

namespace sonospine::stream {

namespace {

// The sender thread waits on the network in slices this long, so stop() is
// never held up by a client that does not read.
constexpr int kPollSliceMs = 50;

void toIgtl(const Eigen::Matrix4d& m, igtl::Matrix4x4& out) {
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) out[r][c] = static_cast<float>(m(r, c));
}

void stamp(igtl::MessageBase* msg, double t_s) {
  igtl::TimeStamp::Pointer ts = igtl::TimeStamp::New();
  ts->SetTime(t_s);
  msg->SetTimeStamp(ts);
}

void closeFd(int& fd) {
  if (fd >= 0) ::close(fd);
  fd = -1;
}

// A non-blocking socket listening on every IPv4 address at `port` (0: an ephemeral one).
int listenOn(int port) {
  const int fd = ::socket(AF_INET, SOCK_STREAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
  if (fd < 0) throw std::runtime_error(std::string("OpenIGTLink server: socket: ") + std::strerror(errno));
  const int one = 1;
  ::setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_ANY);
  a.sin_port = htons(static_cast<std::uint16_t>(port));
  if (::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0 || ::listen(fd, 1) != 0) {
    const std::string why = std::strerror(errno);
    ::close(fd);
    throw std::runtime_error("OpenIGTLink server: cannot listen on port " + std::to_string(port) + " (" + why + ")");
  }
  return fd;
}

int boundPort(int fd) {
  sockaddr_in a{};
  socklen_t len = sizeof a;
  if (::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len) != 0) return 0;
  return ntohs(a.sin_port);
}

}  // namespace

IgtlServer::IgtlServer(IgtlServerConfig cfg) : cfg_(std::move(cfg)) {
  if (cfg_.queue_capacity == 0) throw std::invalid_argument("igtl server: the queue needs room for one frame");
}

IgtlServer::~IgtlServer() { stop(); }

void IgtlServer::start() {
  if (running_) return;
  detail::initialiseIgtlOnce();
  listen_fd_ = listenOn(cfg_.port);
  port_ = boundPort(listen_fd_);
  running_ = true;
  thread_ = std::thread([this] { loop(); });
}

void IgtlServer::stop() {
  if (!running_.exchange(false)) return;
  cv_.notify_all();
  if (thread_.joinable()) thread_.join();
  closeFd(client_fd_);
  closeFd(listen_fd_);
  connected_ = false;
}

bool IgtlServer::publish(IgtlFrame frame) {
  std::lock_guard<std::mutex> lock(mutex_);
  ++counters_.published;
  if (!connected_) {
    ++counters_.dropped;
    return false;
  }
  bool kept = true;
  while (queue_.size() >= cfg_.queue_capacity) {
    queue_.pop_front();
    ++counters_.dropped;
    kept = false;
  }
  queue_.push_back(std::move(frame));
  cv_.notify_one();
  return kept;
}

IgtlCounters IgtlServer::counters() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return counters_;
}

bool IgtlServer::acceptClient() {
  pollfd p{listen_fd_, POLLIN, 0};
  if (::poll(&p, 1, kPollSliceMs) <= 0) return false;
  const int fd = ::accept4(listen_fd_, nullptr, nullptr, SOCK_NONBLOCK | SOCK_CLOEXEC);
  if (fd < 0) return false;
  const int one = 1;
  ::setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
  client_fd_ = fd;
  std::lock_guard<std::mutex> lock(mutex_);
  queue_.clear();
  ++counters_.clients;
  connected_ = true;
  return true;
}

IgtlServer::Sent IgtlServer::sendAll(const void* data, std::size_t n) {
  const auto* p = static_cast<const unsigned char*>(data);
  while (n > 0) {
    if (!running_) return Sent::Stopped;
    // MSG_NOSIGNAL: a client that went away is an error here, not a SIGPIPE.
    const ssize_t k = ::send(client_fd_, p, n, MSG_NOSIGNAL);
    if (k > 0) {
      p += k;
      n -= static_cast<std::size_t>(k);
    } else if (k < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) {
      pollfd pf{client_fd_, POLLOUT, 0};
      ::poll(&pf, 1, kPollSliceMs);
    } else if (k < 0 && errno == EINTR) {
      continue;
    } else {
      return Sent::Closed;
    }
  }
  return Sent::Ok;
}

void IgtlServer::loop() {
  igtl::ImageMessage::Pointer image = igtl::ImageMessage::New();
  igtl::TransformMessage::Pointer transform = igtl::TransformMessage::New();
  while (running_) {
    if (client_fd_ < 0) {
      acceptClient();
      continue;
    }
    IgtlFrame f;
    {
      std::unique_lock<std::mutex> lock(mutex_);
      cv_.wait_for(lock, std::chrono::milliseconds(100), [&] { return !queue_.empty() || !running_; });
      if (queue_.empty()) continue;
      f = std::move(queue_.front());
      queue_.pop_front();
    }
    if (f.width <= 0 || f.height <= 0 || f.pixels.size() != static_cast<std::size_t>(f.width) * static_cast<std::size_t>(f.height)) {
      continue;  // a malformed frame is not sent
    }
    image->SetDeviceName(cfg_.image_device.c_str());
    image->SetDimensions(f.width, f.height, 1);
    image->SetSpacing(static_cast<float>(f.spacing_x_mm), static_cast<float>(f.spacing_y_mm), 1.0f);
    image->SetScalarTypeToUint8();
    image->SetNumComponents(1);
    igtl::Matrix4x4 m;
    toIgtl(f.image_to_reference, m);
    image->SetMatrix(m);
    stamp(image, f.t_s);
    image->AllocateScalars();
    std::memcpy(image->GetScalarPointer(), f.pixels.data(), f.pixels.size());
    image->Pack();
    transform->SetDeviceName(cfg_.transform_device.c_str());
    toIgtl(f.probe_to_reference, m);
    transform->SetMatrix(m);
    stamp(transform, f.t_s);
    transform->Pack();
    Sent s = sendAll(image->GetPackPointer(), static_cast<std::size_t>(image->GetPackSize()));
    if (s == Sent::Ok) s = sendAll(transform->GetPackPointer(), static_cast<std::size_t>(transform->GetPackSize()));
    if (s == Sent::Stopped) break;
    if (s == Sent::Closed) {
      closeFd(client_fd_);
      std::lock_guard<std::mutex> lock(mutex_);
      connected_ = false;
      queue_.clear();
      continue;
    }
    std::lock_guard<std::mutex> lock(mutex_);
    ++counters_.sent;
  }
}

Eigen::Matrix4d imageToReference(const Eigen::Matrix3d& R_E, const Eigen::Vector3d& p_E_m, int width_px, int height_px,
                                 double spacing_x_mm, double spacing_y_mm, double centre_column) {
  Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
  const Eigen::Vector3d i = R_E.col(0), j = R_E.col(2);
  T.block<3, 1>(0, 0) = i;
  T.block<3, 1>(0, 1) = j;
  T.block<3, 1>(0, 2) = i.cross(j);
  // OpenIGTLink's IMAGE origin is the centre of the image.
  T.block<3, 1>(0, 3) = p_E_m * 1e3 + i * ((0.5 * (width_px - 1) - centre_column) * spacing_x_mm) +
                        j * (0.5 * (height_px - 1) * spacing_y_mm);
  return T;
}

Eigen::Matrix4d probeToReference(const Eigen::Matrix3d& R_E, const Eigen::Vector3d& p_E_m) {
  Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
  T.topLeftCorner<3, 3>() = R_E;
  T.block<3, 1>(0, 3) = p_E_m * 1e3;
  return T;
}

}  // namespace sonospine::stream
