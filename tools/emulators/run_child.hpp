#pragma once
// Runs a command with placeholders replaced ("{name}" -> value) and returns its
// exit status, so an emulator can host a bring-up command against itself:
//   xarm_emulator --run sonospine xarm --host 127.0.0.1 --port {command_port}
#include <map>
#include <string>
#include <vector>

namespace sonospine::emulators {

/// Exit code of the child (128 + signal if it was killed, 127 if it could not be started).
int runChild(std::vector<std::string> argv, const std::map<std::string, std::string>& values);

}  // namespace sonospine::emulators
