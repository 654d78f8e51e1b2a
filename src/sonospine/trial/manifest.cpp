#include "sonospine/trial/manifest.hpp"

#include <glob.h>
#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <sstream>

#include "sonospine/scan/fault_injection.hpp"
#include "sonospine/sim/subject.hpp"

namespace sonospine::trial {

namespace {

const std::vector<std::string> kKeys{"subjects", "modes", "seeds", "forces", "faults", "scan_args"};

std::string joined(const std::vector<std::string>& items) {
  std::string out;
  for (const auto& s : items) out += (out.empty() ? "" : ", ") + s;
  return out;
}

class Reader {
 public:
  explicit Reader(std::string source) : source_(std::move(source)) {}

  [[noreturn]] void fail(const YAML::Mark& mark, const std::string& key, const std::string& reason) const {
    std::string where = source_;
    if (!mark.is_null()) where += ":" + std::to_string(mark.line + 1);
    throw ManifestError(where + ": " + key + ": " + reason);
  }
  [[noreturn]] void fail(const YAML::Node& at, const std::string& key, const std::string& reason) const {
    fail(at.IsDefined() ? at.Mark() : YAML::Mark::null_mark(), key, reason);
  }

  /// A scalar or a sequence of scalars (a single value counts as a list of one).
  std::vector<YAML::Node> list(const YAML::Node& n, const std::string& key) const {
    std::vector<YAML::Node> out;
    if (n.IsNull()) return out;
    if (n.IsScalar() || n.IsMap()) {
      out.push_back(n);
    } else if (n.IsSequence()) {
      for (const auto& item : n) out.push_back(item);
    } else {
      fail(n, key, "expected a list");
    }
    return out;
  }

  std::string scalar(const YAML::Node& n, const std::string& key) const {
    if (!n.IsScalar()) fail(n, key, "expected a single value, not a list or mapping");
    return n.Scalar();
  }

  double number(const YAML::Node& n, const std::string& key) const {
    const std::string text = scalar(n, key);
    try {
      const double v = n.as<double>();
      if (std::isfinite(v)) return v;
    } catch (const YAML::Exception&) {
    }
    fail(n, key, "'" + text + "' is not a number");
  }

  std::int64_t whole(const YAML::Node& n, const std::string& key, std::int64_t lo, std::int64_t hi) const {
    const std::string text = scalar(n, key);
    std::int64_t v = 0;
    try {
      v = n.as<std::int64_t>();
    } catch (const YAML::Exception&) {
      fail(n, key, "'" + text + "' is not a whole number");
    }
    if (v < lo || v > hi) fail(n, key, text + " is out of range (allowed " + std::to_string(lo) + " .. " + std::to_string(hi) + ")");
    return v;
  }

 private:
  std::string source_;
};

std::vector<std::filesystem::path> globFiles(const std::filesystem::path& pattern) {
  glob_t g{};
  std::vector<std::filesystem::path> out;
  if (::glob(pattern.c_str(), 0, nullptr, &g) == 0) {
    for (std::size_t i = 0; i < g.gl_pathc; ++i) out.emplace_back(g.gl_pathv[i]);
  }
  ::globfree(&g);
  std::sort(out.begin(), out.end());
  return out;
}

bool isGlob(const std::string& s) { return s.find_first_of("*?[") != std::string::npos; }

SubjectRef fileRef(const Reader& r, const YAML::Node& at, const std::string& key, const std::filesystem::path& file) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(file, ec)) r.fail(at, key, file.string() + ": no such subject file");
  try {
    (void)sim::loadSubject(file);
  } catch (const sim::SubjectError& e) {
    r.fail(at, key, std::string("bad subject file: ") + e.what());
  }
  return {file.stem().string(), "", std::filesystem::absolute(file).lexically_normal()};
}

PopulationRef populationRef(const Reader& r, const YAML::Node& entry, const std::string& key) {
  const YAML::Node p = entry["population"];
  if (entry.size() != 1 || !p) r.fail(entry, key, "a mapping entry must be {population: {n: N, seed: S}}");
  if (!p.IsMap()) r.fail(p, key + ".population", "expected a mapping {n: N, seed: S}");
  PopulationRef ref;
  bool has_n = false;
  for (auto it = p.begin(); it != p.end(); ++it) {
    const std::string k = it->first.Scalar();
    if (k == "n") {
      ref.n = static_cast<int>(r.whole(it->second, key + ".population.n", 1, 100000));
      has_n = true;
    } else if (k == "seed") {
      ref.seed = static_cast<std::uint64_t>(r.whole(it->second, key + ".population.seed", 0, INT64_MAX));
    } else {
      r.fail(it->first, key + ".population." + k, "unknown key (allowed keys: n, seed)");
    }
  }
  if (!has_n) r.fail(p, key + ".population.n", "missing (the number of patients to draw)");
  return ref;
}

SubjectEntry subjectEntry(const Reader& r, const YAML::Node& item, const std::string& key, const std::filesystem::path& base) {
  SubjectEntry entry;
  if (item.IsMap()) {
    entry.population = populationRef(r, item, key);
    return entry;
  }
  const std::string text = r.scalar(item, key);
  if (text.empty()) r.fail(item, key, "empty subject");
  const auto& names = sim::builtinSubjectNames();
  if (std::find(names.begin(), names.end(), text) != names.end()) {
    entry.refs.push_back({text, text, {}});
    return entry;
  }
  const std::filesystem::path path = std::filesystem::path(text).is_absolute() ? std::filesystem::path(text) : base / text;
  if (isGlob(text)) {
    const auto files = globFiles(path);
    if (files.empty()) r.fail(item, key, text + " matches no file (in " + base.string() + ")");
    for (const auto& f : files) entry.refs.push_back(fileRef(r, item, key, f));
    return entry;
  }
  std::error_code ec;
  if (!std::filesystem::exists(path, ec))
    r.fail(item, key, text + ": neither a built-in subject (" + joined(names) + ") nor a file (looked for " + path.string() + ")");
  entry.refs.push_back(fileRef(r, item, key, path));
  return entry;
}

}  // namespace

const std::vector<std::string>& optionsSetByTheTrial() {
  static const std::vector<std::string> options{"--subject", "--subject-file", "--mode", "--force", "--seed",
                                                "--fault",   "--out",          "--robot"};
  return options;
}

Manifest parseManifest(const std::string& yaml_text, const std::string& source, const std::filesystem::path& base_dir) {
  const Reader r(source);
  YAML::Node root;
  try {
    root = YAML::Load(yaml_text);
  } catch (const YAML::ParserException& e) {
    r.fail(e.mark, "", "YAML syntax error: " + e.msg);
  }
  if (!root.IsMap()) r.fail(root, "(top level)", "expected a mapping with the keys " + joined(kKeys));
  Manifest m;
  m.file = source;
  bool has_subjects = false;
  for (auto it = root.begin(); it != root.end(); ++it) {
    const std::string key = it->first.Scalar();
    const YAML::Node v = it->second;  // a copy: the iterator's pair is a temporary
    if (std::find(kKeys.begin(), kKeys.end(), key) == kKeys.end())
      r.fail(it->first, key, "unknown key (allowed keys: " + joined(kKeys) + ")");
    const std::vector<YAML::Node> items = r.list(v, key);
    if (key == "subjects") {
      has_subjects = true;
      for (std::size_t i = 0; i < items.size(); ++i)
        m.subjects.push_back(subjectEntry(r, items[i], "subjects[" + std::to_string(i) + "]", base_dir));
      if (m.subjects.empty()) r.fail(v, key, "no subjects (give at least one)");
    } else if (key == "modes") {
      m.modes.clear();
      for (const auto& n : items) {
        const std::string mode = r.scalar(n, key);
        if (mode != "torque" && mode != "velocity") r.fail(n, key, "'" + mode + "' is not a mode (allowed torque, velocity)");
        m.modes.push_back(mode);
      }
      if (m.modes.empty()) r.fail(v, key, "no modes (allowed torque, velocity)");
    } else if (key == "seeds") {
      m.seeds.clear();
      for (const auto& n : items) m.seeds.push_back(r.whole(n, key, 0, INT64_MAX));
      if (m.seeds.empty()) r.fail(v, key, "no seeds (give at least one)");
    } else if (key == "forces") {
      m.forces_N.clear();
      for (const auto& n : items) {
        if (r.scalar(n, key) == "auto") {
          m.forces_N.push_back(std::nullopt);
          continue;
        }
        const double f = r.number(n, key);
        if (f < 1.0 || f > 20.0) r.fail(n, key, n.Scalar() + " is out of range (allowed auto, or 1 .. 20 N)");
        m.forces_N.push_back(f);
      }
      if (m.forces_N.empty()) r.fail(v, key, "no forces (give auto or numbers in N)");
    } else if (key == "faults") {
      for (const auto& n : items) {
        const std::string spec = r.scalar(n, key);
        try {
          (void)scan::parseFaultSpec(spec);
        } catch (const std::invalid_argument& e) {
          r.fail(n, key, "'" + spec + "': " + e.what());
        }
        m.faults.push_back(spec);
      }
    } else if (key == "scan_args") {
      for (const auto& n : items) {
        const std::string arg = r.scalar(n, key);
        for (const std::string& own : optionsSetByTheTrial()) {
          if (arg == own || arg.rfind(own + "=", 0) == 0)
            r.fail(n, key, arg + " is set by the trial for every run (use subjects, modes, seeds, forces or faults)");
        }
        m.scan_args.push_back(arg);
      }
    }
  }
  if (!has_subjects) r.fail(root, "subjects", "missing (give at least one subject)");
  return m;
}

Manifest loadManifest(const std::filesystem::path& file) {
  std::ifstream in(file);
  if (!in) throw ManifestError(file.string() + ": cannot open the manifest");
  std::stringstream text;
  text << in.rdbuf();
  const std::filesystem::path base = file.has_parent_path() ? file.parent_path() : std::filesystem::path(".");
  return parseManifest(text.str(), file.string(), base);
}

}  // namespace sonospine::trial
