#pragma once
// DIR/report.html: one self-contained page (no network) with the scan's
// subject, settings and figures, and plots of the log (force, pose against the
// references, gains, spinous-process detection, tracking errors, phases and
// safety events) plus the coronal image. The page is the template built from
// report/ (report/dist/report_template.html, compiled in) with the data
// embedded as JSON; its schema is in docs/report.md.
#include <cstddef>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <string_view>
#include <vector>

#include "sonospine/scan/scan_session.hpp"

namespace sonospine::scan {

struct ReportOptions {
  std::size_t max_points = 4000;  ///< log rows plotted at most (every k-th row, phase changes kept)
};

/// The report template (report/dist/report_template.html).
std::string_view reportTemplate();

/// The embedded data: summary, phases (from every log row), decimated series
/// and the coronal PNG (base64; omitted when `coronal_png` is empty or missing).
nlohmann::json reportData(const nlohmann::json& summary, const std::vector<LogRow>& log,
                          const std::filesystem::path& coronal_png = {}, const ReportOptions& options = {});

/// The page: the template with `data` in its JSON element, escaped so that no
/// '<', '>' or '&' can end the element. Throws std::runtime_error when the
/// template has no (or more than one) data marker.
std::string renderReport(const nlohmann::json& data, std::string_view html_template = reportTemplate());

/// Writes DIR/report.html for a finished scan (the coronal image from
/// summary.imaging.coronal, relative to DIR). Returns the file's path; throws
/// std::runtime_error when it cannot be written.
std::filesystem::path writeScanReport(const std::filesystem::path& dir, const nlohmann::json& summary,
                                      const std::vector<LogRow>& log, const ReportOptions& options = {});

/// Base64 (RFC 4648, with padding).
std::string base64Encode(std::string_view bytes);

}  // namespace sonospine::scan
