#include "sonospine/trial/trial_results.hpp"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <sstream>
#include <stdexcept>

#include "sonospine/io/atomic_file.hpp"
#include "sonospine/trial/run_status.hpp"

namespace sonospine::trial {

namespace {

std::optional<double> numberAt(const nlohmann::json& j, const nlohmann::json::json_pointer& p) {
  if (!j.contains(p)) return std::nullopt;
  const nlohmann::json& v = j.at(p);
  if (!v.is_number()) return std::nullopt;
  const double d = v.get<double>();
  return std::isfinite(d) ? std::optional<double>(d) : std::nullopt;
}

std::string stringAt(const nlohmann::json& j, const nlohmann::json::json_pointer& p) {
  return j.contains(p) && j.at(p).is_string() ? j.at(p).get<std::string>() : std::string();
}

RunFigures figuresOf(const nlohmann::json& s) {
  using P = nlohmann::json::json_pointer;
  RunFigures f;
  f.force_N = numberAt(s, P("/settings/force_N"));
  f.force_rms_error_N = numberAt(s, P("/force/rms_error_N"));
  f.force_max_abs_error_N = numberAt(s, P("/force/max_abs_error_N"));
  f.lateral_rms_mm = numberAt(s, P("/pose/lateral_rms_mm"));
  f.orientation_rms_deg = numberAt(s, P("/pose/orientation_rms_deg"));
  f.centering_offset_rms_mm = numberAt(s, P("/centering/offset_rms_mm"));
  f.cobb_estimated_deg = numberAt(s, P("/curvature/estimated_deg"));
  f.cobb_true_deg = numberAt(s, P("/curvature/true_deg"));
  f.secondary_cobb_estimated_deg = numberAt(s, P("/curvature/secondary_estimated_deg"));
  f.secondary_cobb_true_deg = numberAt(s, P("/curvature/secondary_true_deg"));
  f.curve_type_estimated = stringAt(s, P("/curvature/curve_type"));
  f.real_time_factor = numberAt(s, P("/timing/real_time_factor"));
  f.aborted = s.contains(P("/safety/aborted")) && s.at(P("/safety/aborted")).is_boolean() && s.at(P("/safety/aborted")).get<bool>();
  f.abort_reason = stringAt(s, P("/safety/abort_reason"));
  f.imaged = s.contains("imaging") && s.at("imaging").is_object();
  return f;
}

/// The last non-empty line of a run's log (what a failed scan printed last).
std::string lastLogLine(const std::filesystem::path& log) {
  std::ifstream in(log);
  std::string line, last;
  while (std::getline(in, line)) {
    while (!line.empty() && (line.back() == '\r' || line.back() == ' ')) line.pop_back();
    if (const auto cr = line.rfind('\r'); cr != std::string::npos) line = line.substr(cr + 1);  // progress lines
    if (!line.empty()) last = line;
  }
  if (last.size() <= 300) return last;
  std::size_t cut = 300;
  while (cut > 0 && (static_cast<unsigned char>(last[cut]) & 0xC0) == 0x80) --cut;  // not inside a UTF-8 character
  return last.substr(0, cut);
}

nlohmann::json orNull(const std::optional<double>& v) { return v ? nlohmann::json(*v) : nlohmann::json(); }

/// "force_rate: the force changed by ..." -> "force_rate".
std::string reasonKey(const std::string& reason) {
  if (reason.empty()) return "(no reason recorded)";
  const auto colon = reason.find(':');
  return colon == std::string::npos ? reason : reason.substr(0, colon);
}

nlohmann::json spreadJson(const Spread& s) { return {{"n", s.n}, {"median", orNull(s.median)}, {"max", orNull(s.max)}}; }

double sampleSd(const std::vector<double>& v, double mean) {
  if (v.size() < 2) return 0.0;
  double ss = 0.0;
  for (double x : v) ss += (x - mean) * (x - mean);
  return std::sqrt(ss / static_cast<double>(v.size() - 1));
}

std::string csvField(const nlohmann::json& v) {
  if (v.is_null()) return "";
  std::string s;
  if (v.is_string()) {
    s = v.get<std::string>();
  } else if (v.is_boolean()) {
    s = v.get<bool>() ? "true" : "false";
  } else {  // numbers as summary.json writes them (the shortest text that reads back the same)
    s = v.dump();
  }
  if (s.find_first_of(",\"\n\r") == std::string::npos) return s;
  std::string q = "\"";
  for (char c : s) q += c == '"' ? std::string("\"\"") : std::string(1, c);
  return q + "\"";
}

}  // namespace

const char* runStateName(RunState s) {
  switch (s) {
    case RunState::Completed: return "completed";
    case RunState::Aborted: return "aborted";
    case RunState::Crashed: return "crashed";
    case RunState::Failed: return "failed";
    case RunState::Pending: return "pending";
  }
  return "pending";
}

std::string curveClass(const std::string& subject_curve) { return subject_curve == "double" ? "double" : "single"; }

RunResult collectRun(const TrialPlan& plan, const RunSpec& spec, const std::string& command) {
  RunResult r;
  r.spec = &spec;
  const std::filesystem::path dir = plan.runDir(spec);
  const std::optional<RunStatus> status = readRunStatus(dir);
  if (!status || status->command != command) return r;  // pending
  r.exit_code = status->exit_code;
  r.signal = status->signal;
  r.wall_s = status->wall_s;
  std::optional<nlohmann::json> summary;
  if (std::ifstream in(dir / "summary.json"); in) {
    try {
      summary = nlohmann::json::parse(in);
    } catch (const nlohmann::json::exception&) {
    }
  }
  if (summary) r.figures = figuresOf(*summary);
  if (status->signal != 0) {
    r.state = RunState::Crashed;
    r.problem = "killed by signal " + std::to_string(status->signal);
  } else if (summary && r.figures.aborted) {
    r.state = RunState::Aborted;
  } else if (summary && status->exit_code == 0) {
    r.state = RunState::Completed;
  } else {
    r.state = RunState::Failed;
  }
  if (r.state == RunState::Failed || r.state == RunState::Crashed) {
    const std::string last = lastLogLine(dir / "scan.log");
    if (!last.empty()) r.problem += (r.problem.empty() ? "" : "; ") + last;
    if (r.problem.empty()) r.problem = "exit code " + std::to_string(status->exit_code) + ", no summary.json";
  }
  return r;
}

std::vector<CobbPair> cobbPairs(const std::vector<RunResult>& runs) {
  std::vector<CobbPair> out;
  for (const RunResult& r : runs) {
    const RunFigures& f = r.figures;
    if (f.cobb_estimated_deg && f.cobb_true_deg) out.push_back({&r, *f.cobb_estimated_deg, *f.cobb_true_deg, false});
    if (f.secondary_cobb_estimated_deg && f.secondary_cobb_true_deg)
      out.push_back({&r, *f.secondary_cobb_estimated_deg, *f.secondary_cobb_true_deg, true});
  }
  return out;
}

std::vector<RunResult> collectTrial(const TrialPlan& plan, const std::filesystem::path& exe) {
  std::vector<RunResult> out;
  out.reserve(plan.runs.size());
  for (const RunSpec& r : plan.runs) out.push_back(collectRun(plan, r, plan.commandLine(r, exe)));
  return out;
}

Spread spreadOf(std::vector<double> v) {
  std::erase_if(v, [](double x) { return !std::isfinite(x); });
  Spread s;
  s.n = static_cast<int>(v.size());
  if (v.empty()) return s;
  std::sort(v.begin(), v.end());
  const std::size_t m = v.size() / 2;
  s.median = v.size() % 2 ? v[m] : 0.5 * (v[m - 1] + v[m]);
  s.max = v.back();
  return s;
}

Agreement agreementOf(const std::vector<double>& estimate, const std::vector<double>& truth) {
  if (estimate.size() != truth.size()) throw std::invalid_argument("agreementOf: estimate and truth differ in length");
  Agreement a;
  a.n = static_cast<int>(estimate.size());
  if (a.n == 0) return a;
  std::vector<double> d(estimate.size());
  int within2 = 0, within5 = 0;
  for (std::size_t i = 0; i < d.size(); ++i) {
    d[i] = estimate[i] - truth[i];
    a.mean_difference += d[i];
    a.mean_absolute_error += std::abs(d[i]);
    within2 += std::abs(d[i]) <= 2.0;
    within5 += std::abs(d[i]) <= 5.0;
  }
  a.mean_difference /= a.n;
  a.mean_absolute_error /= a.n;
  a.sd_difference = sampleSd(d, a.mean_difference);
  a.lower_limit = a.mean_difference - 1.96 * a.sd_difference;
  a.upper_limit = a.mean_difference + 1.96 * a.sd_difference;
  a.within_2_share = static_cast<double>(within2) / a.n;
  a.within_5_share = static_cast<double>(within5) / a.n;
  return a;
}

nlohmann::json runJson(const RunResult& r) {
  const RunSpec& s = *r.spec;
  const RunFigures& f = r.figures;
  nlohmann::json j;
  j["id"] = s.id;
  j["subject"] = s.subject.label;
  j["subject_file"] = s.subject.builtin.empty() ? nlohmann::json(s.subject.file.string()) : nlohmann::json();
  j["mode"] = s.mode;
  j["force_setting"] = s.force_N ? nlohmann::json(*s.force_N) : nlohmann::json("auto");
  j["force_N"] = orNull(f.force_N);
  j["seed"] = s.seed;
  j["fault"] = s.fault.empty() ? nlohmann::json() : nlohmann::json(s.fault);
  j["status"] = runStateName(r.state);
  j["exit_code"] = r.exit_code ? nlohmann::json(*r.exit_code) : nlohmann::json();
  j["force_rms_error_N"] = orNull(f.force_rms_error_N);
  j["force_max_abs_error_N"] = orNull(f.force_max_abs_error_N);
  j["lateral_rms_mm"] = orNull(f.lateral_rms_mm);
  j["orientation_rms_deg"] = orNull(f.orientation_rms_deg);
  j["centering_offset_rms_mm"] = orNull(f.centering_offset_rms_mm);
  j["cobb_estimated_deg"] = orNull(f.cobb_estimated_deg);
  j["cobb_true_deg"] = orNull(f.cobb_true_deg);
  j["secondary_cobb_estimated_deg"] = orNull(f.secondary_cobb_estimated_deg);
  j["secondary_cobb_true_deg"] = orNull(f.secondary_cobb_true_deg);
  j["curve_type_estimated"] = f.curve_type_estimated.empty() ? nlohmann::json() : nlohmann::json(f.curve_type_estimated);
  j["curve_type_true"] = curveClass(s.facts.curve);
  j["aborted"] = f.aborted;
  j["abort_reason"] = f.abort_reason.empty() ? nlohmann::json() : nlohmann::json(f.abort_reason);
  j["real_time_factor"] = orNull(f.real_time_factor);
  j["wall_s"] = orNull(r.wall_s);
  j["subject_curve"] = s.facts.curve;
  j["subject_cobb_deg"] = s.facts.cobb_deg;
  j["bmi"] = s.facts.bmi;
  j["fat_thickness_mm"] = s.facts.fat_thickness_mm;
  j["stiffness_N_per_mm"] = s.facts.stiffness_N_per_mm;
  j["breathing_amplitude_mm"] = s.facts.breathing_amplitude_mm;
  j["breathing_rate_hz"] = s.facts.breathing_rate_hz;
  j["problem"] = r.problem.empty() ? nlohmann::json() : nlohmann::json(r.problem);
  j["dir"] = "runs/" + s.id;
  return j;
}

const std::vector<std::string>& trialCsvColumns() {
  static const std::vector<std::string> columns{
      "id", "subject", "mode", "force_setting", "force_N", "seed", "fault", "status", "exit_code",
      "force_rms_error_N", "force_max_abs_error_N", "lateral_rms_mm", "orientation_rms_deg", "centering_offset_rms_mm",
      "cobb_estimated_deg", "cobb_true_deg", "secondary_cobb_estimated_deg", "secondary_cobb_true_deg",
      "curve_type_estimated", "curve_type_true", "aborted", "abort_reason", "real_time_factor", "wall_s",
      "subject_curve", "subject_cobb_deg", "bmi", "fat_thickness_mm", "stiffness_N_per_mm", "breathing_amplitude_mm",
      "breathing_rate_hz", "problem", "dir", "subject_file"};
  return columns;
}

nlohmann::json aggregateJson(const std::vector<RunResult>& runs) {
  nlohmann::json a;
  std::map<std::string, int> by_state, by_reason;
  for (const RunResult& r : runs) {
    ++by_state[runStateName(r.state)];
    if (r.state == RunState::Aborted) ++by_reason[reasonKey(r.figures.abort_reason)];
  }
  a["runs"] = runs.size();
  for (const RunState s : {RunState::Completed, RunState::Aborted, RunState::Crashed, RunState::Failed, RunState::Pending})
    a[runStateName(s)] = by_state[runStateName(s)];
  a["aborted_by_reason"] = nlohmann::json::object();
  for (const auto& [k, n] : by_reason) a["aborted_by_reason"][k] = n;

  std::map<std::string, std::vector<const RunResult*>> by_mode;
  for (const RunResult& r : runs) by_mode[r.spec->mode].push_back(&r);
  a["modes"] = nlohmann::json::object();
  for (const auto& entry : by_mode) {
    const std::string& mode = entry.first;
    const std::vector<const RunResult*>& rs = entry.second;  // a plain reference: lambdas may capture it
    const auto spread = [&](std::optional<double> RunFigures::* field) {
      std::vector<double> v;
      for (const RunResult* r : rs)
        if (r->figures.*field) v.push_back(*(r->figures.*field));
      return spreadJson(spreadOf(v));
    };
    int completed = 0, aborted = 0;
    for (const RunResult* r : rs) {
      completed += r->state == RunState::Completed;
      aborted += r->state == RunState::Aborted;
    }
    a["modes"][mode] = {{"runs", rs.size()},
                        {"completed", completed},
                        {"aborted", aborted},
                        {"force_rms_error_N", spread(&RunFigures::force_rms_error_N)},
                        {"force_max_abs_error_N", spread(&RunFigures::force_max_abs_error_N)},
                        {"lateral_rms_mm", spread(&RunFigures::lateral_rms_mm)},
                        {"orientation_rms_deg", spread(&RunFigures::orientation_rms_deg)}};
  }

  std::vector<double> est, truth;
  for (const CobbPair& q : cobbPairs(runs)) {
    est.push_back(q.estimate);
    truth.push_back(q.truth);
  }
  int typed = 0, type_right = 0, missed = 0;
  for (const RunResult& r : runs) {
    const RunFigures& f = r.figures;
    // A curve the subject has that a scan with images did not measure.
    if (f.imaged) {
      missed += f.cobb_true_deg && !f.cobb_estimated_deg;
      missed += f.secondary_cobb_true_deg && !f.secondary_cobb_estimated_deg;
    }
    if (!f.curve_type_estimated.empty()) {
      ++typed;
      type_right += f.curve_type_estimated == curveClass(r.spec->facts.curve);
    }
  }
  const Agreement g = agreementOf(est, truth);
  nlohmann::json cobb = {{"curves", g.n}, {"curves_not_measured", missed}};
  if (g.n > 0) {
    cobb.update({{"mean_error_deg", g.mean_difference},
                 {"mean_absolute_error_deg", g.mean_absolute_error},
                 {"sd_difference_deg", g.sd_difference},
                 {"limits_of_agreement_deg", {g.lower_limit, g.upper_limit}},
                 {"within_2_deg_share", g.within_2_share},
                 {"within_5_deg_share", g.within_5_share}});
  }
  cobb["curve_type_runs"] = typed;
  cobb["curve_type_accuracy"] = typed > 0 ? nlohmann::json(static_cast<double>(type_right) / typed) : nlohmann::json();
  a["cobb"] = cobb;
  return a;
}

void writeTrialCsv(const std::filesystem::path& file, const std::vector<RunResult>& runs) {
  std::ostringstream out;
  const auto& cols = trialCsvColumns();
  for (std::size_t i = 0; i < cols.size(); ++i) out << (i ? "," : "") << cols[i];
  out << "\n";
  for (const RunResult& r : runs) {
    const nlohmann::json j = runJson(r);
    for (std::size_t i = 0; i < cols.size(); ++i) out << (i ? "," : "") << csvField(j.at(cols[i]));
    out << "\n";
  }
  io::writeFileAtomically(file, out.str());
}

nlohmann::json trialJson(const TrialPlan& plan, const std::filesystem::path& manifest, const std::vector<RunResult>& runs) {
  nlohmann::json list = nlohmann::json::array();
  for (const RunResult& r : runs) list.push_back(runJson(r));
  return {{"manifest", manifest.string()}, {"out_dir", plan.out_dir.string()}, {"runs", list}, {"aggregate", aggregateJson(runs)}};
}

}  // namespace sonospine::trial
