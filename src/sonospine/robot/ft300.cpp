#include "sonospine/robot/ft300.hpp"

#include <modbus.h>
#include <poll.h>
#include <termios.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>

namespace sonospine::robot {

namespace {

std::string ms(double s) {
  char b[32];
  std::snprintf(b, sizeof b, "%.1f ms", s * 1e3);
  return b;
}

// Waits up to `timeout` for input on fd and drains it. Returns the number of bytes read (-1 on error).
long drainFor(int fd, std::chrono::milliseconds timeout) {
  long total = 0;
  const auto deadline = HwClock::now() + timeout;
  for (;;) {
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - HwClock::now()).count();
    if (left <= 0) return total;
    pollfd p{fd, POLLIN, 0};
    const int rc = ::poll(&p, 1, static_cast<int>(left));
    if (rc < 0) {
      if (errno == EINTR) continue;
      return -1;
    }
    if (rc == 0) return total;
    if (!(p.revents & POLLIN)) return -1;
    std::uint8_t buf[256];
    const ssize_t n = ::read(fd, buf, sizeof buf);
    if (n < 0) {
      if (errno == EAGAIN || errno == EINTR) continue;
      return -1;
    }
    if (n == 0) return -1;
    total += n;
  }
}

}  // namespace

Ft300::Ft300(Ft300Config config) : config_(std::move(config)) {}

Ft300::~Ft300() {
  try {
    close();
  } catch (...) {
    // A destructor must not throw; the port is closed either way.
  }
}

void Ft300::open() {
  close();
  ctx_ = modbus_new_rtu(config_.port.c_str(), config_.baud, 'N', 8, 1);
  if (ctx_ == nullptr) throw Ft300Error(who() + ": " + modbus_strerror(errno));
  modbus_set_slave(ctx_, config_.slave);
  const auto to = config_.modbus_timeout.count();
  modbus_set_response_timeout(ctx_, static_cast<std::uint32_t>(to / 1000), static_cast<std::uint32_t>((to % 1000) * 1000));
  // On a serial port this sets 19200 8N1 raw with termios. A pseudo-terminal accepts the
  // same settings (and ignores the speed); the RS485 ioctl is not used, because the
  // Robotiq USB converter switches direction by itself and a pty would refuse it.
  if (modbus_connect(ctx_) == -1) {
    const int err = errno;
    modbus_free(ctx_);
    ctx_ = nullptr;
    throw Ft300Error(who() + ": cannot open: " + std::strerror(err));
  }
  fd_ = modbus_get_socket(ctx_);
  // A sensor left streaming by an earlier session does not answer Modbus: stop it first.
  const long pending = drainFor(fd_, std::chrono::milliseconds(50));
  if (pending < 0) {
    close();
    throw Ft300Error(who() + ": read error right after opening the port");
  }
  if (pending > 0) jamStream();
  tcflush(fd_, TCIOFLUSH);
  try {
    const auto fw = readRegisters(ft300::regs::kFirmware, 3);
    info_.firmware = ft300::decodeFirmware(std::span<const std::uint16_t, 3>(fw.data(), 3));
    const auto sn = readRegisters(ft300::regs::kSerial, 4);
    info_.serial = ft300::decodeSerial(std::span<const std::uint16_t, 4>(sn.data(), 4));
    info_.production_year = readRegisters(ft300::regs::kProductionYear, 1)[0];
  } catch (const Ft300Error& e) {
    close();
    throw Ft300Error(std::string(e.what()) + " (is it an FT 300 on slave " + std::to_string(config_.slave) + ", 19200 8N1?)");
  }
}

void Ft300::close() {
  std::string failure;
  if (streaming_) {
    try {
      stopStream();
    } catch (const Ft300Error& e) {
      failure = e.what();
    }
  }
  if (ctx_ != nullptr) {
    modbus_close(ctx_);
    modbus_free(ctx_);
  }
  ctx_ = nullptr;
  fd_ = -1;
  if (!failure.empty()) throw Ft300Error(failure);
}

std::vector<std::uint16_t> Ft300::readRegisters(int address, int count) {
  if (ctx_ == nullptr) throw Ft300Error(who() + ": not open");
  if (streaming_) throw Ft300Error(who() + ": Modbus reads are not possible while the stream runs");
  if (count < 1 || count > 125) throw std::invalid_argument("FT300: FC03 reads 1..125 registers");
  std::vector<std::uint16_t> out(static_cast<std::size_t>(count));
  const int rc = modbus_read_registers(ctx_, address, count, out.data());
  if (rc != count) {
    const int err = errno;
    modbus_flush(ctx_);
    throw Ft300Error(who() + ": FC03 read of " + std::to_string(count) + " register(s) at " + std::to_string(address) +
                     ": " + modbus_strerror(err));
  }
  return out;
}

ft300::Wrench Ft300::readWrench() {
  const auto r = readRegisters(ft300::regs::kWrench, 6);
  ft300::Counts c{};
  for (std::size_t i = 0; i < 6; ++i) c[i] = static_cast<std::int16_t>(r[i]);
  return ft300::countsToWrench(c);
}

void Ft300::startStream() {
  if (ctx_ == nullptr) throw Ft300Error(who() + ": not open");
  if (streaming_) return;
  const std::uint16_t value = ft300::regs::kStreamValue;
  const int rc = modbus_write_registers(ctx_, ft300::regs::kOutputSelect, 1, &value);
  const int err = errno;
  {
    std::lock_guard lk(mutex_);
    parser_.reset();
    latest_.reset();
    lost_.clear();
    stale_flagged_ = false;
    counters_ = {};
    stream_started_ = HwClock::now();
  }
  streaming_ = true;
  stop_reader_ = false;
  reader_ = std::thread([this] { readerLoop(); });
  if (rc != 1) {
    // The echo can be lost in the first stream bytes; Robotiq's driver then accepts a running stream.
    if (!waitForNewer(0, std::chrono::milliseconds(200))) {
      stop_reader_ = true;
      reader_.join();
      streaming_ = false;
      throw Ft300Error(who() + ": start stream (FC16, 0x0200 to register 410): " + modbus_strerror(err));
    }
  }
}

void Ft300::readerLoop() {
  const int step_ms = std::max(1, static_cast<int>(config_.period_s * 1e3));
  auto lose = [&](const std::string& why) {
    std::lock_guard lk(mutex_);
    lost_ = why;
    cv_.notify_all();
  };
  auto watchdog = [&] {
    std::lock_guard lk(mutex_);
    const auto ref = latest_ ? latest_->stamp : stream_started_;
    if (!stale_flagged_ && std::chrono::duration<double>(HwClock::now() - ref).count() > staleThreshold_s()) {
      stale_flagged_ = true;
      ++counters_.stale_events;
    }
  };
  std::uint8_t buf[512];
  while (!stop_reader_) {
    pollfd p{fd_, POLLIN, 0};
    const int rc = ::poll(&p, 1, step_ms);
    if (rc < 0) {
      if (errno == EINTR) continue;
      lose(std::string("poll: ") + std::strerror(errno));
      return;
    }
    if (rc == 0) {
      watchdog();
      continue;
    }
    if (!(p.revents & POLLIN)) {
      lose("serial port hung up (converter unplugged?)");
      return;
    }
    const ssize_t n = ::read(fd_, buf, sizeof buf);
    if (n < 0) {
      if (errno == EAGAIN || errno == EINTR) continue;
      lose(std::string("read: ") + std::strerror(errno));
      return;
    }
    if (n == 0) {
      lose("end of file on the serial port");
      return;
    }
    const auto now = HwClock::now();
    std::lock_guard lk(mutex_);
    parser_.feed(std::span<const std::uint8_t>(buf, static_cast<std::size_t>(n)), [&](const ft300::Counts& c) {
      WrenchSample s;
      s.wrench = ft300::countsToWrench(c);
      s.stamp = now;
      s.sequence = latest_ ? latest_->sequence + 1 : 1;
      latest_ = s;
      stale_flagged_ = false;
    });
    const auto& st = parser_.stats();
    counters_.frames = st.frames;
    counters_.crc_errors = st.crc_errors;
    counters_.discarded_bytes = st.discarded_bytes;
    cv_.notify_all();
    const auto ref = latest_ ? latest_->stamp : stream_started_;
    if (!stale_flagged_ && std::chrono::duration<double>(now - ref).count() > staleThreshold_s()) {
      stale_flagged_ = true;
      ++counters_.stale_events;
    }
  }
}

void Ft300::jamStream() {
  const std::vector<std::uint8_t> burst(ft300::kStopBurst, ft300::kStopByte);
  const auto deadline = HwClock::now() + config_.stop_timeout;
  std::uint64_t bursts = 0;
  for (;;) {
    const ssize_t w = ::write(fd_, burst.data(), burst.size());
    if (w < 0) throw Ft300Error(who() + ": writing the stop burst: " + std::strerror(errno));
    ++bursts;
    const long heard = drainFor(fd_, config_.stop_silence);
    if (heard < 0) throw Ft300Error(who() + ": read error while stopping the stream");
    if (heard == 0) break;
    if (HwClock::now() > deadline)
      throw Ft300Error(who() + ": stream did not stop after " + std::to_string(bursts) + " bursts of 0xFF in " +
                       std::to_string(config_.stop_timeout.count()) + " ms");
  }
  std::lock_guard lk(mutex_);
  counters_.stop_bursts = bursts;
}

void Ft300::stopStream() {
  if (!streaming_) return;
  stop_reader_ = true;
  if (reader_.joinable()) reader_.join();
  streaming_ = false;
  bool lost = false;
  {
    std::lock_guard lk(mutex_);
    lost = !lost_.empty();
    cv_.notify_all();
  }
  if (lost) return;  // the device is gone: nothing to stop
  jamStream();
  tcflush(fd_, TCIOFLUSH);
}

std::optional<WrenchSample> Ft300::latest() const {
  std::lock_guard lk(mutex_);
  return latest_;
}

LinkHealth Ft300::healthAt(HwClock::time_point now) const {
  std::lock_guard lk(mutex_);
  if (!lost_.empty()) return {LinkState::Lost, who() + ": " + lost_};
  if (!streaming_) return {LinkState::NotStarted, who() + ": stream not started"};
  const auto ref = latest_ ? latest_->stamp : stream_started_;
  const double age = std::chrono::duration<double>(now - ref).count();
  if (age > staleThreshold_s())
    return {LinkState::Stale, who() + ": no valid frame for " + ms(age) + " (threshold " + ms(staleThreshold_s()) + ")"};
  if (!latest_) return {LinkState::NotStarted, who() + ": waiting for the first frame"};
  return {LinkState::Ok, {}};
}

std::optional<WrenchSample> Ft300::waitForNewer(std::uint64_t after, std::chrono::milliseconds timeout) const {
  std::unique_lock lk(mutex_);
  cv_.wait_for(lk, timeout, [&] { return (latest_ && latest_->sequence > after) || !lost_.empty() || !streaming_; });
  if (latest_ && latest_->sequence > after) return latest_;
  return std::nullopt;
}

Ft300Counters Ft300::counters() const {
  std::lock_guard lk(mutex_);
  return counters_;
}

}  // namespace sonospine::robot
