#include "sonospine/robot/xarm_net.hpp"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netdb.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

namespace sonospine::robot::xarm {

namespace {

int msUntil(std::chrono::steady_clock::time_point deadline) {
  const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now());
  if (left.count() <= 0) return 0;
  return static_cast<int>(std::min<long long>(left.count() + 1, 1 << 30));
}

}  // namespace

TcpSocket::~TcpSocket() { close(); }

TcpSocket::TcpSocket(TcpSocket&& o) noexcept : fd_(o.fd_) { o.fd_ = -1; }

TcpSocket& TcpSocket::operator=(TcpSocket&& o) noexcept {
  if (this != &o) {
    close();
    fd_ = o.fd_;
    o.fd_ = -1;
  }
  return *this;
}

void TcpSocket::close() {
  if (fd_ >= 0) ::close(fd_);
  fd_ = -1;
}

void TcpSocket::shutdown() {
  if (fd_ >= 0) ::shutdown(fd_, SHUT_RDWR);
}

bool TcpSocket::connect(const std::string& host, std::uint16_t port, std::chrono::milliseconds timeout, bool no_delay,
                        std::string& why) {
  close();
  addrinfo hints{};
  hints.ai_family = AF_UNSPEC;
  hints.ai_socktype = SOCK_STREAM;
  addrinfo* res = nullptr;
  const std::string service = std::to_string(port);
  if (const int rc = ::getaddrinfo(host.c_str(), service.c_str(), &hints, &res); rc != 0) {
    why = "cannot resolve " + host + ": " + gai_strerror(rc);
    return false;
  }
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  why = "no address for " + host;
  for (addrinfo* ai = res; ai != nullptr; ai = ai->ai_next) {
    const int fd = ::socket(ai->ai_family, ai->ai_socktype | SOCK_CLOEXEC, ai->ai_protocol);
    if (fd < 0) {
      why = std::string("socket: ") + std::strerror(errno);
      continue;
    }
    const int flags = ::fcntl(fd, F_GETFL, 0);
    ::fcntl(fd, F_SETFL, flags | O_NONBLOCK);
    int rc = ::connect(fd, ai->ai_addr, ai->ai_addrlen);
    if (rc != 0 && errno == EINPROGRESS) {
      pollfd p{fd, POLLOUT, 0};
      rc = ::poll(&p, 1, msUntil(deadline));
      if (rc == 0) {
        why = "connect to " + host + ":" + service + " timed out after " + std::to_string(timeout.count()) + " ms";
        ::close(fd);
        continue;
      }
      int err = 0;
      socklen_t len = sizeof err;
      ::getsockopt(fd, SOL_SOCKET, SO_ERROR, &err, &len);
      rc = err == 0 ? 0 : -1;
      errno = err;
    }
    if (rc != 0) {
      why = "connect to " + host + ":" + service + ": " + std::strerror(errno);
      ::close(fd);
      continue;
    }
    ::fcntl(fd, F_SETFL, flags & ~O_NONBLOCK);
    if (no_delay) {
      const int one = 1;
      ::setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
    }
    fd_ = fd;
    break;
  }
  ::freeaddrinfo(res);
  return fd_ >= 0;
}

bool TcpSocket::writeAll(const std::uint8_t* data, std::size_t n, std::string& why) {
  if (fd_ < 0) {
    why = "socket is closed";
    return false;
  }
  while (n > 0) {
    const ssize_t w = ::send(fd_, data, n, MSG_NOSIGNAL);
    if (w < 0) {
      if (errno == EINTR) continue;
      why = std::string("send: ") + std::strerror(errno);
      return false;
    }
    data += w;
    n -= static_cast<std::size_t>(w);
  }
  return true;
}

IoResult TcpSocket::readSome(std::uint8_t* data, std::size_t n, std::chrono::steady_clock::time_point deadline,
                             std::size_t* got, std::string& why) {
  *got = 0;
  if (fd_ < 0) {
    why = "socket is closed";
    return IoResult::Error;
  }
  for (;;) {
    pollfd p{fd_, POLLIN, 0};
    const int rc = ::poll(&p, 1, msUntil(deadline));
    if (rc < 0) {
      if (errno == EINTR) continue;
      why = std::string("poll: ") + std::strerror(errno);
      return IoResult::Error;
    }
    if (rc == 0) return IoResult::Timeout;
    const ssize_t r = ::recv(fd_, data, n, 0);
    if (r > 0) {
      *got = static_cast<std::size_t>(r);
      return IoResult::Ok;
    }
    if (r == 0) {
      why = "closed by the peer";
      return IoResult::Closed;
    }
    if (errno == EINTR || errno == EAGAIN) continue;
    why = std::string("recv: ") + std::strerror(errno);
    return errno == ECONNRESET ? IoResult::Closed : IoResult::Error;
  }
}

IoResult TcpSocket::readExact(std::uint8_t* data, std::size_t n, std::chrono::steady_clock::time_point deadline,
                              std::size_t* got, std::string& why) {
  *got = 0;
  while (*got < n) {
    std::size_t part = 0;
    const IoResult r = readSome(data + *got, n - *got, deadline, &part, why);
    if (r != IoResult::Ok) return r;
    *got += part;
  }
  return IoResult::Ok;
}

void TcpSocket::discardPending() {
  if (fd_ < 0) return;
  std::uint8_t buf[512];
  for (;;) {
    const ssize_t r = ::recv(fd_, buf, sizeof buf, MSG_DONTWAIT);
    if (r <= 0) return;
  }
}

}  // namespace sonospine::robot::xarm
