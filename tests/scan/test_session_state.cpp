// The session's state, inspected after every control period through
// SessionHooks::on_step: the phases follow the table of transitions, the
// tare offset is fixed before the descent from the samples of the tare, the
// sweep clock and the safety events are what the figures report. Also the
// output folder's lock and the streamed log.csv.
#include <gtest/gtest.h>

#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "sonospine/scan/scan_output_dir.hpp"
#include "sonospine/scan/scan_outputs.hpp"
#include "sonospine/scan/scan_session.hpp"
#include "sonospine/scan/twin_scan_io.hpp"

using namespace sonospine;

namespace {

struct Observed {
  std::vector<scan::Phase> phases;
  double tare_offset_at_descent_N = std::nan("");
  int tare_samples_at_descent = -1;
  double first_sweep_t = std::nan(""), sweep_t0 = std::nan("");
  long log_rows = 0;
  scan::ScanResult result;
};

Observed observeShortScan(double sweep_s) {
  auto anatomy = std::make_shared<const sim::Anatomy>(sim::builtinSubject("phantom"));
  sim::TwinConfig tc;
  tc.seed = 5;
  sim::Twin twin(tc, anatomy);
  const scan::ScanPath path = scan::planPathOnTwin(twin);
  const scan::ScanPlanner planner(path, scan::SweepConfig{0.003, 10.0});
  scan::placeProbeAboveStart(twin, path, 0.05);
  scan::ScanSessionConfig cfg;
  cfg.sweep_limit_s = sweep_s;
  cfg.approach_time_s = 1.0;
  scan::TwinScanIo io(twin);
  scan::ScanSession session(twin.robotModel(), io, planner, lfd::ImpedanceSchedule::constant(), cfg);
  Observed o;
  scan::SessionHooks hooks;
  hooks.on_step = [&o](const scan::SessionState& s) {
    if (o.phases.empty() || o.phases.back() != s.phase) {
      if (s.phase == scan::Phase::Descend) {
        o.tare_offset_at_descent_N = s.force.tare_offset_N;
        o.tare_samples_at_descent = s.force.tare_samples;
      }
      if (s.phase == scan::Phase::Sweep) {
        o.first_sweep_t = s.t;
        o.sweep_t0 = s.sweep_t0;
      }
      o.phases.push_back(s.phase);
    }
  };
  hooks.on_log_row = [&o](const scan::LogRow&) { ++o.log_rows; };
  o.result = session.run(hooks);
  return o;
}

}  // namespace

TEST(SessionState, PhasesFollowTheTableAndTheStateMatchesTheFigures) {
  const Observed o = observeShortScan(1.0);
  const std::vector<scan::Phase> expected{scan::Phase::Approach, scan::Phase::Tare,    scan::Phase::Descend,
                                          scan::Phase::Settle,   scan::Phase::Sweep,   scan::Phase::Release,
                                          scan::Phase::Retract};
  EXPECT_EQ(o.phases, expected);
  // 0.5 s of tare at 100 Hz: about 50 samples, and the offset is their mean
  // (the twin's sensor has a bias of about 1 N per axis, never exactly 0).
  EXPECT_GE(o.tare_samples_at_descent, 45);
  EXPECT_LE(o.tare_samples_at_descent, 51);
  EXPECT_NE(o.tare_offset_at_descent_N, 0.0);
  EXPECT_LT(std::abs(o.tare_offset_at_descent_N), 5.0);
  // The sweep clock starts in the period the sweep is entered from.
  EXPECT_LE(o.sweep_t0, o.first_sweep_t);
  EXPECT_GT(o.sweep_t0, o.first_sweep_t - 0.0015);
  const scan::ScanFigures& f = o.result.figures;
  EXPECT_TRUE(f.sweep_completed);
  EXPECT_DOUBLE_EQ(f.sweep_duration_s, 1.0);
  EXPECT_DOUBLE_EQ(f.planned_sweep_duration_s, 1.0);
  // Every log row went through the hook, in the order they were recorded.
  EXPECT_EQ(o.log_rows, static_cast<long>(o.result.log.size()));
  for (const scan::SafetyEvent& e : f.events) EXPECT_NE(e.severity, scan::EventSeverity::Fault) << e.text();
}

TEST(SafetyEventText, NamesTheWatchdogOrTheNotice) {
  using scan::EventKind, scan::EventSeverity;
  const scan::SafetyEvent fault{1.0, EventKind::Supervisor, EventSeverity::Fault, control::Fault::ForceRate, "rising", "retract"};
  const scan::SafetyEvent notice{1.0, EventKind::Supervisor, EventSeverity::Notice, control::Fault::None, "spike", "held"};
  const scan::SafetyEvent session{1.0, EventKind::ForceNotSettled, EventSeverity::Warning, control::Fault::None,
                                  "force did not settle", "sweep anyway"};
  EXPECT_EQ(fault.text(), "force_rate: rising");
  EXPECT_EQ(notice.text(), "notice: spike");
  EXPECT_EQ(session.text(), "force did not settle");
}

TEST(ScanOutputDir, ASecondScanCannotWriteIntoALockedFolder) {
  const auto dir = std::filesystem::path(::testing::TempDir()) / "locked_out";
  std::filesystem::remove_all(dir);
  {
    const scan::ScanOutputDir first(dir);
    EXPECT_TRUE(std::filesystem::is_directory(dir));
    try {
      const scan::ScanOutputDir second(dir);
      ADD_FAILURE() << "the second scan got the folder";
    } catch (const std::runtime_error& e) {
      EXPECT_NE(std::string(e.what()).find("another scan"), std::string::npos) << e.what();
    }
  }
  EXPECT_NO_THROW(scan::ScanOutputDir again(dir)) << "the lock ends with the first scan";
}

TEST(ScanOutputDir, AnUncreatableFolderIsFoundBeforeTheScan) {
  const auto file = std::filesystem::path(::testing::TempDir()) / "a_file_not_a_folder";
  std::ofstream(file) << "x";
  EXPECT_THROW(scan::ScanOutputDir(file / "out"), std::runtime_error);
  EXPECT_THROW(scan::ScanOutputDir{file}, std::runtime_error);
}

TEST(ScanOutputDir, SummaryIsReplacedWholeAndReadBack) {
  const auto dir = std::filesystem::path(::testing::TempDir()) / "summary_out";
  std::filesystem::remove_all(dir);
  const scan::ScanOutputDir out(dir);
  out.writeSummary({{"a", 1}});
  out.writeSummary({{"a", 2}, {"b", "x"}});
  std::ifstream f(dir / "summary.json");
  const nlohmann::json j = nlohmann::json::parse(f);
  EXPECT_EQ(j["a"], 2);
  EXPECT_EQ(j["b"], "x");
  EXPECT_FALSE(std::filesystem::exists(dir / ".summary.json.tmp"));
}

TEST(LogCsvWriter, RowsReachTheFileEveryFlushPeriodAndMatchTheBatchWriter) {
  const auto dir = std::filesystem::path(::testing::TempDir()) / "log_stream";
  std::filesystem::create_directories(dir);
  std::vector<scan::LogRow> rows(250);
  for (std::size_t i = 0; i < rows.size(); ++i) {
    rows[i].t = 0.01 * static_cast<double>(i);
    rows[i].q.setConstant(0.1 * static_cast<double>(i));
    rows[i].qd.setZero();
    rows[i].p = rows[i].p_ref = rows[i].rotvec = rows[i].rotvec_ref = Eigen::Vector3d::Zero();
  }
  const auto countLines = [](const std::filesystem::path& p) {
    std::ifstream f(p);
    long n = 0;
    for (std::string line; std::getline(f, line);) ++n;
    return n;
  };
  {
    scan::LogCsvWriter w(dir / "streamed.csv", 100);
    EXPECT_EQ(countLines(dir / "streamed.csv"), 1) << "the header is on disk at once";
    for (std::size_t i = 0; i < 150; ++i) w.add(rows[i]);
    EXPECT_EQ(countLines(dir / "streamed.csv"), 101) << "the first 100 rows are flushed, the rest pending";
    for (std::size_t i = 150; i < rows.size(); ++i) w.add(rows[i]);
    w.flush();
  }
  scan::writeLogCsv(dir / "batch.csv", rows);
  std::ifstream a(dir / "streamed.csv"), b(dir / "batch.csv");
  std::stringstream sa, sb;
  sa << a.rdbuf();
  sb << b.rdbuf();
  EXPECT_EQ(sa.str(), sb.str());
}

TEST(PoseMove, TheRetractLeavesAtItsStartSpeedAndArrivesAtRest) {
  // 50 mm up in 1.5 s starting at 20 mm/s: the reference starts at that
  // speed along the move, ends at rest on the target, and never goes back.
  scan::PoseMove move{Eigen::Vector3d(0.1, 0.2, 0.0), Eigen::Vector3d(0.1, 0.2, 0.05), Eigen::Matrix3d::Identity(),
                      Eigen::Matrix3d::Identity(), 2.0, 1.5, 0.02};
  EXPECT_NEAR(move.at(2.0, 0.0).pd.z(), 0.02, 1e-12);
  EXPECT_NEAR(move.at(2.0, 0.0).pd.head<2>().norm(), 0.0, 1e-12);
  EXPECT_NEAR((move.at(3.5, 0.0).p - move.p1).norm(), 0.0, 1e-12);
  EXPECT_NEAR(move.at(3.5, 0.0).pd.norm(), 0.0, 1e-12);
  double last = 0.0;
  for (double t = 2.0; t <= 3.5; t += 0.01) {
    EXPECT_GE(move.at(t, 0.0).p.z(), last - 1e-15);
    last = move.at(t, 0.0).p.z();
  }
  // Without a start speed it is the minimum-jerk move from rest.
  move.initial_speed_m_per_s = 0.0;
  EXPECT_NEAR(move.at(2.0, 0.0).pd.norm(), 0.0, 1e-15);
  EXPECT_NEAR(move.at(2.75, 0.0).p.z(), 0.025, 1e-12);
}
