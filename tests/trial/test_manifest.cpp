// Manifests: what they expand to, and one clear line for each kind of mistake.
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>

#include "sonospine/sim/subject.hpp"
#include "sonospine/trial/manifest.hpp"
#include "temp_dir.hpp"
#include "sonospine/trial/trial_plan.hpp"

namespace sonospine::trial {
namespace {

/// The error a manifest gives (empty when it parses).
std::string errorOf(const std::string& yaml, const std::filesystem::path& base = ".") {
  try {
    (void)parseManifest(yaml, "m.yaml", base);
  } catch (const ManifestError& e) {
    return e.what();
  }
  return "";
}

void writeSubject(const std::filesystem::path& file, const std::string& name) {
  std::ofstream(file) << "name: " << name
                      << "\nheight_m: 1.6\nbmi: 21\nspine:\n  curve: thoracic\n  cobb_deg: 25\n  apex_level: T8\n";
}

TEST(Manifest, DefaultsAndLists) {
  const Manifest m = parseManifest("subjects: [subject-1, phantom]\n", "m.yaml", ".");
  ASSERT_EQ(m.subjects.size(), 2u);
  EXPECT_EQ(m.subjects[0].refs.at(0).builtin, "subject-1");
  EXPECT_EQ(m.modes, std::vector<std::string>{"torque"});
  EXPECT_EQ(m.seeds, std::vector<std::int64_t>{1});
  ASSERT_EQ(m.forces_N.size(), 1u);
  EXPECT_FALSE(m.forces_N[0].has_value());
  EXPECT_TRUE(m.faults.empty());

  const Manifest full = parseManifest(
      "subjects: [subject-1]\nmodes: [torque, velocity]\nseeds: [1, 2]\nforces: [auto, 7]\nfaults: [ft-spike@3]\n"
      "scan_args: [--no-images, --sweep-seconds, '3']\n",
      "m.yaml", ".");
  EXPECT_EQ(full.modes.size(), 2u);
  EXPECT_EQ(full.seeds, (std::vector<std::int64_t>{1, 2}));
  EXPECT_EQ(full.forces_N.at(1), 7.0);
  EXPECT_EQ(full.faults, std::vector<std::string>{"ft-spike@3"});
  EXPECT_EQ(full.scan_args, (std::vector<std::string>{"--no-images", "--sweep-seconds", "3"}));
}

TEST(Manifest, GlobsAndFilesRelativeToTheManifest) {
  const auto dir = tempDir("manifest-glob");
  std::filesystem::create_directories(dir / "cases");
  writeSubject(dir / "cases" / "b.yaml", "b");
  writeSubject(dir / "cases" / "a.yaml", "a");
  std::ofstream(dir / "trial.yaml") << "subjects: [cases/*.yaml, cases/a.yaml]\n";
  const Manifest m = loadManifest(dir / "trial.yaml");
  ASSERT_EQ(m.subjects.size(), 2u);
  ASSERT_EQ(m.subjects[0].refs.size(), 2u);
  EXPECT_EQ(m.subjects[0].refs[0].label, "a");  // sorted
  EXPECT_EQ(m.subjects[0].refs[1].label, "b");
  EXPECT_TRUE(m.subjects[0].refs[0].file.is_absolute());
}

TEST(Manifest, EachMistakeIsOneLineNamingFileLineAndKey) {
  const auto dir = tempDir("manifest-errors");
  writeSubject(dir / "bad-bmi.yaml", "x");
  std::ofstream(dir / "bad-bmi.yaml", std::ios::app) << "fat_thickness_mm: -4\n";
  struct Case {
    std::string yaml, needle;
  };
  const std::vector<Case> cases{
      {"subjects: [subject-1]\nmode: [torque]\n", "m.yaml:2: mode: unknown key"},
      {"subjects: []\n", "m.yaml:1: subjects: no subjects"},
      {"modes: [torque]\n", "m.yaml:1: subjects: missing"},
      {"subjects: [nobody.yaml]\n", "m.yaml:1: subjects[0]: nobody.yaml: neither a built-in subject"},
      {"subjects: [cases/*.yaml]\n", "subjects[0]: cases/*.yaml matches no file"},
      {"subjects: [bad-bmi.yaml]\n", "m.yaml:1: subjects[0]: bad subject file:"},
      {"subjects: [subject-1]\nfaults: [ft-spike]\n", "m.yaml:2: faults: 'ft-spike': fault 'ft-spike': expected KIND@T"},
      {"subjects: [subject-1]\nfaults: [warp@3]\n", "m.yaml:2: faults: 'warp@3'"},
      {"subjects: [subject-1]\nforces: [25]\n", "m.yaml:2: forces: 25 is out of range"},
      {"subjects: [subject-1]\nmodes: [position]\n", "m.yaml:2: modes: 'position' is not a mode"},
      {"subjects: [subject-1]\nseeds: [-1]\n", "m.yaml:2: seeds: -1 is out of range"},
      {"subjects: [subject-1]\nscan_args: [--mode, velocity]\n", "m.yaml:2: scan_args: --mode is set by the trial"},
      {"subjects: [{population: {n: 0}}]\n", "subjects[0].population.n: 0 is out of range"},
      {"subjects: [{population: {size: 3}}]\n", "subjects[0].population.size: unknown key"},
      {"subjects: [subject-1\n", "m.yaml:"},
  };
  for (const Case& c : cases) {
    const std::string e = errorOf(c.yaml, dir);
    EXPECT_NE(e.find(c.needle), std::string::npos) << "manifest:\n" << c.yaml << "error: " << e;
    EXPECT_EQ(e.find('\n'), std::string::npos) << e;
  }
}

TEST(TrialPlan, EveryCombinationOnceWithUniqueIds) {
  const auto dir = tempDir("plan");
  const Manifest m = parseManifest(
      "subjects: [subject-1, phantom, subject-1, {population: {n: 3, seed: 4}}]\nmodes: [torque, velocity]\n"
      "seeds: [1, 2, 2]\nforces: [auto, 7.5]\nfaults: [ft-spike@3]\nscan_args: [--no-images]\n",
      "m.yaml", ".");
  const TrialPlan plan = planTrial(m, dir);
  // 5 distinct subjects x 2 modes x 2 forces x 2 distinct seeds x 1 fault.
  ASSERT_EQ(plan.runs.size(), 5u * 2 * 2 * 2);
  std::set<std::string> ids;
  for (const RunSpec& r : plan.runs) EXPECT_TRUE(ids.insert(r.id).second) << r.id;
  EXPECT_EQ(plan.runs.front().id, "subject-1-torque-auto-s1-ft-spike_3");
  EXPECT_TRUE(ids.count("s4-patient-0003-velocity-7.5-s2-ft-spike_3"));
  EXPECT_TRUE(std::filesystem::is_regular_file(dir / "subjects" / "population-n3-s4" / "patient-0003.yaml"));
  EXPECT_TRUE(std::filesystem::is_regular_file(dir / "subjects" / "population-n3-s4" / "population.json"));

  const RunSpec& last = plan.runs.back();
  const auto argv = last.command("/bin/sonospine", plan.runDir(last));
  const std::vector<std::string> want{"/bin/sonospine", "scan", "--subject-file", last.subject.file.string(),
                                      "--mode", "velocity", "--seed", "2", "--force", "7.5", "--fault", "ft-spike@3",
                                      "--no-images", "--out", (plan.out_dir / "runs" / last.id).string()};
  EXPECT_EQ(argv, want);
  // The facts come from the subject file itself.
  const sim::Subject s = sim::loadSubject(last.subject.file);
  EXPECT_EQ(last.facts.bmi, s.bmi);
  EXPECT_EQ(last.facts.cobb_deg, s.spine.cobb_deg);
}

TEST(TrialPlan, ShellQuotingRoundTripsThroughTheShell) {
  const std::vector<std::string> argv{"a", "b c", "it's", "", "$HOME", "x\"y", "tab\there", "*"};
  EXPECT_EQ(shellQuoted({"a", "b c", "it's", ""}), "a 'b c' 'it'\\''s' ''");
  // bash splits the quoted line back into exactly these words.
  const std::filesystem::path out = tempDir("quoting") / "words.txt";
  const std::string cmd = "bash -c " + shellQuoted({"printf '%s\\n' " + shellQuoted(argv) + " > " + shellQuoted({out.string()})});
  ASSERT_EQ(std::system(cmd.c_str()), 0) << cmd;
  std::ifstream in(out);
  std::vector<std::string> words;
  for (std::string w; std::getline(in, w);) words.push_back(w);
  EXPECT_EQ(words, argv);
}

}  // namespace
}  // namespace sonospine::trial
