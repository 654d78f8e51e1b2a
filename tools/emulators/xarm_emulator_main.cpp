// xarm_emulator: the xArm controller emulator as a program, for bring-up without
// the arm. Serves until SIGINT/SIGTERM, or runs one command against itself:
//   xarm_emulator [--bind ADDR] [--command-port N] [--realtime-port N] [--develop-port N]
//                 [--run CMD ARGS...]   ({command_port} {realtime_port} {develop_port} are replaced)
// Ports are 0 (an ephemeral port) to 65535; a bad value exits 2 with a message.
#include <arpa/inet.h>
#include <pthread.h>
#include <signal.h>

#include <CLI/CLI.hpp>
#include <csignal>
#include <cstdio>
#include <string>
#include <vector>

#include "emulators/run_child.hpp"
#include "emulators/xarm_emulator.hpp"

int main(int argc, char** argv) {
  sonospine::emulators::XArmEmulatorConfig cfg;
  const sonospine::emulators::RunCommand run = sonospine::emulators::splitRunCommand(argc, argv);
  CLI::App app{"xArm controller emulator (command port, 30000 and 30003 report streams)", "xarm_emulator"};
  app.add_option("--bind", cfg.bind_address, "Address to listen on")
      ->capture_default_str()
      ->check([](const std::string& a) {
        in_addr ip{};
        return ::inet_pton(AF_INET, a.c_str(), &ip) == 1 ? std::string() : std::string("expected an IPv4 address such as 127.0.0.1");
      });
  app.add_option("--command-port", cfg.command_port, "Command port (0: an ephemeral port)")->check(CLI::Range(0, 65535));
  app.add_option("--realtime-port", cfg.realtime_port, "Report port, 30000 layout (0: ephemeral)")->check(CLI::Range(0, 65535));
  app.add_option("--develop-port", cfg.develop_port, "Report port, 30003 layout (0: ephemeral)")->check(CLI::Range(0, 65535));
  app.footer("--run CMD ARGS...: run one command against the emulator ({command_port}, {realtime_port}, {develop_port} are replaced)");
  try {
    app.parse(run.argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? 0 : 2;
  }
  if (run.argc < argc && run.command.empty()) {
    std::fprintf(stderr, "%s: --run needs a command\n", "xarm_emulator");
    return 2;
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
  if (!run.command.empty()) {
    pthread_sigmask(SIG_UNBLOCK, &set, nullptr);
    return sonospine::emulators::runChild(run.command, {{"command_port", std::to_string(emu.commandPort())},
                                                {"realtime_port", std::to_string(emu.realtimePort())},
                                                {"develop_port", std::to_string(emu.developPort())}});
  }
  int sig = 0;
  sigwait(&set, &sig);
  return 0;
}
