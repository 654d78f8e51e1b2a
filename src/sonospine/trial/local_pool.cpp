#include "sonospine/trial/local_pool.hpp"

#include <fcntl.h>
#include <sys/file.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstring>
#include <stdexcept>
#include <thread>

namespace sonospine::trial {

namespace {

using Clock = std::chrono::steady_clock;

struct Child {
  const RunSpec* run = nullptr;
  pid_t pid = -1;
  Clock::time_point start;
  std::string command;
};

/// fork + exec of argv with stdout and stderr to `log`, stdin from /dev/null.
pid_t spawn(const std::vector<std::string>& argv, const std::filesystem::path& log) {
  std::vector<char*> args;
  for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
  args.push_back(nullptr);
  const pid_t parent = ::getpid();
  const pid_t pid = ::fork();
  if (pid < 0) throw std::runtime_error(std::string("cannot start a scan process: ") + std::strerror(errno));
  if (pid == 0) {
    ::setpgid(0, 0);  // terminal signals go to the trial, which stops its runs itself
    ::prctl(PR_SET_PDEATHSIG, SIGTERM);
    if (::getppid() != parent) ::_exit(127);
    for (int s : {SIGINT, SIGTERM, SIGHUP, SIGPIPE}) ::signal(s, SIG_DFL);
    sigset_t none;
    sigemptyset(&none);
    ::sigprocmask(SIG_SETMASK, &none, nullptr);
    const int out = ::open(log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    const int in = ::open("/dev/null", O_RDONLY);
    if (out < 0 || in < 0) ::_exit(127);
    ::dup2(in, 0);
    ::dup2(out, 1);
    ::dup2(out, 2);
    ::execv(args[0], args.data());
    const char msg[] = "cannot execute the sonospine binary\n";
    (void)!::write(2, msg, sizeof msg - 1);
    ::_exit(127);
  }
  ::setpgid(pid, pid);  // also here: a stop right after the fork must reach the child's group
  return pid;
}

RunStatus statusOf(int wstatus, const Child& c) {
  RunStatus s;
  if (WIFSIGNALED(wstatus)) {
    s.signal = WTERMSIG(wstatus);
    s.exit_code = 128 + s.signal;
  } else {
    s.exit_code = WEXITSTATUS(wstatus);
  }
  s.wall_s = std::chrono::duration<double>(Clock::now() - c.start).count();
  s.backend = "local";
  s.host = hostName();
  s.command = c.command;
  return s;
}

/// DIR/runs/<id>.lock, locked (flock) and handed to the run's process: the
/// descriptor survives the exec, so the lock is held until the scan itself
/// exits, even when the trial that started it was killed. A resumed trial
/// waits for it before it clears the folder; refuses when it does not come.
int lockRunFolder(const std::filesystem::path& dir, double timeout_s) {
  const std::filesystem::path lock = dir.string() + ".lock";
  std::error_code ec;
  std::filesystem::create_directories(dir.parent_path(), ec);  // DIR/runs
  const int fd = ::open(lock.c_str(), O_RDWR | O_CREAT, 0644);  // no O_CLOEXEC: the scan keeps it
  if (fd < 0) throw std::runtime_error(lock.string() + ": cannot open (" + std::strerror(errno) + ")");
  const auto deadline = Clock::now() + std::chrono::duration<double>(timeout_s);
  while (::flock(fd, LOCK_EX | LOCK_NB) != 0) {
    if (Clock::now() > deadline) {
      ::close(fd);
      throw std::runtime_error(dir.string() + ": a scan of an earlier trial is still running there (it holds " +
                               lock.filename().string() + ")");
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  return fd;
}

void stopChildren(std::vector<Child>& running, double grace_s) {
  for (const Child& c : running) ::kill(-c.pid, SIGTERM);
  const auto deadline = Clock::now() + std::chrono::duration<double>(grace_s);
  while (!running.empty()) {
    std::erase_if(running, [](const Child& c) {
      int ws = 0;
      return ::waitpid(c.pid, &ws, WNOHANG) == c.pid;
    });
    if (running.empty()) break;
    if (Clock::now() > deadline) {
      for (const Child& c : running) ::kill(-c.pid, SIGKILL);
      for (const Child& c : running) ::waitpid(c.pid, nullptr, 0);
      running.clear();
      break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
}

}  // namespace

std::filesystem::path currentExecutable() {
  std::error_code ec;
  const std::filesystem::path p = std::filesystem::read_symlink("/proc/self/exe", ec);
  if (ec) throw std::runtime_error("cannot find the sonospine binary (/proc/self/exe): " + ec.message());
  return p;
}

namespace {

/// Writes the status of every child that has exited and drops it from `running`.
void reapFinished(const TrialPlan& plan, std::vector<Child>& running, PoolOutcome& outcome, const PoolEvents& events) {
  for (auto it = running.begin(); it != running.end();) {
    int ws = 0;
    if (::waitpid(it->pid, &ws, WNOHANG) != it->pid) {
      ++it;
      continue;
    }
    const RunStatus s = statusOf(ws, *it);
    writeRunStatus(plan.runDir(*it->run), s);
    ++outcome.finished;
    if (events.on_finish) events.on_finish(*it->run, s);
    it = running.erase(it);
  }
}

Child startRun(const TrialPlan& plan, const RunSpec& r, const std::filesystem::path& exe, const LocalPoolConfig& cfg) {
  const std::filesystem::path dir = plan.runDir(r);
  const int lock = lockRunFolder(dir, cfg.earlier_scan_timeout_s);
  std::error_code ec;
  std::filesystem::remove_all(dir, ec);  // an unfinished run starts from nothing
  std::filesystem::create_directories(dir, ec);
  if (ec) {
    ::close(lock);
    throw std::runtime_error(dir.string() + ": cannot create the run folder (" + ec.message() + ")");
  }
  const std::vector<std::string> argv = r.command(exe, dir);
  try {
    Child c{&r, spawn(argv, dir / "scan.log"), Clock::now(), shellQuoted(argv)};
    ::close(lock);  // the child holds it now
    return c;
  } catch (...) {
    ::close(lock);
    throw;
  }
}

}  // namespace

PoolOutcome runLocalPool(const TrialPlan& plan, const std::vector<const RunSpec*>& to_run, const std::filesystem::path& exe,
                         const LocalPoolConfig& cfg, const PoolEvents& events, const volatile std::sig_atomic_t* stop) {
  if (cfg.jobs < 1) throw std::invalid_argument("runLocalPool: jobs must be at least 1");
  PoolOutcome outcome;
  std::vector<Child> running;
  std::size_t next = 0;
  try {
    while (next < to_run.size() || !running.empty()) {
      reapFinished(plan, running, outcome, events);  // first: a run that ended before a stop keeps its status
      if (stop && *stop) {
        stopChildren(running, cfg.stop_grace_s);
        outcome.interrupted = true;
        return outcome;
      }
      while (running.size() < static_cast<std::size_t>(cfg.jobs) && next < to_run.size()) {
        const RunSpec& r = *to_run[next++];
        running.push_back(startRun(plan, r, exe, cfg));
        if (events.on_start) events.on_start(r);
      }
      if (events.on_tick) events.on_tick();
      std::this_thread::sleep_for(std::chrono::duration<double>(cfg.poll_s));
    }
  } catch (...) {
    stopChildren(running, cfg.stop_grace_s);  // no scan outlives a failed trial
    throw;
  }
  return outcome;
}

}  // namespace sonospine::trial
