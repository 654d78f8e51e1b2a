// sonospine bench: the project's performance figures in one run, each timed
// in-process call by call (median and p99) next to a baseline measured in the
// same run. What each row and baseline is: bench/README.md.
#include <mujoco/mujoco.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "commands.hpp"
#include "sonospine/control/controller.hpp"
#include "sonospine/control/qp_enumeration.hpp"
#include "sonospine/imaging/volume_reconstructor.hpp"
#include "sonospine/lfd/impedance_schedule.hpp"
#include "sonospine/perception/spinous_detector.hpp"
#include "sonospine/scan/scan_session.hpp"
#include "sonospine/scan/twin_scan_io.hpp"
#include "sonospine/sim/twin.hpp"
#include "sonospine/sim/ultrasound_simulator.hpp"

namespace sonospine::app {

namespace {

using Clock = std::chrono::steady_clock;
using nlohmann::json;

double elapsedUs(Clock::time_point t0, Clock::time_point t1) {
  return std::chrono::duration<double, std::micro>(t1 - t0).count();
}

volatile double g_sink = 0.0;  // keeps results alive

struct Stats {
  std::size_t n = 0;
  double median = 0.0, p99 = 0.0, mean = 0.0;
};

Stats statsOf(std::vector<double> v) {
  Stats s;
  s.n = v.size();
  if (v.empty()) return s;
  std::sort(v.begin(), v.end());
  s.median = v[v.size() / 2];
  s.p99 = v[std::min(v.size() - 1, static_cast<std::size_t>(std::ceil(0.99 * static_cast<double>(v.size()))) - 1)];
  double sum = 0.0;
  for (double x : v) sum += x;
  s.mean = sum / static_cast<double>(v.size());
  return s;
}

/// Times f(i) for i = 0 .. n-1, one clock pair per call (microseconds), after `warmup` untimed calls.
template <class F>
std::vector<double> timeCalls(std::size_t n, std::size_t warmup, F&& f) {
  for (std::size_t i = 0; i < warmup; ++i) f(i);
  std::vector<double> us;
  us.reserve(n);
  for (std::size_t i = 0; i < n; ++i) {
    const auto t0 = Clock::now();
    f(i);
    const auto t1 = Clock::now();
    us.push_back(elapsedUs(t0, t1));
  }
  return us;
}

struct Row {
  std::string id, name, unit;  // unit: "us" or "ms" (per call)
  Stats value;
  std::string baseline_name;
  Stats baseline;
  std::string rate_unit;  // "" or e.g. "frames/s": rate = rate_scale / time
  double rate_scale = 0.0;
  json checks = json::object();
};

Row makeRow(std::string id, std::string name, std::string unit) {
  Row r;
  r.id = std::move(id);
  r.name = std::move(name);
  r.unit = std::move(unit);
  return r;
}

/// Converts microsecond samples to the row's unit.
Stats inUnit(const std::vector<double>& us, const std::string& unit) {
  std::vector<double> v(us);
  if (unit == "ms")
    for (double& x : v) x *= 1e-3;
  return statsOf(std::move(v));
}

// ---------------------------------------------------------------------------
// Controller QPs recorded on the twin: the probe pressed on subject-1's back
// over T8, the contact controller (torque mode) holding 10 N while the
// reference slides along the sweep at 3 mm/s.

struct StepRecord {
  robot::RobotState state;
  control::TaskReferences ref;
  double force_N = 0.0;
};

struct Recording {
  std::vector<StepRecord> steps;
  std::vector<control::QpProblem> qps;  // what the controller solved at each step
  control::ControllerConfig config;
  control::ImpedanceGains gains;
  int non_optimal = 0;
  double max_tau_mismatch_Nm = 0.0;  // recorded QP re-solved vs the controller's torque
};

Recording recordController(std::size_t steps) {
  Recording rec;
  auto anatomy = std::make_shared<const sim::Anatomy>(sim::builtinSubject("subject-1"));
  sim::TwinConfig tc;
  tc.seed = 3;
  sim::Twin twin(tc, anatomy);
  const Eigen::Vector3d above = anatomy->vertebrae()[7].skin_above_tip;
  if (!twin.placeProbeOnSkin(above.x(), above.y(), 0.004).converged) throw std::runtime_error("bench: IK failed over T8");
  Eigen::Matrix3d R0;
  Eigen::Vector3d p0;
  twin.probePose(R0, p0);

  rec.config.dt_s = twin.timestep();
  rec.config.qp.contact = control::ContactType::NormalPoint;
  rec.config.qp.mode = control::ActuationMode::Torque;
  rec.config.qp.weights = control::TaskWeights::human();
  control::Controller ctl(twin.robotModel(), rec.config);
  control::InverseDynamicsQp rebuild(rec.config.qp, twin.robotModel().limits());
  control::QpSolver check;
  ctl.reset(twin.jointState());
  const double speed = 0.003;
  rec.steps.reserve(steps);
  rec.qps.reserve(steps);
  for (std::size_t i = 0; i < steps; ++i) {
    const double t = twin.time();
    StepRecord s;
    s.state = twin.jointState();
    s.ref.q = s.state.q;
    s.ref.R = R0;
    s.ref.p = p0 + R0.col(1) * speed * t;
    s.ref.pd = R0.col(1) * speed;
    s.ref.force_N = 10.0;
    s.force_N = twin.contact().force_along_minus_zE_N;
    const control::ControlOutput& out = ctl.step({s.state, s.ref, rec.gains, s.force_N, true});
    if (out.status != control::QpStatus::Optimal) ++rec.non_optimal;
    control::ContactGeometry c = control::contactFromProbe(ctl.terms());
    c.measured_force_N = s.force_N;
    rec.qps.push_back(rebuild.build(ctl.terms(), c, out.virtual_input));
    if (out.status == control::QpStatus::Optimal && i % 50 == 0) {
      check.resetWarmStart();
      const control::QpResult& r = check.solve(rec.qps.back());
      if (r.status == control::QpStatus::Optimal) {
        rec.max_tau_mismatch_Nm = std::max(rec.max_tau_mismatch_Nm, (r.x.head<robot::kDof>() - out.tau).cwiseAbs().maxCoeff());
      }
    }
    twin.setTorque(out.tau);
    twin.step();
    rec.steps.push_back(s);
  }
  return rec;
}

// ---------------------------------------------------------------------------

struct Sizes {
  std::size_t record_steps, model_calls, qp_solves, naive_qp_solves, control_steps, twin_steps, bmode_frames,
      detector_calls, heatmap_calls, recon_passes;
  std::optional<double> scan_sweep_s;
};

Sizes sizesFor(bool quick) {
  if (quick) return {1000, 5000, 5000, 2000, 2000, 5000, 24, 100, 20, 2, 3.0};
  return {4000, 40000, 40000, 20000, 20000, 30000, 200, 1000, 200, 5, std::nullopt};
}

/// 1-minute load average: other processes on the cores make the tails longer.
double loadAverage() {
  std::ifstream f("/proc/loadavg");
  double v = -1.0;
  f >> v;
  return v;
}

std::string cpuName() {
  std::ifstream f("/proc/cpuinfo");
  std::string line;
  while (std::getline(f, line)) {
    if (line.rfind("model name", 0) == 0) {
      const auto c = line.find(':');
      if (c != std::string::npos) return line.substr(line.find_first_not_of(' ', c + 1));
    }
  }
  return "unknown";
}

void note(const std::string& what) { std::cerr << "bench: " << what << "\n" << std::flush; }

struct BenchOptions {
  bool json = false;
  bool quick = false;
};

double clockOverheadNs() {
  const auto c = timeCalls(20000, 1000, [](std::size_t) {});
  return statsOf(c).median * 1e3;
}

Row modelUpdateRow(const Sizes& z, const Recording& rec, const robot::RobotModel& model) {
  note("model update");
  const std::size_t R = rec.steps.size();
  Row row = makeRow("model_update", "model update (FK, J, J'q', M, h)", "us");
  robot::RobotWorkspace ws(model);
  robot::RobotTerms terms;
  row.value = inUnit(timeCalls(z.model_calls, z.model_calls / 10, [&](std::size_t i) {
    robot::updateRobotTerms(model, rec.steps[i % R].state, ws, terms);
  }), row.unit);
  g_sink = g_sink + terms.h[0];
  mjData* d = mj_makeData(model.mj());
  row.baseline_name = "mj_forward";
  row.baseline = inUnit(timeCalls(z.model_calls, z.model_calls / 10, [&](std::size_t i) {
    const robot::RobotState& s = rec.steps[i % R].state;
    for (int j = 0; j < robot::kDof; ++j) {
      d->qpos[j] = s.q[j];
      d->qvel[j] = s.qd[j];
    }
    mj_forward(model.mj(), d);
  }), row.unit);
  g_sink = g_sink + d->qacc[0];
  mj_deleteData(d);
  return row;
}

/// Times `calls` solves of the recorded QPs in order (the warm start reset
/// when the sequence starts over), after `warmup` untimed ones; counts the
/// solves that are not optimal.
std::vector<double> timeRecordedSolves(control::DenseQpSolver& solver, const Recording& rec, std::size_t calls,
                                       std::size_t warmup, int& failures) {
  const std::size_t R = rec.qps.size();
  return timeCalls(calls, warmup, [&](std::size_t i) {
    if (i % R == 0) solver.resetWarmStart();
    failures += solver.solve(rec.qps[i % R]).status != control::QpStatus::Optimal;
  });
}

Row qpSolveRow(const Sizes& z, const Recording& rec, control::DenseQpSolver& baseline) {
  note("QP solve");
  const std::size_t R = rec.qps.size();
  Row row = makeRow("qp_solve", "QP solve (controller QPs, warm start)", "us");
  control::QpSolver solver(rec.config.solver);
  int failures = 0, baseline_failures = 0;
  row.value = inUnit(timeRecordedSolves(solver, rec, z.qp_solves, R / 10, failures), row.unit);
  row.baseline_name = "KKT enumeration of active bounds (Eigen LU)";
  row.baseline = inUnit(timeRecordedSolves(baseline, rec, z.naive_qp_solves, 100, baseline_failures), row.unit);
  // The two agree on every recorded QP.
  control::QpSolver cold;
  double max_dx = 0.0;
  int active = 0;
  for (std::size_t i = 0; i < R; i += std::max<std::size_t>(1, R / 500)) {
    cold.resetWarmStart();
    const control::QpResult& r = cold.solve(rec.qps[i]);
    const control::QpResult& rb = baseline.solve(rec.qps[i]);
    if (r.status != control::QpStatus::Optimal || rb.status != control::QpStatus::Optimal) continue;
    max_dx = std::max(max_dx, (r.x - rb.x).cwiseAbs().maxCoeff());
    active += (r.y_bounds.array() != 0.0).count() > 0;
  }
  row.checks = {{"variables", rec.qps.front().q.size()},
                {"equalities", rec.qps.front().A_eq.rows()},
                {"recorded_qps", R},
                {"controller_non_optimal", rec.non_optimal},
                {"recorded_vs_controller_max_dtau_Nm", rec.max_tau_mismatch_Nm},
                {"solver_failures", failures},
                {"baseline_failures", baseline_failures},
                {"max_abs_dx_solver_vs_baseline", max_dx},
                {"qps_with_active_bounds", active}};
  return row;
}

Row controlStepRow(const Sizes& z, const Recording& rec, const robot::RobotModel& model,
                   control::DenseQpSolver& baseline) {
  note("control step");
  const std::size_t R = rec.steps.size();
  Row row = makeRow("control_step", "control step (Controller::step)", "us");
  control::Controller ctl(model, rec.config);
  row.value = inUnit(timeCalls(z.control_steps, R / 10, [&](std::size_t i) {
    const StepRecord& s = rec.steps[i % R];
    if (i % R == 0) ctl.reset(s.state);
    g_sink = g_sink + ctl.step({s.state, s.ref, rec.gains, s.force_N, true}).tau[0];
  }), row.unit);
  // Baseline: the same step (model update, outer loop, QP build) with the enumeration solver.
  robot::RobotWorkspace ws(model);
  robot::RobotTerms terms;
  control::OuterLoop outer;
  control::InverseDynamicsQp idqp(rec.config.qp, model.limits());
  row.baseline_name = "same step, QP by KKT enumeration";
  row.baseline = inUnit(timeCalls(z.control_steps, R / 10, [&](std::size_t i) {
    const StepRecord& s = rec.steps[i % R];
    if (i % R == 0) outer.reset();
    robot::updateRobotTerms(model, s.state, ws, terms);
    const control::VirtualInput v = outer.compute({s.state, terms, s.ref, rec.gains, s.force_N, rec.config.dt_s, true});
    control::ContactGeometry c = control::contactFromProbe(terms);
    c.measured_force_N = s.force_N;
    const control::QpResult& r = baseline.solve(idqp.build(terms, c, v));
    if (r.status == control::QpStatus::Optimal) g_sink = g_sink + r.x[0];
  }), row.unit);
  row.checks = {{"control_period_us", rec.config.dt_s * 1e6}};
  return row;
}

/// The twin-step row; the per-step times go to twin_us (the scan row's baseline).
Row twinStepRow(const Sizes& z, const robot::RobotModel& model, const std::shared_ptr<const sim::Anatomy>& anatomy,
                std::vector<double>& twin_us) {
  note("twin step");
  Row row = makeRow("twin_step", "twin step (Twin::step, 1 kHz)", "us");
  sim::Twin twin(sim::TwinConfig{}, anatomy);
  const Eigen::Vector3d above = anatomy->vertebrae()[7].skin_above_tip;
  twin.placeProbeOnSkin(above.x(), above.y(), 0.005);
  const robot::VecN q0 = twin.jointState().q;
  robot::RobotWorkspace ws(twin.robotModel());
  robot::RobotTerms terms;
  robot::updateRobotTerms(twin.robotModel(), twin.jointState(), ws, terms);
  const robot::VecN g0 = terms.h;
  // The torque update stays outside the timed call: the row is the step alone.
  auto pd = [&] {
    const robot::RobotState s = twin.jointState();
    twin.setTorque(g0 + 2000.0 * (q0 - s.q) - 60.0 * s.qd);
  };
  for (std::size_t i = 0; i < z.twin_steps / 10; ++i) {
    pd();
    twin.step();
  }
  long in_contact = 0;
  twin_us.reserve(z.twin_steps);
  for (std::size_t i = 0; i < z.twin_steps; ++i) {
    pd();
    const auto t0 = Clock::now();
    twin.step();
    twin_us.push_back(elapsedUs(t0, Clock::now()));
    in_contact += twin.contact().in_contact;
  }
  row.value = inUnit(twin_us, row.unit);
  // Baseline: the robot alone in MuJoCo, gravity-compensated (mj_step1 + ctrl + mj_step2).
  mjData* d = mj_makeData(model.mj());
  for (int j = 0; j < robot::kDof; ++j) d->qpos[j] = q0[j];
  row.baseline_name = "bare mj_step of the robot";
  row.baseline = inUnit(timeCalls(z.twin_steps, z.twin_steps / 10, [&](std::size_t) {
    mj_step1(model.mj(), d);
    for (int j = 0; j < model.mj()->nu; ++j) d->ctrl[j] = d->qfrc_bias[j];
    mj_step2(model.mj(), d);
  }), row.unit);
  mj_deleteData(d);
  row.rate_unit = "real-time factor";
  row.rate_scale = twin.timestep() * 1e6;
  row.checks = {{"contact_fraction", static_cast<double>(in_contact) / static_cast<double>(z.twin_steps)},
                {"timestep_s", twin.timestep()}};
  return row;
}

/// B-mode frames along the middle of the spine, 1 mm apart, with their poses
/// (mm): the detectors' and the reconstruction's input.
struct BmodeFrames {
  std::vector<cv::Mat> frames;
  std::vector<Eigen::Matrix4d> poses_mm;
};

std::vector<sim::ProbePose> posesAlongTheSpine(const sim::Anatomy& anatomy, std::size_t count) {
  const double y_mid = anatomy.vertebrae()[9].spinous_tip.y();
  std::vector<sim::ProbePose> poses;
  for (std::size_t k = 0; k < count; ++k) {
    const double y = y_mid + 1e-3 * (static_cast<double>(k) - 0.5 * static_cast<double>(count));
    poses.push_back(sim::probePoseOnBack(anatomy, y, 0.0, 0.0, 0.0, 10.0, 0.1 * static_cast<double>(k)));
  }
  return poses;
}

Row bmodeRow(const Sizes& z, const sim::Anatomy& anatomy, BmodeFrames& out) {
  note("B-mode frames");
  Row row = makeRow("bmode_frame", "B-mode frame (UltrasoundSimulator::render, 640x480)", "ms");
  const std::vector<sim::ProbePose> poses = posesAlongTheSpine(anatomy, z.bmode_frames);
  out.frames.resize(poses.size());
  for (const auto& pose : poses) {
    Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
    m.topLeftCorner<3, 3>() = pose.R_E;
    m.topRightCorner<3, 1>() = pose.p_E * 1000.0;
    out.poses_mm.push_back(m);
  }
  const sim::UltrasoundSimulator us;
  sim::UltrasoundWorkspace ws(1);
  const std::size_t warm = std::min<std::size_t>(5, poses.size());
  const std::vector<double> render_us = timeCalls(poses.size(), warm, [&](std::size_t k) {
    out.frames[k] = us.render(anatomy, poses[k].R_E, poses[k].p_E, 0.1 * static_cast<double>(k), 10.0, ws).image;
  });
  row.value = inUnit(render_us, row.unit);
  sim::UltrasoundConfig no_blur;
  no_blur.psf_blur = false;
  const sim::UltrasoundSimulator us_plain(no_blur);
  sim::UltrasoundWorkspace ws2(1);
  row.baseline_name = "same render without the PSF blur";
  row.baseline = inUnit(timeCalls(poses.size(), warm, [&](std::size_t k) {
    g_sink = g_sink + us_plain.render(anatomy, poses[k].R_E, poses[k].p_E, 0.1 * static_cast<double>(k), 10.0, ws2)
                          .centre_coupling;
  }), row.unit);
  row.rate_unit = "frames/s";
  row.rate_scale = 1e3;
  row.checks = {{"image_period_ms", 100.0}};
  return row;
}

Row detectorRow(perception::SpinousDetector& det, const std::string& id, std::size_t calls,
                const std::vector<cv::Mat>& frames) {
  Row row = makeRow(id, "detector inference (" + det.name() + ")", "ms");
  int detected = 0;
  row.value = inUnit(timeCalls(calls, std::min<std::size_t>(5, calls), [&](std::size_t i) {
    detected += det.detect(frames[i % frames.size()]).detected;
  }), row.unit);
  row.baseline_name = "one pass over the frame (cv::minMaxLoc)";
  row.baseline = inUnit(timeCalls(calls, std::min<std::size_t>(5, calls), [&](std::size_t i) {
    double lo = 0, hi = 0;
    cv::minMaxLoc(frames[i % frames.size()], &lo, &hi);
    g_sink = g_sink + hi;
  }), row.unit);
  row.rate_unit = "frames/s";
  row.rate_scale = 1e3;
  row.checks = {{"detected_fraction",
                 static_cast<double>(detected) / (static_cast<double>(calls) + std::min<std::size_t>(5, calls))}};
  return row;
}

/// The classical detector's row, and the heatmap detector's when its model exists (else listed in `skipped`).
void addDetectorRows(const Sizes& z, const std::vector<cv::Mat>& frames, std::vector<Row>& rows, json& skipped) {
  note("detectors");
  perception::ClassicalDetector classical;
  rows.push_back(detectorRow(classical, "detector_classical", z.detector_calls, frames));
  const std::filesystem::path onnx = perception::defaultDetectorModelPath();
  if (std::filesystem::exists(onnx)) {
    perception::HeatmapDetector heatmap(onnx);
    rows.push_back(detectorRow(heatmap, "detector_heatmap", z.heatmap_calls, frames));
  } else {
    skipped.push_back({{"id", "detector_heatmap"}, {"reason", "no model at " + onnx.string()}});
  }
}

std::vector<imaging::TrackedFrame> trackedFrames(const BmodeFrames& b) {
  std::vector<imaging::TrackedFrame> tracked(b.frames.size());
  for (std::size_t k = 0; k < b.frames.size(); ++k) {
    const cv::Mat& f = b.frames[k];
    tracked[k].image = imaging::Image8(f.cols, f.rows);
    for (int r = 0; r < f.rows; ++r) std::copy_n(f.ptr<std::uint8_t>(r), f.cols, &tracked[k].image.at(0, r));
    tracked[k].probe_to_tracker = b.poses_mm[k];
  }
  return tracked;
}

Row reconstructionRow(const Sizes& z, const BmodeFrames& b) {
  note("reconstruction");
  Row row = makeRow("reconstruction_frame", "reconstruction (VolumeReconstructor::addFrame, 0.5 mm)", "ms");
  const std::vector<imaging::TrackedFrame> tracked = trackedFrames(b);
  const imaging::ReconstructionConfig cfg;
  const imaging::VolumeGeometry geo = imaging::volumeGeometryFromFrames(tracked, cfg);
  imaging::VolumeReconstructor fast(cfg, geo), slow(cfg, geo);
  const std::size_t n = tracked.size() * z.recon_passes;
  std::size_t px_fast = 0, px_slow = 0;
  row.value = inUnit(timeCalls(n, 0, [&](std::size_t i) {
    const auto& f = tracked[i % tracked.size()];
    px_fast += fast.addFrame(f.image, f.probe_to_tracker);
  }), row.unit);
  row.baseline_name = "addFrameNaive (a 4x4 product per pixel)";
  row.baseline = inUnit(timeCalls(n, 0, [&](std::size_t i) {
    const auto& f = tracked[i % tracked.size()];
    px_slow += slow.addFrameNaive(f.image, f.probe_to_tracker);
  }), row.unit);
  row.rate_unit = "frames/s";
  row.rate_scale = 1e3;
  row.checks = {{"frames", tracked.size()},
                {"voxels", static_cast<double>(geo.size[0]) * geo.size[1] * geo.size[2]},
                {"pixels_inserted", px_fast},
                {"pixels_inserted_baseline", px_slow}};
  return row;
}

/// The twin alone over each simulated second: sums of consecutive twin-step times (ms).
std::vector<double> twinMsPerSimulatedSecond(const std::vector<double>& twin_us, double timestep_s) {
  std::vector<double> twin_ms;
  const std::size_t per_s = static_cast<std::size_t>(std::lround(1.0 / timestep_s));
  for (std::size_t i = 0; i + per_s <= twin_us.size(); i += per_s) {
    double sum = 0.0;
    for (std::size_t j = i; j < i + per_s; ++j) sum += twin_us[j];
    twin_ms.push_back(sum * 1e-3);
  }
  return twin_ms;
}

Row scanRow(const Sizes& z, const std::shared_ptr<const sim::Anatomy>& anatomy, const std::vector<double>& twin_us) {
  note(z.scan_sweep_s ? "scan (" + std::to_string(static_cast<int>(*z.scan_sweep_s)) + " s sweep, no images)"
                      : "scan (the whole spine, no images)");
  Row row = makeRow("scan", "simulated scan, no images (per simulated second)", "ms");
  sim::TwinConfig tc;
  tc.seed = 7;
  sim::Twin twin(tc, anatomy);
  const scan::ScanPath path = scan::planPathOnTwin(twin);
  const scan::ScanPlanner planner(path, scan::SweepConfig{0.003, 10.0});
  scan::placeProbeAboveStart(twin, path, 0.05);
  scan::ScanSessionConfig cfg;
  cfg.sweep_limit_s = z.scan_sweep_s;
  const lfd::ImpedanceSchedule schedule = lfd::ImpedanceSchedule::constant();
  scan::TwinScanIo io(twin);
  scan::ScanSession session(twin.robotModel(), io, planner, schedule, cfg);
  std::vector<double> ms_per_s;
  double last_t = -1.0;
  Clock::time_point last_wall;
  const auto wall0 = Clock::now();
  const scan::ScanResult res = session.run({}, [&](double, double t, scan::Phase) {
    const auto now = Clock::now();
    if (last_t >= 0.0 && t - last_t > 0.5) ms_per_s.push_back(elapsedUs(last_wall, now) * 1e-3 / (t - last_t));
    last_t = t;
    last_wall = now;
  });
  const double wall_s = elapsedUs(wall0, Clock::now()) * 1e-6;
  row.value = statsOf(ms_per_s);
  // Baseline: the twin alone over a simulated second (1000 consecutive steps of the twin-step row).
  row.baseline_name = "the twin alone (1000 Twin::step)";
  row.baseline = statsOf(twinMsPerSimulatedSecond(twin_us, twin.timestep()));
  row.rate_unit = "real-time factor";
  row.rate_scale = 1e3;
  row.checks = {{"simulated_s", res.figures.simulated_s},
                {"wall_s", wall_s},
                {"real_time_factor_whole_run", wall_s > 0 ? res.figures.simulated_s / wall_s : 0.0},
                {"session_real_time_factor", res.figures.real_time_factor},
                {"aborted", res.figures.aborted},
                {"qp_failures", res.figures.qp_failures},
                {"sweep_length_m", res.figures.sweep_length_m}};
  return row;
}

/// Every row in order: the controller rows on a recording, then the twin,
/// imaging and scan rows.
std::vector<Row> runBenchmarks(const Sizes& z, json& skipped, double& clock_ns) {
  std::vector<Row> rows;
  clock_ns = clockOverheadNs();
  note("recording " + std::to_string(z.record_steps) + " controller steps on the twin");
  const Recording rec = recordController(z.record_steps);
  const robot::RobotModel model = robot::RobotModel::load(robot::defaultRobotModelPath());
  rows.push_back(modelUpdateRow(z, rec, model));
  control::EnumerationQpSolver baseline;
  rows.push_back(qpSolveRow(z, rec, baseline));
  rows.push_back(controlStepRow(z, rec, model, baseline));

  auto anatomy = std::make_shared<const sim::Anatomy>(sim::builtinSubject("subject-1"));
  std::vector<double> twin_us;
  rows.push_back(twinStepRow(z, model, anatomy, twin_us));
  BmodeFrames bmode;
  rows.push_back(bmodeRow(z, *anatomy, bmode));
  addDetectorRows(z, bmode.frames, rows, skipped);
  rows.push_back(reconstructionRow(z, bmode));
  rows.push_back(scanRow(z, anatomy, twin_us));
  return rows;
}

json rowJson(const Row& r) {
  json j = {{"id", r.id},
            {"name", r.name},
            {"unit", r.unit},
            {"n", r.value.n},
            {"median", r.value.median},
            {"p99", r.value.p99},
            {"mean", r.value.mean},
            {"baseline", {{"name", r.baseline_name}, {"n", r.baseline.n}, {"median", r.baseline.median}, {"p99", r.baseline.p99}, {"mean", r.baseline.mean}}},
            {"ratio", r.value.median > 0 ? r.baseline.median / r.value.median : 0.0},
            {"checks", r.checks}};
  if (!r.rate_unit.empty()) {
    // For a rate the p99 is the slow tail: the rate at the p99 time.
    j["rate"] = {{"unit", r.rate_unit},
                 {"median", r.value.median > 0 ? r.rate_scale / r.value.median : 0.0},
                 {"p99", r.value.p99 > 0 ? r.rate_scale / r.value.p99 : 0.0},
                 {"baseline_median", r.baseline.median > 0 ? r.rate_scale / r.baseline.median : 0.0}};
  } else {
    j["rate"] = nullptr;
  }
  return j;
}

std::string num(double v, const char* fmt = "%.3g") {
  char b[64];
  std::snprintf(b, sizeof b, fmt, v);
  return b;
}

void printTable(const std::vector<Row>& rows, const json& meta) {
  std::printf("sonospine bench (%s run) on %s, %d threads, load average %.2f at the start%s\n",
              meta["quick"].get<bool>() ? "quick" : "default", meta["machine"]["cpu"].get<std::string>().c_str(),
              meta["machine"]["threads"].get<int>(), meta["machine"]["load_average_1min"].get<double>(),
              meta["machine"]["optimised"].get<bool>() ? "" : ", NOT an optimised build");
  std::printf("%-54s %9s %9s %5s | %-44s %9s %9s | %8s | %s\n", "benchmark", "median", "p99", "unit", "baseline (same run)",
              "median", "p99", "ratio", "rate (median, p99)");
  for (const Row& r : rows) {
    std::string rate;
    if (!r.rate_unit.empty()) {
      rate = num(r.rate_scale / r.value.median, "%.1f") + ", " + num(r.rate_scale / r.value.p99, "%.1f") + " " + r.rate_unit;
    }
    std::printf("%-54s %9s %9s %5s | %-44s %9s %9s | %7sx | %s\n", r.name.c_str(), num(r.value.median).c_str(),
                num(r.value.p99).c_str(), r.unit.c_str(), r.baseline_name.c_str(), num(r.baseline.median).c_str(),
                num(r.baseline.p99).c_str(), num(r.baseline.median / r.value.median, "%.2f").c_str(), rate.c_str());
  }
  for (const auto& s : meta["skipped"]) {
    std::printf("skipped %s: %s\n", s["id"].get<std::string>().c_str(), s["reason"].get<std::string>().c_str());
  }
  std::printf("total %.1f s; times per call, p99 = 99th percentile; a rate's p99 is its slow tail (bench/README.md)\n",
              meta["wall_s"].get<double>());
}

int runBench(const BenchOptions& o) {
#ifdef NDEBUG
  const bool optimised = true;
#else
  const bool optimised = false;
  note("warning: this is not an optimised (NDEBUG) build; the times are not representative");
#endif
  const auto t0 = Clock::now();
  const double load = loadAverage();
  json skipped = json::array();
  double clock_ns = 0.0;
  const std::vector<Row> rows = runBenchmarks(sizesFor(o.quick), skipped, clock_ns);
  json meta = {{"command", "sonospine bench"},
               {"format", 1},
               {"quick", o.quick},
               {"machine",
                {{"cpu", cpuName()},
                 {"threads", static_cast<int>(std::thread::hardware_concurrency())},
                 {"load_average_1min", load},
                 {"opencv_threads", cv::getNumThreads()},
                 {"optimised", optimised},
                 {"compiler", __VERSION__}}},
               {"clock_overhead_ns", clock_ns},
               {"skipped", skipped}};
  meta["wall_s"] = elapsedUs(t0, Clock::now()) * 1e-6;
  if (o.json) {
    json out = meta;
    out["results"] = json::array();
    for (const Row& r : rows) out["results"].push_back(rowJson(r));
    std::cout << out.dump(2) << "\n";
  } else {
    printTable(rows, meta);
  }
  return 0;
}

}  // namespace

void addBenchCommand(CLI::App& app, CommandContext& ctx) {
  auto o = std::make_shared<BenchOptions>();
  CLI::App* cmd = app.add_subcommand("bench", "Time the pipeline's stages against baselines (median and p99)");
  cmd->add_flag("--json", o->json, "Print the results as JSON");
  cmd->add_flag("--quick", o->quick, "Fewer samples and a short scan (under 20 s)");
  cmd->callback([o, &ctx] {
    try {
      ctx.exit_code = runBench(*o);
    } catch (const std::exception& e) {
      std::cerr << "error: " << e.what() << "\n";
      ctx.exit_code = 1;
    }
  });
}

}  // namespace sonospine::app
