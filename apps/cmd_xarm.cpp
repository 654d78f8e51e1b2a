// sonospine xarm: bring-up of the xArm controller. Connects to the command port
// and a report port, and prints the controller's firmware, state, mode, error and
// warning codes, the joint state and TCP pose from the report stream, and the
// measured report rate. Read-only: it never enables or moves the arm.
// --state prints the same as one JSON object. docs/hardware.md describes the protocol.
#include <cmath>
#include <cstdio>
#include <iostream>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>

#include "commands.hpp"
#include "sonospine/robot/xarm_client.hpp"

namespace sonospine::app {

namespace {

const char* stateName(int s) {
  switch (s) {
    case 1: return "moving";
    case 2: return "ready";
    case 3: return "suspended";
    case 4: return "stopped";
    default: return "unknown";
  }
}

template <typename V>
nlohmann::json array(const V& v) {
  nlohmann::json a = nlohmann::json::array();
  for (Eigen::Index i = 0; i < v.size(); ++i) a.push_back(v[i]);
  return a;
}

}  // namespace

void addXArmCommand(CLI::App& app, CommandContext& ctx) {
  struct Opts {
    std::string host;
    int port = 502;
    int report_port = 0;
    std::string report = "realtime";
    bool state = false;
    int timeout_ms = 3000;
  };
  auto opts = std::make_shared<Opts>();
  CLI::App* cmd = app.add_subcommand("xarm", "Connect to an xArm controller and print its state (bring-up, read-only)");
  cmd->add_option("--host", opts->host, "Controller address, e.g. 192.168.1.200")->required();
  cmd->add_option("--port", opts->port, "Command port")->capture_default_str()->check(CLI::Range(1, 65535));
  cmd->add_option("--report", opts->report, "Report stream: realtime (port 30000, firmware >= 2.1) or dev (port 30003)")
      ->capture_default_str()
      ->check(CLI::IsMember({"realtime", "dev"}));
  cmd->add_option("--report-port", opts->report_port, "Report port (default: 30000 for realtime, 30003 for dev)")
      ->check(CLI::Range(1, 65535));
  cmd->add_option("--timeout", opts->timeout_ms, "Connect and reply timeout (ms)")->capture_default_str()->check(CLI::Range(10, 60000));
  cmd->add_flag("--state", opts->state, "Print the state once as JSON");
  cmd->callback([opts, &ctx] {
    try {
      robot::XArmConfig cfg;
      cfg.host = opts->host;
      cfg.command_port = static_cast<std::uint16_t>(opts->port);
      cfg.report_kind = opts->report == "dev" ? robot::xarm::ReportKind::Develop : robot::xarm::ReportKind::Realtime;
      cfg.report_port = opts->report_port > 0 ? static_cast<std::uint16_t>(opts->report_port)
                                              : robot::xarm::reportSpec(cfg.report_kind).default_port;
      cfg.connect_timeout = std::chrono::milliseconds(opts->timeout_ms);
      cfg.reply_timeout = std::chrono::milliseconds(opts->timeout_ms);
      robot::XArmClient client(cfg);
      client.connect();
      const std::string version = client.version();
      const robot::XArmStatus st = client.status();
      if (!client.waitForReport(0, std::chrono::milliseconds(opts->timeout_ms))) {
        const robot::LinkHealth h = client.reportHealth(robot::HwClock::now());
        std::cerr << "error: xArm " << cfg.host << ": ";
        if (h.state == robot::LinkState::Lost) std::cerr << h.message << "\n";
        else std::cerr << "no report on port " << cfg.report_port << " within " << opts->timeout_ms << " ms (" << h.message << ")\n";
        ctx.exit_code = 1;
        return;
      }
      // Report rate over half a second.
      const auto n0 = client.counters().reports;
      const auto t0 = robot::HwClock::now();
      std::this_thread::sleep_for(std::chrono::milliseconds(500));
      const double rate = static_cast<double>(client.counters().reports - n0) /
                          std::chrono::duration<double>(robot::HwClock::now() - t0).count();
      const auto rep = *client.latestReport();
      const auto js = *client.jointState();
      // The stream is judged over the half-second window: on a loaded machine the
      // reader thread can be later than the few-period stale threshold at any one
      // instant although the reports keep coming. Stale only when none came.
      robot::LinkHealth health = client.reportHealth(robot::HwClock::now());
      if (health.state == robot::LinkState::Stale && client.counters().reports > n0) health = {robot::LinkState::Ok, {}};
      if (health.state == robot::LinkState::Lost) {
        // A corrupt or implausible frame (e.g. the other report layout): nothing read from it is printed.
        std::cerr << "error: xArm " << cfg.host << ": " << health.message << "\n";
        ctx.exit_code = 1;
        return;
      }
      const char* layout = cfg.report_kind == robot::xarm::ReportKind::Realtime ? "30000" : "30003";
      if (opts->state) {
        nlohmann::json j;
        j["host"] = cfg.host;
        j["version"] = version;
        j["state"] = st.state;
        j["state_name"] = stateName(st.state);
        j["mode"] = rep.mode;
        j["error_code"] = st.error_code;
        j["warn_code"] = st.warn_code;
        j["q_rad"] = array(js.q_rad);
        j["qd_rad_per_s"] = array(js.qd_rad_per_s);
        j["qd_measured"] = js.qd_measured;
        j["tau_Nm"] = array(js.tau_Nm);
        j["tcp_position_m"] = array(rep.tcp_position_m);
        j["tcp_rpy_rad"] = array(rep.tcp_rpy_rad);
        j["report_port"] = cfg.report_port;
        j["report_layout"] = layout;
        j["report_rate_hz"] = std::round(rate * 10.0) / 10.0;
        j["report_health"] = robot::toString(health.state);
        std::cout << j.dump(2) << "\n";
      } else {
        constexpr double deg = 180.0 / 3.14159265358979323846;
        std::printf("xArm %s\n", cfg.host.c_str());
        std::printf("firmware: %s\n", version.c_str());
        std::printf("state %d (%s), mode %d, error %d, warning %d\n", st.state, stateName(st.state), rep.mode, st.error_code,
                    st.warn_code);
        std::printf("q (deg):");
        for (int i = 0; i < 6; ++i) std::printf(" %.2f", js.q_rad[i] * deg);
        std::printf("\nTCP: %.1f %.1f %.1f mm, roll/pitch/yaw %.2f %.2f %.2f deg\n", rep.tcp_position_m.x() * 1e3,
                    rep.tcp_position_m.y() * 1e3, rep.tcp_position_m.z() * 1e3, rep.tcp_rpy_rad.x() * deg,
                    rep.tcp_rpy_rad.y() * deg, rep.tcp_rpy_rad.z() * deg);
        std::printf("report: port %u (%s layout), %.1f Hz, %s\n", static_cast<unsigned>(cfg.report_port), layout, rate,
                    health.ok() ? "ok" : health.message.c_str());
      }
      client.disconnect();
    } catch (const std::exception& e) {
      std::cerr << "error: " << e.what() << "\n";
      ctx.exit_code = 1;
    }
  });
}

}  // namespace sonospine::app
