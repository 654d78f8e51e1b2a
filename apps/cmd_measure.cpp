// sonospine measure: volume -> coronal projection PNG (raw, and with the
// measured lines, end tangents and angles drawn on it) and a JSON with its
// geometry, the spinous-process angle(s) and the Cobb estimate.
#include <unistd.h>

#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <iostream>
#include <memory>
#include <sstream>

#include <nlohmann/json.hpp>

#include "cli_checks.hpp"
#include "commands.hpp"
#include "sonospine/imaging/coronal_projector.hpp"
#include "sonospine/io/volume_file.hpp"
#include "sonospine/scan/scan_imaging.hpp"

namespace sonospine::app {

namespace {
/// A failure writing an output: the message names the output, not the volume.
struct OutputError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

nlohmann::json vec(const Eigen::Vector3d& v) { return {v.x(), v.y(), v.z()}; }
nlohmann::json num(double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr); }

/// Largest coronal PNG measure writes (after magnification), pixels: a volume
/// of 1 x 16384 x 1 voxels must not become a 167 GB image.
constexpr double kMaxPngPixels = 100e6;

/// Empty, or why the coronal PNG of `vol` (the projector's rule: magnified by
/// the smallest integer that makes it >= 400 px wide) would exceed kMaxPngPixels.
std::string pngTooLarge(const imaging::Volume& vol, int depth_axis) {
  const int lat = depth_axis == 0 ? 1 : 0, sw = depth_axis == 2 ? 1 : 2;
  const double w = vol.size[lat], h = vol.size[sw];
  const double scale = std::max(1.0, std::ceil(400.0 / w));
  const double pixels = w * scale * h * scale;
  if (pixels <= kMaxPngPixels) return {};
  char buf[256];
  std::snprintf(buf, sizeof buf,
                "the coronal image of this volume (depth axis %d) would be %.0f x %.0f pixels, magnified x%.0f to %.3g "
                "pixels, more than the cap of %.3g (expected a volume at least a few voxels wide across the spine)",
                depth_axis, w, h, scale, pixels, kMaxPngPixels);
  return buf;
}

/// Empty, or why `file` cannot be written (its folder missing or read-only, or the file read-only).
std::string unwritable(const std::filesystem::path& file) {
  const std::filesystem::path dir = file.has_parent_path() ? file.parent_path() : std::filesystem::path(".");
  std::error_code ec;
  if (std::filesystem::exists(file, ec) && ::access(file.c_str(), W_OK) != 0)
    return file.string() + ": cannot write the output (" + std::strerror(errno) + ")";
  if (std::filesystem::is_directory(dir, ec) && ::access(dir.c_str(), W_OK) != 0)
    return file.string() + ": cannot write the output in " + dir.string() + " (" + std::strerror(errno) + ")";
  return {};
}

/// The PNG beside `png` with `_raw` before the extension.
std::filesystem::path rawPath(const std::filesystem::path& png) {
  std::filesystem::path p = png;
  p.replace_filename(png.stem().string() + "_raw" + png.extension().string());
  return p;
}
}  // namespace

void addMeasureCommand(CLI::App& app, CommandContext& ctx) {
  struct Opts {
    std::string input, png, json, projection = "bone", band = "auto";
    int depth_axis = 2;
    double height_m = scan::kDefaultHeight_m;
    double process_length_mm = 0.0;
    bool rows = false;
  };
  auto o = std::make_shared<Opts>();
  CLI::App* cmd = app.add_subcommand(
      "measure", "Coronal projection of a volume (PNG + JSON), spinous-process angle(s) and the Cobb estimate");
  cmd->add_option("volume", o->input, "Volume (.nrrd, .mha, .mhd)")->required()->check(inputFile());
  cmd->add_option("--out", o->png, "Coronal image with the measurement drawn on it, PNG (the raw projection goes to NAME_raw.png)")
      ->required();
  cmd->add_option("--json", o->json, "Geometry and measurement JSON (default: --out with .json)");
  cmd->add_option("--band", o->band, "Depth band below the skin, mm: START,END, or 'auto' (around the spinous-process tips)")
      ->capture_default_str();
  cmd->add_option("--projection", o->projection, "bone (the first bone surface within the band), or max or mean over the band")
      ->capture_default_str()
      ->check(CLI::IsMember({"bone", "max", "mean"}));
  cmd->add_option("--depth-axis", o->depth_axis, "Volume axis along the beam")->capture_default_str()->check(CLI::Range(0, 2));
  cmd->add_option("--height", o->height_m, "Patient height (m): scales the anatomical lengths of the Cobb estimate")
      ->capture_default_str()
      ->check(finiteRange(1.0, 2.5));
  cmd->add_option("--process-length", o->process_length_mm, "Tip-to-body-centre distance (mm); overrides --height")
      ->check(finiteRange(20.0, 120.0));
  cmd->add_flag("--rows", o->rows, "Add the per-row profiles (lines, rotation) to the JSON, every 1 mm");
  cmd->callback([o, &ctx] {
    const std::filesystem::path raw = rawPath(o->png);
    std::filesystem::path jp = o->json;
    if (jp.empty()) jp = std::filesystem::path(o->png).replace_extension(".json");
    for (const std::filesystem::path& out : {std::filesystem::path(o->png), raw, jp}) {
      if (const std::string clash = outputReplacesInput(out, {o->input}); !clash.empty()) {
        printError(clash);
        ctx.exit_code = kExitUsage;
        return;
      }
    }
    try {
      scan::CurvatureOptions opt = scan::curvatureOptionsForHeight(o->height_m);  // as the scan measures
      if (o->band != "auto") {
        double a = 0.0, b = 0.0;
        char comma = 0;
        std::istringstream is(o->band);
        if (!(is >> a >> comma >> b) || comma != ',' || !(is >> std::ws).eof() || !(a >= 0.0 && b >= a)) {
          printError("--band: expected 'auto' or START,END with 0 <= START <= END, got " + o->band);
          ctx.exit_code = kExitUsage;
          return;
        }
        opt.auto_band = false;
        opt.coronal.band_start_mm = a;
        opt.coronal.band_end_mm = b;
      }
      opt.first_bone = o->projection == "bone";
      opt.coronal.projection = o->projection == "mean" ? imaging::Projection::Mean : imaging::Projection::Max;
      opt.coronal.depth_axis = o->depth_axis;
      if (o->process_length_mm > 0.0) opt.cobb.process_length_mm = o->process_length_mm;
      const imaging::Volume vol = io::readVolume(o->input);
      if (const std::string big = pngTooLarge(vol, o->depth_axis); !big.empty()) throw io::FileError(o->input, "", big);
      const scan::CurvatureMeasurement m = scan::measureCurvature(vol, opt);
      if (std::filesystem::path(o->png).has_parent_path()) std::filesystem::create_directories(std::filesystem::path(o->png).parent_path());
      for (const std::filesystem::path& out : {std::filesystem::path(o->png), raw, jp})
        if (const std::string why = unwritable(out); !why.empty()) throw OutputError(why);
      try {
        scan::writeCurvatureImages(m, o->png, raw);
      } catch (const std::exception& e) {
        throw OutputError(e.what());  // names the PNG, not the volume
      }
      const imaging::CoronalImage& cor = m.coronal;

      nlohmann::json j;
      j["volume"] = o->input;
      j["image"] = o->png;
      j["image_raw"] = raw.string();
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
                         {"band", o->band == "auto" ? "auto" : "given"},
                         {"band_below_skin_mm", {cor.band_start_mm, cor.band_end_mm}},
                         {"pixels_with_data", cor.pixels_with_data}};
      nlohmann::json c = m.json;
      c["valid"] = m.spinous.valid;
      if (!m.spinous.valid) c["reason"] = m.spinous.reason;
      if (m.spinous.valid) {
        c["row_max_tilt"] = m.spinous.row_max_tilt;
        c["row_min_tilt"] = m.spinous.row_min_tilt;
        nlohmann::json line = nlohmann::json::array();
        const int step = std::max(1, static_cast<int>(std::lround((o->rows ? 1.0 : 5.0) / cor.row_spacing_mm)));
        const imaging::CurveResult& body = m.estimate.body;
        for (int r = 0; r < cor.image.height; r += step) {
          const auto ri = static_cast<std::size_t>(r);
          if (std::isnan(m.spinous.line_col[ri])) continue;
          nlohmann::json row = {{"row", r}, {"col", m.spinous.line_col[ri]}, {"tangent_deg", num(m.spinous.tangent_deg[ri])}};
          if (o->rows) {
            row["detected_col"] = num(m.spinous.detected_col[ri]);
            row["rotation_deg"] = num(m.estimate.rotation_deg[ri]);
            row["sagittal_deg"] = num(m.estimate.sagittal_deg[ri]);
            row["plane_rms_mm"] = num(m.estimate.residual_mm[ri]);
            row["plane_tilt_deg"] = num(m.estimate.plane_tilt_deg[ri]);
            if (body.line_col.size() == m.spinous.line_col.size()) {
              row["body_col"] = num(body.line_col[ri]);
              row["body_tangent_deg"] = num(body.tangent_deg[ri]);
            }
          }
          line.push_back(row);
        }
        c["line"] = line;
      }
      j["curvature"] = c;
      std::ofstream out(jp);
      out << j.dump(2) << "\n";
      if (!out) throw OutputError(jp.string() + ": cannot write");
      j["json"] = jp.string();
      nlohmann::json brief = m.json;
      brief.erase("curves");
      j["curvature"] = brief;
      std::cout << j.dump(2) << "\n";
    } catch (const io::FileError& e) {
      printError(e.what());
      ctx.exit_code = kExitFailure;
    } catch (const OutputError& e) {
      printError(e.what());
      ctx.exit_code = kExitFailure;
    } catch (const std::exception& e) {
      printError(o->input + ": " + e.what());
      ctx.exit_code = kExitFailure;
    }
  });
}

}  // namespace sonospine::app
