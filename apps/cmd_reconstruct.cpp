// sonospine reconstruct: tracked frames (PLUS sequence metafile) -> 3D volume
// (NRRD or MetaImage), with a JSON summary on stdout.
#include <chrono>
#include <iostream>
#include <memory>
#include <optional>
#include <nlohmann/json.hpp>

#include "cli_checks.hpp"
#include "commands.hpp"
#include "sonospine/io/input_file.hpp"
#include "sonospine/imaging/plus_reconstruction.hpp"
#include "sonospine/imaging/volume_reconstructor.hpp"
#include "sonospine/io/plus_config.hpp"
#include "sonospine/io/sequence_file.hpp"
#include "sonospine/io/volume_file.hpp"

namespace sonospine::app {

namespace {
double secondsSince(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace

void addReconstructCommand(CLI::App& app, CommandContext& ctx) {
  struct Opts {
    std::string input, output, compounding = "mean", axes = "scan", transform = "ProbeToTracker", plus_config;
    double spacing_mm = 0.5;
    double max_volume_mb = static_cast<double>(imaging::ReconstructionConfig{}.max_memory_bytes >> 20);
    double max_input_mb = static_cast<double>(io::SequenceReadOptions{}.max_pixel_bytes >> 20);
    int hole_radius = imaging::HoleFillingConfig{}.max_radius_vox;
    bool gzip = false, strict = false;
  };
  auto o = std::make_shared<Opts>();
  CLI::App* cmd = app.add_subcommand("reconstruct", "Reconstruct a volume from a tracked sequence (.seq.mha)");
  cmd->add_option("sequence", o->input, "PLUS sequence metafile (.seq.mha, or .mhd + raw)")->required()->check(inputFile());
  cmd->add_option("--out", o->output, "Output volume: .nrrd, .mha or .mhd (never the input)")->required();
  cmd->add_option("--plus-config", o->plus_config,
                  "PLUS device-set configuration: calibration and transforms (CoordinateDefinitions) and the "
                  "reconstruction settings (VolumeReconstruction), reconstructed as PLUS does")
      ->check(inputFile());
  CLI::Option* spacing =
      cmd->add_option("--spacing", o->spacing_mm, "Voxel size, mm")->capture_default_str()->check(finiteRange(0.01, 100.0));
  cmd->add_option("--max-volume-mb", o->max_volume_mb, "Cap on the reconstruction's memory, MiB (the volume is refused above it)")
      ->capture_default_str()
      ->check(finiteRange(1.0, 1048576.0));
  cmd->add_option("--max-input-mb", o->max_input_mb, "Cap on the pixel data the sequence declares, MiB")
      ->capture_default_str()
      ->check(finiteRange(1.0, 1048576.0));
  CLI::Option* compounding =
      cmd->add_option("--compounding", o->compounding, "mean or max")->capture_default_str()->check(CLI::IsMember({"mean", "max"}));
  CLI::Option* axes = cmd->add_option("--axes", o->axes, "Volume axes: scan (aligned with the sweep) or tracker")
                          ->capture_default_str()
                          ->check(CLI::IsMember({"scan", "tracker"}));
  CLI::Option* holes = cmd->add_option("--hole-radius", o->hole_radius, "Hole-filling kernel half-width in voxels (0: off)")
                           ->capture_default_str()
                           ->check(CLI::Range(0, 32));
  CLI::Option* transform =
      cmd->add_option("--transform", o->transform, "Frame transform name in the file (<name>Transform)")->capture_default_str();
  // The configuration sets these (its VolumeReconstruction element, and the chain picks the transforms).
  for (CLI::Option* opt : {spacing, compounding, axes, holes, transform}) opt->excludes("--plus-config");
  cmd->add_flag("--gzip", o->gzip, "Compress the volume (NRRD gzip / MetaImage zlib)");
  cmd->add_flag("--strict", o->strict, "Fail on a truncated sequence instead of using its complete frames");
  cmd->callback([o, &ctx] {
    if (const std::string clash = outputReplacesInput(o->output, {o->input}); !clash.empty()) {
      printError(clash);
      ctx.exit_code = kExitUsage;
      return;
    }
    try {
      const auto t0 = std::chrono::steady_clock::now();
      std::optional<io::PlusConfig> plus;
      if (!o->plus_config.empty()) {
        plus = io::readPlusConfig(o->plus_config);
        if (!plus->reconstruction)
          throw io::FileError(o->plus_config, "", "has no <VolumeReconstruction> element (the reconstruction settings)");
        for (const std::string& a : plus->reconstruction->ignored_attributes)
          std::cerr << "warning: " << io::printable(o->plus_config, 300) << ": <VolumeReconstruction> " << io::printable(a, 60)
                    << " is not honoured\n";
      }
      io::SequenceReadOptions ro;
      ro.transform_name = plus ? std::string() : o->transform;  // with a configuration, the chain picks the transforms
      ro.allow_truncated = !o->strict;
      ro.max_pixel_bytes = static_cast<std::uint64_t>(o->max_input_mb * 1048576.0);
      ro.keep_unusable_frames = plus.has_value();  // the chain decides which transforms a frame needs
      const io::SequenceReadResult seq = io::readSequenceFile(o->input, ro);
      for (const std::string& w : seq.warnings)
        std::cerr << "warning: " << io::printable(o->input, 300) << ": " << io::printable(w, 600) << "\n";
      const double t_read = secondsSince(t0);

      if (plus) {
        const io::PlusReconstructionSettings& rs = *plus->reconstruction;
        const io::ReferencedFrames rf = io::referencedFrames(seq, *plus, "", o->input);
        const auto t1 = std::chrono::steady_clock::now();
        const imaging::PlusStyleResult rec = imaging::reconstructAsPlus(
            rf.frames, io::plusStyleConfig(rs, static_cast<std::uint64_t>(o->max_volume_mb * 1048576.0)));
        const double t_rec = secondsSince(t1);
        const auto t2 = std::chrono::steady_clock::now();
        io::writeVolume(o->output, rec.volume, {.compress = o->gzip});
        const imaging::Volume& v = rec.volume;
        nlohmann::json j;
        j["input"] = o->input;
        j["output"] = o->output;
        j["plus_config"] = o->plus_config;
        j["frames"] = {{"declared", seq.frames_declared},
                       {"complete", seq.frames_complete},
                       {"used", rec.frames_used},
                       {"skipped_transform_status", rf.skipped_transform},
                       {"skipped_image_status", rf.skipped_image},
                       {"truncated", seq.truncated}};
        j["transform"] = rs.image_frame + "To" + rs.reference_frame;
        j["volume"] = {{"size", v.size},
                       {"spacing_mm", {v.spacing_mm.x(), v.spacing_mm.y(), v.spacing_mm.z()}},
                       {"origin_mm", {v.origin_mm.x(), v.origin_mm.y(), v.origin_mm.z()}},
                       {"voxels", v.voxelCount()},
                       {"filled_voxels", rec.voxels_filled},
                       {"filled_share", static_cast<double>(rec.voxels_filled) / static_cast<double>(v.voxelCount())},
                       {"holes_filled", rec.holes_filled},
                       {"interpolation", rs.interpolation == io::PlusInterpolation::Linear ? "LINEAR" : "NEAREST_NEIGHBOR"},
                       {"compounding", rs.compounding == io::PlusCompounding::Max      ? "MAXIMUM"
                                       : rs.compounding == io::PlusCompounding::Latest ? "LATEST"
                                                                                       : "MEAN"}};
        j["time_s"] = {{"read", t_read}, {"reconstruct", t_rec}, {"write", secondsSince(t2)}, {"total", secondsSince(t0)}};
        std::cout << j.dump(2) << "\n";
        return;
      }

      imaging::ReconstructionConfig cfg;
      cfg.spacing_mm = o->spacing_mm;
      cfg.compounding = o->compounding == "max" ? imaging::Compounding::Max : imaging::Compounding::Mean;
      cfg.axes = o->axes == "tracker" ? imaging::VolumeAxes::Tracker : imaging::VolumeAxes::ScanAligned;
      cfg.hole_filling.enabled = o->hole_radius > 0;
      cfg.hole_filling.max_radius_vox = o->hole_radius;
      cfg.max_memory_bytes = static_cast<std::uint64_t>(o->max_volume_mb * 1048576.0);
      if (seq.image_to_probe) cfg.image_to_probe = *seq.image_to_probe;
      const auto t1 = std::chrono::steady_clock::now();
      const imaging::ReconstructionResult rec = imaging::reconstructVolume(seq.frames, cfg);
      const double t_rec = secondsSince(t1);
      const auto t2 = std::chrono::steady_clock::now();
      io::writeVolume(o->output, rec.volume, {.compress = o->gzip});
      const double t_write = secondsSince(t2);

      const imaging::Volume& v = rec.volume;
      nlohmann::json j;
      j["input"] = o->input;
      j["output"] = o->output;
      j["frames"] = {{"declared", seq.frames_declared},
                     {"complete", seq.frames_complete},
                     {"used", rec.frames_used},
                     {"skipped", seq.skipped() + rec.frames_skipped},
                     {"skipped_transform_status", seq.skipped_transform},
                     {"skipped_image_status", seq.skipped_image},
                     {"skipped_bad_pose", rec.frames_skipped},
                     {"truncated", seq.truncated}};
      j["calibration"] = seq.image_to_probe ? "file (ImageToProbeTransform)" : "default (0.125 mm/pixel, column 320)";
      j["volume"] = {{"size", v.size},
                     {"spacing_mm", o->spacing_mm},
                     {"origin_mm", {v.origin_mm.x(), v.origin_mm.y(), v.origin_mm.z()}},
                     {"voxels", v.voxelCount()},
                     {"empty_voxels", rec.voxels_empty},
                     {"holes_filled", rec.holes_filled},
                     {"compounding", o->compounding},
                     {"axes", o->axes}};
      j["time_s"] = {{"read", t_read}, {"reconstruct", t_rec}, {"write", t_write}, {"total", secondsSince(t0)}};
      j["frames_per_s"] = t_rec > 0 ? static_cast<double>(rec.frames_used) / t_rec : 0.0;
      std::cout << j.dump(2) << "\n";
    } catch (const io::FileError& e) {
      printError(e.what());
      ctx.exit_code = kExitFailure;
    } catch (const imaging::ReconstructionError& e) {
      printError(o->input + ": " + e.what() + " (--spacing, --max-volume-mb)");
      ctx.exit_code = kExitFailure;
    }
  });
}

}  // namespace sonospine::app
