#include "sonospine/scan/scan_outputs.hpp"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <stdexcept>

namespace sonospine::scan {

namespace {
nlohmann::json numberOrNull(double v, bool ok = true) { return (ok && std::isfinite(v)) ? nlohmann::json(v) : nlohmann::json(); }
}  // namespace

nlohmann::json summaryJson(const ScanResult& r, const ScanMetadata& m) {
  const ScanFigures& f = r.figures;
  nlohmann::json j;
  j["subject"] = m.subject;
  j["settings"] = {{"mode", m.mode},
                   {"force_N", m.force_N},
                   {"weights", {m.weights.posture, m.weights.position, m.weights.orientation, m.weights.force}},
                   {"impedance", m.impedance},
                   {"seed", m.seed}};
  const bool t = f.has_truth;
  const bool swept = f.sweep_duration_s > 0.0;  // sweep figures of a scan that never swept are not zeros
  j["force"] = {{"rms_error_N", numberOrNull(f.force_rms_error_N, t && swept)},
                {"max_abs_error_N", numberOrNull(f.force_max_abs_error_N, t && swept)},
                {"max_N", numberOrNull(f.force_max_N, t)}};
  j["force_sensor"] = {{"rms_error_N", f.sensor_rms_error_N},
                       {"max_abs_error_N", f.sensor_max_abs_error_N},
                       {"max_N", f.sensor_max_N}};
  j["pose"] = {{"lateral_rms_mm", numberOrNull(f.lateral_rms_mm, t && swept)},
               {"orientation_rms_deg", numberOrNull(f.orientation_rms_deg, t && swept)}};
  const bool detector = f.frames > 0 && f.detected_fraction > 0;
  j["centering"] = {{"offset_rms_mm", numberOrNull(f.centering_offset_rms_mm, detector)},
                    {"detected_fraction", f.frames > 0 ? nlohmann::json(f.detected_fraction) : nlohmann::json()}};
  j["curvature"] = {{"estimated_deg", nullptr}, {"true_deg", nullptr}};
  // The session's own timing; the command adds its parts (setup, reconstruction,
  // report) and replaces real_time_factor by the whole command's (docs/experiments.md, "Timing").
  j["timing"] = {{"real_time_factor", f.real_time_factor},
                 {"session_real_time_factor", f.real_time_factor},
                 {"control_real_time_factor", f.control_real_time_factor},
                 {"control_step_us_median", f.control_step_us_median},
                 {"qp_us_median", f.qp_us_median},
                 {"qp_us_p99", f.qp_us_p99},
                 {"simulated_s", f.simulated_s},
                 {"sweep_s", f.sweep_duration_s},
                 {"session_wall_s", f.session_wall_s},
                 {"parts_s",
                  {{"physics", f.physics_wall_s},
                   {"control", f.control_wall_s},
                   {"images", f.image_wall_s},
                   {"session_other", std::max(0.0, f.session_wall_s - f.physics_wall_s - f.control_wall_s - f.image_wall_s)}}}};
  nlohmann::json events = nlohmann::json::array();
  nlohmann::json abort_reason = nullptr;  // the first fault of an aborted scan: what stopped it
  for (const auto& e : f.events) {
    events.push_back({{"t_s", e.t}, {"severity", severityName(e.severity)}, {"cause", e.text()}, {"action", e.action}});
    if (f.aborted && abort_reason.is_null() && e.severity == EventSeverity::Fault) abort_reason = e.text();
  }
  j["safety"] = {{"aborted", f.aborted}, {"abort_reason", abort_reason}, {"events", events}, {"qp_failures", f.qp_failures}};
  j["sweep"] = {{"length_m", f.sweep_length_m},
                {"duration_s", f.sweep_duration_s},
                {"completed", f.sweep_completed},
                {"planned_length_m", f.planned_sweep_length_m},
                {"planned_duration_s", f.planned_sweep_duration_s}};
  j["contact"] = {{"stiffness_N_per_mm", numberOrNull(f.contact_stiffness_N_per_mm, f.contact_stiffness_N_per_mm > 0)},
                  {"admittance_m_per_s_per_N", numberOrNull(f.admittance_m_per_s_per_N, m.mode == "velocity")},
                  {"stiffness_method", f.stiffness_by_dither ? "dither" : (f.contact_stiffness_N_per_mm > 0 ? "ramp" : "none")},
                  {"admittance_cuts", f.admittance_cuts}};
  j["frames"] = f.frames;
  return j;
}

void TruthRecorder::step() {
  inner_.step();
  if (auto tr = inner_.truth()) true_force_.emplace_back(inner_.time(), tr->contact_force_N);
}

nlohmann::json truthSafetyJson(const ScanResult& r, const TruthRecorder& rec, double reference_N, double force_limit_N,
                               double fault_start_s) {
  const auto& tf = rec.trueForce();
  nlohmann::json j;
  j["force_limit_N"] = force_limit_N;
  j["reference_N"] = reference_N;
  if (tf.empty()) return j;
  const double dt = rec.controlPeriod_s();
  // The scan clock: the session's simulated time ends at the last step.
  const double t0 = tf.back().first - r.figures.simulated_s;
  double max_all = 0.0, above_all = 0.0;
  for (const auto& [t, f] : tf) {
    max_all = std::max(max_all, f);
    if (f > reference_N + 5.0) above_all += dt;
  }
  j["force_max_N"] = max_all;
  j["above_reference_plus_5N_s"] = above_all;
  if (!std::isfinite(fault_start_s)) return j;
  const double tf0 = fault_start_s - t0;  // scan clock
  j["fault_start_s"] = tf0;
  double max_after = 0.0, above_after = 0.0;
  for (const auto& [t, f] : tf) {
    if (t < fault_start_s) continue;
    max_after = std::max(max_after, f);
    if (f > reference_N + 5.0) above_after += dt;
  }
  j["after_fault"] = {{"force_max_N", max_after},
                      {"over_reference_max_N", max_after - reference_N},
                      {"above_reference_plus_5N_s", above_after}};
  double detected = std::nan("");
  for (const SafetyEvent& e : r.figures.events) {
    if (e.severity != EventSeverity::Fault) continue;
    if (e.t >= tf0 - 1e-9) {
      detected = e.t;
      break;
    }
  }
  j["detection_s"] = numberOrNull(detected - tf0);
  double safe = std::nan("");
  if (r.figures.aborted && std::isfinite(detected)) {
    // The last step still in contact; safe from the step after it.
    double last_contact = -1.0;
    for (const auto& [t, f] : tf)
      if (f > 0.0) last_contact = t;
    const double safe_t = std::max(last_contact + dt, detected + t0);
    if (last_contact < tf.back().first) safe = safe_t - fault_start_s;
  }
  j["safe_state_s"] = numberOrNull(safe);
  return j;
}

namespace {

void writeLogHeader(std::ostream& out) {
  out << "t,phase";
  for (int i = 1; i <= 6; ++i) out << ",q" << i;
  for (int i = 1; i <= 6; ++i) out << ",qd" << i;
  out << ",px,py,pz,rx,ry,rz,px_ref,py_ref,pz_ref,rx_ref,ry_ref,rz_ref,"
         "force_true_N,force_sensor_N,force_ref_N,kp_x,kp_y,kp_rot,lateral_offset_mm,confidence,"
         "lateral_error_mm,orientation_error_deg,force_estimate_N\n";
}

void writeLogRow(std::ostream& out, const LogRow& r) {
  out << r.t << ',' << phaseName(r.phase);
  for (int i = 0; i < 6; ++i) out << ',' << r.q[i];
  for (int i = 0; i < 6; ++i) out << ',' << r.qd[i];
  for (int i = 0; i < 3; ++i) out << ',' << r.p[i];
  for (int i = 0; i < 3; ++i) out << ',' << r.rotvec[i];
  for (int i = 0; i < 3; ++i) out << ',' << r.p_ref[i];
  for (int i = 0; i < 3; ++i) out << ',' << r.rotvec_ref[i];
  out << ',' << r.force_true_N << ',' << r.force_sensor_N << ',' << r.force_ref_N << ',' << r.kp_x << ',' << r.kp_y
      << ',' << r.kp_rot << ',' << r.lateral_offset_mm << ',' << r.confidence << ',' << r.lateral_error_mm << ','
      << r.orientation_error_deg << ',' << r.force_estimate_N << '\n';
}

}  // namespace

LogCsvWriter::LogCsvWriter(const std::filesystem::path& file, int flush_rows)
    : file_(file), out_(file, std::ios::trunc), flush_rows_(std::max(1, flush_rows)) {
  if (!out_) throw std::runtime_error(file.string() + ": cannot be written");
  writeLogHeader(out_);
  out_.precision(7);
  out_.flush();
  if (!out_) throw std::runtime_error(file.string() + ": write failed");
}

void LogCsvWriter::add(const LogRow& row) {
  writeLogRow(out_, row);
  if (++pending_ >= flush_rows_) flush();
}

void LogCsvWriter::flush() {
  out_.flush();
  pending_ = 0;
  if (!out_) throw std::runtime_error(file_.string() + ": write failed");
}

void writeLogCsv(const std::filesystem::path& file, const std::vector<LogRow>& log) {
  LogCsvWriter writer(file, static_cast<int>(std::max<std::size_t>(1, log.size())));
  for (const LogRow& r : log) writer.add(r);
  writer.flush();
}

}  // namespace sonospine::scan
