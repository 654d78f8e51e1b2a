#include "emulators/xarm_emulator.hpp"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <bit>
#include <cerrno>
#include <cstring>
#include <stdexcept>

namespace sonospine::emulators {

using Clock = std::chrono::steady_clock;

namespace {

// Encoding as UFACTORY documents it: header integers and report integers big-endian, fp32 little-endian.
void be16(std::vector<std::uint8_t>& v, unsigned x) {
  v.push_back(static_cast<std::uint8_t>((x >> 8) & 0xFF));
  v.push_back(static_cast<std::uint8_t>(x & 0xFF));
}
void be32At(std::vector<std::uint8_t>& v, std::size_t at, std::uint32_t x) {
  for (int i = 0; i < 4; ++i) v[at + static_cast<std::size_t>(i)] = static_cast<std::uint8_t>((x >> (24 - 8 * i)) & 0xFF);
}
void be64At(std::vector<std::uint8_t>& v, std::size_t at, std::uint64_t x) {
  for (int i = 0; i < 8; ++i) v[at + static_cast<std::size_t>(i)] = static_cast<std::uint8_t>((x >> (56 - 8 * i)) & 0xFF);
}
void f32At(std::vector<std::uint8_t>& v, std::size_t at, double x) {
  const auto u = std::bit_cast<std::uint32_t>(static_cast<float>(x));
  for (int i = 0; i < 4; ++i) v[at + static_cast<std::size_t>(i)] = static_cast<std::uint8_t>((u >> (8 * i)) & 0xFF);
}
template <std::size_t N>
void f32sAt(std::vector<std::uint8_t>& v, std::size_t at, const std::array<double, N>& xs) {
  for (std::size_t i = 0; i < N; ++i) f32At(v, at + 4 * i, xs[i]);
}
float f32From(const std::uint8_t* p) {
  std::uint32_t u = 0;
  for (int i = 0; i < 4; ++i) u |= static_cast<std::uint32_t>(p[i]) << (8 * i);
  return std::bit_cast<float>(u);
}
unsigned be16From(const std::uint8_t* p) { return static_cast<unsigned>((p[0] << 8) | p[1]); }

int listenOn(const std::string& addr, std::uint16_t port, std::uint16_t& bound) {
  const int fd = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
  if (fd < 0) throw std::runtime_error(std::string("xArm emulator: socket: ") + std::strerror(errno));
  const int one = 1;
  ::setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
  sockaddr_in sa{};
  sa.sin_family = AF_INET;
  sa.sin_port = htons(port);
  if (::inet_pton(AF_INET, addr.c_str(), &sa.sin_addr) != 1) {
    ::close(fd);
    throw std::runtime_error("xArm emulator: bad bind address " + addr);
  }
  if (::bind(fd, reinterpret_cast<sockaddr*>(&sa), sizeof sa) != 0 || ::listen(fd, 8) != 0) {
    const std::string why = std::strerror(errno);
    ::close(fd);
    throw std::runtime_error("xArm emulator: bind/listen on " + addr + ":" + std::to_string(port) + ": " + why);
  }
  socklen_t len = sizeof sa;
  ::getsockname(fd, reinterpret_cast<sockaddr*>(&sa), &len);
  bound = ntohs(sa.sin_port);
  return fd;
}

bool sendAll(int fd, const std::uint8_t* d, std::size_t n) {
  while (n > 0) {
    const ssize_t w = ::send(fd, d, n, MSG_NOSIGNAL);
    if (w < 0) {
      if (errno == EINTR) continue;
      return false;
    }
    d += w;
    n -= static_cast<std::size_t>(w);
  }
  return true;
}

// Register numbers and status bits (UFACTORY private TCP protocol).
constexpr std::uint8_t kGetVersion = 1, kMotionEnable = 11, kSetState = 12, kGetState = 13, kGetError = 15,
                       kCleanError = 16, kCleanWarn = 17, kSetMode = 19, kJointVelocity = 81;
constexpr std::uint8_t kStError = 0x40, kStWarn = 0x20, kStNotReady = 0x10, kStInvalid = 0x08;
constexpr std::size_t kMaxLength = 1024;

}  // namespace

XArmEmulator::XArmEmulator(XArmEmulatorConfig config) : config_(std::move(config)) {
  for (int i = 0; i < 6; ++i) q_[static_cast<std::size_t>(i)] = config_.q0_rad[static_cast<std::size_t>(i)];
}

XArmEmulator::~XArmEmulator() { stop(); }

void XArmEmulator::start() {
  if (running_) return;
  listeners_[0] = listenOn(config_.bind_address, config_.command_port, ports_[0]);
  listeners_[1] = listenOn(config_.bind_address, config_.realtime_port, ports_[1]);
  listeners_[2] = listenOn(config_.bind_address, config_.develop_port, ports_[2]);
  if (::pipe2(wake_pipe_, O_CLOEXEC | O_NONBLOCK) != 0) throw std::runtime_error("xArm emulator: pipe failed");
  t0_ = t_last_ = Clock::now();
  running_ = true;
  thread_ = std::thread([this] { loop(); });
}

void XArmEmulator::stop() {
  if (!running_.exchange(false)) return;
  wake();
  if (thread_.joinable()) thread_.join();
  for (auto& c : clients_) ::close(c.fd);
  clients_.clear();
  for (int& l : listeners_) {
    if (l >= 0) ::close(l);
    l = -1;
  }
  for (int& p : wake_pipe_) {
    if (p >= 0) ::close(p);
    p = -1;
  }
}

void XArmEmulator::wake() {
  if (wake_pipe_[1] >= 0) {
    const char b = 1;
    [[maybe_unused]] const ssize_t w = ::write(wake_pipe_[1], &b, 1);
  }
}

XArmEmulator::Snapshot XArmEmulator::snapshot() {
  std::lock_guard lk(mutex_);
  advance(Clock::now());
  Snapshot s = counters_;
  s.enabled = enabled_;
  s.mode = mode_;
  s.state = state_;
  s.error = error_;
  s.warn = warn_;
  for (std::size_t i = 0; i < 6; ++i) {
    s.q_rad[i] = q_[i];
    s.qd_rad_per_s[i] = qd_[i];
  }
  return s;
}

void XArmEmulator::setError(int code) {
  std::lock_guard lk(mutex_);
  advance(Clock::now());
  error_ = code;
  qd_.fill(0.0);
  state_ = 4;
}

void XArmEmulator::setWarning(int code) {
  std::lock_guard lk(mutex_);
  warn_ = code;
}

void XArmEmulator::pauseReports(bool paused) {
  std::lock_guard lk(mutex_);
  paused_ = paused;
}

void XArmEmulator::injectFault(XArmFault fault) {
  std::lock_guard lk(mutex_);
  fault_ = fault;
}

void XArmEmulator::dropConnections() {
  std::unique_lock lk(mutex_);
  drop_requested_ = true;
  wake();
  cv_.wait_for(lk, std::chrono::seconds(2), [&] { return !drop_requested_ || !running_; });
}

// Integrates the executed joint velocity up to `now`, ending it at the command's deadline.
void XArmEmulator::advance(Clock::time_point now) {
  if (now <= t_last_) return;
  const Clock::time_point end = has_deadline_ ? std::min(now, deadline_) : now;
  if (end > t_last_) {
    const double dt = std::chrono::duration<double>(end - t_last_).count();
    for (std::size_t i = 0; i < 7; ++i) q_[i] += qd_[i] * dt;
  }
  if (has_deadline_ && now >= deadline_) {
    qd_.fill(0.0);
    has_deadline_ = false;
    if (state_ == 1) state_ = 2;
  }
  t_last_ = now;
}

std::uint8_t XArmEmulator::statusByte() const {
  std::uint8_t s = 0;
  if (error_ != 0) s |= kStError;
  if (warn_ != 0) s |= kStWarn;
  const bool ready = enabled_ && error_ == 0 && (state_ == 1 || state_ == 2);
  if (!ready) s |= kStNotReady;
  return s;
}

std::vector<std::uint8_t> XArmEmulator::handlePrivate(std::uint16_t tid, const std::uint8_t* body, std::size_t n) {
  // body = register + parameters. Called with mutex_ held.
  const std::uint8_t reg = body[0];
  const std::uint8_t* p = body + 1;
  const std::size_t np = n - 1;
  const auto now = Clock::now();
  advance(now);
  std::vector<std::uint8_t> params;
  bool invalid = false;
  bool refused = false;  // a motion command the arm cannot perform now
  switch (reg) {
    case kGetVersion:
      if (np != 0) {
        invalid = true;
        break;
      }
      params.assign(40, 0);
      std::copy_n(config_.version.begin(), std::min<std::size_t>(config_.version.size(), 40), params.begin());
      break;
    case kMotionEnable:
      if (np != 2 || p[0] < 1 || p[0] > 8 || p[1] > 1) {
        invalid = true;
        break;
      }
      enabled_ = p[1] == 1;  // a single joint switches the whole arm here
      qd_.fill(0.0);
      has_deadline_ = false;
      state_ = 4;  // UFACTORY: "the same as the STOP state"
      break;
    case kSetState:
      if (np != 1 || (p[0] != 0 && p[0] != 3 && p[0] != 4)) {
        invalid = true;
        break;
      }
      if (p[0] == 0) {
        if (enabled_ && error_ == 0) state_ = 2;
      } else {
        qd_.fill(0.0);
        has_deadline_ = false;
        state_ = p[0];
      }
      break;
    case kGetState:
      if (np != 0) {
        invalid = true;
        break;
      }
      params.push_back(static_cast<std::uint8_t>(state_));
      break;
    case kGetError:
      if (np != 0) {
        invalid = true;
        break;
      }
      params.push_back(static_cast<std::uint8_t>(error_));
      params.push_back(static_cast<std::uint8_t>(warn_));
      break;
    case kCleanError:
      if (np != 0) {
        invalid = true;
        break;
      }
      error_ = 0;
      state_ = 4;  // system reset
      break;
    case kCleanWarn:
      if (np != 0) {
        invalid = true;
        break;
      }
      warn_ = 0;
      break;
    case kSetMode:
      if ((np != 1 && np != 2) || p[0] > 7 || p[0] == 3) {
        invalid = true;
        break;
      }
      mode_ = p[0];
      qd_.fill(0.0);
      has_deadline_ = false;
      state_ = 4;  // system reset
      break;
    case kJointVelocity: {
      // 7 x fp32 + sync u8 (+ duration fp32 since firmware 1.8.0).
      if (np != 29 && np != 33) {
        invalid = true;
        break;
      }
      const bool can_move = enabled_ && error_ == 0 && mode_ == 4 && (state_ == 1 || state_ == 2);
      if (!can_move) {
        ++counters_.refused_velocity;
        refused = true;
        break;
      }
      bool any = false;
      for (std::size_t i = 0; i < 7; ++i) {
        qd_[i] = f32From(p + 4 * i);
        any = any || qd_[i] != 0.0;
      }
      const double duration = np == 33 ? f32From(p + 29) : 0.0;
      has_deadline_ = duration > 0.0;
      if (has_deadline_) deadline_ = now + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(duration));
      state_ = any ? 1 : 2;
      ++counters_.velocity_commands;
      break;
    }
    default:
      invalid = true;
  }
  std::vector<std::uint8_t> reply;
  be16(reply, tid);
  be16(reply, 0x0002);
  be16(reply, static_cast<unsigned>(2 + params.size()));
  reply.push_back(reg);
  reply.push_back(static_cast<std::uint8_t>(statusByte() | (invalid ? kStInvalid : 0) | (refused ? kStNotReady : 0)));
  reply.insert(reply.end(), params.begin(), params.end());
  ++counters_.requests;
  if (invalid) ++counters_.invalid_replies;
  return reply;
}

bool XArmEmulator::handleCommandBytes(Client& c) {
  for (;;) {
    if (c.rx.size() < 6) return true;
    const unsigned tid = be16From(c.rx.data());
    const unsigned protocol = be16From(c.rx.data() + 2);
    const std::size_t length = be16From(c.rx.data() + 4);
    if (protocol != 0x0002 && protocol != 0x0000) return false;  // not a protocol this port speaks
    if (length == 0 || length > kMaxLength) return false;      // the stream cannot be re-framed
    if (c.rx.size() < 6 + length) return true;                 // wait for the rest (request_timeout)
    std::vector<std::uint8_t> reply;
    std::unique_lock lk(mutex_);
    if (protocol == 0x0000) {
      // Standard Modbus TCP (UFACTORY's Modbus-TCP manual): unit id, function code. This
      // emulator implements none of its registers and answers exception 0x01.
      if (length < 2) return false;
      be16(reply, tid);
      be16(reply, 0x0000);
      be16(reply, 3);
      reply.push_back(c.rx[6]);
      reply.push_back(static_cast<std::uint8_t>(c.rx[7] | 0x80));
      reply.push_back(0x01);
      ++counters_.modbus_exceptions;
    } else {
      reply = handlePrivate(static_cast<std::uint16_t>(tid), c.rx.data() + 6, length);
    }
    const XArmFault fault = fault_;
    if (fault == XArmFault::TruncateNextReply || fault == XArmFault::WrongProtocolInNextReply ||
        fault == XArmFault::LateReplyBeforeNext)
      fault_ = XArmFault::None;
    lk.unlock();
    c.rx.erase(c.rx.begin(), c.rx.begin() + static_cast<std::ptrdiff_t>(6 + length));
    c.partial_since = Clock::now();
    switch (fault) {
      case XArmFault::TruncateNextReply:
        if (!sendAll(c.fd, reply.data(), reply.size() / 2)) return false;
        continue;
      case XArmFault::WrongProtocolInNextReply:
        reply[3] = 0x03;
        break;
      case XArmFault::LateReplyBeforeNext: {
        std::vector<std::uint8_t> late = reply;
        const unsigned old = (tid + 65533) % 65535 + 1;  // the previous id in the 1..65535 cycle
        late[0] = static_cast<std::uint8_t>(old >> 8);
        late[1] = static_cast<std::uint8_t>(old & 0xFF);
        if (!sendAll(c.fd, late.data(), late.size())) return false;
        break;
      }
      default:
        break;
    }
    if (!sendAll(c.fd, reply.data(), reply.size())) return false;
  }
}

std::vector<std::uint8_t> XArmEmulator::reportFrame(int kind, Clock::time_point now) {
  // Called with mutex_ held. Offsets: UFACTORY "Data Description of TCP port" (1-based there).
  std::array<double, 7> q{}, qd{};
  for (std::size_t i = 0; i < 7; ++i) {
    q[i] = q_[i];
    qd[i] = qd_[i];
  }
  std::array<double, 7> tau{};
  std::copy(config_.tau_Nm.begin(), config_.tau_Nm.end(), tau.begin());
  const auto state_mode = static_cast<std::uint8_t>((state_ & 0x0F) | (mode_ << 4));
  std::vector<std::uint8_t> f;
  if (kind == 1) {
    f.assign(784, 0);
    be32At(f, 0, 784);
    be64At(f, 4, static_cast<std::uint64_t>(std::chrono::duration_cast<std::chrono::microseconds>(now - t0_).count()));
    f[12] = state_mode;
    f32sAt(f, 32, q);     // target joint positions
    f32sAt(f, 60, qd);    // target joint velocities
    f32sAt(f, 116, q);    // actual joint positions
    f32sAt(f, 144, qd);   // actual joint velocities
    f32sAt(f, 228, tau);  // estimated joint torques
    f32sAt(f, 472, config_.tcp_pose_mm_rad);  // actual TCP pose
  } else {
    const std::size_t n = config_.develop_with_ft ? 135 : 87;
    f.assign(n, 0);
    be32At(f, 0, static_cast<std::uint32_t>(n));
    f[4] = state_mode;
    f32sAt(f, 7, q);
    f32sAt(f, 35, config_.tcp_pose_mm_rad);
    f32sAt(f, 59, tau);
  }
  return f;
}

void XArmEmulator::loop() {
  const auto rt_period = std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(config_.realtime_period_s));
  const auto dev_period = std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(config_.develop_period_s));
  auto next_rt = Clock::now() + rt_period;
  auto next_dev = Clock::now() + dev_period;
  auto closeClient = [&](std::size_t i) {
    ::close(clients_[i].fd);
    clients_.erase(clients_.begin() + static_cast<std::ptrdiff_t>(i));
  };
  while (running_) {
    // Wait for I/O or the next report tick.
    std::vector<pollfd> fds;
    fds.push_back({wake_pipe_[0], POLLIN, 0});
    for (int l : listeners_) fds.push_back({l, POLLIN, 0});
    for (const auto& c : clients_) fds.push_back({c.fd, POLLIN, 0});
    const auto next = std::min(next_rt, next_dev);
    const auto wait_ms = std::chrono::duration_cast<std::chrono::milliseconds>(next - Clock::now()).count();
    ::poll(fds.data(), fds.size(), static_cast<int>(std::clamp<long long>(wait_ms, 0, 20)));
    if (!running_) break;
    if (fds[0].revents & POLLIN) {
      char b[64];
      while (::read(wake_pipe_[0], b, sizeof b) > 0) {
      }
    }
    {
      std::lock_guard lk(mutex_);
      if (drop_requested_) {
        for (auto& c : clients_) ::close(c.fd);
        clients_.clear();
        fds.resize(4);
        drop_requested_ = false;
        cv_.notify_all();
      }
    }
    // Existing clients (indices shift as clients close, so walk backwards).
    for (std::size_t k = fds.size(); k-- > 4;) {
      const std::size_t i = k - 4;
      if (!(fds[k].revents & (POLLIN | POLLHUP | POLLERR))) continue;
      std::uint8_t buf[2048];
      const ssize_t r = ::recv(clients_[i].fd, buf, sizeof buf, MSG_DONTWAIT);
      if (r <= 0) {
        if (r < 0 && (errno == EAGAIN || errno == EINTR)) continue;
        closeClient(i);
        continue;
      }
      if (clients_[i].kind != 0) continue;  // report ports ignore input
      if (clients_[i].rx.empty()) clients_[i].partial_since = Clock::now();
      clients_[i].rx.insert(clients_[i].rx.end(), buf, buf + r);
      if (!handleCommandBytes(clients_[i])) {
        std::lock_guard lk(mutex_);
        ++counters_.closed_connections;
        closeClient(i);
      }
    }
    // Incomplete requests left too long.
    const auto now = Clock::now();
    for (std::size_t i = clients_.size(); i-- > 0;) {
      auto& c = clients_[i];
      if (c.kind == 0 && !c.rx.empty() && now - c.partial_since > config_.request_timeout) {
        std::lock_guard lk(mutex_);
        ++counters_.closed_connections;
        closeClient(i);
      }
    }
    // New connections.
    for (int l = 0; l < 3; ++l) {
      if (!(fds[static_cast<std::size_t>(1 + l)].revents & POLLIN)) continue;
      const int fd = ::accept4(listeners_[l], nullptr, nullptr, SOCK_CLOEXEC);
      if (fd < 0) continue;
      const int one = 1;
      ::setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
      clients_.push_back(Client{fd, l, {}, {}});
    }
    // Report ticks.
    for (int kind = 1; kind <= 2; ++kind) {
      auto& next_tick = kind == 1 ? next_rt : next_dev;
      const auto period = kind == 1 ? rt_period : dev_period;
      if (now < next_tick) continue;
      next_tick += period;
      if (next_tick < now) next_tick = now + period;  // fell behind: do not burst
      std::vector<std::uint8_t> frame;
      XArmFault fault;
      {
        std::lock_guard lk(mutex_);
        if (paused_) continue;
        advance(now);
        frame = reportFrame(kind, now);
        fault = fault_;
        if (fault == XArmFault::CorruptReportLength || fault == XArmFault::TruncateReportAndClose) {
          bool any = false;
          for (const auto& c : clients_) any = any || c.kind == kind;
          if (any) fault_ = XArmFault::None;
          else fault = XArmFault::None;
        } else {
          fault = XArmFault::None;
        }
      }
      if (fault == XArmFault::CorruptReportLength) be32At(frame, 0, 3);
      const std::size_t n = fault == XArmFault::TruncateReportAndClose ? frame.size() / 2 : frame.size();
      for (std::size_t i = clients_.size(); i-- > 0;) {
        if (clients_[i].kind != kind) continue;
        const ssize_t w = ::send(clients_[i].fd, frame.data(), n, MSG_NOSIGNAL | MSG_DONTWAIT);
        if (w != static_cast<ssize_t>(n) || fault == XArmFault::TruncateReportAndClose) closeClient(i);
      }
    }
    std::lock_guard lk(mutex_);
    counters_.command_clients = static_cast<int>(std::count_if(clients_.begin(), clients_.end(), [](const Client& c) { return c.kind == 0; }));
    counters_.report_clients = static_cast<int>(clients_.size()) - counters_.command_clients;
  }
  std::lock_guard lk(mutex_);
  cv_.notify_all();
}

}  // namespace sonospine::emulators
