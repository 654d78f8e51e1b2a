// sonospine trial: many scans over a manifest of subjects, modes, forces,
// seeds and faults, with one report (docs/trials.md).
//   sonospine trial MANIFEST.yaml --out DIR [--jobs N] [--backend local|slurm]
//                   [--dry-run] [--collect] [--no-wait]
// Each run is its own `sonospine scan` process into DIR/runs/<id>/. Running
// the same command again resumes: runs that finished are kept.
#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cerrno>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <thread>

#include "cli_checks.hpp"
#include "commands.hpp"
#include "stop_signals.hpp"
#include "sonospine/trial/local_pool.hpp"
#include "sonospine/trial/manifest.hpp"
#include "sonospine/trial/slurm_backend.hpp"
#include "sonospine/trial/trial_report.hpp"

namespace sonospine::app {

namespace {

struct TrialOptions {
  std::string manifest, out, backend = "local";
  int jobs = 1;
  bool dry_run = false, collect = false, no_wait = false;
  double poll_s = 5.0;
};

constexpr char kTrialStopMessage[] =
    "\nstop requested: the trial stops, finished runs are kept (again to end at once)\n";

/// DIR/.trial.lock held for the command's life: one trial per folder at a time.
class TrialDirLock {
 public:
  explicit TrialDirLock(const std::filesystem::path& dir) {
    const std::filesystem::path file = dir / ".trial.lock";
    fd_ = ::open(file.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
    if (fd_ < 0) throw std::runtime_error(file.string() + ": cannot open the trial lock");
    if (::flock(fd_, LOCK_EX | LOCK_NB) != 0) {
      ::close(fd_);
      throw std::runtime_error(dir.string() + ": another sonospine trial is running in this folder");
    }
  }
  ~TrialDirLock() { ::close(fd_); }
  TrialDirLock(const TrialDirLock&) = delete;
  TrialDirLock& operator=(const TrialDirLock&) = delete;

 private:
  int fd_ = -1;
};

std::string duration(double s) {
  char buf[32];
  const long t = static_cast<long>(s + 0.5);
  if (t >= 3600) {
    std::snprintf(buf, sizeof buf, "%ldh%02ldm", t / 3600, t / 60 % 60);
  } else {
    std::snprintf(buf, sizeof buf, "%ldm%02lds", t / 60, t % 60);
  }
  return buf;
}

/// Progress over the runs still to do: a bar on a terminal, a line per finished run otherwise.
class TrialProgress {
 public:
  TrialProgress(int total, int already_done, int to_run)
      : tty_(isatty(STDERR_FILENO) != 0), total_(total), done_before_(already_done), to_run_(to_run),
        t0_(std::chrono::steady_clock::now()) {}

  void finished(const trial::RunResult& r) {
    ++finished_;
    if (tty_) std::cerr << "\r\033[K";
    std::cerr << "[" << done_before_ + finished_ << "/" << total_ << "] " << r.spec->id << ": " << trial::runStateName(r.state);
    if (r.state == trial::RunState::Aborted && !r.figures.abort_reason.empty()) std::cerr << " (" << r.figures.abort_reason << ")";
    if (!r.problem.empty()) std::cerr << " (" << r.problem << ")";
    if (r.figures.force_rms_error_N) std::cerr << ", force rms error " << *r.figures.force_rms_error_N << " N";
    std::cerr << "; " << left() << "\n";
    tick(running_);
  }
  void tick(int running) {
    running_ = running;
    if (!tty_) return;
    const int done = done_before_ + finished_;
    const int filled = total_ > 0 ? 25 * done / total_ : 25;
    std::string bar(static_cast<std::size_t>(filled), '#');
    bar.resize(25, '.');
    std::cerr << "\r\033[K[" << bar << "] " << done << "/" << total_ << " runs, " << running << " running, elapsed "
              << duration(elapsed()) << ", " << left() << std::flush;
  }
  void end() const {
    if (tty_) std::cerr << "\r\033[K";
  }

 private:
  double elapsed() const { return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0_).count(); }
  std::string left() const {
    if (finished_ == 0) return "time left unknown";
    return "about " + duration(elapsed() / finished_ * (to_run_ - finished_)) + " left";
  }
  bool tty_;
  int total_, done_before_, to_run_, finished_ = 0, running_ = 0;
  std::chrono::steady_clock::time_point t0_;
};

void printOutcome(const trial::TrialPlan& plan, const std::vector<trial::RunResult>& runs) {
  const nlohmann::json a = trial::aggregateJson(runs);
  std::printf("%zu runs: %d completed, %d aborted, %d crashed, %d failed, %d pending\n", runs.size(), a["completed"].get<int>(),
              a["aborted"].get<int>(), a["crashed"].get<int>(), a["failed"].get<int>(), a["pending"].get<int>());
  for (const auto& [mode, m] : a["modes"].items()) {
    const nlohmann::json& f = m["force_rms_error_N"];
    if (f["median"].is_number())
      std::printf("  %s: force rms error median %.2f N, max %.2f N over %d runs\n", mode.c_str(), f["median"].get<double>(),
                  f["max"].get<double>(), f["n"].get<int>());
  }
  const nlohmann::json& c = a["cobb"];
  if (c["curves"].get<int>() > 0)
    std::printf("  Cobb: MAE %.2f deg, mean error %.2f deg, 95 %% limits %.2f to %.2f deg over %d curves\n",
                c["mean_absolute_error_deg"].get<double>(), c["mean_error_deg"].get<double>(),
                c["limits_of_agreement_deg"][0].get<double>(), c["limits_of_agreement_deg"][1].get<double>(),
                c["curves"].get<int>());
  std::printf("report: %s\n", (plan.out_dir / "trial.html").c_str());
}

/// The Slurm job this folder submitted last, if it still has tasks queued or
/// running: submitting the pending runs again would run them twice.
void refuseWhileJobRuns(const std::filesystem::path& out_dir) {
  std::ifstream in(out_dir / "slurm" / "job_id");
  std::string job;
  if (!(in >> job)) return;
  int queued = 0;
  try {
    queued = trial::tasksInQueue(job);
  } catch (const std::exception& e) {
    throw std::runtime_error("cannot ask Slurm about job " + job + " of this trial (" + e.what() +
                             "): is it still running? Delete " + (out_dir / "slurm" / "job_id").string() + " if not");
  }
  if (queued > 0)
    throw std::runtime_error("Slurm job " + job + " of this trial still has " + std::to_string(queued) +
                             " tasks queued or running: wait for it (or --collect what it has done), or scancel " + job);
}

std::vector<std::string> stateNames(const std::vector<trial::RunResult>& runs) {
  std::vector<std::string> s;
  for (const trial::RunResult& r : runs) s.push_back(trial::runStateName(r.state));
  return s;
}

/// The local backend; returns false when it was interrupted.
bool runLocally(const trial::TrialPlan& plan, const std::vector<int>& to_run, const std::filesystem::path& exe, int jobs,
                int already_done) {
  std::vector<const trial::RunSpec*> specs;
  for (const int i : to_run) specs.push_back(&plan.runs[static_cast<std::size_t>(i)]);
  TrialProgress progress(static_cast<int>(plan.runs.size()), already_done, static_cast<int>(to_run.size()));
  int running = 0;
  trial::PoolEvents events;
  events.on_start = [&](const trial::RunSpec&) { ++running; };
  events.on_finish = [&](const trial::RunSpec& r, const trial::RunStatus& s) {
    --running;
    progress.finished(trial::collectRun(plan, r, s.command));
  };
  events.on_tick = [&] { progress.tick(running); };
  trial::LocalPoolConfig cfg;
  cfg.jobs = jobs;
  cfg.poll_s = 0.2;
  const trial::PoolOutcome outcome = trial::runLocalPool(plan, specs, exe, cfg, events, StopSignals::flag());
  progress.end();
  return !outcome.interrupted;
}

/// The Slurm backend: submit, then (unless no_wait) wait; returns false when interrupted while waiting.
bool runOnSlurm(const trial::TrialPlan& plan, const std::vector<int>& to_run, const std::filesystem::path& exe,
                const TrialOptions& o, const std::filesystem::path& script, int already_done) {
  const std::string job = trial::submitArrayJob(script);
  {
    std::ofstream(plan.out_dir / "slurm" / "job_id") << job << "\n";
  }
  std::printf("submitted Slurm array job %s (%zu tasks, at most %d at once)\n", job.c_str(), to_run.size(), o.jobs);
  std::fflush(stdout);
  if (o.no_wait) return true;
  TrialProgress progress(static_cast<int>(plan.runs.size()), already_done, static_cast<int>(to_run.size()));
  std::vector<bool> reported(to_run.size(), false);
  int queue_failures = 0;
  while (true) {
    int in_queue = 0;
    try {
      in_queue = trial::tasksInQueue(job);
      queue_failures = 0;
    } catch (const std::exception&) {
      // Ctrl-C reaches squeue too (it runs in the terminal's process group); a
      // busy controller may not answer once: ask again before giving up.
      if (!StopSignals::requested() && ++queue_failures >= 5) throw;
      in_queue = 1;
    }
    for (std::size_t k = 0; k < to_run.size(); ++k) {
      if (reported[k]) continue;
      const trial::RunSpec& r = plan.runs[static_cast<std::size_t>(to_run[k])];
      const trial::RunResult res = trial::collectRun(plan, r, plan.commandLine(r, exe));
      if (res.state == trial::RunState::Pending) continue;
      reported[k] = true;
      progress.finished(res);
    }
    if (in_queue == 0) break;
    progress.tick(in_queue);
    for (int i = 0; i < static_cast<int>(o.poll_s * 10) && !StopSignals::requested(); ++i)
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    if (StopSignals::requested()) {
      progress.end();
      std::fprintf(stderr, "the Slurm job %s keeps running: collect it later with --collect, or stop it with scancel %s\n",
                   job.c_str(), job.c_str());
      return false;
    }
  }
  progress.end();
  return true;
}

int runTrial(const TrialOptions& o) {
  trial::Manifest manifest;
  try {
    manifest = trial::loadManifest(o.manifest);
  } catch (const trial::ManifestError& e) {
    printError(e.what());
    return kExitUsage;
  }
  std::filesystem::create_directories(o.out);
  const TrialDirLock lock(o.out);
  const std::filesystem::path exe = trial::currentExecutable();
  const trial::TrialPlan plan = trial::planTrial(manifest, o.out);
  if (plan.runs.empty()) throw std::runtime_error(o.manifest + ": the manifest gives no runs");
  const std::filesystem::path record = plan.out_dir / "manifest.yaml";  // what the trial ran, for the record
  std::error_code same_ec;
  if (!std::filesystem::equivalent(o.manifest, record, same_ec))
    std::filesystem::copy_file(o.manifest, record, std::filesystem::copy_options::overwrite_existing);

  std::vector<trial::RunResult> results = trial::collectTrial(plan, exe);
  std::vector<int> to_run;
  for (std::size_t i = 0; i < results.size(); ++i)
    if (results[i].state == trial::RunState::Pending) to_run.push_back(static_cast<int>(i));
  const int already_done = static_cast<int>(plan.runs.size() - to_run.size());
  trial::writeRunList(plan.out_dir / "run_list.tsv", plan, stateNames(results), exe);

  std::filesystem::path script;
  if (o.backend == "slurm" && !to_run.empty() && !o.collect && !o.dry_run) refuseWhileJobRuns(plan.out_dir);
  if (o.backend == "slurm" && !to_run.empty() && !o.collect) {
    std::filesystem::create_directories(plan.out_dir / "slurm");
    trial::SlurmScriptConfig cfg;
    cfg.jobs = o.jobs;
    cfg.working_dir = std::filesystem::current_path();
    script = plan.out_dir / "slurm" / "trial.sbatch";
    std::ofstream(script) << trial::sbatchScript(plan, to_run, exe, cfg);
    std::filesystem::permissions(script, std::filesystem::perms::owner_exec, std::filesystem::perm_options::add);
  }
  std::printf("trial %s: %zu runs, %d finished before, %zu to run (%s backend, %d at a time)\n", o.manifest.c_str(),
              plan.runs.size(), already_done, to_run.size(), o.backend.c_str(), o.jobs);
  if (o.dry_run) {
    std::printf("run list: %s\n", (plan.out_dir / "run_list.tsv").c_str());
    if (!script.empty()) std::printf("array script: %s\n", script.c_str());
    return kExitOk;
  }
  std::fflush(stdout);

  bool complete = true;
  if (!o.collect && !to_run.empty()) {
    const StopSignals signals(kTrialStopMessage);
    complete = o.backend == "slurm" ? runOnSlurm(plan, to_run, exe, o, script, already_done)
                                    : runLocally(plan, to_run, exe, o.jobs, already_done);
    if (o.no_wait && o.backend == "slurm") {
      std::printf("collect the results when the job has finished: sonospine trial %s --out %s --collect\n",
                  o.manifest.c_str(), o.out.c_str());
      return kExitOk;
    }
  }
  results = trial::collectTrial(plan, exe);
  trial::writeTrialFiles(plan, o.manifest, results);
  trial::writeRunList(plan.out_dir / "run_list.tsv", plan, stateNames(results), exe);
  printOutcome(plan, results);
  if (!complete) {
    std::fprintf(stderr, "interrupted: run the same command again to run the unfinished runs\n");
    return 130;
  }
  const auto pending = std::count_if(results.begin(), results.end(),
                                     [](const trial::RunResult& r) { return r.state == trial::RunState::Pending; });
  if (pending > 0) {
    std::fprintf(stderr, "%ld runs have no result yet (%s): run the same command again to run them\n",
                 static_cast<long>(pending), o.collect ? "not run, or still running" : "their tasks ended without a status");
    return kExitFailure;
  }
  return kExitOk;
}

}  // namespace

void addTrialCommand(CLI::App& app, CommandContext& ctx) {
  auto o = std::make_shared<TrialOptions>();
  o->jobs = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  CLI::App* cmd = app.add_subcommand("trial", "Run many scans over a manifest of subjects, modes and seeds (docs/trials.md)");
  cmd->add_option("manifest", o->manifest, "Trial manifest (YAML)")->required()->check(inputFile());
  cmd->add_option("--out", o->out, "Trial folder (DIR/runs/<id>/, trial.csv, trial.json, trial.html)")->required();
  cmd->add_option("--jobs", o->jobs, "Scans at once (Slurm: array tasks at once); default: this machine's cores")->check(CLI::Range(1, 4096))->capture_default_str();
  cmd->add_option("--backend", o->backend, "Where the scans run")->check(CLI::IsMember({"local", "slurm"}))->capture_default_str();
  auto* dry = cmd->add_flag("--dry-run", o->dry_run, "Plan only: write the run list (and the Slurm script), run nothing");
  auto* collect = cmd->add_flag("--collect", o->collect, "Run nothing: collect the finished runs into the trial files");
  cmd->add_flag("--no-wait", o->no_wait, "Slurm: submit and return (collect later with --collect)");
  cmd->add_option("--poll-seconds", o->poll_s, "Slurm: how often the queue is asked")->check(finiteRange(0.2, 600.0))->capture_default_str();
  dry->excludes(collect);
  cmd->callback([o, &ctx] {
    if (o->no_wait && o->backend != "slurm") {
      printError("--no-wait needs --backend slurm");
      ctx.exit_code = kExitUsage;
      return;
    }
    try {
      ctx.exit_code = runTrial(*o);
    } catch (const std::exception& e) {
      printError(e.what());
      ctx.exit_code = kExitFailure;
    }
  });
}

}  // namespace sonospine::app
