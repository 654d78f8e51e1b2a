// sonospine ft300: bring-up of a Robotiq FT 300. Opens the port, prints the
// sensor's firmware, serial number and production year on stderr, starts the
// 100 Hz stream and prints one line per sample on stdout: Fx Fy Fz (N) Mx My Mz (N m).
// docs/hardware.md describes the protocol.
#include <csignal>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>
#include <string>

#include "commands.hpp"
#include "sonospine/robot/ft300.hpp"

namespace sonospine::app {

namespace {

volatile std::sig_atomic_t g_interrupted = 0;
void onInterrupt(int) { g_interrupted = 1; }

// The FTDI converter's default 16 ms latency timer delivers only 62.5 Hz; 2 ms gives 100 Hz.
void warnAboutLatencyTimer(const std::string& port) {
  std::error_code ec;
  const auto real = std::filesystem::canonical(port, ec);
  if (ec) return;
  const std::string name = real.filename().string();
  if (name.rfind("ttyUSB", 0) != 0) return;
  std::ifstream f("/sys/bus/usb-serial/devices/" + name + "/latency_timer");
  int ms = 0;
  if (f >> ms && ms > 2)
    std::fprintf(stderr,
                 "ft300: warning: %s latency_timer is %d ms, the stream arrives at < 100 Hz; "
                 "echo 2 > /sys/bus/usb-serial/devices/%s/latency_timer\n",
                 name.c_str(), ms, name.c_str());
}

}  // namespace

void addFt300Command(CLI::App& app, CommandContext& ctx) {
  struct Opts {
    std::string port;
    long samples = 100;
  };
  auto opts = std::make_shared<Opts>();
  CLI::App* cmd = app.add_subcommand("ft300", "Read a Robotiq FT 300 (bring-up): one line 'Fx Fy Fz Mx My Mz' per sample");
  cmd->add_option("--port", opts->port, "Serial port of the sensor, e.g. /dev/ttyUSB0")->required();
  cmd->add_option("--samples", opts->samples, "Samples to print (0: until Ctrl-C)")
      ->capture_default_str()
      ->check(CLI::Range(0L, 100000000L));
  cmd->callback([opts, &ctx] {
    try {
      robot::Ft300Config cfg;
      cfg.port = opts->port;
      robot::Ft300 sensor(cfg);
      sensor.open();
      const auto& info = sensor.info();
      std::fprintf(stderr, "ft300: %s: firmware %s, serial %s, produced %d\n", opts->port.c_str(), info.firmware.c_str(),
                   info.serial.c_str(), info.production_year);
      warnAboutLatencyTimer(opts->port);
      g_interrupted = 0;
      const auto previous = std::signal(SIGINT, onInterrupt);
      sensor.startStream();
      std::uint64_t seq = 0;
      for (long n = 0; (opts->samples == 0 || n < opts->samples) && !g_interrupted; ++n) {
        const auto s = sensor.waitForNewer(seq, std::chrono::milliseconds(500));
        if (!s) {
          if (g_interrupted) break;
          std::signal(SIGINT, previous);
          std::cerr << "error: " << sensor.health().message << "\n";
          ctx.exit_code = 1;
          return;
        }
        seq = s->sequence;
        const auto& w = s->wrench;
        std::printf("%.2f %.2f %.2f %.3f %.3f %.3f\n", w[0], w[1], w[2], w[3], w[4], w[5]);
        std::fflush(stdout);
      }
      std::signal(SIGINT, previous);
      sensor.stopStream();
      const auto c = sensor.counters();
      if (c.crc_errors > 0 || c.discarded_bytes > 0)
        std::fprintf(stderr, "ft300: %llu frames dropped for a wrong CRC, %llu stray bytes skipped\n",
                     static_cast<unsigned long long>(c.crc_errors), static_cast<unsigned long long>(c.discarded_bytes));
    } catch (const std::exception& e) {
      std::cerr << "error: " << e.what() << "\n";
      ctx.exit_code = 1;
    }
  });
}

}  // namespace sonospine::app
