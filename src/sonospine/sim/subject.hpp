#pragma once
// A virtual subject: immutable data read from a YAML file (schema and defaults:
// docs/subjects.md). Anatomy (anatomy.hpp) turns it into geometry.
#include <filesystem>
#include <stdexcept>
#include <string>
#include <vector>

namespace sonospine::sim {

/// A subject file that cannot be read or does not follow the schema. what() is
/// one line: "FILE:LINE: KEY: reason (allowed ...)".
class SubjectError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

enum class CurveType { Thoracic, Lumbar, Double };
enum class Side { Right, Left };

/// Vertebral levels from T1 (index 0) to L5 (16) and the sacrum S1 (17).
inline constexpr int kNumLevels = 18;
inline constexpr int kNumVertebrae = 17;  ///< T1..L5
/// "T1".."T12", "L1".."L5", "S1".
const char* levelName(int index);
/// Index of a level name (case-insensitive), or -1.
int levelIndex(const std::string& name);

const char* curveTypeName(CurveType c);
const char* sideName(Side s);

struct SpineShape {
  CurveType curve = CurveType::Thoracic;
  double cobb_deg = 0.0;                ///< primary curve (the thoracic one for a double curve)
  int apex_level = 7;                   ///< index of the primary apex (T8)
  Side side = Side::Right;              ///< convexity of the primary curve
  double secondary_cobb_deg = 0.0;      ///< lumbar curve of a double curve, else 0
  int secondary_apex_level = 13;        ///< lumbar apex of a double curve (L2)
  double kyphosis_deg = 35.0;           ///< T4-T12
  double lordosis_deg = 45.0;           ///< L1-S1
  double axial_rotation_deg = 0.0;      ///< apical vertebral rotation of the primary curve
};

struct Tissue {
  double stiffness_N_per_mm = 1.5;  ///< soft tissue between and beside the spinous processes
  double bone_gain = 1.0;           ///< extra stiffness over a spinous-process tip, see stiffness profile
  double damping_s = 0.01;          ///< viscous coefficient c = damping_s * k
};

struct Breathing {
  double amplitude_mm = 0.0;  ///< peak-to-peak rise of the thoracic back
  double rate_hz = 0.25;
};

struct Subject {
  std::string name;
  std::string source;          ///< file it was read from, or "<builtin>"
  double height_m = 1.70;
  double bmi = 22.0;
  double fat_thickness_mm = 0.0;   ///< always set: from the file or from the BMI
  bool fat_from_bmi = true;
  Tissue tissue;
  bool stiffness_from_bmi = true;
  SpineShape spine;
  Breathing breathing;
  bool phantom = false;
};

/// Subcutaneous fat over the spinous processes from the BMI (documented model):
/// fat_mm = clamp(4 + 1.4 (BMI - 18), 3, 50).
double fatThicknessFromBmi_mm(double bmi);
/// Default soft-tissue stiffness from the fat thickness: 1.5 sqrt(10 / fat_mm), clamped to 0.4..3 N/mm.
double stiffnessFromFat_N_per_mm(double fat_mm);

/// Parses a subject from YAML text; `source` names it in error messages.
/// Besides each key's range, the subject must be buildable: a fat layer too
/// thick for the spine's curvature is rejected (with the largest thickness
/// that works) when given, or reduced to it when derived from the BMI.
Subject parseSubject(const std::string& yaml_text, const std::string& source);
/// Reads a subject file; throws SubjectError.
Subject loadSubject(const std::filesystem::path& file);

/// Folder of the built-in subject files (models/subjects).
std::filesystem::path builtinSubjectDir();
/// Names of the built-in subjects: phantom, subject-1 .. subject-6.
std::vector<std::string> builtinSubjectNames();
/// A built-in subject by name; throws SubjectError for an unknown name.
Subject builtinSubject(const std::string& name);

}  // namespace sonospine::sim
