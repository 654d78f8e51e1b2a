#pragma once
// Random virtual patients for in-silico trials (`sonospine population`).
// Each patient's parameters are drawn from distributions of the people who
// are scanned for scoliosis (docs/subjects.md "Populations": the numbers and
// where they come from), written as a subject YAML file and checked by the
// subject schema (sim::parseSubject); a draw the schema rejects is drawn
// again and the rejection counted with its reason.
//
// Deterministic for a seed, and patient i depends only on (seed, i): the
// first 20 patients of a population of 30 are the population of 20.
#include <cstdint>
#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "sonospine/sim/subject.hpp"

namespace sonospine::trial {

/// The drawn values of one patient, in the units of the subject schema.
struct PatientDraw {
  std::string group;   ///< "adolescent" or "adult"
  std::string sex;     ///< "female" or "male"
  double height_m = 0.0;
  double bmi = 0.0;
  double fat_thickness_mm = 0.0;
  double tissue_stiffness_N_per_mm = 0.0;
  sim::CurveType curve = sim::CurveType::Thoracic;
  double cobb_deg = 0.0;
  int apex_level = 7;
  sim::Side side = sim::Side::Right;
  double secondary_cobb_deg = 0.0;
  int secondary_apex_level = 13;
  double kyphosis_deg = 0.0;
  double lordosis_deg = 0.0;
  double axial_rotation_deg = 0.0;
  double breathing_amplitude_mm = 0.0;
  double breathing_rate_hz = 0.0;
};

/// Counter-based random numbers: the k-th number of stream (seed, patient,
/// attempt) is a pure function of the four, so draws do not depend on the
/// standard library's distributions or on the order of calls elsewhere.
class DrawStream {
 public:
  DrawStream(std::uint64_t seed, std::uint64_t patient, std::uint64_t attempt);
  double uniform();                         ///< [0, 1)
  double uniform(double lo, double hi);     ///< [lo, hi)
  double normal(double mean, double sd);    ///< Box-Muller
  double logNormal(double median, double sigma);
  /// Index i with probability weights[i] / sum(weights).
  int categorical(const std::vector<double>& weights);

 private:
  std::uint64_t key_;
  std::uint64_t counter_ = 0;
};

/// One draw from the population distributions (docs/subjects.md "Populations").
PatientDraw drawPatient(DrawStream& rng);

/// The subject YAML of a draw (schema keys only, plus a comment header).
std::string patientYaml(const PatientDraw& d, const std::string& name, const std::string& comment);
/// The drawn values as JSON (schema key names, plus group and sex).
nlohmann::json drawJson(const PatientDraw& d);

struct Rejection {
  int patient = 0;   ///< 1-based index of the patient being drawn
  int attempt = 0;   ///< 0-based draw number for that patient
  std::string key;   ///< schema key the subject parser named
  std::string message;
};

struct Patient {
  std::string name;  ///< patient-0001 ...
  std::string yaml;
  PatientDraw draw;
  int attempts = 1;  ///< draws it took (1: accepted at once)
};

struct Population {
  std::uint64_t seed = 0;
  std::vector<Patient> patients;
  std::vector<Rejection> rejections;
  /// Rejections per schema key.
  std::map<std::string, int> rejectionsByKey() const;
};

/// Draws n patients (n >= 1). Throws std::runtime_error when a patient is
/// still rejected after `max_attempts` draws (a broken distribution, not bad luck).
Population drawPopulation(int n, std::uint64_t seed, int max_attempts = 100);

/// population.json: seed, n, the distributions' summary, every patient's
/// drawn values and file, and the rejected draws with their reasons.
nlohmann::json populationJson(const Population& p);

/// Writes DIR/patient-0001.yaml ... and DIR/population.json (creates DIR).
/// Throws std::runtime_error naming the file that cannot be written.
void writePopulation(const Population& p, const std::filesystem::path& dir);

}  // namespace sonospine::trial
