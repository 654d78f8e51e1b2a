#pragma once
// DIR/trial.html: the trial's self-contained report (no scripts, no external
// files; plots are inline SVG drawn here). Everything shown comes from the
// collected results (trial_results.hpp): the state of every run and why runs
// stopped, the force-error distributions per mode, the Cobb agreement
// (Bland-Altman, estimate against truth, error against the true Cobb angle,
// BMI and breathing) and the worst runs, linked to their scan reports.
#include <filesystem>
#include <string>
#include <vector>

#include "sonospine/trial/trial_results.hpp"

namespace sonospine::trial {

/// One point of a scatter plot; `label` becomes its tooltip, `href` a link.
struct PlotPoint {
  double x = 0.0, y = 0.0;
  std::string label, href, color = "#1f6feb";
};

struct PlotLine {
  double y = 0.0;
  std::string label;
  bool dashed = false;
};

struct ScatterPlot {
  std::string title, x_label, y_label;
  std::vector<PlotPoint> points;
  std::vector<PlotLine> horizontal;  ///< e.g. the mean and limits of agreement
  bool identity = false;             ///< draw y = x
  bool y_from_zero = false;          ///< the y axis includes 0 (errors, magnitudes)
  /// Category names for x = 0, 1, ... (a strip plot); empty for a numeric x axis.
  std::vector<std::string> categories;
};

/// An SVG element for the plot (a note instead when it has no points).
std::string svgScatter(const ScatterPlot& p);

/// "&<>\"'" escaped for HTML text and attributes.
std::string htmlEscaped(const std::string& s);

/// The whole report.
std::string trialReportHtml(const nlohmann::json& trial_json, const std::vector<RunResult>& runs);

/// Writes DIR/trial.html (atomically) and returns its path.
std::filesystem::path writeTrialReport(const std::filesystem::path& dir, const nlohmann::json& trial_json,
                                       const std::vector<RunResult>& runs);

/// DIR/trial.csv, DIR/trial.json and DIR/trial.html from the collected runs.
void writeTrialFiles(const TrialPlan& plan, const std::filesystem::path& manifest, const std::vector<RunResult>& runs);

}  // namespace sonospine::trial
