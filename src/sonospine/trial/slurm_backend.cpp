#include "sonospine/trial/slurm_backend.hpp"

#include <sys/wait.h>

#include <algorithm>
#include <array>
#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <stdexcept>

namespace sonospine::trial {

namespace {

/// Runs a command line through /bin/sh and returns its exit code and output (stdout and stderr).
std::pair<int, std::string> capture(const std::string& command_line) {
  FILE* p = ::popen((command_line + " 2>&1").c_str(), "r");
  if (!p) throw std::runtime_error("cannot run: " + command_line);
  std::string out;
  std::array<char, 4096> buf{};
  while (const std::size_t n = std::fread(buf.data(), 1, buf.size(), p)) out.append(buf.data(), n);
  const int status = ::pclose(p);
  const int code = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + (WIFSIGNALED(status) ? WTERMSIG(status) : 0);
  return {code, out};
}

std::string trimmed(std::string s) {
  while (!s.empty() && (s.back() == '\n' || s.back() == '\r' || s.back() == ' ')) s.pop_back();
  return s;
}

std::string oneLine(std::string s) {
  s = trimmed(std::move(s));
  std::replace(s.begin(), s.end(), '\n', ' ');
  return s;
}

}  // namespace

std::string arraySpec(std::vector<int> indices, int jobs) {
  if (indices.empty()) throw std::invalid_argument("arraySpec: no indices");
  if (jobs < 1) throw std::invalid_argument("arraySpec: jobs must be at least 1");
  std::sort(indices.begin(), indices.end());
  indices.erase(std::unique(indices.begin(), indices.end()), indices.end());
  std::string out;
  for (std::size_t i = 0; i < indices.size();) {
    std::size_t j = i;
    while (j + 1 < indices.size() && indices[j + 1] == indices[j] + 1) ++j;
    if (!out.empty()) out += ',';
    out += std::to_string(indices[i]);
    if (j > i) out += '-' + std::to_string(indices[j]);
    i = j + 1;
  }
  return out + '%' + std::to_string(jobs);
}

std::string sbatchScript(const TrialPlan& plan, const std::vector<int>& indices, const std::filesystem::path& exe,
                         const SlurmScriptConfig& cfg) {
  const std::filesystem::path slurm_dir = plan.out_dir / "slurm";
  // #SBATCH lines take no shell quoting: a folder with white space cannot be
  // named there, and '%' would be read as one of Slurm's filename patterns.
  for (const std::filesystem::path& p : {plan.out_dir, cfg.working_dir}) {
    if (p.string().find_first_of(" \t\n\r") != std::string::npos)
      throw std::runtime_error(p.string() + ": the Slurm backend needs folder names without white space");
  }
  std::string output = (slurm_dir / "task-").string();
  for (std::size_t at = 0; (at = output.find('%', at)) != std::string::npos; at += 2) output.insert(at, 1, '%');
  output += "%a.out";
  std::ostringstream s;
  s << "#!/bin/bash\n"
    << "# sonospine trial: one array task per run (docs/trials.md). Written by\n"
    << "# `sonospine trial --backend slurm`; DIR/run_list.tsv maps task index to run.\n"
    << "#SBATCH --job-name=" << cfg.job_name << "\n"
    << "#SBATCH --array=" << arraySpec(indices, cfg.jobs) << "\n"
    << "#SBATCH --ntasks=1\n"
    << "#SBATCH --cpus-per-task=" << cfg.cpus_per_task << "\n"
    << "#SBATCH --output=" << output << "\n"
    << "#SBATCH --chdir=" << cfg.working_dir.string() << "\n"
    << "set -u\n"
    << "case \"${SLURM_ARRAY_TASK_ID:?not started as a Slurm array task}\" in\n";
  for (const int i : indices) {
    const RunSpec& r = plan.runs.at(static_cast<std::size_t>(i));
    const std::filesystem::path dir = plan.runDir(r);
    const std::string command = plan.commandLine(r, exe);
    s << "  " << i << ")\n"
      << "    run_dir=" << shellQuoted({dir.string()}) << "\n"
      << "    command_json=" << shellQuoted({nlohmann::json(command).dump()}) << "\n"
      << "    set -- " << command << " ;;\n";
  }
  s << "  *) echo \"no run for array task $SLURM_ARRAY_TASK_ID\" >&2; exit 2 ;;\n"
    << "esac\n"
    << "rm -rf \"$run_dir\" && mkdir -p \"$run_dir\" || exit 1\n"
    << "start_ns=$(date +%s%N)\n"
    << "\"$@\" </dev/null >\"$run_dir/scan.log\" 2>&1\n"
    << "code=$?\n"
    << "end_ns=$(date +%s%N)\n"
    << "signal=0\n"
    << "if [ \"$code\" -gt 128 ]; then signal=$((code - 128)); fi\n"
    << "wall_ms=$(( (end_ns - start_ns) / 1000000 ))\n"
    << "host_json=$(hostname | sed 's/[\\\\\"]//g')\n"
    << "printf '{\"exit_code\": %d, \"signal\": %d, \"wall_s\": %d.%03d, \"backend\": \"slurm\", \"host\": \"%s\", "
       "\"command\": %s}\\n' \\\n"
    << "  \"$code\" \"$signal\" $((wall_ms / 1000)) $((wall_ms % 1000)) \"$host_json\" \"$command_json\" "
       ">\"$run_dir/status.json.tmp\" &&\n"
    << "  mv -f \"$run_dir/status.json.tmp\" \"$run_dir/status.json\"\n"
    << "exit \"$code\"\n";
  return s.str();
}

void writeRunList(const std::filesystem::path& file, const TrialPlan& plan, const std::vector<std::string>& states,
                  const std::filesystem::path& exe) {
  if (states.size() != plan.runs.size()) throw std::invalid_argument("writeRunList: one state per run");
  std::ofstream out(file, std::ios::trunc);
  out << "index\tid\tstate\tcommand\n";
  for (std::size_t i = 0; i < plan.runs.size(); ++i) {
    const RunSpec& r = plan.runs[i];
    out << i << '\t' << r.id << '\t' << states[i] << '\t' << plan.commandLine(r, exe) << '\n';
  }
  if (!out.flush()) throw std::runtime_error(file.string() + ": cannot write");
}

std::string submitArrayJob(const std::filesystem::path& script) {
  const auto [code, out] = capture("sbatch --parsable " + shellQuoted({script.string()}));
  if (code == 127) throw std::runtime_error("sbatch not found: is this a Slurm submit host? (PATH, SLURM_CONF)");
  if (code != 0) throw std::runtime_error("sbatch refused " + script.string() + ": " + oneLine(out));
  // --parsable prints "jobid" or "jobid;cluster" (after any warnings).
  std::string last = trimmed(out);
  if (const auto nl = last.rfind('\n'); nl != std::string::npos) last = last.substr(nl + 1);
  const std::string id = last.substr(0, last.find(';'));
  if (id.empty() || id.find_first_not_of("0123456789") != std::string::npos)
    throw std::runtime_error("sbatch printed no job id: " + oneLine(out));
  return id;
}

int tasksInQueue(const std::string& job_id) {
  const auto [code, out] = capture("squeue -h -r -j " + shellQuoted({job_id}) + " -o %i");
  if (code != 0) {
    // A job that left the queue a while ago is unknown to squeue: nothing left.
    if (out.find("Invalid job id") != std::string::npos) return 0;
    throw std::runtime_error("squeue -j " + job_id + ": " + oneLine(out));
  }
  int n = 0;
  std::istringstream in(out);
  for (std::string line; std::getline(in, line);) n += !trimmed(line).empty();
  return n;
}

}  // namespace sonospine::trial
