#include "sonospine/sim/ground_truth.hpp"

#include <Eigen/Geometry>

#include "sonospine/sim/world.hpp"

namespace sonospine::sim {

namespace {
nlohmann::json vec(const Eigen::Vector3d& v) { return {v.x(), v.y(), v.z()}; }
}  // namespace

nlohmann::json subjectJson(const Subject& s) {
  nlohmann::json j;
  j["name"] = s.name;
  j["source"] = s.source;
  j["height_m"] = s.height_m;
  j["bmi"] = s.bmi;
  j["fat_thickness_mm"] = s.fat_thickness_mm;
  j["fat_thickness_from_bmi"] = s.fat_from_bmi;
  j["tissue_stiffness_N_per_mm"] = {{"base", s.tissue.stiffness_N_per_mm}, {"bone_gain", s.tissue.bone_gain}};
  j["tissue_stiffness_from_bmi"] = s.stiffness_from_bmi;
  j["tissue_damping_s"] = s.tissue.damping_s;
  j["phantom"] = s.phantom;
  const SpineShape& sp = s.spine;
  j["spine"] = {{"curve", curveTypeName(sp.curve)},
                {"cobb_deg", sp.cobb_deg},
                {"apex_level", levelName(sp.apex_level)},
                {"side", sideName(sp.side)},
                {"kyphosis_deg", sp.kyphosis_deg},
                {"lordosis_deg", sp.lordosis_deg},
                {"axial_rotation_deg", sp.axial_rotation_deg}};
  if (sp.curve == CurveType::Double) {
    j["spine"]["secondary_cobb_deg"] = sp.secondary_cobb_deg;
    j["spine"]["secondary_apex_level"] = levelName(sp.secondary_apex_level);
  }
  j["breathing"] = {{"amplitude_mm", s.breathing.amplitude_mm}, {"rate_hz", s.breathing.rate_hz}};
  return j;
}

nlohmann::json groundTruthJson(const Anatomy& a, double spacing) {
  nlohmann::json j;
  j["subject"] = subjectJson(a.subject());
  j["world"] = {{"frame", "robot base I = world; z up; patient prone, spine along +y (head at +y), patient's right at +x"},
                {"midline_x_m", kMidlineX_m},
                {"spine_centre_y_m", kSpineCentreY_m},
                {"skin_top_z_m", kSkinTopZ_m},
                {"table_z_m", a.tableHeight_m()}};
  nlohmann::json verts = nlohmann::json::array();
  for (const Vertebra& v : a.vertebrae()) {
    const Eigen::Quaterniond q(v.R);
    nlohmann::json R = nlohmann::json::array();
    for (int r = 0; r < 3; ++r) R.push_back({v.R(r, 0), v.R(r, 1), v.R(r, 2)});
    verts.push_back({{"level", levelName(v.level)},
                     {"centre_m", vec(v.centre)},
                     {"rotation", R},
                     {"quaternion_wxyz", {q.w(), q.x(), q.y(), q.z()}},
                     {"spinous_tip_m", vec(v.spinous_tip)},
                     {"skin_above_tip_m", vec(v.skin_above_tip)},
                     {"coronal_tilt_deg", v.coronal_tilt_deg},
                     {"sagittal_tilt_deg", v.sagittal_tilt_deg},
                     {"axial_rotation_deg", v.axial_rotation_deg},
                     {"segment_length_m", v.segment_length_m}});
  }
  j["vertebrae"] = verts;
  nlohmann::json line = nlohmann::json::array();
  for (const auto& p : a.centreline(spacing)) line.push_back(vec(p));
  j["centreline_m"] = line;
  nlohmann::json curves = nlohmann::json::array();
  for (const CobbCurve& c : a.coronalCurves()) {
    curves.push_back({{"upper_end", levelName(c.upper_end)},
                      {"lower_end", levelName(c.lower_end)},
                      {"apex", levelName(c.apex)},
                      {"cobb_deg", c.cobb_deg},
                      {"convexity", c.convex_right ? "right" : "left"}});
  }
  j["curves"] = curves;
  j["cobb_deg"] = a.trueCobb_deg();
  if (a.subject().spine.curve == CurveType::Double) j["secondary_cobb_deg"] = a.trueSecondaryCobb_deg();
  j["kyphosis_T4_T12_deg"] = a.measuredKyphosis_deg();
  j["lordosis_L1_S1_deg"] = a.measuredLordosis_deg();
  return j;
}

}  // namespace sonospine::sim
