#include "sonospine/trial/trial_report.hpp"

#include "sonospine/io/atomic_file.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <sstream>
#include <stdexcept>

namespace sonospine::trial {

namespace {

constexpr double kWidth = 420, kHeight = 300, kLeft = 56, kRight = 14, kTop = 28, kBottom = 44;

std::string num(double v, int digits = 2) {
  char buf[48];
  std::snprintf(buf, sizeof buf, "%.*f", digits, v);
  return buf;
}

std::string optNum(const std::optional<double>& v, int digits = 2) { return v ? num(*v, digits) : "&ndash;"; }

/// Rounded tick positions covering [lo, hi] (about five).
std::vector<double> ticks(double lo, double hi) {
  const double span = hi - lo;
  const double raw = span / 5.0;
  const double mag = std::pow(10.0, std::floor(std::log10(raw)));
  double step = mag;
  for (const double m : {1.0, 2.0, 5.0, 10.0})
    if (raw <= m * mag) {
      step = m * mag;
      break;
    }
  std::vector<double> t;
  for (double v = std::ceil(lo / step) * step; v <= hi + 1e-9 * span; v += step) t.push_back(std::abs(v) < 1e-12 ? 0 : v);
  return t;
}

std::string tickText(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%g", v);
  return buf;
}

struct Range {
  double lo = 0, hi = 1;
  void widen() {
    if (!(hi > lo)) {
      lo -= 1;
      hi += 1;
    }
    const double pad = 0.06 * (hi - lo);
    lo -= pad;
    hi += pad;
  }
};

const char* kStateColors[] = {"#2e7d32", "#ef6c00", "#c62828", "#6a1b9a", "#8c959f"};

std::string stateColor(RunState s) { return kStateColors[static_cast<int>(s)]; }

std::string runHref(const RunResult& r) { return "runs/" + r.spec->id + "/report.html"; }

std::string badge(const std::string& text, const std::string& color) {
  return "<span class=\"badge\" style=\"background:" + color + "\">" + htmlEscaped(text) + "</span>";
}

std::string section(const std::string& title, const std::string& body) {
  return "<section class=\"card\"><h2>" + htmlEscaped(title) + "</h2>" + body + "</section>\n";
}

std::string overviewTable(const nlohmann::json& agg) {
  std::ostringstream o;
  o << "<table><tr><th>runs</th><th>completed</th><th>aborted</th><th>crashed</th><th>failed</th><th>pending</th></tr><tr>";
  for (const char* k : {"runs", "completed", "aborted", "crashed", "failed", "pending"}) o << "<td>" << agg.value(k, 0) << "</td>";
  o << "</tr></table>";
  return o.str();
}

std::string modeTable(const nlohmann::json& agg) {
  const auto cell = [](const nlohmann::json& s) {
    const auto v = [&](const char* k) { return s.contains(k) && s[k].is_number() ? num(s[k].get<double>()) : "&ndash;"; };
    return "<td>" + v("median") + "</td><td>" + v("max") + "</td>";
  };
  std::ostringstream o;
  o << "<table><tr><th rowspan=\"2\">mode</th><th rowspan=\"2\">runs</th><th rowspan=\"2\">completed</th>"
       "<th rowspan=\"2\">aborted</th><th colspan=\"2\">force rms error (N)</th><th colspan=\"2\">force max error (N)</th>"
       "<th colspan=\"2\">lateral rms (mm)</th><th colspan=\"2\">orientation rms (deg)</th></tr>"
       "<tr><th>median</th><th>max</th><th>median</th><th>max</th><th>median</th><th>max</th><th>median</th><th>max</th></tr>";
  for (const auto& [mode, m] : agg.at("modes").items()) {
    o << "<tr><td>" << htmlEscaped(mode) << "</td><td>" << m.value("runs", 0) << "</td><td>" << m.value("completed", 0)
      << "</td><td>" << m.value("aborted", 0) << "</td>" << cell(m.at("force_rms_error_N"))
      << cell(m.at("force_max_abs_error_N")) << cell(m.at("lateral_rms_mm")) << cell(m.at("orientation_rms_deg")) << "</tr>";
  }
  o << "</table><p class=\"note\">Force errors are of the true contact force against the reference, over the sweep of "
       "every run that swept (aborted runs included up to their stop).</p>";
  return o.str();
}

std::string abortTable(const nlohmann::json& agg, const std::vector<RunResult>& runs) {
  std::ostringstream o;
  const nlohmann::json& reasons = agg.at("aborted_by_reason");
  if (reasons.empty()) {
    o << "<p class=\"none\">No run aborted.</p>";
  } else {
    o << "<table><tr><th>reason</th><th>runs</th></tr>";
    for (const auto& [k, n] : reasons.items()) o << "<tr><td>" << htmlEscaped(k) << "</td><td>" << n << "</td></tr>";
    o << "</table>";
  }
  std::vector<const RunResult*> stopped;
  for (const RunResult& r : runs)
    if (r.state == RunState::Aborted || r.state == RunState::Crashed || r.state == RunState::Failed) stopped.push_back(&r);
  if (!stopped.empty()) {
    o << "<h3>Runs that did not complete</h3><table><tr><th>run</th><th>state</th><th>why</th></tr>";
    for (const RunResult* r : stopped) {
      const std::string why = r->state == RunState::Aborted ? r->figures.abort_reason : r->problem;
      o << "<tr><td><a href=\"" << htmlEscaped(runHref(*r)) << "\">" << htmlEscaped(r->spec->id) << "</a></td><td>"
        << badge(runStateName(r->state), stateColor(r->state)) << "</td><td>" << htmlEscaped(why) << "</td></tr>";
    }
    o << "</table>";
  }
  return o.str();
}

/// One strip plot per figure: every run's value per actuation mode, coloured by state.
std::string stripPlot(const std::vector<RunResult>& runs, const std::vector<std::string>& modes,
                      std::optional<double> RunFigures::* field, const std::string& title, const std::string& unit,
                      const PlotLine& limit) {
  ScatterPlot p{title, "actuation mode", unit, {}, {limit}, false, true, modes};
  int k = 0;
  for (const RunResult& r : runs) {
    const auto& v = r.figures.*field;
    if (!v) continue;
    const double cat = static_cast<double>(std::find(modes.begin(), modes.end(), r.spec->mode) - modes.begin());
    const double jitter = 0.28 * (std::fmod(0.618034 * (++k), 1.0) - 0.5);  // spread, deterministically
    p.points.push_back({cat + jitter, *v, r.spec->id + ": " + num(*v) + " (" + runStateName(r.state) + ")", runHref(r),
                        stateColor(r.state)});
  }
  return svgScatter(p);
}

std::string forcePlots(const std::vector<RunResult>& runs) {
  std::vector<std::string> modes;
  for (const RunResult& r : runs)
    if (std::find(modes.begin(), modes.end(), r.spec->mode) == modes.end()) modes.push_back(r.spec->mode);
  return "<div class=\"plots\">" +
         stripPlot(runs, modes, &RunFigures::force_rms_error_N, "Force rms error per run", "error (N)", {1.0, "1 N", true}) +
         stripPlot(runs, modes, &RunFigures::force_max_abs_error_N, "Force max error per run", "error (N)", {1.0, "1 N", true}) +
         stripPlot(runs, modes, &RunFigures::lateral_rms_mm, "Lateral rms error per run", "error (mm)", {2.0, "2 mm", true}) +
         "</div><p class=\"note\">Colour: state of the run (green completed, orange aborted, red crashed).</p>";
}

std::string cobbSection(const nlohmann::json& agg, const std::vector<RunResult>& runs) {
  const std::vector<CobbPair> pairs = cobbPairs(runs);
  const nlohmann::json& c = agg.at("cobb");
  std::ostringstream o;
  if (pairs.empty()) return "<p class=\"none\">No run measured a Cobb angle.</p>";
  const auto v = [&](const char* k, int d = 2) { return c.contains(k) && c[k].is_number() ? num(c[k].get<double>(), d) : "&ndash;"; };
  o << "<table><tr><th>curves</th><th>mean error</th><th>MAE</th><th>SD of difference</th><th>95 % limits</th>"
       "<th>within 2 deg</th><th>within 5 deg</th><th>curve type accuracy</th></tr><tr><td>"
    << c.value("curves", 0) << "</td><td>" << v("mean_error_deg") << "</td><td>" << v("mean_absolute_error_deg") << "</td><td>"
    << v("sd_difference_deg") << "</td><td>" << num(c["limits_of_agreement_deg"][0].get<double>()) << " to "
    << num(c["limits_of_agreement_deg"][1].get<double>()) << "</td><td>" << num(100 * c["within_2_deg_share"].get<double>(), 0)
    << " %</td><td>" << num(100 * c["within_5_deg_share"].get<double>(), 0) << " %</td><td>"
    << (c["curve_type_accuracy"].is_number() ? num(100 * c["curve_type_accuracy"].get<double>(), 0) + " %" : "&ndash;")
    << " of " << c.value("curve_type_runs", 0) << "</td></tr></table>";
  const auto point = [](const CobbPair& q, double x, double y) {
    return PlotPoint{x, y,
                     q.run->spec->id + (q.secondary ? " (secondary)" : "") + ": estimate " + num(q.estimate, 1) +
                         ", truth " + num(q.truth, 1) + " deg",
                     runHref(*q.run), q.secondary ? "#8250df" : "#1f6feb"};
  };
  const double mean = c["mean_error_deg"].get<double>();
  const double lo = c["limits_of_agreement_deg"][0].get<double>(), hi = c["limits_of_agreement_deg"][1].get<double>();
  ScatterPlot ba{"Bland-Altman", "mean of estimate and truth (deg)", "estimate - truth (deg)", {}, {}, false, false, {}};
  ScatterPlot et{"Estimate against truth", "true Cobb angle (deg)", "estimated (deg)", {}, {}, true, true, {}};
  ScatterPlot e_cobb{"Error against the true Cobb angle", "true Cobb angle (deg)", "estimate - truth (deg)", {}, {}, false, false, {}};
  ScatterPlot e_bmi{"Error against BMI", "BMI (kg/m2)", "estimate - truth (deg)", {}, {}, false, false, {}};
  ScatterPlot e_breath{"Error against breathing", "breathing amplitude (mm)", "estimate - truth (deg)", {}, {}, false, false, {}};
  for (const CobbPair& q : pairs) {
    const double d = q.estimate - q.truth;
    ba.points.push_back(point(q, 0.5 * (q.estimate + q.truth), d));
    et.points.push_back(point(q, q.truth, q.estimate));
    e_cobb.points.push_back(point(q, q.truth, d));
    e_bmi.points.push_back(point(q, q.run->spec->facts.bmi, d));
    e_breath.points.push_back(point(q, q.run->spec->facts.breathing_amplitude_mm, d));
  }
  ba.horizontal = {{mean, "mean " + num(mean, 1), false}, {lo, "-1.96 SD " + num(lo, 1), true}, {hi, "+1.96 SD " + num(hi, 1), true}};
  for (ScatterPlot* p : {&e_cobb, &e_bmi, &e_breath}) p->horizontal = {{0.0, "", true}};
  o << "<div class=\"plots\">" << svgScatter(ba) << svgScatter(et) << svgScatter(e_cobb) << svgScatter(e_bmi)
    << svgScatter(e_breath) << "</div><p class=\"note\">Blue: primary curve; purple: secondary curve of a double curve.</p>";
  return o.str();
}

std::string worstTables(const std::vector<RunResult>& runs) {
  constexpr std::size_t kShown = 10;
  std::ostringstream o;
  std::vector<const RunResult*> by_force;
  for (const RunResult& r : runs)
    if (r.figures.force_rms_error_N) by_force.push_back(&r);
  std::sort(by_force.begin(), by_force.end(), [](const RunResult* a, const RunResult* b) {
    return *a->figures.force_rms_error_N > *b->figures.force_rms_error_N;
  });
  by_force.resize(std::min(by_force.size(), kShown));
  o << "<div class=\"tables\"><div><h3>Largest force error</h3><table><tr><th>run</th><th>state</th><th>rms (N)</th>"
       "<th>max (N)</th><th>lateral rms (mm)</th></tr>";
  for (const RunResult* r : by_force)
    o << "<tr><td><a href=\"" << htmlEscaped(runHref(*r)) << "\">" << htmlEscaped(r->spec->id) << "</a></td><td>"
      << runStateName(r->state) << "</td><td>" << optNum(r->figures.force_rms_error_N) << "</td><td>"
      << optNum(r->figures.force_max_abs_error_N) << "</td><td>" << optNum(r->figures.lateral_rms_mm) << "</td></tr>";
  o << "</table></div>";
  std::vector<CobbPair> pairs = cobbPairs(runs);
  if (pairs.empty()) return o.str() + "</div>";
  std::sort(pairs.begin(), pairs.end(),
            [](const CobbPair& a, const CobbPair& b) { return std::abs(a.estimate - a.truth) > std::abs(b.estimate - b.truth); });
  pairs.resize(std::min(pairs.size(), kShown));
  o << "<div><h3>Largest Cobb error</h3><table><tr><th>run</th><th>curve</th><th>truth (deg)</th><th>estimate (deg)</th>"
       "<th>error (deg)</th></tr>";
  for (const CobbPair& q : pairs)
    o << "<tr><td><a href=\"" << htmlEscaped(runHref(*q.run)) << "\">" << htmlEscaped(q.run->spec->id) << "</a></td><td>"
      << (q.secondary ? "secondary" : "primary") << "</td><td>" << num(q.truth, 1) << "</td><td>" << num(q.estimate, 1)
      << "</td><td>" << num(q.estimate - q.truth, 1) << "</td></tr>";
  o << "</table></div></div>";
  return o.str();
}

constexpr char kStyle[] = R"(:root { --ink: #1b1f24; --muted: #5f6b76; --line: #d8dee4; --bg: #f4f6f8; --card: #ffffff; }
* { box-sizing: border-box; }
body { margin: 0; font: 14px/1.45 system-ui, -apple-system, "Segoe UI", Roboto, "DejaVu Sans", sans-serif; color: var(--ink); background: var(--bg); }
header { padding: 18px 24px 8px; } h1 { margin: 0 0 4px; font-size: 22px; } h2 { margin: 0 0 8px; font-size: 15px; }
h3 { margin: 10px 0 4px; font-size: 14px; } .subtitle { margin: 0; color: var(--muted); }
main { padding: 0 24px 24px; display: grid; gap: 12px; }
.card { background: var(--card); border: 1px solid var(--line); border-radius: 6px; padding: 12px; overflow-x: auto; }
.tables { display: grid; grid-template-columns: repeat(auto-fit, minmax(380px, 1fr)); gap: 12px; align-items: start; }
.plots { display: flex; flex-wrap: wrap; gap: 8px; }
table { border-collapse: collapse; } th, td { text-align: left; padding: 3px 8px; border-bottom: 1px solid #eef1f4; vertical-align: top; }
th { font-weight: 600; color: var(--muted); } td { font-variant-numeric: tabular-nums; }
.none, .note { color: var(--muted); } .none { font-style: italic; }
.badge { display: inline-block; padding: 0 8px; border-radius: 10px; font-size: 12px; font-weight: 600; color: #fff; }
svg text { font: 11px system-ui, "DejaVu Sans", sans-serif; fill: var(--ink); } svg .title { font-size: 13px; font-weight: 600; }
a { color: #0969da; })";

}  // namespace

std::string htmlEscaped(const std::string& s) {
  std::string out;
  out.reserve(s.size());
  for (const char c : s) {
    switch (c) {
      case '&': out += "&amp;"; break;
      case '<': out += "&lt;"; break;
      case '>': out += "&gt;"; break;
      case '"': out += "&quot;"; break;
      case '\'': out += "&#39;"; break;
      default: out += c;
    }
  }
  return out;
}

std::string svgScatter(const ScatterPlot& p) {
  std::ostringstream o;
  o << "<svg width=\"" << kWidth << "\" height=\"" << kHeight << "\" viewBox=\"0 0 " << kWidth << " " << kHeight
    << "\" role=\"img\"><title>" << htmlEscaped(p.title) << "</title>"
    << "<text class=\"title\" x=\"" << kLeft << "\" y=\"16\">" << htmlEscaped(p.title) << "</text>";
  std::vector<PlotPoint> pts;
  for (const PlotPoint& q : p.points)
    if (std::isfinite(q.x) && std::isfinite(q.y)) pts.push_back(q);
  if (pts.empty()) {
    o << "<text x=\"" << kLeft << "\" y=\"" << kHeight / 2 << "\" class=\"none\">no values</text></svg>";
    return o.str();
  }
  Range xr{pts[0].x, pts[0].x}, yr{pts[0].y, pts[0].y};
  for (const PlotPoint& q : pts) {
    xr.lo = std::min(xr.lo, q.x), xr.hi = std::max(xr.hi, q.x);
    yr.lo = std::min(yr.lo, q.y), yr.hi = std::max(yr.hi, q.y);
  }
  for (const PlotLine& l : p.horizontal)
    if (std::isfinite(l.y)) yr.lo = std::min(yr.lo, l.y), yr.hi = std::max(yr.hi, l.y);
  if (p.y_from_zero) yr.lo = std::min(yr.lo, 0.0), yr.hi = std::max(yr.hi, 0.0);
  if (p.identity) {
    xr.lo = yr.lo = std::min(xr.lo, yr.lo);
    xr.hi = yr.hi = std::max(xr.hi, yr.hi);
  }
  if (!p.categories.empty()) {
    xr = {-0.5, static_cast<double>(p.categories.size()) - 0.5};
  } else {
    xr.widen();
  }
  yr.widen();
  if (p.identity) xr = yr;
  const double w = kWidth - kLeft - kRight, h = kHeight - kTop - kBottom;
  const auto X = [&](double x) { return kLeft + (x - xr.lo) / (xr.hi - xr.lo) * w; };
  const auto Y = [&](double y) { return kTop + (yr.hi - y) / (yr.hi - yr.lo) * h; };
  o << "<rect x=\"" << kLeft << "\" y=\"" << kTop << "\" width=\"" << w << "\" height=\"" << h
    << "\" fill=\"none\" stroke=\"#d8dee4\"/>";
  for (const double t : ticks(yr.lo, yr.hi))
    o << "<line x1=\"" << kLeft << "\" x2=\"" << kLeft + w << "\" y1=\"" << num(Y(t)) << "\" y2=\"" << num(Y(t))
      << "\" stroke=\"#eef1f4\"/><text x=\"" << kLeft - 4 << "\" y=\"" << num(Y(t) + 4) << "\" text-anchor=\"end\">"
      << tickText(t) << "</text>";
  if (p.categories.empty()) {
    for (const double t : ticks(xr.lo, xr.hi))
      o << "<text x=\"" << num(X(t)) << "\" y=\"" << kTop + h + 14 << "\" text-anchor=\"middle\">" << tickText(t) << "</text>";
  } else {
    for (std::size_t i = 0; i < p.categories.size(); ++i)
      o << "<text x=\"" << num(X(static_cast<double>(i))) << "\" y=\"" << kTop + h + 14 << "\" text-anchor=\"middle\">"
        << htmlEscaped(p.categories[i]) << "</text>";
  }
  o << "<text x=\"" << kLeft + w / 2 << "\" y=\"" << kHeight - 8 << "\" text-anchor=\"middle\">" << htmlEscaped(p.x_label)
    << "</text><text transform=\"translate(14 " << kTop + h / 2 << ") rotate(-90)\" text-anchor=\"middle\">"
    << htmlEscaped(p.y_label) << "</text>";
  if (p.identity)
    o << "<line x1=\"" << num(X(xr.lo)) << "\" y1=\"" << num(Y(xr.lo)) << "\" x2=\"" << num(X(xr.hi)) << "\" y2=\""
      << num(Y(xr.hi)) << "\" stroke=\"#8c959f\" stroke-dasharray=\"4 3\"/>";
  for (const PlotLine& l : p.horizontal) {
    if (!std::isfinite(l.y)) continue;
    o << "<line x1=\"" << kLeft << "\" x2=\"" << kLeft + w << "\" y1=\"" << num(Y(l.y)) << "\" y2=\"" << num(Y(l.y))
      << "\" stroke=\"#8c959f\"" << (l.dashed ? " stroke-dasharray=\"4 3\"" : "") << "/>";
    if (!l.label.empty())
      o << "<text x=\"" << kLeft + w - 2 << "\" y=\"" << num(Y(l.y) - 3) << "\" text-anchor=\"end\" fill=\"#5f6b76\">"
        << htmlEscaped(l.label) << "</text>";
  }
  for (const PlotPoint& q : pts) {
    const std::string dot = "<circle cx=\"" + num(X(q.x)) + "\" cy=\"" + num(Y(q.y)) + "\" r=\"3.5\" fill=\"" + q.color +
                            "\" fill-opacity=\"0.75\"><title>" + htmlEscaped(q.label) + "</title></circle>";
    o << (q.href.empty() ? dot : "<a href=\"" + htmlEscaped(q.href) + "\">" + dot + "</a>");
  }
  o << "</svg>";
  return o.str();
}

std::string trialReportHtml(const nlohmann::json& trial_json, const std::vector<RunResult>& runs) {
  const nlohmann::json& agg = trial_json.at("aggregate");
  std::ostringstream o;
  o << "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>sonospine trial</title><style>" << kStyle
    << "</style></head><body><header><h1>sonospine trial</h1><p class=\"subtitle\">"
    << htmlEscaped(trial_json.value("manifest", "")) << " &middot; " << runs.size() << " runs</p></header><main>\n"
    << section("Runs", overviewTable(agg)) << section("Per actuation mode", modeTable(agg))
    << section("Why runs stopped", abortTable(agg, runs)) << section("Force error", forcePlots(runs))
    << section("Cobb angle", cobbSection(agg, runs)) << section("Worst runs", worstTables(runs)) << "</main></body></html>\n";
  return o.str();
}

std::filesystem::path writeTrialReport(const std::filesystem::path& dir, const nlohmann::json& trial_json,
                                       const std::vector<RunResult>& runs) {
  const std::filesystem::path file = dir / "trial.html";
  io::writeFileAtomically(file, trialReportHtml(trial_json, runs));
  return file;
}

void writeTrialFiles(const TrialPlan& plan, const std::filesystem::path& manifest, const std::vector<RunResult>& runs) {
  const nlohmann::json j = trialJson(plan, manifest, runs);
  writeTrialCsv(plan.out_dir / "trial.csv", runs);
  // Text from the runs (a log line) may hold invalid UTF-8: replaced, not fatal.
  io::writeFileAtomically(plan.out_dir / "trial.json", j.dump(2, ' ', false, nlohmann::json::error_handler_t::replace) + "\n");
  writeTrialReport(plan.out_dir, j, runs);
}

}  // namespace sonospine::trial
