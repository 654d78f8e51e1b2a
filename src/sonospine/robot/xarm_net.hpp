#pragma once
// Minimal blocking TCP client socket with deadlines, for the xArm links.
#include <chrono>
#include <cstddef>
#include <cstdint>
#include <string>

namespace sonospine::robot::xarm {

/// Result of a read with a deadline.
enum class IoResult { Ok, Timeout, Closed, Error };

class TcpSocket {
 public:
  TcpSocket() = default;
  ~TcpSocket();
  TcpSocket(const TcpSocket&) = delete;
  TcpSocket& operator=(const TcpSocket&) = delete;
  TcpSocket(TcpSocket&& o) noexcept;
  TcpSocket& operator=(TcpSocket&& o) noexcept;

  /// Connects to host:port within timeout. Returns false and a one-line reason on failure.
  bool connect(const std::string& host, std::uint16_t port, std::chrono::milliseconds timeout, bool no_delay,
               std::string& why);
  bool isOpen() const { return fd_ >= 0; }
  void close();
  /// Wakes a thread blocked in readSome/readExact and makes further reads fail (thread-safe).
  void shutdown();

  /// Writes all bytes (never raises SIGPIPE). Returns false and errno text on failure.
  bool writeAll(const std::uint8_t* data, std::size_t n, std::string& why);
  /// Reads exactly n bytes before the deadline. *got tells how many arrived.
  IoResult readExact(std::uint8_t* data, std::size_t n, std::chrono::steady_clock::time_point deadline,
                     std::size_t* got, std::string& why);
  /// Reads whatever is available (at most n bytes), waiting until the deadline for the first byte.
  IoResult readSome(std::uint8_t* data, std::size_t n, std::chrono::steady_clock::time_point deadline, std::size_t* got,
                    std::string& why);
  /// Discards bytes already received (stale replies of a previous command).
  void discardPending();

 private:
  int fd_ = -1;
};

}  // namespace sonospine::robot::xarm
