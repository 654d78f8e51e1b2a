// sonospine measure: volume -> coronal projection PNG (with a scale bar) and a
// JSON with its geometry and the spinous-process angle.
#include <cmath>
#include <fstream>
#include <iostream>
#include <memory>
#include <nlohmann/json.hpp>

#include "commands.hpp"
#include "sonospine/imaging/coronal_projector.hpp"
#include "sonospine/imaging/curve_measure.hpp"
#include "sonospine/io/volume_file.hpp"

namespace sonospine::app {

namespace {
nlohmann::json vec(const Eigen::Vector3d& v) { return {v.x(), v.y(), v.z()}; }
}  // namespace

void addMeasureCommand(CLI::App& app, CommandContext& ctx) {
  struct Opts {
    std::string input, png, json, projection = "max";
    std::vector<double> band{5.0, 25.0};
    int depth_axis = 2;
  };
  auto o = std::make_shared<Opts>();
  CLI::App* cmd = app.add_subcommand("measure", "Coronal projection of a volume (PNG + JSON) and the spinous-process angle");
  cmd->add_option("volume", o->input, "Volume (.nrrd, .mha, .mhd)")->required();
  cmd->add_option("--out", o->png, "Coronal image, PNG")->required();
  cmd->add_option("--json", o->json, "Geometry and measurement JSON (default: --out with .json)");
  cmd->add_option("--band", o->band, "Depth band below the skin, mm: START,END")->expected(2)->delimiter(',')->capture_default_str();
  cmd->add_option("--projection", o->projection, "max or mean over the band")
      ->capture_default_str()
      ->check(CLI::IsMember({"max", "mean"}));
  cmd->add_option("--depth-axis", o->depth_axis, "Volume axis along the beam")->capture_default_str()->check(CLI::Range(0, 2));
  cmd->callback([o, &ctx] {
    try {
      if (!(o->band[0] >= 0.0 && o->band[1] >= o->band[0])) {
        std::cerr << "error: --band: expected 0 <= START <= END, got " << o->band[0] << "," << o->band[1] << "\n";
        ctx.exit_code = 2;
        return;
      }
      const imaging::Volume vol = io::readVolume(o->input);
      imaging::CoronalConfig cfg;
      cfg.band_start_mm = o->band[0];
      cfg.band_end_mm = o->band[1];
      cfg.projection = o->projection == "mean" ? imaging::Projection::Mean : imaging::Projection::Max;
      cfg.depth_axis = o->depth_axis;
      const imaging::CoronalImage cor = imaging::projectCoronal(vol, cfg);
      imaging::writeCoronalPng(o->png, cor);
      const imaging::CurveResult curve = imaging::measureCurve(cor);

      nlohmann::json j;
      j["volume"] = o->input;
      j["image"] = o->png;
      j["geometry"] = {{"width_px", cor.image.width},
                       {"height_px", cor.image.height},
                       {"column_spacing_mm", cor.column_spacing_mm},
                       {"row_spacing_mm", cor.row_spacing_mm},
                       {"origin_mm", vec(cor.origin_mm)},
                       {"column_direction", vec(cor.column_direction)},
                       {"row_direction", vec(cor.row_direction)},
                       {"depth_direction", vec(cor.depth_direction)},
                       {"view", "posterior, neck up"},
                       {"note", "pixel (c, r) centre = origin_mm + c*column_spacing_mm*column_direction + "
                                "r*row_spacing_mm*row_direction (tracker frame, mm); the PNG is magnified by an "
                                "integer factor and carries a scale bar"}};
      j["projection"] = {{"mode", o->projection},
                         {"band_below_skin_mm", {cor.band_start_mm, cor.band_end_mm}},
                         {"pixels_with_data", cor.pixels_with_data}};
      nlohmann::json c = {{"valid", curve.valid}, {"detected_fraction", curve.detected_fraction}};
      if (curve.valid) {
        c["spinous_process_angle_deg"] = curve.spa_deg;
        c["row_max_tilt"] = curve.row_max_tilt;
        c["row_min_tilt"] = curve.row_min_tilt;
        nlohmann::json line = nlohmann::json::array();
        const int step = std::max(1, static_cast<int>(std::lround(5.0 / cor.row_spacing_mm)));  // every 5 mm
        for (int r = 0; r < cor.image.height; r += step)
          if (!std::isnan(curve.line_col[static_cast<std::size_t>(r)]))
            line.push_back({{"row", r},
                            {"col", curve.line_col[static_cast<std::size_t>(r)]},
                            {"tangent_deg", curve.tangent_deg[static_cast<std::size_t>(r)]}});
        c["line"] = line;
      } else {
        c["reason"] = curve.reason;
      }
      j["curvature"] = c;
      std::filesystem::path jp = o->json;
      if (jp.empty()) jp = std::filesystem::path(o->png).replace_extension(".json");
      std::ofstream out(jp);
      out << j.dump(2) << "\n";
      if (!out) {
        std::cerr << "error: " << jp.string() << ": cannot write\n";
        ctx.exit_code = 1;
        return;
      }
      j["json"] = jp.string();
      j.erase("curvature");
      j["spinous_process_angle_deg"] = curve.valid ? nlohmann::json(curve.spa_deg) : nlohmann::json(nullptr);
      std::cout << j.dump(2) << "\n";
    } catch (const io::FileError& e) {
      std::cerr << "error: " << e.what() << "\n";
      ctx.exit_code = 1;
    } catch (const std::exception& e) {
      std::cerr << "error: " << o->input << ": " << e.what() << "\n";
      ctx.exit_code = 1;
    }
  });
}

}  // namespace sonospine::app
