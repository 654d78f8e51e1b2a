// xarm_emulator: the xArm controller emulator as a program, for bring-up without
// the arm. Serves until SIGINT/SIGTERM, or runs one command against itself:
//   xarm_emulator [--bind ADDR] [--command-port N] [--realtime-port N] [--develop-port N]
//                 [--run CMD ARGS...]   ({command_port} {realtime_port} {develop_port} are replaced)
#include <pthread.h>
#include <signal.h>

#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "emulators/run_child.hpp"
#include "emulators/xarm_emulator.hpp"

int main(int argc, char** argv) {
  sonospine::emulators::XArmEmulatorConfig cfg;
  std::vector<std::string> run;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto value = [&]() -> std::string {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "xarm_emulator: %s needs a value\n", a.c_str());
        std::exit(2);
      }
      return argv[++i];
    };
    if (a == "--bind") cfg.bind_address = value();
    else if (a == "--command-port") cfg.command_port = static_cast<std::uint16_t>(std::stoi(value()));
    else if (a == "--realtime-port") cfg.realtime_port = static_cast<std::uint16_t>(std::stoi(value()));
    else if (a == "--develop-port") cfg.develop_port = static_cast<std::uint16_t>(std::stoi(value()));
    else if (a == "--run") {
      run.assign(argv + i + 1, argv + argc);
      break;
    } else {
      std::fprintf(stderr, "usage: xarm_emulator [--bind ADDR] [--command-port N] [--realtime-port N] "
                           "[--develop-port N] [--run CMD ARGS...]\n");
      return 2;
    }
  }
  sigset_t set;
  sigemptyset(&set);
  sigaddset(&set, SIGINT);
  sigaddset(&set, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &set, nullptr);  // before the server thread starts
  sonospine::emulators::XArmEmulator emu(cfg);
  try {
    emu.start();
  } catch (const std::exception& e) {
    std::fprintf(stderr, "error: %s\n", e.what());
    return 1;
  }
  std::fprintf(stderr, "xarm_emulator: command port %u, report ports %u (30000 layout) and %u (30003 layout)\n",
               emu.commandPort(), emu.realtimePort(), emu.developPort());
  if (!run.empty()) {
    pthread_sigmask(SIG_UNBLOCK, &set, nullptr);
    return sonospine::emulators::runChild(run, {{"command_port", std::to_string(emu.commandPort())},
                                                {"realtime_port", std::to_string(emu.realtimePort())},
                                                {"develop_port", std::to_string(emu.developPort())}});
  }
  int sig = 0;
  sigwait(&set, &sig);
  return 0;
}
