#include "sonospine/robot/ft300_protocol.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>

namespace sonospine::robot::ft300 {

std::uint16_t crc16Modbus(const std::uint8_t* data, std::size_t n) {
  std::uint16_t crc = 0xFFFF;
  for (std::size_t i = 0; i < n; ++i) {
    crc ^= data[i];
    for (int k = 0; k < 8; ++k) crc = (crc & 1u) ? static_cast<std::uint16_t>((crc >> 1) ^ 0xA001u) : static_cast<std::uint16_t>(crc >> 1);
  }
  return crc;
}

Counts wrenchToCounts(const Wrench& w) {
  Counts c{};
  for (int i = 0; i < 6; ++i) {
    const double scaled = std::round(w[i] * (i < 3 ? kForceScale : kMomentScale));
    const double sat = std::isfinite(scaled) ? std::clamp(scaled, -32768.0, 32767.0) : 0.0;
    c[static_cast<std::size_t>(i)] = static_cast<std::int16_t>(sat);
  }
  return c;
}

Wrench countsToWrench(const Counts& c) {
  Wrench w;
  for (int i = 0; i < 6; ++i) w[i] = c[static_cast<std::size_t>(i)] / (i < 3 ? kForceScale : kMomentScale);
  return w;
}

std::array<std::uint8_t, kFrameSize> encodeStreamFrame(const Counts& c) {
  std::array<std::uint8_t, kFrameSize> f{};
  f[0] = kHeader0;
  f[1] = kHeader1;
  for (std::size_t i = 0; i < 6; ++i) {
    const auto u = static_cast<std::uint16_t>(c[i]);
    f[2 + 2 * i] = static_cast<std::uint8_t>(u & 0xFF);
    f[3 + 2 * i] = static_cast<std::uint8_t>(u >> 8);
  }
  const std::uint16_t crc = crc16Modbus(f.data(), 14);
  f[14] = static_cast<std::uint8_t>(crc & 0xFF);
  f[15] = static_cast<std::uint8_t>(crc >> 8);
  return f;
}

bool StreamParser::next(std::size_t& i, Counts& out) {
  for (;;) {
    // Find the next header at or after i.
    std::size_t h = i;
    while (h + 1 < buf_.size() && !(buf_[h] == kHeader0 && buf_[h + 1] == kHeader1)) ++h;
    if (h + 1 >= buf_.size()) {
      // No header; keep a trailing 0x20, which may be the first half of one.
      const std::size_t keep = (!buf_.empty() && h < buf_.size() && buf_[h] == kHeader0) ? 1 : 0;
      const std::size_t end = buf_.size() - keep;
      if (end > i) stats_.discarded_bytes += end - i;
      i = std::max(i, end);
      return false;
    }
    stats_.discarded_bytes += h - i;
    i = h;
    if (buf_.size() - i < kFrameSize) return false;
    const std::uint8_t* f = buf_.data() + i;
    const std::uint16_t got = static_cast<std::uint16_t>(f[14] | (f[15] << 8));
    if (crc16Modbus(f, 14) != got) {
      ++stats_.crc_errors;
      ++stats_.discarded_bytes;
      ++i;
      continue;
    }
    for (std::size_t k = 0; k < 6; ++k)
      out[k] = static_cast<std::int16_t>(static_cast<std::uint16_t>(f[2 + 2 * k] | (f[3 + 2 * k] << 8)));
    i += kFrameSize;
    ++stats_.frames;
    return true;
  }
}

std::string decodeFirmware(std::span<const std::uint16_t, 3> r) {
  char b[48];
  std::snprintf(b, sizeof b, "%c%c%c-%u.%u.%u", r[0] >> 8, r[0] & 0xFF, r[1] >> 8, r[1] & 0xFFu, r[2] >> 8u, r[2] & 0xFFu);
  return b;
}

std::string decodeSerial(std::span<const std::uint16_t, 4> r) {
  const unsigned long number = (static_cast<unsigned long>(r[3]) << 16) | r[2];
  if (number == 0) return "UNKNOWN";
  char b[48];
  std::snprintf(b, sizeof b, "%c%c%c-%.4lu", r[0] >> 8, r[0] & 0xFF, r[1] >> 8, number);
  return b;
}

}  // namespace sonospine::robot::ft300
