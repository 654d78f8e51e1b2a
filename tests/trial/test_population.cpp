// Populations: deterministic, prefix-stable, schema-valid, distributed as documented.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>

#include "sonospine/sim/subject.hpp"
#include "sonospine/trial/population.hpp"

namespace sonospine::trial {
namespace {

TEST(DrawStream, IsAPureFunctionOfItsKey) {
  DrawStream a(7, 3, 0), b(7, 3, 0), c(7, 3, 1), d(8, 3, 0);
  for (int i = 0; i < 100; ++i) {
    const double x = a.uniform();
    EXPECT_EQ(x, b.uniform());
    EXPECT_GE(x, 0.0);
    EXPECT_LT(x, 1.0);
    EXPECT_NE(x, c.uniform());
    EXPECT_NE(x, d.uniform());
  }
}

TEST(DrawStream, MomentsMatchTheDistributions) {
  DrawStream r(1, 1, 0);
  constexpr int kN = 200000;
  double su = 0, sn = 0, sn2 = 0, slog = 0;
  std::vector<int> cat(3, 0);
  for (int i = 0; i < kN; ++i) {
    su += r.uniform(2.0, 4.0);
    const double z = r.normal(1.5, 0.5);
    sn += z;
    sn2 += z * z;
    slog += std::log(r.logNormal(20.0, 0.2));
    ++cat[static_cast<std::size_t>(r.categorical({0.5, 0.3, 0.2}))];
  }
  EXPECT_NEAR(su / kN, 3.0, 0.01);
  const double mean = sn / kN;
  EXPECT_NEAR(mean, 1.5, 0.01);
  EXPECT_NEAR(std::sqrt(sn2 / kN - mean * mean), 0.5, 0.01);
  EXPECT_NEAR(slog / kN, std::log(20.0), 0.005);  // the median of a log-normal is exp(mean of its log)
  EXPECT_NEAR(cat[0] / double(kN), 0.5, 0.01);
  EXPECT_NEAR(cat[1] / double(kN), 0.3, 0.01);
  EXPECT_NEAR(cat[2] / double(kN), 0.2, 0.01);
}

TEST(Population, SameSeedSamePatientsAndPrefixStable) {
  const Population a = drawPopulation(30, 5), b = drawPopulation(30, 5), small = drawPopulation(20, 5),
                   other = drawPopulation(30, 6);
  ASSERT_EQ(a.patients.size(), 30u);
  int differing = 0;
  for (std::size_t i = 0; i < 30; ++i) {
    EXPECT_EQ(a.patients[i].yaml, b.patients[i].yaml);
    if (i < 20) {
      EXPECT_EQ(a.patients[i].yaml, small.patients[i].yaml) << "patient " << i + 1;
    }
    differing += a.patients[i].yaml != other.patients[i].yaml;
  }
  EXPECT_EQ(differing, 30);
  EXPECT_EQ(a.patients[0].name, "patient-0001");
  EXPECT_EQ(a.patients[29].name, "patient-0030");
}

TEST(Population, EveryPatientFollowsTheSubjectSchemaAndKeepsItsDraw) {
  const Population p = drawPopulation(200, 11);
  for (const Patient& pt : p.patients) {
    const sim::Subject s = sim::parseSubject(pt.yaml, pt.name + ".yaml");
    EXPECT_NEAR(s.height_m, pt.draw.height_m, 0.006) << pt.name;
    EXPECT_NEAR(s.bmi, pt.draw.bmi, 0.06) << pt.name;
    EXPECT_NEAR(s.spine.cobb_deg, pt.draw.cobb_deg, 0.6) << pt.name;
    EXPECT_EQ(s.spine.curve, pt.draw.curve) << pt.name;
    EXPECT_GE(s.spine.cobb_deg, 0.0);
    EXPECT_LE(s.spine.cobb_deg, 80.0);
  }
}

TEST(Population, RejectedDrawsAreRecordedWithTheSchemaReason) {
  const Population p = drawPopulation(300, 2);
  int extra_attempts = 0;
  for (const Patient& pt : p.patients) extra_attempts += pt.attempts - 1;
  EXPECT_EQ(static_cast<int>(p.rejections.size()), extra_attempts);
  // Thin adolescents: a log-normal BMI (median 19.5) falls below the schema's 15 in about 3 % of draws.
  ASSERT_GT(p.rejections.size(), 0u);
  EXPECT_GT(p.rejectionsByKey().count("bmi"), 0u);
  for (const Rejection& r : p.rejections) {
    EXPECT_FALSE(r.key.empty());
    EXPECT_FALSE(r.message.empty());
    EXPECT_GE(r.patient, 1);
  }
  const nlohmann::json j = populationJson(p);
  EXPECT_EQ(j["n"], 300);
  EXPECT_EQ(j["rejected"]["total"].get<std::size_t>(), p.rejections.size());
  EXPECT_EQ(j["patients"].size(), 300u);
}

TEST(Population, FollowsTheDocumentedDistributions) {
  const Population p = drawPopulation(4000, 1);
  std::map<sim::CurveType, int> curves;
  int adolescent = 0, in_10_40 = 0, over_50 = 0, under_10 = 0;
  double kyph = 0;
  for (const Patient& pt : p.patients) {
    ++curves[pt.draw.curve];
    adolescent += pt.draw.group == "adolescent";
    in_10_40 += pt.draw.cobb_deg >= 10 && pt.draw.cobb_deg <= 40;
    over_50 += pt.draw.cobb_deg > 50;
    under_10 += pt.draw.cobb_deg < 10;
    kyph += pt.draw.kyphosis_deg;
  }
  const double n = static_cast<double>(p.patients.size());
  // docs/subjects.md "Populations": curve types 50 / 15 / 35 %, 70 % adolescents,
  // Cobb mostly 10-40 deg with a tail of severe curves, kyphosis about 33 deg.
  EXPECT_NEAR(curves[sim::CurveType::Thoracic] / n, 0.50, 0.03);
  EXPECT_NEAR(curves[sim::CurveType::Lumbar] / n, 0.15, 0.03);
  EXPECT_NEAR(curves[sim::CurveType::Double] / n, 0.35, 0.03);
  EXPECT_NEAR(adolescent / n, 0.70, 0.03);
  EXPECT_GT(in_10_40 / n, 0.6);
  EXPECT_GT(over_50 / n, 0.02);
  EXPECT_LT(over_50 / n, 0.15);
  EXPECT_NEAR(under_10 / n, 0.10, 0.03);
  EXPECT_NEAR(kyph / n, 33.0, 1.0);
}

TEST(Population, WritesItsFilesAndJson) {
  const std::filesystem::path dir = std::filesystem::path(testing::TempDir()) / "population-write";
  std::filesystem::remove_all(dir);
  const Population p = drawPopulation(3, 9);
  writePopulation(p, dir);
  for (const char* f : {"patient-0001.yaml", "patient-0002.yaml", "patient-0003.yaml", "population.json"})
    EXPECT_TRUE(std::filesystem::is_regular_file(dir / f)) << f;
  const sim::Subject s = sim::loadSubject(dir / "patient-0002.yaml");
  EXPECT_NEAR(s.bmi, p.patients[1].draw.bmi, 0.06);
  std::ifstream in(dir / "population.json");
  const nlohmann::json j = nlohmann::json::parse(in);
  EXPECT_EQ(j["seed"], 9);
  EXPECT_EQ(j["patients"][1]["file"], "patient-0002.yaml");
}

}  // namespace
}  // namespace sonospine::trial
