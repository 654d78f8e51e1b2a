// ft300_emulator: the FT 300 emulator as a program, on a pseudo-terminal. Prints
// the device path and serves until SIGINT/SIGTERM, or runs one command against it:
//   ft300_emulator [--stream-at-start] [--wrench Fx,Fy,Fz,Mx,My,Mz] [--run CMD ARGS...]   ({device} is replaced)
// The wrench is six finite numbers within the sensor's encodable range; a bad
// value exits 2 with a message.
#include <pthread.h>
#include <signal.h>

#include <CLI/CLI.hpp>
#include <array>
#include <csignal>
#include <cstdio>
#include <string>
#include <vector>

#include "emulators/ft300_emulator.hpp"
#include "emulators/run_child.hpp"

namespace {

/// Each component finite and within what the int16 stream can carry.
void checkWrench(const std::vector<double>& w) {
  for (std::size_t k = 0; k < w.size(); ++k) {
    const double limit = k < 3 ? 327.0 : 32.7;
    if (!(w[k] >= -limit && w[k] <= limit)) {
      char msg[160];
      std::snprintf(msg, sizeof msg, "component %zu is %g, expected a number from %g to %g %s", k + 1, w[k], -limit, limit,
                    k < 3 ? "N" : "N m");
      throw CLI::ValidationError("--wrench", msg);
    }
  }
}

}  // namespace

int main(int argc, char** argv) {
  sonospine::emulators::Ft300EmulatorConfig cfg;
  std::vector<double> wrench{0.5, -1.25, 10.0, 0.012, -0.034, 0.005};
  const sonospine::emulators::RunCommand run = sonospine::emulators::splitRunCommand(argc, argv);
  CLI::App app{"Robotiq FT 300 emulator on a pseudo-terminal", "ft300_emulator"};
  app.add_flag("--stream-at-start", cfg.stream_at_start, "Stream from power-up, as the sensor does after an unclean stop");
  // The stream encodes forces in 1/100 N and moments in 1/1000 N m as int16.
  app.add_option("--wrench", wrench, "Emulated wrench Fx,Fy,Fz (N, |F| <= 327),Mx,My,Mz (N m, |M| <= 32.7)")
      ->expected(6)
      ->delimiter(',')
      ->capture_default_str();
  app.footer("--run CMD ARGS...: run one command against the emulator ({device} is replaced)");
  try {
    app.parse(run.argc, argv);
    checkWrench(wrench);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? 0 : 2;
  }
  if (run.argc < argc && run.command.empty()) {
    std::fprintf(stderr, "%s: --run needs a command\n", "ft300_emulator");
    return 2;
  }
  sigset_t set;
  sigemptyset(&set);
  sigaddset(&set, SIGINT);
  sigaddset(&set, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &set, nullptr);
  sonospine::emulators::Ft300Emulator emu(cfg);
  try {
    emu.start();
  } catch (const std::exception& e) {
    std::fprintf(stderr, "error: %s\n", e.what());
    return 1;
  }
  emu.setWrench({wrench[0], wrench[1], wrench[2], wrench[3], wrench[4], wrench[5]});
  std::fprintf(stderr, "ft300_emulator: device %s\n", emu.devicePath().c_str());
  if (!run.command.empty()) {
    pthread_sigmask(SIG_UNBLOCK, &set, nullptr);
    return sonospine::emulators::runChild(run.command, {{"device", emu.devicePath()}});
  }
  int sig = 0;
  sigwait(&set, &sig);
  return 0;
}
