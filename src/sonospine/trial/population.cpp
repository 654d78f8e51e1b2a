#include "sonospine/trial/population.hpp"

#include "sonospine/io/atomic_file.hpp"

#include <cctype>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <numbers>
#include <stdexcept>

namespace sonospine::trial {

namespace {

std::uint64_t splitMix64(std::uint64_t x) {
  x += 0x9e3779b97f4a7c15ULL;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
  return x ^ (x >> 31);
}

double roundTo(double v, double step) { return std::round(v / step) * step; }

// Shares and parameters of the distributions; docs/subjects.md "Populations" gives their sources.
constexpr double kAdolescentShare = 0.70;
constexpr double kFemaleShareAdolescent = 0.80;
constexpr double kFemaleShareAdult = 0.65;
constexpr double kBelowDiagnosisShare = 0.10;  // Cobb 0..10 deg: asymmetry, not scoliosis
constexpr double kCobbTailMean_deg = 15.0;     // Cobb - 10 ~ exponential above the 10 deg threshold

struct HeightModel {
  double mean_m, sd_m;
};
HeightModel heightModel(bool adolescent, bool female) {
  if (adolescent) return female ? HeightModel{1.60, 0.065} : HeightModel{1.70, 0.08};
  return female ? HeightModel{1.63, 0.065} : HeightModel{1.76, 0.07};
}

int levelAt(int first, int index) { return first + index; }

}  // namespace

DrawStream::DrawStream(std::uint64_t seed, std::uint64_t patient, std::uint64_t attempt)
    : key_(splitMix64(splitMix64(splitMix64(seed) ^ patient) ^ attempt)) {}

double DrawStream::uniform() {
  const std::uint64_t bits = splitMix64(key_ + 0x632be59bd9b4e019ULL * ++counter_);
  return static_cast<double>(bits >> 11) * 0x1.0p-53;
}

double DrawStream::uniform(double lo, double hi) { return lo + (hi - lo) * uniform(); }

double DrawStream::normal(double mean, double sd) {
  const double u1 = 1.0 - uniform();  // (0, 1]
  const double u2 = uniform();
  return mean + sd * std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * std::numbers::pi * u2);
}

double DrawStream::logNormal(double median, double sigma) { return median * std::exp(normal(0.0, sigma)); }

int DrawStream::categorical(const std::vector<double>& weights) {
  double total = 0.0;
  for (double w : weights) total += w;
  double u = uniform() * total;
  for (std::size_t i = 0; i < weights.size(); ++i) {
    if (u < weights[i]) return static_cast<int>(i);
    u -= weights[i];
  }
  return static_cast<int>(weights.size()) - 1;
}

PatientDraw drawPatient(DrawStream& rng) {
  PatientDraw d;
  const bool adolescent = rng.uniform() < kAdolescentShare;
  const bool female = rng.uniform() < (adolescent ? kFemaleShareAdolescent : kFemaleShareAdult);
  d.group = adolescent ? "adolescent" : "adult";
  d.sex = female ? "female" : "male";
  const HeightModel h = heightModel(adolescent, female);
  d.height_m = roundTo(rng.normal(h.mean_m, h.sd_m), 0.01);
  d.bmi = roundTo(adolescent ? rng.logNormal(19.5, 0.15) : rng.logNormal(25.0, 0.17), 0.1);
  d.fat_thickness_mm = roundTo(sim::fatThicknessFromBmi_mm(d.bmi) * rng.logNormal(1.0, 0.30), 0.1);
  d.tissue_stiffness_N_per_mm = roundTo(sim::stiffnessFromFat_N_per_mm(d.fat_thickness_mm) * rng.logNormal(1.0, 0.35), 0.01);

  // Curve pattern: Lenke types 1 (thoracic), 5 (lumbar), 2-4 and 6 (two structural curves).
  const int pattern = rng.categorical({0.50, 0.15, 0.35});
  d.curve = pattern == 0 ? sim::CurveType::Thoracic : pattern == 1 ? sim::CurveType::Lumbar : sim::CurveType::Double;
  d.cobb_deg = rng.uniform() < kBelowDiagnosisShare ? rng.uniform(0.0, 10.0)
                                                      : 10.0 - kCobbTailMean_deg * std::log(1.0 - rng.uniform());
  d.cobb_deg = roundTo(d.cobb_deg, 0.1);
  const int t1 = sim::levelIndex("T1"), l1 = sim::levelIndex("L1");
  switch (d.curve) {
    case sim::CurveType::Thoracic:  // apex T5..T11
      d.apex_level = levelAt(t1 + 4, rng.categorical({0.03, 0.08, 0.22, 0.30, 0.22, 0.10, 0.05}));
      d.side = rng.uniform() < 0.9 ? sim::Side::Right : sim::Side::Left;
      break;
    case sim::CurveType::Lumbar:  // apex L1..L4
      d.apex_level = levelAt(l1, rng.categorical({0.40, 0.35, 0.20, 0.05}));
      d.side = rng.uniform() < 0.8 ? sim::Side::Left : sim::Side::Right;
      break;
    case sim::CurveType::Double:  // thoracic apex T6..T10, lumbar apex L1..L4
      d.apex_level = levelAt(t1 + 5, rng.categorical({0.15, 0.30, 0.30, 0.20, 0.05}));
      d.side = rng.uniform() < 0.9 ? sim::Side::Right : sim::Side::Left;
      d.secondary_cobb_deg = roundTo(d.cobb_deg * rng.uniform(0.6, 1.1), 0.1);
      d.secondary_apex_level = levelAt(l1, rng.categorical({0.30, 0.40, 0.25, 0.05}));
      break;
  }
  d.axial_rotation_deg = roundTo(0.3 * d.cobb_deg * rng.logNormal(1.0, 0.30), 0.1);
  d.kyphosis_deg = roundTo(rng.normal(33.0, 10.0), 0.1);
  d.lordosis_deg = roundTo(rng.normal(50.0, 10.0), 0.1);
  d.breathing_amplitude_mm = roundTo(rng.logNormal(4.0, 0.40), 0.1);
  d.breathing_rate_hz = roundTo(rng.normal(0.27, 0.05), 0.01);
  return d;
}

std::string patientYaml(const PatientDraw& d, const std::string& name, const std::string& comment) {
  std::string y;
  char line[160];
  const auto add = [&](const char* fmt, auto... v) {
    std::snprintf(line, sizeof line, fmt, v...);
    y += line;
  };
  if (!comment.empty()) y += "# " + comment + "\n";
  add("# %s, %s\n", d.group.c_str(), d.sex.c_str());
  add("name: %s\n", name.c_str());
  add("height_m: %.2f\n", d.height_m);
  add("bmi: %.1f\n", d.bmi);
  add("fat_thickness_mm: %.1f\n", d.fat_thickness_mm);
  add("tissue_stiffness_N_per_mm: %.2f\n", d.tissue_stiffness_N_per_mm);
  y += "spine:\n";
  add("  curve: %s\n", sim::curveTypeName(d.curve));
  add("  cobb_deg: %.1f\n", d.cobb_deg);
  add("  apex_level: %s\n", sim::levelName(d.apex_level));
  add("  side: %s\n", sim::sideName(d.side));
  if (d.curve == sim::CurveType::Double) {
    add("  secondary_cobb_deg: %.1f\n", d.secondary_cobb_deg);
    add("  secondary_apex_level: %s\n", sim::levelName(d.secondary_apex_level));
  }
  add("  kyphosis_deg: %.1f\n", d.kyphosis_deg);
  add("  lordosis_deg: %.1f\n", d.lordosis_deg);
  add("  axial_rotation_deg: %.1f\n", d.axial_rotation_deg);
  y += "breathing:\n";
  add("  amplitude_mm: %.1f\n", d.breathing_amplitude_mm);
  add("  rate_hz: %.2f\n", d.breathing_rate_hz);
  return y;
}

nlohmann::json drawJson(const PatientDraw& d) {
  nlohmann::json spine = {{"curve", sim::curveTypeName(d.curve)},
                          {"cobb_deg", d.cobb_deg},
                          {"apex_level", sim::levelName(d.apex_level)},
                          {"side", sim::sideName(d.side)},
                          {"kyphosis_deg", d.kyphosis_deg},
                          {"lordosis_deg", d.lordosis_deg},
                          {"axial_rotation_deg", d.axial_rotation_deg}};
  if (d.curve == sim::CurveType::Double) {
    spine["secondary_cobb_deg"] = d.secondary_cobb_deg;
    spine["secondary_apex_level"] = sim::levelName(d.secondary_apex_level);
  }
  return {{"group", d.group},
          {"sex", d.sex},
          {"height_m", d.height_m},
          {"bmi", d.bmi},
          {"fat_thickness_mm", d.fat_thickness_mm},
          {"tissue_stiffness_N_per_mm", d.tissue_stiffness_N_per_mm},
          {"spine", spine},
          {"breathing", {{"amplitude_mm", d.breathing_amplitude_mm}, {"rate_hz", d.breathing_rate_hz}}}};
}

namespace {

/// "SOURCE:LINE: KEY: reason" -> KEY (the message itself when it has no such shape).
std::string rejectedKey(const std::string& message, const std::string& source) {
  std::string rest = message.rfind(source + ":", 0) == 0 ? message.substr(source.size() + 1) : message;
  std::size_t i = 0;
  while (i < rest.size() && std::isdigit(static_cast<unsigned char>(rest[i]))) ++i;
  if (i > 0 && i < rest.size() && rest[i] == ':') rest = rest.substr(i + 1);
  while (!rest.empty() && rest.front() == ' ') rest.erase(0, 1);
  const std::size_t colon = rest.find(':');
  return colon == std::string::npos ? rest : rest.substr(0, colon);
}

std::string patientName(int index) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "patient-%04d", index);
  return buf;
}

}  // namespace

std::map<std::string, int> Population::rejectionsByKey() const {
  std::map<std::string, int> out;
  for (const Rejection& r : rejections) ++out[r.key];
  return out;
}

Population drawPopulation(int n, std::uint64_t seed, int max_attempts) {
  if (n < 1) throw std::invalid_argument("population size must be at least 1");
  Population pop;
  pop.seed = seed;
  for (int i = 1; i <= n; ++i) {
    const std::string name = patientName(i);
    const std::string source = name + ".yaml";
    for (int attempt = 0;; ++attempt) {
      if (attempt >= max_attempts)
        throw std::runtime_error(name + ": every one of " + std::to_string(max_attempts) + " draws was rejected");
      DrawStream rng(seed, static_cast<std::uint64_t>(i), static_cast<std::uint64_t>(attempt));
      Patient p{name, "", drawPatient(rng), attempt + 1};
      p.yaml = patientYaml(p.draw, name,
                           "sonospine population, seed " + std::to_string(seed) + ", patient " + std::to_string(i));
      try {
        (void)sim::parseSubject(p.yaml, source);
      } catch (const sim::SubjectError& e) {
        pop.rejections.push_back({i, attempt, rejectedKey(e.what(), source), e.what()});
        continue;
      }
      pop.patients.push_back(std::move(p));
      break;
    }
  }
  return pop;
}

nlohmann::json populationJson(const Population& p) {
  nlohmann::json patients = nlohmann::json::array();
  for (const Patient& pt : p.patients) {
    nlohmann::json j = drawJson(pt.draw);
    j["name"] = pt.name;
    j["file"] = pt.name + ".yaml";
    j["draws"] = pt.attempts;
    patients.push_back(j);
  }
  nlohmann::json draws = nlohmann::json::array();
  for (const Rejection& r : p.rejections)
    draws.push_back({{"patient", r.patient}, {"attempt", r.attempt}, {"key", r.key}, {"message", r.message}});
  nlohmann::json by_key = nlohmann::json::object();
  for (const auto& [k, c] : p.rejectionsByKey()) by_key[k] = c;
  return {{"seed", p.seed},
          {"n", p.patients.size()},
          {"distributions", "docs/subjects.md, section Populations"},
          {"patients", patients},
          {"rejected", {{"total", p.rejections.size()}, {"by_key", by_key}, {"draws", draws}}}};
}

void writePopulation(const Population& p, const std::filesystem::path& dir) {
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec) throw std::runtime_error(dir.string() + ": cannot create folder (" + ec.message() + ")");
  // Unchanged files are left alone: a trial that plans again (resume, --collect)
  // does not touch the subject files its running scans read.
  for (const Patient& pt : p.patients) io::writeFileIfChanged(dir / (pt.name + ".yaml"), pt.yaml);
  io::writeFileIfChanged(dir / "population.json", populationJson(p).dump(2) + "\n");
}

}  // namespace sonospine::trial
