#include "emulators/run_child.hpp"

#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>

namespace sonospine::emulators {

RunCommand splitRunCommand(int argc, char** argv) {
  RunCommand r;
  r.argc = argc;
  for (int i = 1; i < argc; ++i) {
    if (std::strcmp(argv[i], "--run") == 0) {
      r.argc = i;
      r.command.assign(argv + i + 1, argv + argc);
      break;
    }
  }
  return r;
}

int runChild(std::vector<std::string> argv, const std::map<std::string, std::string>& values) {
  if (argv.empty()) return 127;
  for (auto& a : argv)
    for (const auto& [key, value] : values)
      for (std::size_t at = a.find("{" + key + "}"); at != std::string::npos; at = a.find("{" + key + "}"))
        a.replace(at, key.size() + 2, value);
  std::vector<char*> args;
  for (auto& a : argv) args.push_back(a.data());
  args.push_back(nullptr);
  std::fflush(nullptr);
  const pid_t pid = ::fork();
  if (pid < 0) return 127;
  if (pid == 0) {
    ::execvp(args[0], args.data());
    std::fprintf(stderr, "cannot run %s: %s\n", args[0], std::strerror(errno));
    ::_exit(127);
  }
  int status = 0;
  while (::waitpid(pid, &status, 0) < 0) {
    if (errno != EINTR) return 127;
  }
  if (WIFEXITED(status)) return WEXITSTATUS(status);
  if (WIFSIGNALED(status)) return 128 + WTERMSIG(status);
  return 127;
}

}  // namespace sonospine::emulators
