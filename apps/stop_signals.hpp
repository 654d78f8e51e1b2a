#pragma once
// SIGINT (Ctrl-C), SIGTERM and SIGHUP as the operator's stop request, for
// the life of one StopSignals object: the first one sets a flag the command
// polls and prints the command's message; a second signal of the same kind
// ends the process at once (the handler resets itself). SIGPIPE is ignored
// meanwhile, so a console that goes away (a closed pipe, a hung-up terminal)
// cannot end the command on its next progress line: writes fail with EPIPE.
#include <array>
#include <csignal>

namespace sonospine::app {

class StopSignals {
 public:
  /// `message` (static storage: a string literal) is written to stderr on the first signal.
  explicit StopSignals(const char* message);
  ~StopSignals();
  StopSignals(const StopSignals&) = delete;
  StopSignals& operator=(const StopSignals&) = delete;

  /// True once a stop signal has arrived.
  static bool requested();
  /// The flag itself, for code that polls it (a signal handler writes it).
  static const volatile std::sig_atomic_t* flag();

 private:
  static constexpr std::array<int, 3> kSignals{SIGINT, SIGTERM, SIGHUP};
  std::array<struct sigaction, 3> previous_{};
  struct sigaction previous_pipe_ {};
};

}  // namespace sonospine::app
