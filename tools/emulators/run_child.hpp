#pragma once
// Runs a command with placeholders replaced ("{name}" -> value) and returns its
// exit status, so an emulator can host a bring-up command against itself:
//   xarm_emulator --run sonospine xarm --host 127.0.0.1 --port {command_port}
#include <map>
#include <string>
#include <vector>

namespace sonospine::emulators {

/// An emulator's command line split at the first "--run": argc counts the
/// emulator's own arguments (argv[0] included), command is what follows
/// "--run" (empty without it).
struct RunCommand {
  int argc = 0;
  std::vector<std::string> command;
};
RunCommand splitRunCommand(int argc, char** argv);

/// Exit code of the child (128 + signal if it was killed, 127 if it could not be started).
int runChild(std::vector<std::string> argv, const std::map<std::string, std::string>& values);

}  // namespace sonospine::emulators
