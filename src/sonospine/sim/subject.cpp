#include "sonospine/sim/subject.hpp"

#include "sonospine/sim/anatomy.hpp"

#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <array>
#include <cctype>
#include <cmath>
#include <fstream>
#include <optional>
#include <set>
#include <sstream>

namespace sonospine::sim {

namespace {

constexpr std::array<const char*, kNumLevels> kLevelNames = {"T1", "T2", "T3", "T4",  "T5",  "T6", "T7", "T8", "T9",
                                                             "T10", "T11", "T12", "L1", "L2", "L3", "L4", "L5", "S1"};

std::string lower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

std::string fmt(double v) {
  std::ostringstream os;
  os << v;
  return os.str();
}

/// Everything the parser needs to point at the offending line.
class Reader {
 public:
  explicit Reader(std::string source) : source_(std::move(source)) {}

  [[noreturn]] void fail(const YAML::Node& at, const std::string& key, const std::string& reason) const {
    std::string where = source_;
    const YAML::Mark mark = at.IsDefined() ? at.Mark() : YAML::Mark::null_mark();
    if (mark.line >= 0) where += ":" + std::to_string(mark.line + 1);
    throw SubjectError(where + ": " + (key.empty() ? std::string() : key + ": ") + reason);
  }
  mutable YAML::Mark key_mark;  ///< mark of the key being visited by mapping()

  [[noreturn]] void failAtMark(const YAML::Mark& mark, const std::string& key, const std::string& reason) const {
    std::string where = source_;
    if (mark.line >= 0) where += ":" + std::to_string(mark.line + 1);
    throw SubjectError(where + ": " + (key.empty() ? std::string() : key + ": ") + reason);
  }

  double number(const YAML::Node& n, const std::string& key, double lo, double hi, const char* unit = "") const {
    const std::string range = "(allowed " + fmt(lo) + " .. " + fmt(hi) + (unit[0] ? " " : "") + unit + ")";
    if (!n.IsScalar()) fail(n, key, "expected a number " + range);
    double v = 0.0;
    try {
      v = n.as<double>();
    } catch (const YAML::Exception&) {
      fail(n, key, "'" + n.Scalar() + "' is not a number " + range);
    }
    if (!std::isfinite(v)) fail(n, key, "'" + n.Scalar() + "' is not a finite number " + range);
    if (v < lo || v > hi) fail(n, key, n.Scalar() + " is out of range " + range);
    return v;
  }

  bool boolean(const YAML::Node& n, const std::string& key) const {
    if (!n.IsScalar()) fail(n, key, "expected true or false");
    try {
      return n.as<bool>();
    } catch (const YAML::Exception&) {
      fail(n, key, "'" + n.Scalar() + "' is not a boolean (allowed true, false)");
    }
  }

  std::string string(const YAML::Node& n, const std::string& key) const {
    if (!n.IsScalar()) fail(n, key, "expected a string");
    return n.Scalar();
  }

  std::string choice(const YAML::Node& n, const std::string& key, const std::vector<std::string>& allowed) const {
    const std::string v = lower(string(n, key));
    if (std::find(allowed.begin(), allowed.end(), v) == allowed.end()) {
      std::string list;
      for (const auto& a : allowed) list += (list.empty() ? "" : ", ") + a;
      fail(n, key, "'" + n.Scalar() + "' is not allowed (allowed " + list + ")");
    }
    return v;
  }

  int level(const YAML::Node& n, const std::string& key, int lo, int hi) const {
    const std::string range = std::string("(allowed ") + kLevelNames[lo] + " .. " + kLevelNames[hi] + ")";
    if (!n.IsScalar()) fail(n, key, "expected a vertebral level " + range);
    const int i = levelIndex(n.Scalar());
    if (i < 0) fail(n, key, "'" + n.Scalar() + "' is not a vertebral level " + range);
    if (i < lo || i > hi) fail(n, key, n.Scalar() + " is out of range " + range);
    return i;
  }

  /// Visits the entries of a mapping, rejecting unknown and repeated keys;
  /// null values count as left out.
  template <typename F>
  void mapping(const YAML::Node& n, const std::string& prefix, const std::vector<std::string>& known, F&& visit) const {
    if (!n.IsMap()) fail(n, prefix, "expected a mapping of keys to values");
    std::set<std::string> seen;
    for (auto it = n.begin(); it != n.end(); ++it) {
      const YAML::Node k = it->first;
      const std::string key = k.IsScalar() ? k.Scalar() : std::string("?");
      const std::string full = prefix.empty() ? key : prefix + "." + key;
      if (std::find(known.begin(), known.end(), key) == known.end()) {
        std::string list;
        for (const auto& a : known) list += (list.empty() ? "" : ", ") + a;
        fail(k, full, "unknown key (allowed keys" + std::string(prefix.empty() ? "" : " under " + prefix) + ": " + list + ")");
      }
      if (!seen.insert(key).second) fail(k, full, "repeated key");
      if (it->second.IsNull()) continue;
      key_mark = k.Mark();
      visit(key, full, it->second);
    }
  }

 private:
  std::string source_;
};

struct ApexRange {
  int lo, hi;
};
ApexRange apexRange(CurveType c) {
  switch (c) {
    case CurveType::Thoracic: return {levelIndex("T3"), levelIndex("T12")};
    case CurveType::Lumbar: return {levelIndex("L1"), levelIndex("L4")};
    case CurveType::Double: return {levelIndex("T5"), levelIndex("T10")};
  }
  return {0, 0};
}

bool buildsAnatomy(const Subject& s) {
  try {
    const Anatomy a(s);
    return true;
  } catch (const AnatomyError&) {
    return false;
  }
}

/// The skin must lie fat_thickness over every spinous process; a thick fat
/// layer over a tightly curved spine cannot (the skin would fold). A fat
/// thickness from the file is then rejected with the largest one that works;
/// one derived from the BMI is reduced to it.
void checkRepresentable(Subject& s, const Reader& r, const YAML::Mark& fat_mark, const YAML::Mark& spine_mark) {
  if (buildsAnatomy(s)) return;
  Subject thin = s;
  thin.fat_thickness_mm = 2.0;
  if (!buildsAnatomy(thin)) {
    r.failAtMark(spine_mark, "spine",
                 "these curves cannot be built: the spinous processes would overlap along the spine (reduce cobb_deg, "
                 "secondary_cobb_deg, lordosis_deg, kyphosis_deg or axial_rotation_deg)");
  }
  double lo = 2.0, hi = s.fat_thickness_mm;
  for (int it = 0; it < 14; ++it) {
    const double mid = 0.5 * (lo + hi);
    thin.fat_thickness_mm = mid;
    (buildsAnatomy(thin) ? lo : hi) = mid;
  }
  const double allowed = std::floor(lo * 10.0) / 10.0;
  if (!s.fat_from_bmi) {
    r.failAtMark(fat_mark, "fat_thickness_mm",
                 fmt(s.fat_thickness_mm) + " is too thick for this spine's curvature (allowed 2 .. " + fmt(allowed) +
                     " mm with these spine values)");
  }
  s.fat_thickness_mm = allowed;
  if (s.stiffness_from_bmi) s.tissue.stiffness_N_per_mm = stiffnessFromFat_N_per_mm(allowed);
}

}  // namespace

const char* levelName(int index) {
  if (index < 0 || index >= kNumLevels) return "?";
  return kLevelNames[static_cast<size_t>(index)];
}

int levelIndex(const std::string& name) {
  std::string up = name;
  for (char& c : up) c = static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
  for (int i = 0; i < kNumLevels; ++i) {
    if (up == kLevelNames[static_cast<size_t>(i)]) return i;
  }
  return -1;
}

const char* curveTypeName(CurveType c) {
  switch (c) {
    case CurveType::Thoracic: return "thoracic";
    case CurveType::Lumbar: return "lumbar";
    case CurveType::Double: return "double";
  }
  return "?";
}

const char* sideName(Side s) { return s == Side::Right ? "right" : "left"; }

double fatThicknessFromBmi_mm(double bmi) { return std::clamp(4.0 + 1.4 * (bmi - 18.0), 3.0, 50.0); }

double stiffnessFromFat_N_per_mm(double fat_mm) {
  return std::clamp(1.5 * std::sqrt(10.0 / std::max(fat_mm, 1e-3)), 0.4, 3.0);
}

Subject parseSubject(const std::string& yaml_text, const std::string& source) {
  const Reader r(source);
  YAML::Node root;
  try {
    root = YAML::Load(yaml_text);
  } catch (const YAML::ParserException& e) {
    r.failAtMark(e.mark, "", "YAML syntax error: " + e.msg);
  }
  Subject s;
  s.source = source;
  s.name = std::filesystem::path(source).stem().string();
  std::optional<YAML::Node> spine_node, breathing_node, stiffness_node;
  std::optional<double> fat, damping;
  YAML::Mark fat_mark = YAML::Mark::null_mark(), spine_mark = YAML::Mark::null_mark();
  const bool empty = !root.IsDefined() || root.IsNull();  // an empty file: every field takes its default
  if (!empty) r.mapping(root, "",
            {"name", "height_m", "bmi", "fat_thickness_mm", "tissue_stiffness_N_per_mm", "tissue_damping_s", "spine",
             "breathing", "phantom"},
            [&](const std::string& key, const std::string& full, const YAML::Node& v) {
              if (key == "name") {
                s.name = r.string(v, full);
                if (s.name.empty()) r.fail(v, full, "must not be empty");
              } else if (key == "height_m") {
                s.height_m = r.number(v, full, 1.40, 2.10, "m");
              } else if (key == "bmi") {
                s.bmi = r.number(v, full, 15.0, 45.0, "kg/m^2");
              } else if (key == "fat_thickness_mm") {
                fat = r.number(v, full, 2.0, 50.0, "mm");
                fat_mark = r.key_mark;
              } else if (key == "tissue_stiffness_N_per_mm") {
                stiffness_node = v;
              } else if (key == "tissue_damping_s") {
                damping = r.number(v, full, 0.0, 0.1, "s");
              } else if (key == "spine") {
                spine_node = v;
                spine_mark = r.key_mark;
              } else if (key == "breathing") {
                breathing_node = v;
              } else if (key == "phantom") {
                s.phantom = r.boolean(v, full);
              }
            });

  s.fat_from_bmi = !fat.has_value();
  s.fat_thickness_mm = fat ? *fat : fatThicknessFromBmi_mm(s.bmi);
  s.tissue.stiffness_N_per_mm = stiffnessFromFat_N_per_mm(s.fat_thickness_mm);
  if (damping) s.tissue.damping_s = *damping;

  if (stiffness_node) {
    s.stiffness_from_bmi = false;
    if (stiffness_node->IsScalar()) {
      s.tissue.stiffness_N_per_mm = r.number(*stiffness_node, "tissue_stiffness_N_per_mm", 0.2, 20.0, "N/mm");
    } else {
      bool base_given = false;
      r.mapping(*stiffness_node, "tissue_stiffness_N_per_mm", {"base", "bone_gain"},
                [&](const std::string& key, const std::string& full, const YAML::Node& v) {
                  if (key == "base") {
                    s.tissue.stiffness_N_per_mm = r.number(v, full, 0.2, 20.0, "N/mm");
                    base_given = true;
                  } else {
                    s.tissue.bone_gain = r.number(v, full, 0.0, 5.0);
                  }
                });
      s.stiffness_from_bmi = !base_given;
    }
  }

  // Spine: the curve type decides the allowed apex levels, so read it first.
  SpineShape& sp = s.spine;
  if (spine_node) {
    if (!spine_node->IsMap()) r.fail(*spine_node, "spine", "expected a mapping of keys to values");
    const YAML::Node& sn = *spine_node;  // const: operator[] must not insert
    if (const YAML::Node c = sn["curve"]; c.IsDefined() && !c.IsNull()) {
      const std::string v = r.choice(c, "spine.curve", {"thoracic", "lumbar", "double"});
      sp.curve = v == "thoracic" ? CurveType::Thoracic : v == "lumbar" ? CurveType::Lumbar : CurveType::Double;
    }
  }
  sp.apex_level = sp.curve == CurveType::Lumbar ? levelIndex("L2") : levelIndex("T8");
  sp.side = sp.curve == CurveType::Lumbar ? Side::Left : Side::Right;
  std::optional<double> secondary, rotation;
  if (spine_node) {
    const ApexRange ar = apexRange(sp.curve);
    r.mapping(*spine_node, "spine",
              {"curve", "cobb_deg", "apex_level", "side", "secondary_cobb_deg", "secondary_apex_level", "kyphosis_deg",
               "lordosis_deg", "axial_rotation_deg"},
              [&](const std::string& key, const std::string& full, const YAML::Node& v) {
                if (key == "curve") return;  // read above
                if (key == "cobb_deg") {
                  sp.cobb_deg = r.number(v, full, 0.0, 80.0, "deg");
                } else if (key == "apex_level") {
                  sp.apex_level = r.level(v, full, ar.lo, ar.hi);
                } else if (key == "side") {
                  sp.side = r.choice(v, full, {"right", "left"}) == "right" ? Side::Right : Side::Left;
                } else if (key == "secondary_cobb_deg") {
                  if (sp.curve != CurveType::Double) r.fail(v, full, "only allowed with curve: double");
                  secondary = r.number(v, full, 0.0, 80.0, "deg");
                } else if (key == "secondary_apex_level") {
                  if (sp.curve != CurveType::Double) r.fail(v, full, "only allowed with curve: double");
                  sp.secondary_apex_level = r.level(v, full, levelIndex("L1"), levelIndex("L4"));
                } else if (key == "kyphosis_deg") {
                  sp.kyphosis_deg = r.number(v, full, 0.0, 80.0, "deg");
                } else if (key == "lordosis_deg") {
                  sp.lordosis_deg = r.number(v, full, 0.0, 80.0, "deg");
                } else if (key == "axial_rotation_deg") {
                  rotation = r.number(v, full, 0.0, 45.0, "deg");
                }
              });
  }
  sp.secondary_cobb_deg = sp.curve == CurveType::Double ? (secondary ? *secondary : 0.8 * sp.cobb_deg) : 0.0;
  sp.axial_rotation_deg = rotation ? *rotation : 0.3 * sp.cobb_deg;

  s.breathing.amplitude_mm = s.phantom ? 0.0 : 4.0;
  if (breathing_node) {
    r.mapping(*breathing_node, "breathing", {"amplitude_mm", "rate_hz"},
              [&](const std::string& key, const std::string& full, const YAML::Node& v) {
                if (key == "amplitude_mm") {
                  s.breathing.amplitude_mm = r.number(v, full, 0.0, 20.0, "mm");
                  if (s.phantom && s.breathing.amplitude_mm != 0.0) {
                    r.fail(v, full, "a phantom does not breathe (allowed 0 when phantom: true)");
                  }
                } else {
                  s.breathing.rate_hz = r.number(v, full, 0.05, 1.0, "Hz");
                }
              });
  }
  checkRepresentable(s, r, fat_mark, spine_mark);
  return s;
}

Subject loadSubject(const std::filesystem::path& file) {
  std::ifstream in(file);
  if (!in) throw SubjectError(file.string() + ": cannot open the subject file");
  std::stringstream ss;
  ss << in.rdbuf();
  return parseSubject(ss.str(), file.string());
}

std::filesystem::path builtinSubjectDir() { return std::filesystem::path(SONOSPINE_MODEL_DIR) / "subjects"; }

std::vector<std::string> builtinSubjectNames() {
  std::vector<std::string> names;
  std::error_code ec;
  for (const auto& e : std::filesystem::directory_iterator(builtinSubjectDir(), ec)) {
    if (e.is_regular_file() && e.path().extension() == ".yaml") names.push_back(e.path().stem().string());
  }
  std::sort(names.begin(), names.end());
  return names;
}

Subject builtinSubject(const std::string& name) {
  const auto names = builtinSubjectNames();
  if (std::find(names.begin(), names.end(), name) == names.end()) {
    std::string list;
    for (const auto& n : names) list += (list.empty() ? "" : ", ") + n;
    throw SubjectError("unknown subject '" + name + "' (built-in subjects: " + list + ")");
  }
  Subject s = loadSubject(builtinSubjectDir() / (name + ".yaml"));
  s.source = "<builtin>/" + name + ".yaml";
  return s;
}

}  // namespace sonospine::sim
