#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>

#include "sonospine/sim/subject.hpp"

using namespace sonospine::sim;

namespace {

/// The message of the SubjectError thrown by parsing `text`, or "" if it parses.
std::string errorOf(const std::string& text, const std::string& source = "bad.yaml") {
  try {
    parseSubject(text, source);
  } catch (const SubjectError& e) {
    return e.what();
  }
  return "";
}

const char* kFull = R"(name: full
height_m: 1.75
bmi: 23.0
fat_thickness_mm: 12
tissue_stiffness_N_per_mm:
  base: 1.2
  bone_gain: 0.8
tissue_damping_s: 0.02
phantom: false
spine:
  curve: double
  cobb_deg: 30
  apex_level: T7
  side: left
  secondary_cobb_deg: 20
  secondary_apex_level: L3
  kyphosis_deg: 33
  lordosis_deg: 44
  axial_rotation_deg: 9
breathing:
  amplitude_mm: 5
  rate_hz: 0.3
)";

}  // namespace

TEST(Subject, ParsesEveryField) {
  const Subject s = parseSubject(kFull, "full.yaml");
  EXPECT_EQ(s.name, "full");
  EXPECT_DOUBLE_EQ(s.height_m, 1.75);
  EXPECT_DOUBLE_EQ(s.bmi, 23.0);
  EXPECT_DOUBLE_EQ(s.fat_thickness_mm, 12.0);
  EXPECT_FALSE(s.fat_from_bmi);
  EXPECT_DOUBLE_EQ(s.tissue.stiffness_N_per_mm, 1.2);
  EXPECT_DOUBLE_EQ(s.tissue.bone_gain, 0.8);
  EXPECT_DOUBLE_EQ(s.tissue.damping_s, 0.02);
  EXPECT_EQ(s.spine.curve, CurveType::Double);
  EXPECT_DOUBLE_EQ(s.spine.cobb_deg, 30.0);
  EXPECT_EQ(s.spine.apex_level, levelIndex("T7"));
  EXPECT_EQ(s.spine.side, Side::Left);
  EXPECT_DOUBLE_EQ(s.spine.secondary_cobb_deg, 20.0);
  EXPECT_EQ(s.spine.secondary_apex_level, levelIndex("L3"));
  EXPECT_DOUBLE_EQ(s.spine.kyphosis_deg, 33.0);
  EXPECT_DOUBLE_EQ(s.spine.lordosis_deg, 44.0);
  EXPECT_DOUBLE_EQ(s.spine.axial_rotation_deg, 9.0);
  EXPECT_DOUBLE_EQ(s.breathing.amplitude_mm, 5.0);
  EXPECT_DOUBLE_EQ(s.breathing.rate_hz, 0.3);
}

TEST(Subject, DocumentedDefaults) {
  const Subject s = parseSubject("", "empty.yaml");
  EXPECT_EQ(s.name, "empty");
  EXPECT_DOUBLE_EQ(s.height_m, 1.70);
  EXPECT_DOUBLE_EQ(s.bmi, 22.0);
  EXPECT_DOUBLE_EQ(s.fat_thickness_mm, fatThicknessFromBmi_mm(22.0));
  EXPECT_NEAR(s.fat_thickness_mm, 9.6, 1e-12);  // 4 + 1.4 (22 - 18)
  EXPECT_DOUBLE_EQ(s.tissue.stiffness_N_per_mm, stiffnessFromFat_N_per_mm(9.6));
  EXPECT_DOUBLE_EQ(s.tissue.bone_gain, 1.0);
  EXPECT_DOUBLE_EQ(s.tissue.damping_s, 0.01);
  EXPECT_FALSE(s.phantom);
  EXPECT_EQ(s.spine.curve, CurveType::Thoracic);
  EXPECT_DOUBLE_EQ(s.spine.cobb_deg, 0.0);
  EXPECT_EQ(s.spine.apex_level, levelIndex("T8"));
  EXPECT_DOUBLE_EQ(s.breathing.amplitude_mm, 4.0);
  EXPECT_DOUBLE_EQ(s.breathing.rate_hz, 0.25);

  const Subject d = parseSubject("spine: {curve: double, cobb_deg: 40}", "d.yaml");
  EXPECT_DOUBLE_EQ(d.spine.secondary_cobb_deg, 32.0);  // 0.8 of the primary
  EXPECT_EQ(d.spine.secondary_apex_level, levelIndex("L2"));
  EXPECT_DOUBLE_EQ(d.spine.axial_rotation_deg, 12.0);  // 0.3 of the Cobb angle
  const Subject l = parseSubject("spine: {curve: lumbar}", "l.yaml");
  EXPECT_EQ(l.spine.apex_level, levelIndex("L2"));
  EXPECT_EQ(l.spine.side, Side::Left);
  const Subject p = parseSubject("phantom: true", "p.yaml");
  EXPECT_DOUBLE_EQ(p.breathing.amplitude_mm, 0.0);
}

TEST(Subject, FatAndStiffnessFromBmi) {
  EXPECT_NEAR(fatThicknessFromBmi_mm(18.0), 4.0, 1e-12);
  EXPECT_NEAR(fatThicknessFromBmi_mm(30.0), 20.8, 1e-12);
  EXPECT_DOUBLE_EQ(fatThicknessFromBmi_mm(15.0), 3.0);   // clamped
  EXPECT_DOUBLE_EQ(fatThicknessFromBmi_mm(45.0), 41.8);
  EXPECT_NEAR(stiffnessFromFat_N_per_mm(10.0), 1.5, 1e-12);
  EXPECT_GT(stiffnessFromFat_N_per_mm(5.0), stiffnessFromFat_N_per_mm(20.0));
  EXPECT_DOUBLE_EQ(stiffnessFromFat_N_per_mm(50.0), 0.67082039324993692);
  // A subject with a given stiffness does not take it from the BMI.
  const Subject s = parseSubject("bmi: 35\ntissue_stiffness_N_per_mm: 2.5", "s.yaml");
  EXPECT_DOUBLE_EQ(s.tissue.stiffness_N_per_mm, 2.5);
  EXPECT_NEAR(s.fat_thickness_mm, 27.8, 1e-12);
}

TEST(Subject, LeavingOutAnyFieldStillParses) {
  // Drop each key of the full file in turn (with its nested block); the
  // result parses with the documented default in its place.
  std::vector<std::string> lines;
  std::istringstream in(kFull);
  for (std::string l; std::getline(in, l);) lines.push_back(l);
  auto indent = [](const std::string& l) { return l.find_first_not_of(' '); };
  for (size_t skip = 0; skip < lines.size(); ++skip) {
    std::string text;
    for (size_t i = 0; i < lines.size(); ++i) {
      const bool nested = i > skip && [&] {
        for (size_t k = skip + 1; k <= i; ++k) if (indent(lines[k]) <= indent(lines[skip])) return false;
        return true;
      }();
      if (i != skip && !nested) text += lines[i] + "\n";
    }
    if (lines[skip] == "  curve: double") {
      // Without the curve type the spine is thoracic, where secondary keys do not apply.
      EXPECT_NE(errorOf(text).find("only allowed with curve: double"), std::string::npos);
      continue;
    }
    Subject s;
    ASSERT_NO_THROW(s = parseSubject(text, "partial.yaml")) << "without line: " << lines[skip];
    EXPECT_GT(s.fat_thickness_mm, 0.0);
    EXPECT_GT(s.tissue.stiffness_N_per_mm, 0.0);
  }
  // Keys present with no value are left out too.
  const Subject s = parseSubject("height_m:\nspine:\n  cobb_deg:\nbreathing:\n", "nulls.yaml");
  EXPECT_DOUBLE_EQ(s.height_m, 1.70);
  EXPECT_DOUBLE_EQ(s.spine.cobb_deg, 0.0);
}

TEST(Subject, UnknownKeysAreRejectedWithLine) {
  const std::string e = errorOf("name: x\nheight_m: 1.7\nheigth_m: 1.8\n");
  EXPECT_NE(e.find("bad.yaml:3:"), std::string::npos) << e;
  EXPECT_NE(e.find("heigth_m"), std::string::npos) << e;
  EXPECT_NE(e.find("unknown key"), std::string::npos) << e;
  EXPECT_NE(e.find("height_m"), std::string::npos) << e;  // the allowed keys are listed
  const std::string n = errorOf("spine:\n  cobb_deg: 10\n  cob_deg: 3\n");
  EXPECT_NE(n.find("bad.yaml:3: spine.cob_deg: unknown key"), std::string::npos) << n;
  const std::string b = errorOf("breathing:\n  amplitude: 3\n");
  EXPECT_NE(b.find("bad.yaml:2: breathing.amplitude: unknown key"), std::string::npos) << b;
}

TEST(Subject, WrongTypesAreRejectedWithRange) {
  const std::string e = errorOf("height_m: tall\n");
  EXPECT_NE(e.find("bad.yaml:1: height_m: 'tall' is not a number (allowed 1.4 .. 2.1 m)"), std::string::npos) << e;
  const std::string l = errorOf("bmi: [1, 2]\n");
  EXPECT_NE(l.find("bad.yaml:1: bmi: expected a number (allowed 15 .. 45 kg/m^2)"), std::string::npos) << l;
  const std::string p = errorOf("phantom: maybe\n");
  EXPECT_NE(p.find("bad.yaml:1: phantom: 'maybe' is not a boolean"), std::string::npos) << p;
  const std::string s = errorOf("spine: 3\n");
  EXPECT_NE(s.find("bad.yaml:1: spine: expected a mapping"), std::string::npos) << s;
  const std::string c = errorOf("spine:\n  curve: kyphotic\n");
  EXPECT_NE(c.find("bad.yaml:2: spine.curve: 'kyphotic' is not allowed (allowed thoracic, lumbar, double)"),
            std::string::npos)
      << c;
  const std::string a = errorOf("spine:\n  apex_level: X9\n");
  EXPECT_NE(a.find("bad.yaml:2: spine.apex_level: 'X9' is not a vertebral level (allowed T3 .. T12)"),
            std::string::npos)
      << a;
}

TEST(Subject, OutOfRangeValuesAreRejectedWithRange) {
  struct Case {
    std::string text, expect;
  };
  const std::vector<Case> cases = {
      {"height_m: 2.5", "bad.yaml:1: height_m: 2.5 is out of range (allowed 1.4 .. 2.1 m)"},
      {"bmi: 9", "bad.yaml:1: bmi: 9 is out of range (allowed 15 .. 45 kg/m^2)"},
      {"fat_thickness_mm: 0.5", "fat_thickness_mm: 0.5 is out of range (allowed 2 .. 50 mm)"},
      {"tissue_stiffness_N_per_mm: 0", "tissue_stiffness_N_per_mm: 0 is out of range (allowed 0.2 .. 20 N/mm)"},
      {"tissue_stiffness_N_per_mm: {bone_gain: 9}", "tissue_stiffness_N_per_mm.bone_gain: 9 is out of range (allowed 0 .. 5)"},
      {"spine:\n  cobb_deg: -3", "bad.yaml:2: spine.cobb_deg: -3 is out of range (allowed 0 .. 80 deg)"},
      {"spine:\n  cobb_deg: .nan", "spine.cobb_deg: '.nan' is not a finite number"},
      {"spine:\n  apex_level: L3", "spine.apex_level: L3 is out of range (allowed T3 .. T12)"},
      {"spine:\n  curve: lumbar\n  apex_level: T8", "bad.yaml:3: spine.apex_level: T8 is out of range (allowed L1 .. L4)"},
      {"spine:\n  apex_level: T3\n  curve: double", "bad.yaml:2: spine.apex_level: T3 is out of range (allowed T5 .. T10)"},
      {"spine:\n  secondary_cobb_deg: 10", "bad.yaml:2: spine.secondary_cobb_deg: only allowed with curve: double"},
      {"spine:\n  curve: double\n  secondary_apex_level: T12",
       "spine.secondary_apex_level: T12 is out of range (allowed L1 .. L4)"},
      {"spine:\n  axial_rotation_deg: 60", "spine.axial_rotation_deg: 60 is out of range (allowed 0 .. 45 deg)"},
      {"breathing:\n  rate_hz: 3", "bad.yaml:2: breathing.rate_hz: 3 is out of range (allowed 0.05 .. 1 Hz)"},
      {"phantom: true\nbreathing:\n  amplitude_mm: 3", "bad.yaml:3: breathing.amplitude_mm: a phantom does not breathe"},
      {"name: a\nname: b", "bad.yaml:2: name: repeated key"},
  };
  for (const Case& c : cases) {
    const std::string e = errorOf(c.text);
    EXPECT_NE(e.find(c.expect), std::string::npos) << "input:\n" << c.text << "\nmessage: " << e;
  }
}

TEST(Subject, SyntaxErrorsAndMissingFiles) {
  const std::string e = errorOf("name: x\nspine: [1, 2\n");
  EXPECT_NE(e.find("bad.yaml:"), std::string::npos) << e;
  EXPECT_NE(e.find("YAML syntax error"), std::string::npos) << e;
  EXPECT_NE(errorOf("- 1\n- 2\n").find("expected a mapping"), std::string::npos);
  try {
    loadSubject("/nonexistent/dir/s.yaml");
    FAIL() << "no exception";
  } catch (const SubjectError& err) {
    EXPECT_NE(std::string(err.what()).find("/nonexistent/dir/s.yaml: cannot open"), std::string::npos);
  }
}

TEST(Subject, ErrorsNameTheFile) {
  const auto dir = std::filesystem::temp_directory_path() / "sonospine_test_subject";
  std::filesystem::create_directories(dir);
  const auto file = dir / "typo.yaml";
  std::ofstream(file) << "name: t\nspine:\n  curve: thoracic\n  cobb_deg: 100\n";
  try {
    loadSubject(file);
    FAIL() << "no exception";
  } catch (const SubjectError& err) {
    EXPECT_EQ(std::string(err.what()),
              file.string() + ":4: spine.cobb_deg: 100 is out of range (allowed 0 .. 80 deg)");
  }
  std::filesystem::remove_all(dir);
}

TEST(Subject, BuiltinSubjects) {
  const auto names = builtinSubjectNames();
  const std::vector<std::string> expect = {"phantom", "subject-1", "subject-2", "subject-3",
                                           "subject-4", "subject-5", "subject-6"};
  EXPECT_EQ(names, expect);
  std::set<CurveType> curves;
  std::set<double> heights, bmis, stiffness;
  for (const auto& n : names) {
    const Subject s = builtinSubject(n);
    EXPECT_EQ(s.name, n);
    curves.insert(s.spine.curve);
    heights.insert(s.height_m);
    bmis.insert(s.bmi);
    stiffness.insert(s.tissue.stiffness_N_per_mm);
    if (n == "phantom") {
      EXPECT_TRUE(s.phantom);
      EXPECT_DOUBLE_EQ(s.breathing.amplitude_mm, 0.0);
      EXPECT_GE(s.tissue.stiffness_N_per_mm, 3.0);
    } else {
      EXPECT_FALSE(s.phantom);
      EXPECT_GT(s.breathing.amplitude_mm, 0.0);
      EXPECT_GT(s.spine.cobb_deg, 0.0);
    }
  }
  EXPECT_EQ(curves.size(), 3u);  // thoracic, lumbar and double curves
  EXPECT_GE(heights.size(), 5u);
  EXPECT_GE(bmis.size(), 5u);
  EXPECT_GE(stiffness.size(), 5u);
  try {
    builtinSubject("subject-9");
    FAIL() << "no exception";
  } catch (const SubjectError& e) {
    EXPECT_NE(std::string(e.what()).find("unknown subject 'subject-9'"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("subject-6"), std::string::npos);
  }
}

TEST(Subject, LevelNames) {
  EXPECT_EQ(levelIndex("T1"), 0);
  EXPECT_EQ(levelIndex("t12"), 11);
  EXPECT_EQ(levelIndex("L5"), 16);
  EXPECT_EQ(levelIndex("S1"), 17);
  EXPECT_EQ(levelIndex("C7"), -1);
  for (int i = 0; i < kNumLevels; ++i) EXPECT_EQ(levelIndex(levelName(i)), i);
}
