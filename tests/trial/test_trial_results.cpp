// Collected results and aggregates against hand computation; the local pool
// and the Slurm array script run against a stand-in scan binary (a shell
// script writing a summary.json), so the bookkeeping is tested without scans.
#include <gtest/gtest.h>

#include <sys/stat.h>

#include <cmath>
#include <cstdlib>
#include <csignal>
#include <filesystem>
#include <fstream>
#include <set>
#include <thread>

#include "sonospine/trial/local_pool.hpp"
#include "sonospine/trial/manifest.hpp"
#include "temp_dir.hpp"
#include "sonospine/trial/run_status.hpp"
#include "sonospine/trial/slurm_backend.hpp"
#include "sonospine/trial/trial_report.hpp"
#include "sonospine/trial/trial_results.hpp"

namespace sonospine::trial {
namespace {

/// A stand-in for `sonospine scan`: writes summary.json into --out with
/// force rms error = seed / 10 N, Cobb estimate = truth + seed - 2, and
/// aborts (exit 3) for seed 3, crashes (SIGSEGV) for seed 4, sleeps for seed 9.
std::filesystem::path fakeScanBinary(const std::filesystem::path& dir) {
  const std::filesystem::path exe = dir / "fake-sonospine";
  std::ofstream(exe) << R"(#!/bin/bash
out= seed=
while [ $# -gt 0 ]; do
  case "$1" in --out) out=$2; shift;; --seed) seed=$2; shift;; esac; shift
done
echo "fake scan seed $seed"
[ "$seed" = 9 ] && sleep "${FAKE_SCAN_SLEEP_S:-60}"
[ "$seed" = 4 ] && kill -SEGV $$
aborted=false reason=null code=0
if [ "$seed" = 3 ]; then aborted=true; reason='"force_limit: the true force reached 31 N"'; code=3; fi
cat > "$out/summary.json" <<JSON
{"settings": {"force_N": 10},
 "force": {"rms_error_N": 0.$seed, "max_abs_error_N": $seed.5},
 "pose": {"lateral_rms_mm": 1.$seed, "orientation_rms_deg": 2.$seed},
 "curvature": {"estimated_deg": $((20 + seed - 2)), "true_deg": 20, "curve_type": "single"},
 "timing": {"real_time_factor": 3.0},
 "safety": {"aborted": $aborted, "abort_reason": $reason}}
JSON
exit $code
)";
  std::filesystem::permissions(exe, std::filesystem::perms::owner_all);
  return exe;
}

TrialPlan planFor(const std::string& seeds, const std::filesystem::path& out) {
  return planTrial(parseManifest("subjects: [subject-1]\nseeds: " + seeds + "\n", "m.yaml", "."), out);
}

LocalPoolConfig fastPool() {
  LocalPoolConfig c;
  c.jobs = 2;
  c.poll_s = 0.01;
  c.stop_grace_s = 1.0;
  return c;
}

std::vector<const RunSpec*> allRuns(const TrialPlan& p) {
  std::vector<const RunSpec*> v;
  for (const RunSpec& r : p.runs) v.push_back(&r);
  return v;
}

TEST(Agreement, MatchesHandComputation) {
  const Agreement a = agreementOf({12, 21, 29, 43}, {10, 20, 30, 40});  // differences 2, 1, -1, 3
  EXPECT_EQ(a.n, 4);
  EXPECT_DOUBLE_EQ(a.mean_difference, 1.25);
  EXPECT_DOUBLE_EQ(a.mean_absolute_error, 1.75);
  const double sd = std::sqrt((0.75 * 0.75 + 0.25 * 0.25 + 2.25 * 2.25 + 1.75 * 1.75) / 3.0);
  EXPECT_NEAR(a.sd_difference, sd, 1e-12);
  EXPECT_NEAR(a.lower_limit, 1.25 - 1.96 * sd, 1e-12);
  EXPECT_NEAR(a.upper_limit, 1.25 + 1.96 * sd, 1e-12);
  EXPECT_DOUBLE_EQ(a.within_2_share, 0.75);
  EXPECT_DOUBLE_EQ(a.within_5_share, 1.0);
  const Spread s = spreadOf({3, 1, NAN, 2, 10});
  EXPECT_EQ(s.n, 4);
  EXPECT_DOUBLE_EQ(*s.median, 2.5);
  EXPECT_DOUBLE_EQ(*s.max, 10);
}

TEST(LocalPool, RunsEveryRunRecordsItsStateAndAggregates) {
  const auto dir = tempDir("pool-all");
  const auto exe = fakeScanBinary(dir);
  const TrialPlan plan = planFor("[1, 2, 3, 4, 5]", dir / "trial");
  int started = 0, finished = 0;
  const PoolOutcome out = runLocalPool(plan, allRuns(plan), exe, fastPool(),
                                       PoolEvents{[&](const RunSpec&) { ++started; },
                                                  [&](const RunSpec&, const RunStatus&) { ++finished; }, {}},
                                       nullptr);
  EXPECT_FALSE(out.interrupted);
  EXPECT_EQ(started, 5);
  EXPECT_EQ(finished, 5);
  const std::vector<RunResult> runs = collectTrial(plan, exe);
  ASSERT_EQ(runs.size(), 5u);
  EXPECT_EQ(runs[0].state, RunState::Completed);
  EXPECT_EQ(runs[2].state, RunState::Aborted);
  EXPECT_EQ(runs[2].exit_code, 3);
  EXPECT_EQ(runs[3].state, RunState::Crashed);
  EXPECT_EQ(runs[3].signal, SIGSEGV);
  EXPECT_NE(runs[3].problem.find("fake scan seed 4"), std::string::npos) << runs[3].problem;
  EXPECT_DOUBLE_EQ(*runs[1].figures.force_rms_error_N, 0.2);

  const nlohmann::json a = aggregateJson(runs);
  EXPECT_EQ(a["runs"], 5);
  EXPECT_EQ(a["completed"], 3);
  EXPECT_EQ(a["aborted"], 1);
  EXPECT_EQ(a["crashed"], 1);
  EXPECT_EQ(a["aborted_by_reason"]["force_limit"], 1);
  // Seeds 1, 2, 3, 5 wrote figures: force rms 0.1, 0.2, 0.3, 0.5.
  const nlohmann::json& f = a["modes"]["torque"]["force_rms_error_N"];
  EXPECT_EQ(f["n"], 4);
  EXPECT_DOUBLE_EQ(f["median"].get<double>(), 0.25);
  EXPECT_DOUBLE_EQ(f["max"].get<double>(), 0.5);
  // Cobb errors seed - 2: -1, 0, 1, 3.
  const Agreement g = agreementOf({19, 20, 21, 23}, {20, 20, 20, 20});
  EXPECT_EQ(a["cobb"]["curves"], 4);
  EXPECT_EQ(a["cobb"]["curves_not_measured"], 0);
  EXPECT_DOUBLE_EQ(a["cobb"]["mean_error_deg"].get<double>(), g.mean_difference);
  EXPECT_DOUBLE_EQ(a["cobb"]["mean_absolute_error_deg"].get<double>(), 1.25);
  EXPECT_DOUBLE_EQ(a["cobb"]["sd_difference_deg"].get<double>(), g.sd_difference);
  EXPECT_DOUBLE_EQ(a["cobb"]["within_2_deg_share"].get<double>(), 0.75);
  EXPECT_DOUBLE_EQ(a["cobb"]["curve_type_accuracy"].get<double>(), 1.0);

  // trial.csv's columns are exactly the keys of a run in trial.json.
  std::set<std::string> keys;
  const nlohmann::json first = runJson(runs[0]);
  for (const auto& [k, v] : first.items()) keys.insert(k);
  EXPECT_EQ(keys, std::set<std::string>(trialCsvColumns().begin(), trialCsvColumns().end()));
  EXPECT_EQ(keys.size(), trialCsvColumns().size());

  writeTrialFiles(plan, "m.yaml", runs);
  std::ifstream csv(plan.out_dir / "trial.csv");
  std::string header, line;
  std::getline(csv, header);
  int rows = 0;
  while (std::getline(csv, line)) ++rows;
  EXPECT_EQ(rows, 5);
  EXPECT_EQ(header.rfind("id,subject,mode,", 0), 0u);
  std::ifstream tj(plan.out_dir / "trial.json");
  const nlohmann::json j = nlohmann::json::parse(tj);
  EXPECT_EQ(j["runs"].size(), 5u);
  EXPECT_EQ(j["runs"][2]["abort_reason"], "force_limit: the true force reached 31 N");
  std::ifstream html(plan.out_dir / "trial.html");
  const std::string page((std::istreambuf_iterator<char>(html)), std::istreambuf_iterator<char>());
  EXPECT_NE(page.find("Bland-Altman"), std::string::npos);
  EXPECT_NE(page.find("runs/" + plan.runs[2].id + "/report.html"), std::string::npos);
  EXPECT_EQ(page.find("<script"), std::string::npos);  // self-contained, no scripts
}

TEST(LocalPool, AnInterruptedRunIsPendingAndOnlyItRunsAgain) {
  const auto dir = tempDir("pool-resume");
  const auto exe = fakeScanBinary(dir);
  const TrialPlan plan = planFor("[1, 9]", dir / "trial");
  volatile std::sig_atomic_t stop = 0;
  PoolEvents ev;
  ev.on_finish = [&](const RunSpec& r, const RunStatus&) {
    if (r.seed == 1) stop = 1;  // seed 9 sleeps: stop the trial while it runs
  };
  const PoolOutcome out = runLocalPool(plan, allRuns(plan), exe, fastPool(), ev, &stop);
  EXPECT_TRUE(out.interrupted);
  std::vector<RunResult> runs = collectTrial(plan, exe);
  EXPECT_EQ(runs[0].state, RunState::Completed);
  EXPECT_EQ(runs[1].state, RunState::Pending);
  // A status recorded for another command line does not count either.
  EXPECT_EQ(collectTrial(plan, dir / "other-binary")[0].state, RunState::Pending);
  EXPECT_EQ(runs[0].figures.force_rms_error_N, 0.1);

  // Resumed: only the pending run runs; the finished one keeps its status.
  const auto kept = std::filesystem::last_write_time(plan.runDir(plan.runs[0]) / "status.json");
  ::setenv("FAKE_SCAN_SLEEP_S", "0", 1);
  std::vector<const RunSpec*> pending;
  for (const RunResult& r : runs)
    if (r.state == RunState::Pending) pending.push_back(r.spec);
  ASSERT_EQ(pending.size(), 1u);
  int started = 0;
  PoolEvents count;
  count.on_start = [&](const RunSpec&) { ++started; };
  EXPECT_FALSE(runLocalPool(plan, pending, exe, fastPool(), count, nullptr).interrupted);
  ::unsetenv("FAKE_SCAN_SLEEP_S");
  EXPECT_EQ(started, 1);
  runs = collectTrial(plan, exe);
  EXPECT_EQ(runs[0].state, RunState::Completed);
  EXPECT_EQ(runs[1].state, RunState::Completed);
  EXPECT_EQ(std::filesystem::last_write_time(plan.runDir(plan.runs[0]) / "status.json"), kept);
}

TEST(Slurm, ArraySpecCompressesRanges) {
  EXPECT_EQ(arraySpec({0, 1, 2, 3, 5, 9, 7, 8}, 2), "0-3,5,7-9%2");
  EXPECT_EQ(arraySpec({4}, 1), "4%1");
  EXPECT_THROW(arraySpec({}, 1), std::invalid_argument);
}

TEST(Slurm, ArrayTasksRunTheSameCommandsAndWriteTheirStatus) {
  const auto dir = tempDir("slurm-script");
  const auto exe = fakeScanBinary(dir);
  const TrialPlan plan = planFor("[1, 2, 4]", dir / "trial");
  SlurmScriptConfig cfg;
  cfg.jobs = 2;
  cfg.working_dir = dir;
  const std::string script = sbatchScript(plan, {1, 2}, exe, cfg);
  EXPECT_NE(script.find("#SBATCH --array=1-2%2\n"), std::string::npos) << script;
  const std::filesystem::path file = dir / "trial.sbatch";
  std::ofstream(file) << script;
  ASSERT_EQ(std::system(("bash -n " + file.string()).c_str()), 0) << script;
  // Each task as Slurm would start it.
  for (const int task : {1, 2}) {
    const std::string cmd = "SLURM_ARRAY_TASK_ID=" + std::to_string(task) + " bash " + file.string() + " > /dev/null 2>&1";
    (void)std::system(cmd.c_str());
  }
  EXPECT_NE(std::system(("SLURM_ARRAY_TASK_ID=7 bash " + file.string() + " 2>/dev/null").c_str()), 0);
  const std::vector<RunResult> runs = collectTrial(plan, exe);
  EXPECT_EQ(runs[0].state, RunState::Pending);  // not in this array
  EXPECT_EQ(runs[1].state, RunState::Completed);
  EXPECT_DOUBLE_EQ(*runs[1].figures.force_rms_error_N, 0.2);
  EXPECT_EQ(runs[2].state, RunState::Crashed);
  EXPECT_EQ(runs[2].signal, SIGSEGV);
  const auto status = readRunStatus(plan.runDir(plan.runs[1]));
  ASSERT_TRUE(status);
  EXPECT_EQ(status->backend, "slurm");
  EXPECT_GE(status->wall_s, 0.0);
}

TEST(Report, ScatterPlotPlacesPointsInsideItsFrame) {
  ScatterPlot p{"t", "x", "y", {{0, 0, "a", "", "#000"}, {10, 5, "b<", "", "#000"}}, {}, false, false, {}};
  const std::string svg = svgScatter(p);
  EXPECT_NE(svg.find("b&lt;"), std::string::npos);
  EXPECT_EQ(svg.find("b<"), std::string::npos);
  EXPECT_NE(svg.find("<circle"), std::string::npos);
  EXPECT_NE(svgScatter(ScatterPlot{"t", "x", "y", {}, {}, false, false, {}}).find("no values"), std::string::npos);
}

}  // namespace
}  // namespace sonospine::trial
