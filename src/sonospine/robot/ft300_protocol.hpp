#pragma once
// Robotiq FT 300 wire formats: Modbus RTU register map, the 16-byte stream
// frame, CRC-16/Modbus, and a stream parser that resynchronises after garbage.
// Sources: docs/hardware.md.
//
// Stream frame (100 Hz once 0x0200 is written to register 410):
//   0x20 0x4E | Fx Fy Fz Mx My Mz as int16, low byte first | CRC-16/Modbus of bytes 0..13, low byte first
//   forces in 1/100 N, moments in 1/1000 N m.
#include <Eigen/Core>
#include <array>
#include <cstddef>
#include <cstdint>
#include <span>
#include <string>
#include <vector>

namespace sonospine::robot::ft300 {

inline constexpr int kSlaveId = 9;
inline constexpr int kBaud = 19200;  ///< 8 data bits, no parity, 1 stop bit

namespace regs {
inline constexpr int kWrench = 180;          ///< 180..185: Fx Fy Fz (1/100 N), Mx My Mz (1/1000 N m)
inline constexpr int kAcceleration = 190;    ///< 190..192 (1/1000 g)
inline constexpr int kOutputSelect = 410;    ///< write kStreamValue with FC16 to start the stream
inline constexpr std::uint16_t kStreamValue = 0x0200;
inline constexpr int kFirmware = 500;        ///< 500..502
inline constexpr int kSerial = 510;          ///< 510..513
inline constexpr int kProductionYear = 514;
}  // namespace regs

inline constexpr std::uint8_t kHeader0 = 0x20;
inline constexpr std::uint8_t kHeader1 = 0x4E;
inline constexpr std::size_t kFrameSize = 16;
inline constexpr std::uint8_t kStopByte = 0xFF;  ///< sent in bursts to stop the stream
inline constexpr std::size_t kStopBurst = 50;    ///< bytes per burst (Robotiq's driver)
inline constexpr double kForceScale = 100.0;     ///< counts per N
inline constexpr double kMomentScale = 1000.0;   ///< counts per N m

using Counts = std::array<std::int16_t, 6>;
using Wrench = Eigen::Matrix<double, 6, 1>;

/// CRC-16/Modbus (reflected polynomial 0xA001, initial value 0xFFFF).
std::uint16_t crc16Modbus(const std::uint8_t* data, std::size_t n);

/// Wrench (N, N m) to counts, rounded and saturated to the int16 range.
Counts wrenchToCounts(const Wrench& w);
Wrench countsToWrench(const Counts& c);

/// One stream frame.
std::array<std::uint8_t, kFrameSize> encodeStreamFrame(const Counts& c);

/// Splits a byte stream into valid frames. Bytes before a header are discarded;
/// a header whose 16 bytes fail the CRC is counted and skipped one byte at a
/// time, so a real frame starting inside it is still found.
class StreamParser {
 public:
  struct Stats {
    std::uint64_t frames = 0;           ///< valid frames
    std::uint64_t crc_errors = 0;       ///< header found, CRC wrong: frame dropped
    std::uint64_t discarded_bytes = 0;  ///< bytes that were not part of a valid frame
  };

  /// Appends bytes; calls on_frame(counts) for each valid frame, in order.
  template <typename F>
  void feed(std::span<const std::uint8_t> bytes, F&& on_frame) {
    buf_.insert(buf_.end(), bytes.begin(), bytes.end());
    std::size_t i = 0;
    Counts c{};
    while (next(i, c)) on_frame(c);
    buf_.erase(buf_.begin(), buf_.begin() + static_cast<std::ptrdiff_t>(i));
  }
  const Stats& stats() const { return stats_; }
  std::size_t buffered() const { return buf_.size(); }
  void reset() {
    buf_.clear();
    stats_ = {};
  }

 private:
  bool next(std::size_t& i, Counts& out);
  std::vector<std::uint8_t> buf_;
  Stats stats_;
};

/// "FTS-3.0.1"-style firmware string from registers 500..502 (three characters, three numbers).
std::string decodeFirmware(std::span<const std::uint16_t, 3> r);
/// "ABC-0123"-style serial number from registers 510..513 ("UNKNOWN" when the number is 0).
std::string decodeSerial(std::span<const std::uint16_t, 4> r);

}  // namespace sonospine::robot::ft300
