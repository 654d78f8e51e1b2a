#include "stop_signals.hpp"

#include <unistd.h>

#include <cerrno>
#include <cstring>

namespace sonospine::app {

namespace {

// A signal handler can reach only static storage: one stop request per process.
volatile std::sig_atomic_t g_stop_requested = 0;
const char* g_stop_message = "";

extern "C" void onStopSignal(int) {
  const int saved_errno = errno;
  g_stop_requested = 1;
  [[maybe_unused]] const ssize_t n = write(STDERR_FILENO, g_stop_message, std::strlen(g_stop_message));
  errno = saved_errno;
}

}  // namespace

StopSignals::StopSignals(const char* message) {
  g_stop_requested = 0;
  g_stop_message = message;
  struct sigaction sa {};
  sa.sa_handler = onStopSignal;
  sigemptyset(&sa.sa_mask);
  sa.sa_flags = SA_RESETHAND;
  for (std::size_t i = 0; i < kSignals.size(); ++i) sigaction(kSignals[i], &sa, &previous_[i]);
  struct sigaction ignore {};
  ignore.sa_handler = SIG_IGN;
  sigemptyset(&ignore.sa_mask);
  sigaction(SIGPIPE, &ignore, &previous_pipe_);
}

StopSignals::~StopSignals() {
  for (std::size_t i = 0; i < kSignals.size(); ++i) sigaction(kSignals[i], &previous_[i], nullptr);
  sigaction(SIGPIPE, &previous_pipe_, nullptr);
}

bool StopSignals::requested() { return g_stop_requested != 0; }

const volatile std::sig_atomic_t* StopSignals::flag() { return &g_stop_requested; }

}  // namespace sonospine::app
