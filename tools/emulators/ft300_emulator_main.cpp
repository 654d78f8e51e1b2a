// ft300_emulator: the FT 300 emulator as a program, on a pseudo-terminal. Prints
// the device path and serves until SIGINT/SIGTERM, or runs one command against it:
//   ft300_emulator [--stream-at-start] [--wrench Fx,Fy,Fz,Mx,My,Mz] [--run CMD ARGS...]   ({device} is replaced)
#include <array>
#include <pthread.h>
#include <signal.h>

#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <sstream>
#include <string>
#include <vector>

#include "emulators/ft300_emulator.hpp"
#include "emulators/run_child.hpp"

int main(int argc, char** argv) {
  sonospine::emulators::Ft300EmulatorConfig cfg;
  std::array<double, 6> wrench{0.5, -1.25, 10.0, 0.012, -0.034, 0.005};
  std::vector<std::string> run;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--stream-at-start") cfg.stream_at_start = true;
    else if (a == "--wrench" && i + 1 < argc) {
      std::stringstream ss(argv[++i]);
      std::string item;
      for (std::size_t k = 0; k < 6; ++k) {
        if (!std::getline(ss, item, ',')) {
          std::fprintf(stderr, "ft300_emulator: --wrench needs six comma-separated numbers\n");
          return 2;
        }
        wrench[k] = std::stod(item);
      }
    } else if (a == "--run") {
      run.assign(argv + i + 1, argv + argc);
      break;
    } else {
      std::fprintf(stderr, "usage: ft300_emulator [--stream-at-start] [--wrench Fx,Fy,Fz,Mx,My,Mz] [--run CMD ARGS...]\n");
      return 2;
    }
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
  emu.setWrench(wrench);
  std::fprintf(stderr, "ft300_emulator: device %s\n", emu.devicePath().c_str());
  if (!run.empty()) {
    pthread_sigmask(SIG_UNBLOCK, &set, nullptr);
    return sonospine::emulators::runChild(run, {{"device", emu.devicePath()}});
  }
  int sig = 0;
  sigwait(&set, &sig);
  return 0;
}
