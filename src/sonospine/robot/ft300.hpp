#pragma once
// Ft300: the Robotiq FT 300 on a serial port (RS485 through the USB converter).
//
//   open()         opens the port with libmodbus (19200 8N1, slave 9); if the
//                  sensor is still streaming from an earlier session, stops the
//                  stream first; reads firmware, serial number and production
//                  year with FC03.
//   startStream()  FC16 writes 0x0200 to register 410; from then on the sensor
//                  sends 16-byte frames at 100 Hz and no longer answers Modbus.
//                  One reader thread parses them (CRC check, resynchronisation
//                  after garbage) into the latest WrenchSample.
//   stopStream()   sends bursts of 0xFF until no byte has arrived for
//                  stop_silence; the sensor then answers Modbus again.
//
// Watchdog: no valid frame for stale_periods x 10 ms -> Stale; a read error or
// hang-up (converter unplugged) -> Lost.
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "sonospine/robot/ft300_protocol.hpp"
#include "sonospine/robot/hardware_interfaces.hpp"

struct _modbus;

namespace sonospine::robot {

struct Ft300Config {
  std::string port = "/dev/ttyUSB0";
  int baud = ft300::kBaud;
  int slave = ft300::kSlaveId;
  std::chrono::milliseconds modbus_timeout{300};
  double period_s = 0.01;     ///< the stream's nominal period (100 Hz)
  double stale_periods = 3.0;  ///< stale threshold in periods
  std::chrono::milliseconds stop_silence{80};   ///< no byte for this long: the stream has stopped
  std::chrono::milliseconds stop_timeout{2000};  ///< give up stopping the stream after this long
};

class Ft300Error : public HardwareError {
 public:
  using HardwareError::HardwareError;
};

struct Ft300Info {
  std::string firmware;  ///< e.g. "FTS-3.0.1"
  std::string serial;    ///< e.g. "ABC-0123"
  int production_year = 0;
};

struct Ft300Counters {
  std::uint64_t frames = 0;           ///< valid stream frames (since the last startStream)
  std::uint64_t crc_errors = 0;       ///< frames dropped for a wrong CRC
  std::uint64_t discarded_bytes = 0;  ///< bytes outside valid frames
  std::uint64_t stale_events = 0;     ///< times the stream went stale
  std::uint64_t stop_bursts = 0;      ///< 0xFF bursts sent by the last stopStream
};

class Ft300 final : public ForceSensor {
 public:
  explicit Ft300(Ft300Config config);
  ~Ft300() override;
  Ft300(const Ft300&) = delete;
  Ft300& operator=(const Ft300&) = delete;

  /// Throws Ft300Error: the port cannot be opened, or the sensor does not answer.
  void open();
  void close();
  bool isOpen() const { return ctx_ != nullptr; }
  const Ft300Info& info() const { return info_; }
  const Ft300Config& config() const { return config_; }

  /// FC03 read of holding registers (not while streaming). Throws Ft300Error,
  /// with the Modbus exception in the message (e.g. "Illegal data address").
  std::vector<std::uint16_t> readRegisters(int address, int count);
  /// One Modbus-polled wrench (registers 180..185), for when the stream is not used.
  ft300::Wrench readWrench();

  void startStream();
  void stopStream();
  bool streaming() const { return streaming_; }

  // ForceSensor
  std::optional<WrenchSample> latest() const override;
  LinkHealth health() const override { return healthAt(HwClock::now()); }
  double samplePeriod_s() const override { return config_.period_s; }

  /// The watchdog rule evaluated at `now`.
  LinkHealth healthAt(HwClock::time_point now) const;
  /// Waits for a sample with sequence > after; nullopt on timeout or when the link is lost.
  std::optional<WrenchSample> waitForNewer(std::uint64_t after, std::chrono::milliseconds timeout) const;
  Ft300Counters counters() const;

 private:
  void readerLoop();
  void jamStream();
  std::string who() const { return "FT300 " + config_.port; }
  double staleThreshold_s() const { return config_.stale_periods * config_.period_s; }

  Ft300Config config_;
  _modbus* ctx_ = nullptr;
  int fd_ = -1;
  Ft300Info info_;

  std::thread reader_;
  std::atomic<bool> stop_reader_{false};
  std::atomic<bool> streaming_{false};

  mutable std::mutex mutex_;  // guards everything below
  mutable std::condition_variable cv_;
  ft300::StreamParser parser_;
  std::optional<WrenchSample> latest_;
  HwClock::time_point stream_started_{};
  std::string lost_;
  bool stale_flagged_ = false;
  Ft300Counters counters_;
};

}  // namespace sonospine::robot
