// The scan report (DIR/report.html): the compiled-in template is the built
// one, the embedded data is complete, decimated within bounds and cannot end
// its <script> element, the coronal image is embedded, and a whole-spine
// scan's report stays under 5 MB.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <numbers>
#include <random>

#include "sonospine/math/so3.hpp"
#include "sonospine/scan/scan_report.hpp"
#include "sonospine/sim/ik.hpp"

using namespace sonospine;
using nlohmann::json;

namespace {

std::string readFile(const std::filesystem::path& p) {
  std::ifstream in(p, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

std::size_t count(std::string_view text, std::string_view what) {
  std::size_t n = 0;
  for (std::size_t at = text.find(what); at != std::string_view::npos; at = text.find(what, at + 1)) ++n;
  return n;
}

/// A log of `seconds` at 100 Hz through every phase, with a probe pose that
/// follows a known rotation.
std::vector<scan::LogRow> syntheticLog(double seconds) {
  const scan::Phase order[] = {scan::Phase::Approach, scan::Phase::Tare,    scan::Phase::Descend, scan::Phase::Settle,
                               scan::Phase::Sweep,    scan::Phase::Release, scan::Phase::Retract};
  const double ends[] = {2.0, 2.5, 5.0, 6.0, seconds - 2.5, seconds - 1.5, seconds};
  std::vector<scan::LogRow> log;
  const auto n = static_cast<std::size_t>(std::lround(seconds * 100.0));
  std::mt19937 g(3);
  std::normal_distribution<double> noise(0.0, 0.2);
  for (std::size_t i = 0; i < n; ++i) {
    scan::LogRow r;
    r.t = 0.01 * static_cast<double>(i);
    std::size_t k = 0;
    while (k + 1 < std::size(order) && r.t >= ends[k]) ++k;
    r.phase = order[k];
    r.q = robot::VecN::Zero();
    r.qd = robot::VecN::Zero();
    r.p = Eigen::Vector3d(0.4 + 0.001 * std::sin(r.t), -0.2 + 0.003 * r.t, 0.1);
    r.p_ref = r.p;
    r.rotvec = Eigen::Vector3d(0.01, -0.02, 0.03);
    r.rotvec_ref = r.rotvec;
    r.force_ref_N = r.phase == scan::Phase::Sweep ? 10.0 : 0.0;
    r.force_true_N = r.force_ref_N + noise(g);
    r.force_sensor_N = r.force_true_N + noise(g);
    r.kp_x = 400.0;
    r.kp_y = 300.0 + 10.0 * std::sin(r.t);
    r.kp_rot = 200.0;
    r.confidence = 0.5 + 0.5 * std::sin(r.t);
    r.lateral_offset_mm = 3.0 * std::cos(r.t);
    r.lateral_error_mm = r.phase == scan::Phase::Approach ? std::nan("") : 1.0;
    r.orientation_error_deg = 2.0;
    log.push_back(r);
  }
  return log;
}

json summaryFor(const std::string& subject) {
  return {{"subject", subject},
          {"settings", {{"mode", "torque"}, {"force_N", 10.0}}},
          {"safety", {{"aborted", false}, {"events", json::array({{{"t_s", 12.5}, {"cause", "test"}, {"action", "hold"}}})}}}};
}

/// The JSON between <script id="scan-data" ...> and its </script>.
json embeddedData(const std::string& html) {
  const std::string open = R"(<script id="scan-data" type="application/json">)";
  const std::size_t a = html.find(open);
  EXPECT_NE(a, std::string::npos);
  const std::size_t b = html.find("</script>", a);
  EXPECT_NE(b, std::string::npos);
  return json::parse(html.substr(a + open.size(), b - a - open.size()));
}

}  // namespace

TEST(ScanReport, CompiledTemplateIsTheBuiltOne) {
  const std::string built = readFile(std::filesystem::path(SONOSPINE_SOURCE_DIR) / "report/dist/report_template.html");
  ASSERT_FALSE(built.empty());
  EXPECT_EQ(scan::reportTemplate(), built) << "rebuild report/ (docs/report.md) and the C++";
  EXPECT_EQ(count(built, "/*SONOSPINE_SCAN_DATA*/"), 1u);
  // Self-contained: no external scripts, styles or images.
  EXPECT_EQ(count(built, "<script src"), 0u);
  EXPECT_EQ(count(built, "<link"), 0u);
  for (const char* remote : {"src=\"http", "src='http", "href=\"http", "url(http", "src=\"//", "@import"}) {
    EXPECT_EQ(count(built, remote), 0u) << remote;
  }
  EXPECT_NE(built.find("default-src 'none'"), std::string::npos);
}

TEST(ScanReport, Base64MatchesRfc4648Vectors) {
  EXPECT_EQ(scan::base64Encode(""), "");
  EXPECT_EQ(scan::base64Encode("f"), "Zg==");
  EXPECT_EQ(scan::base64Encode("fo"), "Zm8=");
  EXPECT_EQ(scan::base64Encode("foo"), "Zm9v");
  EXPECT_EQ(scan::base64Encode("foob"), "Zm9vYg==");
  EXPECT_EQ(scan::base64Encode("fooba"), "Zm9vYmE=");
  EXPECT_EQ(scan::base64Encode("foobar"), "Zm9vYmFy");
  EXPECT_EQ(scan::base64Encode(std::string("\xff\xfe\x00", 3)), "//4A");
}

TEST(ScanReport, DataKeepsPhasesAndDecimatesTheSeries) {
  const auto log = syntheticLog(150.0);  // 15000 rows
  const json d = scan::reportData(summaryFor("subject-1"), log);
  EXPECT_EQ(d["format"], "sonospine-report/1");
  EXPECT_EQ(d["summary"]["subject"], "subject-1");
  EXPECT_TRUE(d["coronal"].is_null());

  // Phases from every row, in order, contiguous.
  const json& ph = d["phases"];
  ASSERT_EQ(ph.size(), 7u);
  const char* names[] = {"approach", "tare", "descend", "settle", "sweep", "release", "retract"};
  for (std::size_t i = 0; i < ph.size(); ++i) {
    EXPECT_EQ(ph[i]["name"], names[i]);
    if (i > 0) {
      EXPECT_DOUBLE_EQ(ph[i]["t0_s"].get<double>(), ph[i - 1]["t1_s"].get<double>());
    }
  }
  EXPECT_DOUBLE_EQ(ph[0]["t0_s"].get<double>(), 0.0);
  EXPECT_NEAR(ph[2]["t0_s"].get<double>(), 2.5, 1e-9);
  EXPECT_DOUBLE_EQ(ph[6]["t1_s"].get<double>(), log.back().t);

  // At most 4000 rows, every series of equal length, time increasing, first and last row kept.
  const json& s = d["series"];
  const std::size_t n = s["t"].size();
  EXPECT_LE(n, 4000u);
  EXPECT_GE(n, 3000u);
  EXPECT_EQ(d["decimation"]["plotted_rows"], n);
  EXPECT_EQ(d["decimation"]["log_rows"], log.size());
  for (const char* k : {"force_true_N", "force_sensor_N", "force_ref_N", "x_mm", "y_mm", "z_mm", "x_ref_mm", "y_ref_mm",
                        "z_ref_mm", "ax_deg", "ay_deg", "az_deg", "ax_ref_deg", "ay_ref_deg", "az_ref_deg", "kp_x",
                        "kp_y", "kp_rot", "lateral_offset_mm", "confidence", "lateral_error_mm",
                        "orientation_error_deg"}) {
    ASSERT_TRUE(s.contains(k)) << k;
    EXPECT_EQ(s[k].size(), n) << k;
  }
  for (std::size_t i = 1; i < n; ++i) ASSERT_LT(s["t"][i - 1].get<double>(), s["t"][i].get<double>());
  EXPECT_DOUBLE_EQ(s["t"][0].get<double>(), 0.0);
  EXPECT_NEAR(s["t"][n - 1].get<double>(), log.back().t, 1e-4);
  // Units: mm and the values of the rows.
  EXPECT_NEAR(s["y_mm"][n - 1].get<double>(), log.back().p.y() * 1e3, 1e-3);
  EXPECT_DOUBLE_EQ(s["kp_x"][0].get<double>(), 400.0);
  // Not-a-number (no ground truth) becomes null, the rest stays numbers.
  EXPECT_TRUE(s["lateral_error_mm"][0].is_null());
  EXPECT_DOUBLE_EQ(s["lateral_error_mm"][n - 1].get<double>(), 1.0);

  // A small budget is honoured too, the phase starts still among the rows.
  const json small = scan::reportData(summaryFor("x"), log, {}, scan::ReportOptions{100});
  EXPECT_LE(small["series"]["t"].size(), 100u);
  for (const auto& p : ph) {
    bool found = false;
    for (const auto& t : small["series"]["t"]) found = found || std::abs(t.get<double>() - p["t0_s"].get<double>()) < 1e-6;
    EXPECT_TRUE(found) << p["name"];
  }
}

TEST(ScanReport, OrientationAnglesAreFromTheProbeDownPose) {
  const Eigen::Matrix3d R0 = sim::probeOrientationOnSkin(Eigen::Vector3d::UnitZ());
  auto log = syntheticLog(10.0);
  const double a = 5.0 * std::numbers::pi / 180.0;
  // 5 degrees about the probe-down frame's x_E, then -3 degrees about its y_E (reference).
  for (auto& r : log) {
    r.rotvec = math::logSO3(R0 * math::expSO3(Eigen::Vector3d(a, 0, 0)));
    r.rotvec_ref = math::logSO3(R0 * math::expSO3(Eigen::Vector3d(0, -0.6 * a, 0)));
  }
  const json s = scan::reportData(summaryFor("x"), log)["series"];
  EXPECT_NEAR(s["ax_deg"][5].get<double>(), 5.0, 2e-3);
  EXPECT_NEAR(s["ay_deg"][5].get<double>(), 0.0, 2e-3);
  EXPECT_NEAR(s["az_deg"][5].get<double>(), 0.0, 2e-3);
  EXPECT_NEAR(s["ay_ref_deg"][5].get<double>(), -3.0, 2e-3);
  EXPECT_NEAR(s["ax_ref_deg"][5].get<double>(), 0.0, 2e-3);
}

TEST(ScanReport, EmbeddedDataCannotEndItsScriptElement) {
  const std::string hostile = "</script><script>document.title='x'</script><!-- & >";
  const json d = scan::reportData(summaryFor(hostile), syntheticLog(10.0));
  const std::string html = scan::renderReport(d);
  const std::string tpl(scan::reportTemplate());
  EXPECT_EQ(count(html, "</script"), count(tpl, "</script"));
  EXPECT_EQ(count(html, "<!--"), count(tpl, "<!--"));
  EXPECT_EQ(count(html, "/*SONOSPINE_SCAN_DATA*/"), 0u);
  const json back = embeddedData(html);
  EXPECT_EQ(back["summary"]["subject"], hostile);
  EXPECT_EQ(back, d) << json::diff(back, d).dump().substr(0, 400);
  EXPECT_THROW(scan::renderReport(d, "<html>no marker</html>"), std::runtime_error);
  EXPECT_THROW(scan::renderReport(d, "/*SONOSPINE_SCAN_DATA*/ /*SONOSPINE_SCAN_DATA*/"), std::runtime_error);
}

TEST(ScanReport, WritesTheReportWithTheCoronalImageUnderFiveMegabytes) {
  const auto dir = std::filesystem::path(::testing::TempDir()) / "scan_report_test";
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  // A stand-in for coronal.png of a whole spine (about 0.5 MB); only its bytes matter here.
  std::string png(500000, '\0');
  std::mt19937 g(1);
  for (char& c : png) c = static_cast<char>(g() & 0xff);
  std::ofstream(dir / "coronal.png", std::ios::binary).write(png.data(), static_cast<std::streamsize>(png.size()));
  json summary = summaryFor("subject-3");
  summary["imaging"] = {{"coronal", "coronal.png"}, {"detector", "classical"}};

  const auto log = syntheticLog(200.0);  // longer than a whole-spine sweep at 3 mm/s
  const std::filesystem::path file = scan::writeScanReport(dir, summary, log);
  EXPECT_EQ(file, dir / "report.html");
  const std::string html = readFile(file);
  EXPECT_LT(html.size(), 5u * 1024 * 1024);
  const json d = embeddedData(html);
  EXPECT_EQ(d["coronal"]["file"], "coronal.png");
  EXPECT_EQ(d["coronal"]["png_base64"], scan::base64Encode(png));
  EXPECT_EQ(d["summary"]["imaging"]["detector"], "classical");
  EXPECT_EQ(d["summary"]["safety"]["events"].size(), 1u);

  // A folder that cannot be written: an error, not a silent success.
  EXPECT_THROW(scan::writeScanReport(dir / "missing" / "folder", summary, log), std::runtime_error);
}
