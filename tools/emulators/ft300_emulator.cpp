#include "emulators/ft300_emulator.hpp"

#include <fcntl.h>
#include <poll.h>
#include <pty.h>
#include <termios.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <stdexcept>

namespace sonospine::emulators {

using Clock = std::chrono::steady_clock;

namespace {

// CRC-16/Modbus: reflected polynomial 0xA001, initial value 0xFFFF.
std::uint16_t crc16(const std::uint8_t* d, std::size_t n) {
  std::uint16_t crc = 0xFFFF;
  while (n--) {
    crc ^= *d++;
    for (int k = 0; k < 8; ++k) crc = static_cast<std::uint16_t>((crc & 1) ? (crc >> 1) ^ 0xA001 : crc >> 1);
  }
  return crc;
}

void appendCrc(std::vector<std::uint8_t>& f) {
  const std::uint16_t c = crc16(f.data(), f.size());
  f.push_back(static_cast<std::uint8_t>(c & 0xFF));
  f.push_back(static_cast<std::uint8_t>(c >> 8));
}

bool crcOk(const std::uint8_t* f, std::size_t n) {
  return n >= 4 && crc16(f, n - 2) == static_cast<std::uint16_t>(f[n - 2] | (f[n - 1] << 8));
}

}  // namespace

Ft300Emulator::Ft300Emulator(Ft300EmulatorConfig config) : config_(std::move(config)) {}

Ft300Emulator::~Ft300Emulator() { stop(); }

void Ft300Emulator::start() {
  if (running_) return;
  char name[256] = {0};
  if (::openpty(&master_, &slave_, name, nullptr, nullptr) != 0)
    throw std::runtime_error(std::string("FT300 emulator: openpty: ") + std::strerror(errno));
  // Raw line discipline on the slave: no echo of what the device writes, no line editing.
  termios t{};
  ::tcgetattr(slave_, &t);
  ::cfmakeraw(&t);
  ::tcsetattr(slave_, TCSANOW, &t);
  ::fcntl(master_, F_SETFL, ::fcntl(master_, F_GETFL) | O_NONBLOCK);
  path_ = name;
  {
    std::lock_guard lk(mutex_);
    streaming_ = config_.stream_at_start;
    if (streaming_) output_select_ = 0x0200;
  }
  running_ = true;
  thread_ = std::thread([this] { loop(); });
}

void Ft300Emulator::stop() {
  if (!running_.exchange(false)) return;
  if (thread_.joinable()) thread_.join();
  if (master_ >= 0) ::close(master_);
  if (slave_ >= 0) ::close(slave_);
  master_ = slave_ = -1;
}

void Ft300Emulator::hangUp() {
  running_ = false;
  if (thread_.joinable()) thread_.join();
  if (master_ >= 0) ::close(master_);
  if (slave_ >= 0) ::close(slave_);
  master_ = slave_ = -1;
}

void Ft300Emulator::setWrench(const std::array<double, 6>& w) {
  std::lock_guard lk(mutex_);
  for (std::size_t i = 0; i < 6; ++i) {
    const double v = std::round(w[i] * (i < 3 ? 100.0 : 1000.0));
    counts_[i] = static_cast<std::int16_t>(std::clamp(v, -32768.0, 32767.0));
  }
}

void Ft300Emulator::corruptNextFrames(int n) {
  std::lock_guard lk(mutex_);
  corrupt_ = n;
}

void Ft300Emulator::injectGarbage(const std::vector<std::uint8_t>& bytes) {
  std::lock_guard lk(mutex_);
  garbage_.insert(garbage_.end(), bytes.begin(), bytes.end());
}

void Ft300Emulator::pauseStream(bool paused) {
  std::lock_guard lk(mutex_);
  paused_ = paused;
}

Ft300Emulator::Stats Ft300Emulator::stats() {
  std::lock_guard lk(mutex_);
  Stats s = stats_;
  s.streaming = streaming_;
  return s;
}

bool Ft300Emulator::readRegister(int a, std::uint16_t& v) const {
  if (a >= 180 && a <= 185) v = static_cast<std::uint16_t>(counts_[static_cast<std::size_t>(a - 180)]);
  else if (a >= 190 && a <= 192) v = a == 192 ? 1000 : 0;  // 1 g along z, at rest
  else if (a == 410) v = output_select_;
  else if (a >= 500 && a <= 502) v = config_.firmware_regs[static_cast<std::size_t>(a - 500)];
  else if (a >= 510 && a <= 513) v = config_.serial_regs[static_cast<std::size_t>(a - 510)];
  else if (a == 514) v = config_.production_year;
  else return false;
  return true;
}

void Ft300Emulator::reply(std::vector<std::uint8_t> f) {
  appendCrc(f);
  [[maybe_unused]] const ssize_t w = ::write(master_, f.data(), f.size());
}

// Parses Modbus RTU requests at the front of rx (mutex_ held). Frames are
// delimited by their structure and CRC; bytes that start no valid frame are
// dropped one at a time, and a partial frame idle for 50 ms is discarded (the
// RTU inter-frame silence).
void Ft300Emulator::handleModbus(std::vector<std::uint8_t>& rx, Clock::time_point last_rx) {
  const std::uint8_t me = static_cast<std::uint8_t>(config_.slave);
  while (rx.size() >= 4) {
    const std::uint8_t fc = rx[1];
    std::size_t need = 0;
    if (fc == 0x03 || fc == 0x04 || fc == 0x06) need = 8;
    else if (fc == 0x10) need = rx.size() >= 7 ? 9u + rx[6] : 0;
    if (need == 0 && fc == 0x10) break;  // wait for the byte count
    if (need == 0) {
      // Unknown function code: the frame ends where a CRC matches.
      for (std::size_t k = 4; k <= rx.size() && k <= 256; ++k)
        if (crcOk(rx.data(), k)) {
          need = k;
          break;
        }
      if (need == 0) break;
    }
    if (rx.size() < need) break;
    if (!crcOk(rx.data(), need)) {
      ++stats_.ignored_requests;
      rx.erase(rx.begin());
      continue;
    }
    std::vector<std::uint8_t> req(rx.begin(), rx.begin() + static_cast<std::ptrdiff_t>(need));
    rx.erase(rx.begin(), rx.begin() + static_cast<std::ptrdiff_t>(need));
    if (req[0] != me) {
      ++stats_.ignored_requests;
      continue;
    }
    auto exception = [&](std::uint8_t code) {
      reply({me, static_cast<std::uint8_t>(fc | 0x80), code});
      ++stats_.modbus_exceptions;
    };
    if (fc == 0x03) {
      const int addr = (req[2] << 8) | req[3];
      const int count = (req[4] << 8) | req[5];
      if (count < 1 || count > 125) {
        exception(0x03);
        continue;
      }
      std::vector<std::uint8_t> out{me, 0x03, static_cast<std::uint8_t>(2 * count)};
      bool ok = true;
      for (int a = addr; a < addr + count && ok; ++a) {
        std::uint16_t v = 0;
        ok = readRegister(a, v);
        out.push_back(static_cast<std::uint8_t>(v >> 8));
        out.push_back(static_cast<std::uint8_t>(v & 0xFF));
      }
      if (!ok) {
        exception(0x02);
        continue;
      }
      reply(out);
      ++stats_.modbus_replies;
    } else if (fc == 0x10) {
      const int addr = (req[2] << 8) | req[3];
      const int count = (req[4] << 8) | req[5];
      if (count < 1 || count > 123 || req[6] != 2 * count) {
        exception(0x03);
        continue;
      }
      if (addr != 410 || count != 1) {
        exception(0x02);  // read-only or unknown register
        continue;
      }
      const std::uint16_t value = static_cast<std::uint16_t>((req[7] << 8) | req[8]);
      if (value != 0x0200) {
        exception(0x03);
        continue;
      }
      output_select_ = value;
      reply({me, 0x10, req[2], req[3], req[4], req[5]});
      ++stats_.modbus_replies;
      streaming_ = true;
      ff_run_ = 0;
      rx.clear();
      return;
    } else {
      exception(0x01);
    }
  }
  if (!rx.empty() && Clock::now() - last_rx > std::chrono::milliseconds(50)) {
    ++stats_.ignored_requests;
    rx.clear();
  }
}

void Ft300Emulator::loop() {
  const auto period = std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(config_.period_s));
  auto next_frame = Clock::now() + period;
  std::vector<std::uint8_t> rx;
  auto last_rx = Clock::now();
  while (running_) {
    const auto wait = std::chrono::duration_cast<std::chrono::milliseconds>(next_frame - Clock::now()).count();
    pollfd p{master_, POLLIN, 0};
    const int rc = ::poll(&p, 1, static_cast<int>(std::clamp<long long>(wait, 0, 10)));
    if (rc > 0 && (p.revents & POLLIN)) {
      std::uint8_t buf[512];
      const ssize_t n = ::read(master_, buf, sizeof buf);
      if (n > 0) {
        last_rx = Clock::now();
        std::lock_guard lk(mutex_);
        if (streaming_) {
          for (ssize_t i = 0; i < n; ++i) {
            if (buf[i] == 0xFF) {
              ++stats_.ff_bytes;
              if (++ff_run_ >= config_.stop_after_ff_bytes && streaming_) {
                streaming_ = false;
                output_select_ = 0;
                ++stats_.stream_stops;
              }
            } else {
              ff_run_ = 0;
              if (streaming_) ++stats_.ignored_requests;
            }
          }
          rx.clear();
        } else {
          rx.insert(rx.end(), buf, buf + n);
        }
      }
    }
    const auto now = Clock::now();
    std::lock_guard lk(mutex_);
    if (!streaming_) {
      // Bytes that arrive together with (after) the stop run are no request.
      if (!rx.empty() && std::all_of(rx.begin(), rx.end(), [](std::uint8_t b) { return b == 0xFF; })) rx.clear();
      handleModbus(rx, last_rx);
      next_frame = now + period;
      continue;
    }
    if (now < next_frame) continue;
    next_frame += period;
    if (next_frame < now) next_frame = now + period;
    if (paused_) continue;
    if (!garbage_.empty()) {
      [[maybe_unused]] const ssize_t w = ::write(master_, garbage_.data(), garbage_.size());
      garbage_.clear();
    }
    std::vector<std::uint8_t> f{0x20, 0x4E};
    for (const std::int16_t c : counts_) {
      const auto u = static_cast<std::uint16_t>(c);
      f.push_back(static_cast<std::uint8_t>(u & 0xFF));
      f.push_back(static_cast<std::uint8_t>(u >> 8));
    }
    appendCrc(f);
    if (corrupt_ > 0) {
      --corrupt_;
      f[14] ^= 0x5A;
    }
    if (::write(master_, f.data(), f.size()) == static_cast<ssize_t>(f.size())) ++stats_.frames_sent;
  }
}

}  // namespace sonospine::emulators
