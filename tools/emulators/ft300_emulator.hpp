#pragma once
// Ft300Emulator: a Robotiq FT 300 on the master side of a pseudo-terminal pair.
// The client opens devicePath() (the slave side) like /dev/ttyUSB0.
//
// Modbus RTU mode (slave 9): answers FC03 for the documented registers (180-185
// wrench, 190-192 acceleration, 410 output select, 500-502 firmware, 510-513
// serial number, 514 production year) and FC16 for register 410, with CRC-16/Modbus;
// exception 0x01 for other function codes, 0x02 for registers outside the map
// (or FC16 to a read-only one), 0x03 for a bad count or value. Requests for other
// slaves and requests with a wrong CRC get no answer, as Modbus RTU specifies.
//
// Stream mode (after 0x0200 is written to register 410): 16-byte frames at 100 Hz
// with the current wrench; Modbus requests are ignored; a run of
// stop_after_ff_bytes consecutive 0xFF bytes ends the stream.
//
// Written from the manual's description, independently of src/sonospine/robot.
#include <array>
#include <atomic>
#include <chrono>
#include <cstdint>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

namespace sonospine::emulators {

struct Ft300EmulatorConfig {
  int slave = 9;
  double period_s = 0.01;
  std::size_t stop_after_ff_bytes = 50;  ///< consecutive 0xFF bytes that end the stream
  std::array<std::uint16_t, 3> firmware_regs{0x4654, 0x5303, 0x0001};  ///< "FTS-3.0.1"
  std::array<std::uint16_t, 4> serial_regs{0x4142, 0x4300, 0x04D2, 0x0000};  ///< "ABC-1234"
  std::uint16_t production_year = 2019;
  bool stream_at_start = false;  ///< the sensor is already streaming (left so by an earlier session)
};

class Ft300Emulator {
 public:
  explicit Ft300Emulator(Ft300EmulatorConfig config = {});
  ~Ft300Emulator();
  Ft300Emulator(const Ft300Emulator&) = delete;
  Ft300Emulator& operator=(const Ft300Emulator&) = delete;

  /// Opens the pseudo-terminal pair and starts the device thread. Throws std::runtime_error.
  void start();
  void stop();
  /// Path of the slave side, e.g. /dev/pts/3.
  const std::string& devicePath() const { return path_; }

  /// Wrench sent from now on (N, N m), also readable at registers 180..185.
  void setWrench(const std::array<double, 6>& w);
  /// The next n stream frames go out with a wrong CRC.
  void corruptNextFrames(int n);
  /// Bytes written to the line before the next stream frame.
  void injectGarbage(const std::vector<std::uint8_t>& bytes);
  /// Keeps stream mode but sends nothing (a stalled sensor).
  void pauseStream(bool paused);
  /// Closes the master side: the client sees a hang-up, as when the converter is unplugged.
  void hangUp();

  struct Stats {
    bool streaming = false;
    std::uint64_t frames_sent = 0;
    std::uint64_t ff_bytes = 0;         ///< 0xFF bytes received while streaming
    std::uint64_t stream_stops = 0;
    std::uint64_t modbus_replies = 0;   ///< normal replies
    std::uint64_t modbus_exceptions = 0;
    std::uint64_t ignored_requests = 0;  ///< wrong CRC or other slave, or received while streaming
  };
  Stats stats();

 private:
  void loop();
  void handleModbus(std::vector<std::uint8_t>& rx, std::chrono::steady_clock::time_point last_rx);
  bool readRegister(int address, std::uint16_t& value) const;
  void reply(std::vector<std::uint8_t> pdu_with_address);

  Ft300EmulatorConfig config_;
  int master_ = -1;
  int slave_ = -1;
  std::string path_;
  std::thread thread_;
  std::atomic<bool> running_{false};

  std::mutex mutex_;  // guards everything below
  std::array<std::int16_t, 6> counts_{};
  std::uint16_t output_select_ = 0;
  bool streaming_ = false;
  bool paused_ = false;
  int corrupt_ = 0;
  std::vector<std::uint8_t> garbage_;
  std::size_t ff_run_ = 0;
  Stats stats_;
};

}  // namespace sonospine::emulators
