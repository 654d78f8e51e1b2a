#include "sonospine/scan/scan_report.hpp"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <iterator>
#include <numbers>
#include <stdexcept>

#include "sonospine/math/so3.hpp"
#include "sonospine/sim/ik.hpp"

namespace sonospine::scan {

namespace {

// report/build.mjs writes this file from report/src (rebuild: docs/report.md).
constexpr char kTemplate[] =
#include "../../../report/dist/report_template.inc"
    ;

constexpr std::string_view kDataMarker = "/*SONOSPINE_SCAN_DATA*/";

/// A number rounded to 1/scale (shorter JSON: dividing by the integer scale
/// gives the double nearest the decimal, which prints short), or null when not finite.
nlohmann::json rounded(double v, double scale) {
  if (!std::isfinite(v)) return nullptr;
  return std::round(v * scale) / scale;
}

/// Rows to plot: every `stride`-th row, the first row of each phase and the last row.
std::vector<std::size_t> selectRows(const std::vector<LogRow>& log, std::size_t stride) {
  std::vector<std::size_t> rows;
  for (std::size_t i = 0; i < log.size(); ++i) {
    const bool phase_change = i > 0 && log[i].phase != log[i - 1].phase;
    if (i % stride == 0 || phase_change || i + 1 == log.size()) rows.push_back(i);
  }
  return rows;
}

std::string readBinary(const std::filesystem::path& file) {
  std::ifstream in(file, std::ios::binary);
  if (!in) throw std::runtime_error(file.string() + ": cannot be read");
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

}  // namespace

std::string_view reportTemplate() { return {kTemplate, sizeof kTemplate - 1}; }

std::string base64Encode(std::string_view bytes) {
  static constexpr char kAlphabet[] = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  out.reserve((bytes.size() + 2) / 3 * 4);
  std::size_t i = 0;
  for (; i + 2 < bytes.size(); i += 3) {
    const auto b0 = static_cast<unsigned char>(bytes[i]), b1 = static_cast<unsigned char>(bytes[i + 1]),
               b2 = static_cast<unsigned char>(bytes[i + 2]);
    out += kAlphabet[b0 >> 2];
    out += kAlphabet[((b0 & 0x03) << 4) | (b1 >> 4)];
    out += kAlphabet[((b1 & 0x0f) << 2) | (b2 >> 6)];
    out += kAlphabet[b2 & 0x3f];
  }
  if (i < bytes.size()) {
    const auto b0 = static_cast<unsigned char>(bytes[i]);
    const auto b1 = i + 1 < bytes.size() ? static_cast<unsigned char>(bytes[i + 1]) : 0u;
    out += kAlphabet[b0 >> 2];
    out += kAlphabet[((b0 & 0x03) << 4) | (b1 >> 4)];
    out += i + 1 < bytes.size() ? kAlphabet[(b1 & 0x0f) << 2] : '=';
    out += '=';
  }
  return out;
}

nlohmann::json reportData(const nlohmann::json& summary, const std::vector<LogRow>& log,
                          const std::filesystem::path& coronal_png, const ReportOptions& options) {
  nlohmann::json d;
  d["format"] = "sonospine-report/1";
  d["summary"] = summary;

  // Phases over every row, so the shading is exact whatever the decimation.
  nlohmann::json phases = nlohmann::json::array();
  for (std::size_t i = 0; i < log.size(); ++i) {
    if (i == 0 || log[i].phase != log[i - 1].phase) {
      if (!phases.empty()) phases.back()["t1_s"] = log[i].t;
      phases.push_back({{"name", phaseName(log[i].phase)}, {"t0_s", log[i].t}, {"t1_s", log[i].t}});
    }
  }
  if (!phases.empty()) phases.back()["t1_s"] = log.back().t;
  d["phases"] = phases;

  const std::size_t max_points = std::max<std::size_t>(options.max_points, 16);
  std::size_t stride = std::max<std::size_t>(1, (log.size() + max_points - 1) / max_points);
  std::vector<std::size_t> rows = selectRows(log, stride);
  while (rows.size() > max_points) rows = selectRows(log, ++stride);
  d["decimation"] = {{"log_rows", log.size()}, {"plotted_rows", rows.size()}, {"stride", stride}};

  // Orientation as angles: the rotation from the probe-down pose (z_E = -z,
  // y_E = +y) as rotation-vector components about its axes, in degrees.
  const Eigen::Matrix3d R0 = sim::probeOrientationOnSkin(Eigen::Vector3d::UnitZ());
  const double deg = 180.0 / std::numbers::pi;
  auto angles = [&](const Eigen::Vector3d& rotvec) -> Eigen::Vector3d {
    return math::logSO3(R0.transpose() * math::expSO3(rotvec)) * deg;
  };

  const char* names[] = {"t",        "force_true_N", "force_sensor_N", "force_ref_N",       "x_mm",
                         "y_mm",     "z_mm",         "x_ref_mm",       "y_ref_mm",          "z_ref_mm",
                         "ax_deg",   "ay_deg",       "az_deg",         "ax_ref_deg",        "ay_ref_deg",
                         "az_ref_deg", "kp_x",       "kp_y",           "kp_rot",            "lateral_offset_mm",
                         "confidence", "lateral_error_mm", "orientation_error_deg", "force_estimate_N"};
  constexpr std::size_t kSeries = std::size(names);
  std::vector<nlohmann::json> cols(kSeries, nlohmann::json::array());
  for (const std::size_t i : rows) {
    const LogRow& r = log[i];
    const Eigen::Vector3d a = angles(r.rotvec), a_ref = angles(r.rotvec_ref);
    const double v[kSeries] = {r.t,
                               r.force_true_N,
                               r.force_sensor_N,
                               r.force_ref_N,
                               r.p.x() * 1e3,
                               r.p.y() * 1e3,
                               r.p.z() * 1e3,
                               r.p_ref.x() * 1e3,
                               r.p_ref.y() * 1e3,
                               r.p_ref.z() * 1e3,
                               a.x(),
                               a.y(),
                               a.z(),
                               a_ref.x(),
                               a_ref.y(),
                               a_ref.z(),
                               r.kp_x,
                               r.kp_y,
                               r.kp_rot,
                               r.lateral_offset_mm,
                               r.confidence,
                               r.lateral_error_mm,
                               r.orientation_error_deg,
                               r.force_estimate_N};
    constexpr double scale[] = {1e4, 1e4, 1e4, 1e4, 1e3, 1e3, 1e3, 1e3, 1e3, 1e3, 1e3, 1e3,
                                1e3, 1e3, 1e3, 1e3, 1e2, 1e2, 1e2, 1e3, 1e4, 1e3, 1e3, 1e4};
    static_assert(std::size(scale) == kSeries, "one rounding scale per series");
    for (std::size_t k = 0; k < kSeries; ++k) cols[k].push_back(rounded(v[k], scale[k]));
  }
  nlohmann::json series = nlohmann::json::object();
  for (std::size_t k = 0; k < kSeries; ++k) series[names[k]] = std::move(cols[k]);
  d["series"] = std::move(series);

  if (!coronal_png.empty() && std::filesystem::is_regular_file(coronal_png)) {
    d["coronal"] = {{"file", coronal_png.filename().string()}, {"png_base64", base64Encode(readBinary(coronal_png))}};
  } else {
    d["coronal"] = nullptr;
  }
  return d;
}

std::string renderReport(const nlohmann::json& data, std::string_view html_template) {
  const std::size_t at = html_template.find(kDataMarker);
  if (at == std::string_view::npos || html_template.find(kDataMarker, at + 1) != std::string_view::npos) {
    throw std::runtime_error("report template: expected one data marker " + std::string(kDataMarker));
  }
  const std::string json = data.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
  std::string out;
  out.reserve(html_template.size() + json.size() + json.size() / 16);
  out.append(html_template.substr(0, at));
  // '<', '>' and '&' occur only inside JSON strings, where \u escapes mean the same.
  for (const char c : json) {
    switch (c) {
      case '<': out += "\\u003c"; break;
      case '>': out += "\\u003e"; break;
      case '&': out += "\\u0026"; break;
      default: out += c;
    }
  }
  out.append(html_template.substr(at + kDataMarker.size()));
  return out;
}

std::filesystem::path writeScanReport(const std::filesystem::path& dir, const nlohmann::json& summary,
                                      const std::vector<LogRow>& log, const ReportOptions& options) {
  std::filesystem::path coronal;
  if (summary.contains("imaging") && summary["imaging"].is_object() && summary["imaging"].contains("coronal") &&
      summary["imaging"]["coronal"].is_string()) {
    coronal = dir / summary["imaging"]["coronal"].get<std::string>();
  }
  const std::string html = renderReport(reportData(summary, log, coronal, options));
  const std::filesystem::path file = dir / "report.html";
  std::ofstream out(file, std::ios::binary);
  if (!out) throw std::runtime_error(file.string() + ": cannot be written");
  out.write(html.data(), static_cast<std::streamsize>(html.size()));
  out.close();
  if (!out) throw std::runtime_error(file.string() + ": write failed");
  return file;
}

}  // namespace sonospine::scan
