#include "sonospine/trial/trial_plan.hpp"

#include <algorithm>
#include <cctype>
#include <charconv>
#include <cstdio>
#include <map>
#include <set>
#include <stdexcept>

#include "sonospine/sim/subject.hpp"
#include "sonospine/trial/population.hpp"

namespace sonospine::trial {

namespace {

/// The shortest text that reads back as the same double (7.5, 12.25, 7.3).
std::string forceText(const std::optional<double>& f) {
  if (!f) return "auto";
  char buf[32];
  const auto res = std::to_chars(buf, buf + sizeof buf, *f);
  return std::string(buf, res.ptr);
}

/// The list without repeated entries, in first-seen order.
template <typename T>
std::vector<T> distinct(const std::vector<T>& v) {
  std::vector<T> out;
  for (const T& x : v)
    if (std::find(out.begin(), out.end(), x) == out.end()) out.push_back(x);
  return out;
}

/// Letters, digits, '.', '-' and '_' kept; everything else becomes '_'.
std::string slug(const std::string& s) {
  std::string out;
  for (char c : s) out += (std::isalnum(static_cast<unsigned char>(c)) || c == '.' || c == '-' || c == '_') ? c : '_';
  return out;
}

SubjectFacts factsOf(const SubjectRef& ref) {
  const sim::Subject s = ref.builtin.empty() ? sim::loadSubject(ref.file) : sim::builtinSubject(ref.builtin);
  return {s.height_m,
          s.bmi,
          s.fat_thickness_mm,
          s.tissue.stiffness_N_per_mm,
          sim::curveTypeName(s.spine.curve),
          s.spine.cobb_deg,
          s.breathing.amplitude_mm,
          s.breathing.rate_hz};
}

std::vector<SubjectRef> populationRefs(const PopulationRef& p, const std::filesystem::path& out_dir) {
  const std::string folder = "population-n" + std::to_string(p.n) + "-s" + std::to_string(p.seed);
  const std::filesystem::path dir = out_dir / "subjects" / folder;
  const Population pop = drawPopulation(p.n, p.seed);
  writePopulation(pop, dir);
  std::vector<SubjectRef> refs;
  for (const Patient& pt : pop.patients)
    refs.push_back({"s" + std::to_string(p.seed) + "-" + pt.name, "", std::filesystem::absolute(dir / (pt.name + ".yaml"))});
  return refs;
}

}  // namespace

std::vector<std::string> RunSpec::command(const std::filesystem::path& exe, const std::filesystem::path& run_dir) const {
  std::vector<std::string> argv{exe.string(), "scan"};
  if (subject.builtin.empty()) {
    argv.insert(argv.end(), {"--subject-file", subject.file.string()});
  } else {
    argv.insert(argv.end(), {"--subject", subject.builtin});
  }
  argv.insert(argv.end(), {"--mode", mode, "--seed", std::to_string(seed)});
  if (force_N) argv.insert(argv.end(), {"--force", forceText(force_N)});
  if (!fault.empty()) argv.insert(argv.end(), {"--fault", fault});
  argv.insert(argv.end(), scan_args.begin(), scan_args.end());
  argv.insert(argv.end(), {"--out", run_dir.string()});
  return argv;
}

TrialPlan planTrial(const Manifest& m, const std::filesystem::path& out_dir) {
  TrialPlan plan;
  plan.out_dir = std::filesystem::absolute(out_dir).lexically_normal();
  // Subjects in manifest order; the same subject twice runs once; labels made unique.
  std::vector<SubjectRef> subjects;
  std::set<std::string> seen_sources;
  std::set<std::string> labels;
  for (const SubjectEntry& e : m.subjects) {
    const std::vector<SubjectRef> refs = e.population ? populationRefs(*e.population, plan.out_dir) : e.refs;
    for (SubjectRef r : refs) {
      const std::string source = r.builtin.empty() ? r.file.string() : "builtin:" + r.builtin;
      if (!seen_sources.insert(source).second) continue;
      r.label = slug(r.label);
      const std::string base = r.label;
      for (int n = 2; !labels.insert(r.label).second; ++n) r.label = base + "-" + std::to_string(n);
      subjects.push_back(r);
    }
  }
  const std::vector<std::string> faults = m.faults.empty() ? std::vector<std::string>{""} : distinct(m.faults);
  for (const SubjectRef& s : subjects) {
    const SubjectFacts facts = factsOf(s);
    for (const std::string& mode : distinct(m.modes))
      for (const auto& force : distinct(m.forces_N))
        for (const std::int64_t seed : distinct(m.seeds))
          for (const std::string& fault : faults) {
            RunSpec r{"", s, facts, mode, force, seed, fault, m.scan_args};
            r.id = s.label + "-" + mode + "-" + forceText(force) + "-s" + std::to_string(seed);
            if (!fault.empty()) r.id += "-" + slug(fault);
            plan.runs.push_back(std::move(r));
          }
  }
  std::map<std::string, const RunSpec*> ids;
  for (const RunSpec& r : plan.runs) {
    const auto [it, added] = ids.emplace(r.id, &r);
    if (!added)
      throw std::runtime_error("two runs would share the folder runs/" + r.id + " (faults '" + it->second->fault + "' and '" +
                               r.fault + "'): make them differ in letters or digits");
  }
  return plan;
}

std::string TrialPlan::commandLine(const RunSpec& r, const std::filesystem::path& exe) const {
  return shellQuoted(r.command(exe, runDir(r)));
}

std::string shellQuoted(const std::vector<std::string>& argv) {
  std::string out;
  for (const std::string& a : argv) {
    if (!out.empty()) out += ' ';
    const bool plain = !a.empty() && a.find_first_not_of("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789"
                                                          "@%+=:,./-_") == std::string::npos;
    if (plain) {
      out += a;
      continue;
    }
    out += '\'';
    for (char c : a) out += c == '\'' ? std::string("'\\''") : std::string(1, c);
    out += '\'';
  }
  return out;
}

}  // namespace sonospine::trial
