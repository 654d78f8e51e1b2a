#include "sonospine/stream/igtl_server.hpp"
#include "sonospine/stream/igtl_once.hpp"

#include <Eigen/Geometry>
#include <arpa/inet.h>
#include <igtlImageMessage.h>
#include <igtlTransformMessage.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <sys/eventfd.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cerrno>
#include <cmath>
#include <cstring>
#include <stdexcept>

namespace sonospine::stream {

namespace {

// The sender thread waits on the network in slices this long, so stop() is
// never held up by a client that does not read (and stall timeouts are checked).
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

// A non-blocking socket listening on the IPv4 `address` at `port` (0: an ephemeral one).
int listenOn(const std::string& address, int port) {
  in_addr addr{};
  if (::inet_pton(AF_INET, address.c_str(), &addr) != 1)
    throw std::runtime_error("OpenIGTLink server: '" + address + "' is not an IPv4 address (for example 127.0.0.1 or 0.0.0.0)");
  const int fd = ::socket(AF_INET, SOCK_STREAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
  if (fd < 0) throw std::runtime_error(std::string("OpenIGTLink server: socket: ") + std::strerror(errno));
  const int one = 1;
  ::setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr = addr;
  a.sin_port = htons(static_cast<std::uint16_t>(port));
  if (::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0 || ::listen(fd, 8) != 0) {
    const std::string why = std::strerror(errno);
    ::close(fd);
    throw std::runtime_error("OpenIGTLink server: cannot listen on port " + std::to_string(port) + " of " + address + " (" +
                             why + ")");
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
  if (cfg_.max_clients == 0) throw std::invalid_argument("igtl server: max_clients must be at least 1");
}

IgtlServer::~IgtlServer() { stop(); }

void IgtlServer::start() {
  if (running_) return;
  detail::initialiseIgtlOnce();
  listen_fd_ = listenOn(cfg_.bind_address, cfg_.port);
  wake_fd_ = ::eventfd(0, EFD_NONBLOCK | EFD_CLOEXEC);
  if (wake_fd_ < 0) {
    closeFd(listen_fd_);
    throw std::runtime_error(std::string("OpenIGTLink server: eventfd: ") + std::strerror(errno));
  }
  port_ = boundPort(listen_fd_);
  running_ = true;
  thread_ = std::thread([this] { loop(); });
}

void IgtlServer::stop() {
  if (!running_.exchange(false)) return;
  wake();
  if (thread_.joinable()) thread_.join();
  for (Client& c : clients_) closeFd(c.fd);
  clients_.clear();
  client_count_ = 0;
  closeFd(listen_fd_);
  closeFd(wake_fd_);
}

void IgtlServer::wake() {
  const std::uint64_t one = 1;
  if (wake_fd_ >= 0) (void)!::write(wake_fd_, &one, sizeof one);
}

bool IgtlServer::publish(IgtlFrame frame) {
  bool kept = true;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    ++counters_.published;
    if (client_count_ == 0) {
      ++counters_.dropped;
      return false;
    }
    while (queue_.size() >= cfg_.queue_capacity) {
      queue_.pop_front();
      ++counters_.dropped;
      kept = false;
    }
    queue_.push_back(std::move(frame));
  }
  wake();
  return kept;
}

IgtlCounters IgtlServer::counters() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return counters_;
}

void IgtlServer::acceptClients() {
  for (;;) {
    const int fd = ::accept4(listen_fd_, nullptr, nullptr, SOCK_NONBLOCK | SOCK_CLOEXEC);
    if (fd < 0) return;
    std::lock_guard<std::mutex> lock(mutex_);
    if (clients_.size() >= cfg_.max_clients) {
      ::close(fd);
      ++counters_.refused;
      continue;
    }
    const int one = 1;
    ::setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
    Client c;
    c.fd = fd;
    c.progress = std::chrono::steady_clock::now();
    clients_.push_back(std::move(c));
    ++counters_.clients;
    client_count_ = clients_.size();
  }
}

namespace {

// The frame's IMAGE and TRANSFORM messages, packed into one buffer (shared by every client's queue).
std::shared_ptr<const std::vector<std::uint8_t>> packFrame(const IgtlFrame& f, const IgtlServerConfig& cfg,
                                                           igtl::ImageMessage* image, igtl::TransformMessage* transform) {
  image->SetDeviceName(cfg.image_device.c_str());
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
  transform->SetDeviceName(cfg.transform_device.c_str());
  toIgtl(f.probe_to_reference, m);
  transform->SetMatrix(m);
  stamp(transform, f.t_s);
  transform->Pack();
  auto out = std::make_shared<std::vector<std::uint8_t>>();
  const auto* a = static_cast<const std::uint8_t*>(image->GetPackPointer());
  const auto* b = static_cast<const std::uint8_t*>(transform->GetPackPointer());
  out->reserve(static_cast<std::size_t>(image->GetPackSize() + transform->GetPackSize()));
  out->insert(out->end(), a, a + image->GetPackSize());
  out->insert(out->end(), b, b + transform->GetPackSize());
  return out;
}

bool wellFormed(const IgtlFrame& f) {
  return f.width > 0 && f.height > 0 && f.pixels.size() == static_cast<std::size_t>(f.width) * static_cast<std::size_t>(f.height);
}

}  // namespace

void IgtlServer::enqueue(Client& c, const Packed& p) {
  // The frame being sent (offset > 0) is never dropped: a torn message would desynchronise the client.
  const std::size_t keep = c.offset > 0 ? 1 : 0;
  while (c.queue.size() >= cfg_.queue_capacity + keep) {
    c.queue.erase(c.queue.begin() + static_cast<std::ptrdiff_t>(keep));
    std::lock_guard<std::mutex> lock(mutex_);
    ++counters_.dropped;
  }
  if (c.queue.empty()) c.progress = std::chrono::steady_clock::now();  // the stall clock starts with waiting data
  c.queue.push_back(p);
}

void IgtlServer::distribute(std::deque<IgtlFrame> frames, igtl::ImageMessage* image, igtl::TransformMessage* transform) {
  for (const IgtlFrame& f : frames) {
    if (!wellFormed(f)) continue;  // a malformed frame is not sent
    const Packed p = packFrame(f, cfg_, image, transform);
    for (Client& c : clients_) enqueue(c, p);
  }
}

bool IgtlServer::flush(Client& c) {
  while (!c.queue.empty()) {
    const std::vector<std::uint8_t>& buf = *c.queue.front();
    // MSG_NOSIGNAL: a client that went away is an error here, not a SIGPIPE.
    const ssize_t k = ::send(c.fd, buf.data() + c.offset, buf.size() - c.offset, MSG_NOSIGNAL);
    if (k < 0 && errno == EINTR) continue;
    if (k < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) return true;
    if (k <= 0) return false;
    c.offset += static_cast<std::size_t>(k);
    c.progress = std::chrono::steady_clock::now();
    if (c.offset == buf.size()) {
      c.queue.pop_front();
      c.offset = 0;
      std::lock_guard<std::mutex> lock(mutex_);
      ++counters_.sent;
    }
  }
  return true;
}

bool IgtlServer::drainIncoming(Client& c) {
  // Clients may send (e.g. STATUS or GET_ messages); they are read and ignored, and a close is noticed.
  unsigned char buf[4096];
  for (int i = 0; i < 16; ++i) {
    const ssize_t k = ::recv(c.fd, buf, sizeof buf, 0);
    if (k > 0) continue;
    if (k < 0 && errno == EINTR) continue;
    return k < 0 && (errno == EAGAIN || errno == EWOULDBLOCK);
  }
  return true;
}

void IgtlServer::closeStalledAndGone(std::vector<bool>& gone) {
  const auto now = std::chrono::steady_clock::now();
  for (std::size_t i = 0; i < clients_.size(); ++i) {
    Client& c = clients_[i];
    const bool stalled = !c.queue.empty() && std::chrono::duration<double>(now - c.progress).count() > cfg_.stall_timeout_s;
    if (!gone[i] && !stalled) continue;
    closeFd(c.fd);
    if (stalled && !gone[i]) {
      std::lock_guard<std::mutex> lock(mutex_);
      ++counters_.stalled;
    }
  }
  std::erase_if(clients_, [](const Client& c) { return c.fd < 0; });
  client_count_ = clients_.size();
}

void IgtlServer::loop() {
  igtl::ImageMessage::Pointer image = igtl::ImageMessage::New();
  igtl::TransformMessage::Pointer transform = igtl::TransformMessage::New();
  std::vector<pollfd> fds;
  while (running_) {
    fds.assign({pollfd{listen_fd_, POLLIN, 0}, pollfd{wake_fd_, POLLIN, 0}});
    for (const Client& c : clients_) fds.push_back(pollfd{c.fd, static_cast<short>(POLLIN | (c.queue.empty() ? 0 : POLLOUT)), 0});
    if (::poll(fds.data(), fds.size(), kPollSliceMs) < 0 && errno != EINTR) break;
    if (!running_) break;
    std::uint64_t woken = 0;
    if (fds[1].revents & POLLIN) (void)!::read(wake_fd_, &woken, sizeof woken);
    std::deque<IgtlFrame> frames;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      frames.swap(queue_);
    }
    distribute(std::move(frames), image, transform);
    std::vector<bool> gone(clients_.size(), false);
    for (std::size_t i = 0; i < clients_.size(); ++i) {
      const short ev = fds[i + 2].revents;
      if (ev & (POLLERR | POLLNVAL)) gone[i] = true;
      else if ((ev & (POLLIN | POLLHUP)) && !drainIncoming(clients_[i])) gone[i] = true;
      if (!gone[i] && !flush(clients_[i])) gone[i] = true;
    }
    closeStalledAndGone(gone);
    if (fds[0].revents & POLLIN) acceptClients();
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
