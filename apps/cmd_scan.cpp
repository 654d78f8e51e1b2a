// sonospine scan: a complete scan of a subject on the digital twin (or on the
// real arm with --robot), with simulated ultrasound or frames received from
// an OpenIGTLink server (--ultrasound igtl://HOST:PORT, e.g. PLUS).
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <array>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdlib>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>
#include <sstream>

#include "cli_checks.hpp"
#include "commands.hpp"
#include "stop_signals.hpp"
#include "sonospine/lfd/impedance_schedule.hpp"
#include "sonospine/lfd/learn.hpp"
#include "sonospine/robot/ft300.hpp"
#include "sonospine/robot/xarm_client.hpp"
#include "sonospine/scan/cloud_input.hpp"
#include "sonospine/scan/hardware_scan_io.hpp"
#include "sonospine/scan/fault_injection.hpp"
#include "sonospine/scan/received_ultrasound.hpp"
#include "sonospine/scan/scan_imaging.hpp"
#include "sonospine/scan/scan_output_dir.hpp"
#include "sonospine/scan/scan_outputs.hpp"
#include "sonospine/scan/scan_report.hpp"
#include "sonospine/scan/scan_session.hpp"
#include "sonospine/scan/twin_scan_io.hpp"
#include "sonospine/sim/expert_demos.hpp"
#include "sonospine/sim/subject.hpp"
#include "sonospine/sim/twin.hpp"
#include "sonospine/stream/igtl_client.hpp"
#include "sonospine/stream/igtl_server.hpp"

namespace sonospine::app {

namespace {

struct ScanOptions {
  std::string subject = "subject-1";
  std::string subject_file;
  double force_N = 0.0;  // 0: from the subject
  std::vector<double> weights;
  std::string mode = "torque";
  std::string impedance = "constant";
  std::uint64_t seed = 1;
  std::string out;
  double sweep_s = 0.0;  // 0: the whole spine
  double speed_mm_s = 3.0;
  std::string detector = "auto";
  bool images = true;
  bool compress_frames = false;
  std::vector<std::string> faults;  // --fault SPEC (docs/safety.md)
  // Hardware (docs/hardware.md): the surface from a recorded cloud, the real arm and sensor.
  std::string cloud;             // --cloud back.pcd|back.ply (camera frame, m)
  std::string camera_pose;       // --camera-pose x,y,z,qw,qx,qy,qz | FILE (4x4 or JSON)
  std::vector<double> path_range;  // --path-range Y_START,Y_END,X_GUESS (m, base frame)
  std::string robot;             // --robot xarm://HOST[:PORT]
  std::string ft;                // --ft /dev/ttyUSB0
  bool xarm_torques = false;     // --xarm-torques: the report's joint torques feed the force estimate
  int igtl_port = -1;            // --igtl-port 18944: live IMAGE + TRANSFORM (OpenIGTLink)
  std::string igtl_bind = "127.0.0.1";  // --igtl-bind ADDR: where the server listens
  std::string ultrasound;        // --ultrasound igtl://HOST[:PORT]: frames and probe poses from a PLUS server
};

/// How long the scan waits at the start for the ultrasound server and its first frame.
constexpr double kUltrasoundStartWait_s = 5.0;
/// On the twin (simulated clock) each image period waits this long (wall) for a received frame.
constexpr double kTwinFrameWait_s = 0.25;

// --impedance on the twin: 'constant', a schedule file, or 'learned': learnt
// here from 5 demonstrations of the subject by the twin's scripted expert
// (`sonospine demos` and `sonospine learn` with their defaults, both seeded by
// --seed), written to OUT/impedance.json and OUT/impedance_bands.csv.
lfd::ImpedanceSchedule impedanceOnTwin(const ScanOptions& o, const sim::Anatomy& anatomy, const std::filesystem::path& out) {
  if (o.impedance == "constant") return lfd::ImpedanceSchedule::constant();
  if (o.impedance != "learned") return lfd::ImpedanceSchedule::load(o.impedance);
  std::mt19937_64 rng(o.seed);
  const lfd::LearnResult learned = lfd::learnImpedance(sim::expertDemonstrations(anatomy, 5, o.seed), {}, rng);
  learned.schedule.save(out / "impedance.json");
  lfd::writeBandsCsv(out / "impedance_bands.csv", learned.schedule);
  return learned.schedule;
}

/// --ultrasound: connected, with a first frame seen, or a clear error before anything moves.
std::unique_ptr<stream::IgtlClient> connectUltrasound(const ScanOptions& o) {
  if (o.ultrasound.empty()) return nullptr;
  stream::IgtlClientConfig cfg;
  try {
    cfg = stream::parseIgtlUrl(o.ultrasound);
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument(std::string("--ultrasound ") + e.what());
  }
  if (!o.images) throw std::invalid_argument("--ultrasound records the received frames: drop --no-images");
  const std::string where = cfg.host + ":" + std::to_string(cfg.port);
  auto client = std::make_unique<stream::IgtlClient>(cfg);
  client->start();
  if (!client->waitConnected(kUltrasoundStartWait_s)) {
    throw std::runtime_error("--ultrasound: no OpenIGTLink server at " + where + " (" + client->lastError() + ")");
  }
  const std::optional<stream::ReceivedFrame> first = client->waitFrame(kUltrasoundStartWait_s);
  if (!first) {
    const stream::IgtlClientCounters n = client->counters();
    throw std::runtime_error("--ultrasound: connected to " + where + ", but no IMAGE '" + cfg.image_device + "' within " +
                             std::to_string(static_cast<int>(kUltrasoundStartWait_s)) + " s (" + std::to_string(n.messages) +
                             " messages: " + std::to_string(n.rejected) + " rejected, " + std::to_string(n.bad) + " bad, " +
                             std::to_string(n.skipped) + " other types or devices" +
                             (client->lastError().empty() ? "" : "; " + client->lastError()) + ")");
  }
  std::cerr << "OpenIGTLink: receiving IMAGE '" << cfg.image_device << "' (" << first->width << " x " << first->height << ", "
            << first->spacing_x_mm << " x " << first->spacing_y_mm << " mm"
            << (scan::onScannerGrid(*first) ? "" : ", resampled to 640 x 480 at 0.125 mm") << ") and TRANSFORM '"
            << cfg.probe_device << "' from " << where << "\n";
  return client;
}

/// summary.json "ultrasound": where the frames came from and how the stream went.
nlohmann::json ultrasoundJson(const ScanOptions& o, const stream::IgtlClient& client, const scan::ReceivedUltrasound& source) {
  const stream::IgtlClientCounters n = client.counters();
  const scan::ReceivedUltrasoundCounters r = source.counters();
  return {{"source", o.ultrasound},
          {"image_device", client.config().image_device},
          {"probe_device", client.config().probe_device},
          {"link", stream::linkStateName(client.state())},
          {"last_error", client.lastError()},
          {"frames_recorded", r.recorded},
          {"frames_resampled", r.resampled},
          {"frames_posed_from_image", r.image_posed},
          {"periods_without_frame", r.missing},
          {"images_received", n.images},
          {"images_dropped", n.dropped},
          {"transforms_received", n.transforms},
          {"messages_bad", n.bad},
          {"images_rejected", n.rejected},
          {"messages_skipped", n.skipped},
          {"connections", n.connections},
          {"disconnects", n.disconnects}};
}

/// One line on stderr after the scan: how the received stream went.
void reportUltrasound(const stream::IgtlClient& client, const scan::ReceivedUltrasound& source) {
  const scan::ReceivedUltrasoundCounters r = source.counters();
  const stream::IgtlClientCounters n = client.counters();
  std::cerr << "ultrasound: " << r.recorded << " frames recorded (" << r.resampled << " resampled), " << r.missing
            << " image periods without a new frame; " << n.bad << " bad messages, " << n.rejected << " rejected images, "
            << n.disconnects << " disconnects" << (client.lastError().empty() ? "" : "; last problem: " + client.lastError())
            << "\n";
}

scan::ScanImagingConfig imagingConfig(const ScanOptions& o) {
  scan::ScanImagingConfig ic;
  ic.detector = o.detector;
  if (ic.detector == "auto") {  // the trained network when its model is there, else the classical detector
    ic.detector = std::filesystem::exists(ic.detector_model) ? "heatmap" : "classical";
  }
  ic.seed = o.seed;
  ic.compress_sequence = o.compress_frames;
  return ic;
}

/// summary.json "imaging" of a finished recording.
nlohmann::json imagingJson(const scan::ScanImaging& imaging, const scan::ImagingOutputs& im) {
  nlohmann::json j = {{"detector", imaging.detectorName()},
                      {"sequence", im.sequence.filename().string()},
                      {"volume", im.volume.filename().string()},
                      {"coronal", im.coronal.filename().string()},
                      {"coronal_raw", im.coronal_raw.filename().string()},
                      {"curvature", im.curvature_json.filename().string()},
                      {"reconstruction_s", imaging.times().reconstruction_s + imaging.times().measurement_s},
                      {"sequence_compressed", im.sequence_compression.has_value()}};
  if (im.sequence_compression) {
    j["sequence_bytes"] = im.sequence_compression->bytes_after;
    j["sequence_uncompressed_bytes"] = im.sequence_compression->bytes_before;
  }
  if (!im.sequence_compression_error.empty()) j["sequence_compression_error"] = im.sequence_compression_error;
  return j;
}

/// The end of every scan: summary.json first (log.csv is already streamed),
/// so a stop or a failure in the reconstruction loses neither; then the
/// volume and curvature from the frames (when there are images) into the summary.
void writeScanFiles(const scan::ScanOutputDir& out, nlohmann::json& summary, scan::ScanImaging* imaging,
                    const scan::ScanResult& result, scan::LogCsvWriter& log) {
  try {
    log.flush();
  } catch (const std::exception& e) {  // the summary still gets written, and says so
    summary["log_error"] = e.what();
    std::cerr << "warning: " << e.what() << "\n";
  }
  out.writeSummary(summary);
  if (imaging) {
    std::cerr << "reconstructing the volume from " << result.figures.frames << " frames ...\n";
    const scan::ImagingOutputs im = imaging->finish();
    if (const auto& c = im.sequence_compression)
      std::cerr << "compressed " << im.sequence.filename().string() << ": " << c->bytes_before / 1000000 << " MB -> "
                << c->bytes_after / 1000000 << " MB\n";
    if (!im.sequence_compression_error.empty())
      std::cerr << "warning: " << im.sequence_compression_error << " (left uncompressed)\n";
    summary["curvature"].update(im.curvature);
    if (!result.figures.sweep_completed) {
      summary["curvature"]["partial_sweep"] = true;  // measured on the part swept before the stop
      summary["curvature"]["swept_fraction"] =
          result.figures.planned_sweep_length_m > 0 ? result.figures.sweep_length_m / result.figures.planned_sweep_length_m : 0.0;
    }
    summary["imaging"] = imagingJson(*imaging, im);
    out.writeSummary(summary);
  }
}

using Clock = std::chrono::steady_clock;
double secondsSince(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

/// summary.json's timing of the whole command, added when everything else is
/// written: its parts (the setup before the session, the session's own, the
/// imaging's, the report, what is left), its wall time, and real_time_factor
/// for the whole command (simulated time over the command's wall time).
void addCommandTiming(nlohmann::json& summary, const scan::ScanResult& r, const scan::ScanImaging* imaging, double setup_s,
                      double report_s, double command_s) {
  nlohmann::json& t = summary["timing"];
  nlohmann::json& parts = t["parts_s"];
  parts["setup"] = setup_s;
  if (imaging) {
    const scan::ImagingTimes& it = imaging->times();
    parts["reconstruction"] = it.reconstruction_s;
    parts["measurement"] = it.measurement_s;
    parts["compression"] = it.compression_s;
    t["images_s"] = {{"render", it.render_s}, {"detect", it.detect_s}, {"record", it.record_s}};
  }
  parts["report"] = report_s;
  double listed = 0.0;
  for (const auto& [name, v] : parts.items())
    if (name != "other") listed += v.get<double>();  // (set by an earlier call)
  parts["other"] = std::max(0.0, command_s - listed);
  t["command_wall_s"] = command_s;
  t["real_time_factor"] = r.figures.simulated_s / std::max(1e-9, command_s);
}

/// --igtl-port: the server, and a frame callback that publishes each B-mode frame (never blocks).
std::unique_ptr<stream::IgtlServer> startIgtl(const ScanOptions& o) {
  if (o.igtl_port < 0) return nullptr;
  stream::IgtlServerConfig c;
  c.port = o.igtl_port;
  c.bind_address = o.igtl_bind;
  auto s = std::make_unique<stream::IgtlServer>(c);
  s->start();
  std::cerr << "OpenIGTLink: serving IMAGE and TRANSFORM on " << c.bind_address << ":" << s->port()
            << (c.bind_address == "127.0.0.1" ? " (this machine only; --igtl-bind 0.0.0.0 for every interface)" : "") << "\n";
  return s;
}

void publishFrame(stream::IgtlServer& server, const imaging::TrackedFrame& f) {
  stream::IgtlFrame out;
  out.t_s = f.timestamp_s;
  out.width = f.image.width;
  out.height = f.image.height;
  out.pixels = f.image.pixels;
  out.spacing_x_mm = out.spacing_y_mm = imaging::kPixelSpacing_mm;
  const Eigen::Matrix3d R = f.probe_to_tracker.topLeftCorner<3, 3>();
  const Eigen::Vector3d p = f.probe_to_tracker.topRightCorner<3, 1>() * 1e-3;
  // The tracker frame is LPS in the files; OpenIGTLink (3D Slicer) is RAS.
  out.image_to_reference = stream::rasFromLps() * stream::imageToReference(R, p, out.width, out.height, imaging::kPixelSpacing_mm,
                                                                           imaging::kPixelSpacing_mm, imaging::kCentreColumn);
  out.probe_to_reference = stream::rasFromLps() * stream::probeToReference(R, p);
  server.publish(std::move(out));
}

/// `on_image`, then the recorded frame published on `server` (when serving, --igtl-port).
scan::ImageCallback withPublishing(scan::ImageCallback on_image, stream::IgtlServer* server, const scan::ScanImaging& imaging) {
  if (!server) return on_image;
  return [on_image = std::move(on_image), server, &imaging](double t, const Eigen::Matrix3d& R, const Eigen::Vector3d& p, double f) {
    auto obs = on_image(t, R, p, f);
    if (!obs || obs->received) publishFrame(*server, imaging.lastFrame());
    return obs;
  };
}

/// The sweep path from --cloud (with --camera-pose) instead of the twin's camera.
scan::ScanPath planFromCloudFile(const ScanOptions& o, const scan::ScanPathConfig& range) {
  const scan::CameraPose pose = scan::parseCameraPose(o.camera_pose);
  const std::vector<Eigen::Vector3d> pts = scan::loadCloud(o.cloud);
  std::cerr << "cloud " << o.cloud << ": " << pts.size() << " points\n";
  return scan::planPathFromCloud(scan::toBase(pts, pose), pose.t, range);
}

scan::ScanPathConfig pathRangeOption(const ScanOptions& o) {
  if (o.path_range.size() != 3) {
    throw std::invalid_argument("--path-range Y_START,Y_END,X_GUESS (m, robot base frame) is needed without a simulated subject");
  }
  scan::ScanPathConfig pc;
  pc.start_y_m = o.path_range[0];
  pc.end_y_m = o.path_range[1];
  pc.midline_guess_x_m = o.path_range[2];
  return pc;
}

/// xarm://HOST[:PORT][?report=PORT] -> the client's settings (command port default 502, real-time report port 30000).
robot::XArmConfig parseRobotUrl(const std::string& url) {
  const std::string scheme = "xarm://";
  if (url.rfind(scheme, 0) != 0 || url.size() == scheme.size()) {
    throw std::invalid_argument("--robot '" + url + "': expected xarm://HOST[:PORT]");
  }
  robot::XArmConfig c;
  std::string rest = url.substr(scheme.size());
  if (const auto q = rest.find("?report="); q != std::string::npos) {  // the report port (default 30000), e.g. for the emulator
    const std::string port = rest.substr(q + 8);
    char* end = nullptr;
    const long v = std::strtol(port.c_str(), &end, 10);
    if (port.empty() || *end != '\0' || v < 1 || v > 65535) throw std::invalid_argument("--robot '" + url + "': bad report port '" + port + "'");
    c.report_port = static_cast<std::uint16_t>(v);
    rest = rest.substr(0, q);
  }
  if (const auto colon = rest.rfind(':'); colon != std::string::npos) {
    const std::string port = rest.substr(colon + 1);
    char* end = nullptr;
    const long v = std::strtol(port.c_str(), &end, 10);
    if (port.empty() || *end != '\0' || v < 1 || v > 65535) throw std::invalid_argument("--robot '" + url + "': bad port '" + port + "'");
    c.command_port = static_cast<std::uint16_t>(v);
    rest = rest.substr(0, colon);
  }
  c.host = rest;
  return c;
}



/// SIGINT (Ctrl-C), SIGTERM and SIGHUP are the operator stop, from the start
/// of the command to its end (stop_signals.hpp): during the scan the probe is
/// released and lifted and the files are written; after it (reconstruction,
/// report) the summary and log are already on disk and the command finishes.
constexpr char kScanStopMessage[] =
    "\nstop requested: the scan stops safely and its files are written (again to end at once)\n";

/// A stop requested while the scan was being set up: nothing has moved, and nothing will.
void refuseToStartIfStopped() {
  if (StopSignals::requested()) throw std::runtime_error("stopped before the scan started: nothing moved");
}

/// log.csv streamed while the scan runs, and the console's reason when a scan stops.
void streamLog(scan::SessionHooks& hooks, scan::LogCsvWriter& log) {
  hooks.on_log_row = [&log](const scan::LogRow& row) { log.add(row); };
}

/// The first fault of a stopped scan, on the console (the summary has them all).
void reportAbort(const scan::ScanResult& result) {
  if (!result.figures.aborted) return;
  for (const scan::SafetyEvent& e : result.figures.events) {
    if (e.severity != scan::EventSeverity::Fault) continue;
    std::cerr << "scan aborted at " << e.t << " s: " << e.text() << "; the robot: " << e.action << " (exit code "
              << kExitAborted << ")\n";
    return;
  }
  std::cerr << "scan aborted (exit code " << kExitAborted << ")\n";
}

/// A progress line: a bar on a terminal, plain lines (every 10 %) otherwise.
/// Once the scan stops itself the line says so where it happened (one line
/// with the reason) and the bar stays where the sweep stopped.
class Progress {
 public:
  Progress() : tty_(isatty(STDERR_FILENO) != 0), wall0_(std::chrono::steady_clock::now()) {}

  /// Watches the session for the start of a safe stop (SessionHooks::on_step).
  void watch(const scan::SessionState& st) {
    if (aborted_ || st.stop.reason.empty()) return;
    aborted_ = true;
    char line[120];
    std::snprintf(line, sizeof line, "%saborted at %.1f s during the %s: ", tty_ ? "\n" : "", st.stop.reason_t,
                  scan::phaseName(st.stop.reason_phase));
    std::cerr << line << st.stop.reason << "\n";  // what the robot did follows at the end (reportAbort)
  }

  void update(double frac, double t_sim, scan::Phase phase) {
    if (!aborted_) last_frac_ = frac;
    frac = last_frac_;
    const char* label = aborted_ && phase != scan::Phase::Done ? "aborted" : scan::phaseName(phase);
    const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall0_).count();
    const double remaining = frac > 0.02 && !aborted_ ? wall * (1.0 - frac) / frac : -1.0;
    char line[200];
    const int pct = static_cast<int>(frac * 100.0 + 0.5);
    if (tty_) {
      const int filled = pct / 4;
      std::string bar(static_cast<std::size_t>(filled), '#');
      bar.resize(25, '.');
      std::snprintf(line, sizeof line, "\r[%s] %3d%% %-8s sim %6.1f s  elapsed %5.1f s  remaining %s", bar.c_str(), pct,
                    label, t_sim, wall, remaining < 0 ? "  ?  " : (std::to_string(static_cast<int>(remaining)) + " s").c_str());
      std::cerr << line << std::flush;
      if (phase == scan::Phase::Done) std::cerr << "\n";
    } else if (pct / 10 != last_decile_ || phase == scan::Phase::Done || (aborted_ && !abort_line_done_)) {
      abort_line_done_ = aborted_;
      last_decile_ = pct / 10;
      std::snprintf(line, sizeof line, "scan %3d%% %-8s sim %.1f s elapsed %.1f s\n", pct, label, t_sim, wall);
      std::cerr << line;
    }
  }

 private:
  bool tty_;
  std::chrono::steady_clock::time_point wall0_;
  int last_decile_ = -1;
  double last_frac_ = 0.0;
  bool aborted_ = false, abort_line_done_ = false;
};

/// The planned path with the true spinous-process line at the same y.
void writePathCsv(const std::filesystem::path& file, const scan::ScanPath& path, const sim::Anatomy& anatomy) {
  std::ofstream f(file);
  f << "s_m,x_m,y_m,z_m,nx,ny,nz,true_line_x_m,true_line_z_m\n";
  f.precision(7);
  for (const auto& st : path.stations()) {
    const Eigen::Vector2d line = anatomy.midline(st.point.y());
    f << st.s_m << ',' << st.point.x() << ',' << st.point.y() << ',' << st.point.z() << ',' << st.normal_out.x() << ','
      << st.normal_out.y() << ',' << st.normal_out.z() << ',' << line.x() << ',' << line.y() << '\n';
  }
  if (!f) throw std::runtime_error(file.string() + ": write failed");
}

/// sonospine scan --robot: the same ScanSession on the real arm (velocity mode).
int runHardwareScan(const ScanOptions& o) {
  const auto command0 = Clock::now();
  if (o.mode != "velocity") throw std::invalid_argument("--robot needs --mode velocity (the xArm streams joint velocities, mode 4)");
  if (o.ft.empty()) throw std::invalid_argument("--robot needs --ft DEVICE (the FT300's serial port, e.g. /dev/ttyUSB0): no scan without force feedback");
  if (o.cloud.empty() || o.camera_pose.empty()) {
    throw std::invalid_argument("--robot needs --cloud FILE and --camera-pose (the patient surface comes from a recorded cloud)");
  }
  if (!o.faults.empty()) throw std::invalid_argument("--fault is for the twin only");
  if (o.impedance == "learned")
    throw std::invalid_argument(
        "--impedance learned learns from the twin's scripted experts; on the robot give a schedule from "
        "`sonospine learn DIR` (your own demonstrations) or 'constant'");
  if (o.igtl_port >= 0 && o.ultrasound.empty()) {
    throw std::invalid_argument("--igtl-port needs B-mode frames: on hardware they come from --ultrasound igtl://HOST:PORT");
  }
  const scan::ScanPath path = planFromCloudFile(o, pathRangeOption(o));
  scan::SweepConfig sc;
  sc.speed_m_per_s = o.speed_mm_s * 1e-3;
  sc.force_N = o.force_N > 0 ? o.force_N : 10.0;
  const scan::ScanPlanner planner(path, sc);
  scan::ScanSessionConfig cfg;
  cfg.mode = control::ActuationMode::Velocity;
  if (!o.weights.empty()) cfg.weights = {o.weights[0], o.weights[1], o.weights[2], o.weights[3]};
  if (o.sweep_s > 0) cfg.sweep_limit_s = o.sweep_s;
  const lfd::ImpedanceSchedule schedule =
      o.impedance == "constant" ? lfd::ImpedanceSchedule::constant() : lfd::ImpedanceSchedule::load(o.impedance);
  const robot::RobotModel model = robot::RobotModel::load(robot::defaultRobotModelPath());

  // The output folder (locked, writable) and the ultrasound server first:
  // no frames, no scan (nothing has moved yet).
  const scan::ScanOutputDir out_dir(o.out);
  const std::filesystem::path out = out_dir.path();
  scan::LogCsvWriter log(out / "log.csv");
  if (o.compress_frames && o.ultrasound.empty())
    throw std::invalid_argument("--compress-frames compresses the recorded frames: on hardware they come with --ultrasound");
  const std::unique_ptr<stream::IgtlClient> ultrasound = connectUltrasound(o);
  std::unique_ptr<scan::ScanImaging> imaging;
  std::unique_ptr<scan::ReceivedUltrasound> received;
  if (ultrasound) {
    imaging = std::make_unique<scan::ScanImaging>(out, imagingConfig(o));  // no subject: no simulator, no truth
    received = std::make_unique<scan::ReceivedUltrasound>(*ultrasound, *imaging);  // never waits in the control loop
  }
  const std::unique_ptr<stream::IgtlServer> igtl = startIgtl(o);

  robot::Ft300Config fc;
  fc.port = o.ft;
  robot::Ft300 ft(fc);
  ft.open();
  ft.startStream();
  robot::XArmClient arm(parseRobotUrl(o.robot));
  arm.connect();
  std::cerr << "xArm " << arm.version() << "; FT300 " << ft.info().serial << "\n";

  scan::HardwareScanIoConfig io_cfg;
  io_cfg.use_reported_torques = o.xarm_torques;
  scan::HardwareScanIo io(model, arm, ft, io_cfg);
  io.start();
  scan::ScanSession session(model, io, planner, schedule, cfg);
  Progress progress;
  scan::SessionHooks hooks;
  hooks.on_progress = [&](double f, double t, scan::Phase p) { progress.update(f, t, p); };
  hooks.on_step = [&](const scan::SessionState& st) { progress.watch(st); };
  hooks.stop_requested = [](double) { return StopSignals::requested(); };
  if (received) hooks.on_image = withPublishing(received->callback(), igtl.get(), *imaging);
  streamLog(hooks, log);
  refuseToStartIfStopped();
  const double setup_s = secondsSince(command0);
  const scan::ScanResult result = session.run(hooks);
  io.finish();
  ft.stopStream();
  if (ultrasound) ultrasound->stop();
  scan::ScanMetadata meta{"hardware", "velocity", sc.force_N, cfg.weights, o.impedance, 0};
  nlohmann::json summary = scan::summaryJson(result, meta);
  const scan::HardwareScanIoCounters n = io.counters();
  summary["hardware"] = {{"robot", o.robot},
                         {"ft", o.ft},
                         {"cloud", o.cloud},
                         {"failure", io.failure()},
                         {"control_steps", n.steps},
                         {"fresh_reports", n.fresh_reports},
                         {"missed_reports", n.missed_reports},
                         {"velocity_commands", n.commands_sent},
                         {"skipped_commands", n.skipped_commands},
                         {"force_samples", n.force_samples}};
  if (imaging) {
    summary["ultrasound"] = ultrasoundJson(o, *ultrasound, *received);
    reportUltrasound(*ultrasound, *received);
  }
  writeScanFiles(out_dir, summary, imaging.get(), result, log);
  addCommandTiming(summary, result, imaging.get(), setup_s, 0.0, secondsSince(command0));
  out_dir.writeSummary(summary);
  reportAbort(result);
  std::cout << "hardware scan: " << n.commands_sent << " velocity commands, " << result.figures.events.size()
            << " safety events" << (io.failure().empty() ? "" : "; link: " + io.failure()) << "\nwrote "
            << (out / "summary.json").string() << ", " << (out / "log.csv").string() << "\n";
  return result.figures.aborted ? kExitAborted : kExitOk;
}

int runScan(const ScanOptions& o) {
  const auto command0 = Clock::now();
  const StopSignals stop_signals(kScanStopMessage);
  if (!o.robot.empty()) return runHardwareScan(o);
  const sim::Subject subject = o.subject_file.empty() ? sim::builtinSubject(o.subject) : sim::loadSubject(o.subject_file);
  auto anatomy = std::make_shared<const sim::Anatomy>(subject);
  sim::TwinConfig tc;
  tc.seed = o.seed;
  tc.mode = o.mode == "velocity" ? sim::ActuationMode::Velocity : sim::ActuationMode::Torque;
  sim::Twin twin(tc, anatomy);

  // Perception: one depth image of the back, the surface, the sweep path.
  // --path-range (start, end, midline guess) overrides the subject's own range, on the twin's camera or a cloud file.
  const scan::ScanPathConfig range = o.path_range.empty() ? scan::pathRangeFromAnatomy(*anatomy) : pathRangeOption(o);
  const scan::ScanPath path = o.cloud.empty() ? scan::planPathOnTwin(twin, range) : planFromCloudFile(o, range);
  scan::SweepConfig sc;
  sc.speed_m_per_s = o.speed_mm_s * 1e-3;
  sc.force_N = o.force_N > 0 ? o.force_N : scan::defaultForceN(subject.bmi, subject.phantom);
  const scan::ScanPlanner planner(path, sc);

  scan::ScanSessionConfig cfg;
  cfg.mode = o.mode == "velocity" ? control::ActuationMode::Velocity : control::ActuationMode::Torque;
  if (subject.phantom) cfg.weights = control::TaskWeights::phantom();
  if (!o.weights.empty()) cfg.weights = {o.weights[0], o.weights[1], o.weights[2], o.weights[3]};
  if (o.sweep_s > 0) cfg.sweep_limit_s = o.sweep_s;
  scan::placeProbeAboveStart(twin, path, 0.08);  // 8 cm above the waist end, probe down

  const scan::ScanOutputDir out_dir(o.out);
  const std::filesystem::path out = out_dir.path();
  const lfd::ImpedanceSchedule schedule = impedanceOnTwin(o, *anatomy, out);
  scan::LogCsvWriter log(out / "log.csv");
  std::unique_ptr<scan::ScanImaging> imaging;
  if (o.igtl_port >= 0 && !o.images) throw std::invalid_argument("--igtl-port streams the B-mode frames: drop --no-images");
  if (o.compress_frames && !o.images) throw std::invalid_argument("--compress-frames compresses the recorded frames: drop --no-images");
  const std::unique_ptr<stream::IgtlClient> ultrasound = connectUltrasound(o);
  const std::unique_ptr<stream::IgtlServer> igtl = startIgtl(o);
  std::unique_ptr<scan::ReceivedUltrasound> received;
  scan::ImageCallback on_image;
  if (o.images) {
    imaging = std::make_unique<scan::ScanImaging>(*anatomy, out, imagingConfig(o));
    if (ultrasound) {  // the received frames instead of the simulated B-mode; waiting for them paces the twin
      received = std::make_unique<scan::ReceivedUltrasound>(*ultrasound, *imaging, scan::ReceivedUltrasoundConfig{kTwinFrameWait_s});
      on_image = received->callback();
    } else {
      on_image = [&](double t, const Eigen::Matrix3d& R, const Eigen::Vector3d& p, double f) { return imaging->onFrame(t, R, p, f); };
    }
    on_image = withPublishing(on_image, igtl.get(), *imaging);
  }

  scan::TwinScanIo twin_io(twin);
  scan::TruthRecorder truth_io(twin_io);  // the true contact force every step (summary safety.truth)
  std::vector<scan::FaultSpec> faults;
  for (const std::string& spec : o.faults) {
    faults.push_back(scan::parseFaultSpec(spec));
    if (const std::string outside = scan::outsideEnvelope(faults.back()); !outside.empty())
      std::cerr << "warning: --fault " << outside << ": docs/safety.md's force criteria are not claimed for it\n";
  }
  scan::FaultInjector injector(truth_io, faults, scan::FaultProfile{}, o.seed);
  injector.setPatientMover([&](const Eigen::Vector3d& offset, const Eigen::Vector3d& rate) { twin_io.setPatientOffset(offset, rate); });
  scan::ScanIo& io = faults.empty() ? static_cast<scan::ScanIo&>(truth_io) : injector;
  scan::ScanSession session(twin.robotModel(), io, planner, schedule, cfg);
  Progress progress;
  scan::SessionHooks hooks;
  hooks.on_image = on_image;
  hooks.on_progress = [&](double f, double t, scan::Phase p) { progress.update(f, t, p); };
  hooks.on_step = [&](const scan::SessionState& st) { progress.watch(st); };
  hooks.stop_requested = [](double) { return StopSignals::requested(); };
  if (!faults.empty()) hooks = injector.attach(hooks);
  streamLog(hooks, log);
  refuseToStartIfStopped();
  const double setup_s = secondsSince(command0);
  const scan::ScanResult result = session.run(hooks);
  if (ultrasound) ultrasound->stop();
  scan::ScanMetadata meta{subject.name, o.mode, sc.force_N, cfg.weights, o.impedance, o.seed};
  nlohmann::json summary = scan::summaryJson(result, meta);
  summary["curvature"]["true_deg"] = anatomy->trueCobb_deg();
  if (!faults.empty()) {
    nlohmann::json injected = nlohmann::json::array();
    for (const scan::FaultSpec& f : faults) {
      const double start = injector.startTime(f);  // on the twin's clock, which is the scan clock (log.csv t)
      const std::string outside = scan::outsideEnvelope(f);
      injected.push_back({{"spec", f.text},
                          {"kind", scan::faultKindName(f.kind)},
                          {"start_s", std::isnan(start) ? nlohmann::json() : nlohmann::json(start)},
                          {"duration_s", f.duration_s},
                          {"outside_envelope", outside.empty() ? nlohmann::json() : nlohmann::json(outside)}});
    }
    summary["safety"]["injected_faults"] = injected;
    summary["safety"]["commands_non_finite"] = injector.nonFiniteCommands();  // what reached the actuators
  }
  summary["safety"]["truth"] = scan::truthSafetyJson(result, truth_io, sc.force_N,
                                                     std::min(cfg.safety.force_limit_N, cfg.force_max_N),
                                                     faults.empty() ? std::nan("") : injector.firstStart());
  if (received) {
    summary["ultrasound"] = ultrasoundJson(o, *ultrasound, *received);
    reportUltrasound(*ultrasound, *received);
  }
  writeScanFiles(out_dir, summary, imaging.get(), result, log);
  reportAbort(result);
  writePathCsv(out / "path.csv", path, *anatomy);
  // The report shows the timing up to itself; summary.json then gets the report's time too.
  addCommandTiming(summary, result, imaging.get(), setup_s, 0.0, secondsSince(command0));
  const auto report0 = Clock::now();
  const std::filesystem::path report = scan::writeScanReport(out, summary, result.log);  // DIR/report.html
  addCommandTiming(summary, result, imaging.get(), setup_s, secondsSince(report0), secondsSince(command0));
  out_dir.writeSummary(summary);
  std::cout << "subject " << subject.name << ", " << o.mode << " mode, " << sc.force_N << " N, sweep "
            << result.figures.sweep_length_m * 1e3 << " mm"
            << (result.figures.sweep_completed ? "" : " of " + std::to_string(static_cast<int>(result.figures.planned_sweep_length_m * 1e3 + 0.5)) + " mm planned (stopped)")
            << "\n"
            << "force error rms " << summary["force"]["rms_error_N"] << " N, max " << summary["force"]["max_abs_error_N"]
            << " N; lateral rms " << summary["pose"]["lateral_rms_mm"] << " mm; orientation rms "
            << summary["pose"]["orientation_rms_deg"] << " deg; real-time factor " << summary["timing"]["real_time_factor"]
            << " (the whole command; " << result.figures.control_real_time_factor << " without the images)"
            << "\ncurvature: estimated " << summary["curvature"]["estimated_deg"] << " deg, true "
            << summary["curvature"]["true_deg"] << " deg\nwrote " << (out / "summary.json").string() << ", "
            << (out / "log.csv").string() << "\n";
  std::cout << "report " << report.string() << "\n";
  return result.figures.aborted ? kExitAborted : kExitOk;
}

}  // namespace

void addScanCommand(CLI::App& app, CommandContext& ctx) {
  auto o = std::make_shared<ScanOptions>();
  CLI::App* cmd = app.add_subcommand("scan", "Run a complete scan of a subject (on the twin, or on the arm with --robot) and write its report");
  auto* subj = cmd->add_option("--subject", o->subject, "Built-in subject (sonospine subjects lists them)")->capture_default_str();
  cmd->add_option("--subject-file", o->subject_file, "Subject YAML file")->excludes(subj)->check(inputFile());
  cmd->add_option("--force", o->force_N, "Contact force reference (N); default from the subject")->check(finiteRange(1.0, 20.0));
  cmd->add_option("--weights", o->weights, "Task weights posture,position,orientation,force (each 0 to 1e6, not all 0)")
      ->expected(4)
      ->delimiter(',')
      ->check(finiteRange(0.0, 1e6));
  cmd->parse_complete_callback([o] {
    if (!o->weights.empty() && std::all_of(o->weights.begin(), o->weights.end(), [](double w) { return w == 0.0; }))
      throw CLI::ValidationError("--weights", "expected at least one weight above 0, got 0,0,0,0");
  });
  cmd->add_option("--mode", o->mode, "Actuation mode")->check(CLI::IsMember({"torque", "velocity"}))->capture_default_str();
  cmd->add_option("--impedance", o->impedance,
                  "Impedance schedule JSON (sonospine learn), 'constant', or 'learned' (twin: learnt from 5 demonstrations "
                  "of the subject by the scripted expert)")
      ->capture_default_str()
      ->check(CLI::IsMember({"constant", "learned"}) | inputFile());
  cmd->add_option("--seed", o->seed, "Random seed of the twin's sensors")->capture_default_str()->check(wholeNumber());
  cmd->add_option("--sweep-seconds", o->sweep_s, "Stop the sweep after this long (0: the whole spine)")
      ->check(finiteRange(0.0, 3600.0));
  cmd->add_option("--speed", o->speed_mm_s, "Sweep speed (mm/s)")->check(finiteRange(0.5, 20.0))->capture_default_str();
  cmd->add_option("--detector", o->detector, "Spinous-process detector steering the probe")
      ->check(CLI::IsMember({"auto", "heatmap", "classical", "none"}))
      ->capture_default_str();
  cmd->add_flag("!--no-images", o->images, "Skip the ultrasound frames (control only)");
  cmd->add_flag("--compress-frames", o->compress_frames,
                "zlib-compress scan.seq.mha at the end of the scan (PLUS's CompressedData; the default scan: 490 MB to 210 MB)");
  cmd->add_option("--out", o->out, "Output folder")->required();
  cmd->add_option("--fault", o->faults,
                  "Inject a fault, repeatable: KIND@T[+D], T s after the sweep starts (KIND@scan:T from the scan start), "
                  "lasting D s; kinds ft-dropout, ft-stale, ft-spike, ft-bias, ft-nan, image-dropout, joint-noise, "
                  "patient-shift, cough, qp-fail, stop (docs/safety.md)")
      ->check([](const std::string& spec) {
        try {
          scan::parseFaultSpec(spec);
          return std::string();
        } catch (const std::invalid_argument& e) {
          return std::string(e.what());
        }
      });
  // Hardware and recorded clouds (docs/hardware.md).
  auto* cloud = cmd->add_option("--cloud", o->cloud, "Plan on a recorded point cloud (.pcd or .ply, camera frame, metres) "
                                                   "instead of the twin's depth camera")
                    ->check(inputFile());
  auto* pose = cmd->add_option("--camera-pose", o->camera_pose,
                               "Camera in the robot base frame: x,y,z,qw,qx,qy,qz (m), or a file with a 4x4 matrix or "
                               "JSON {position, quaternion_wxyz} (docs/hardware.md)");
  cloud->needs(pose);
  pose->needs(cloud);
  cmd->add_option("--path-range", o->path_range, "Sweep from Y_START to Y_END with the midline near X_GUESS (m, base frame); "
                                                 "default on the twin: from midway between the L5 and S1 processes to T1")
      ->expected(3)
      ->delimiter(',');
  cmd->add_option("--robot", o->robot, "Scan on the real arm: xarm://HOST[:PORT][?report=PORT] (needs --mode velocity, --ft, --cloud; images from --ultrasound)");
  cmd->add_option("--ft", o->ft, "FT300 serial port for --robot, e.g. /dev/ttyUSB0");
  cmd->add_flag("--xarm-torques", o->xarm_torques,
                "With --robot: estimate the contact force from the xArm's reported joint torques too (the fast overload "
                "channel and the F/T consistency check; check the estimate against the F/T first, docs/safety.md)");
  cmd->add_option("--igtl-port", o->igtl_port, "Serve live OpenIGTLink IMAGE and TRANSFORM messages on this TCP port (e.g. 18944)")
      ->check(CLI::Range(0, 65535));
  cmd->add_option("--igtl-bind", o->igtl_bind, "IPv4 address the OpenIGTLink server listens on (0.0.0.0: every interface)")
      ->capture_default_str();
  cmd->add_option("--ultrasound", o->ultrasound,
                  "Ultrasound frames from an OpenIGTLink server (e.g. PLUS) instead of the simulator: "
                  "igtl://HOST[:PORT][?image=DEVICE&transform=DEVICE] (default port 18944, devices Image_Reference "
                  "and ProbeToReference, uint8 frames, pose in mm); recorded, reconstructed and used for steering; "
                  "needed on hardware for images")
      ->check([](const std::string& url) {
        try {
          stream::parseIgtlUrl(url);
          return std::string();
        } catch (const std::invalid_argument& e) {
          return std::string(e.what());
        }
      });
  cmd->callback([o, &ctx] {
    try {
      ctx.exit_code = runScan(*o);
    } catch (const std::exception& e) {
      std::cerr << "error: " << e.what() << "\n";
      ctx.exit_code = 1;
    }
  });
}

}  // namespace sonospine::app
