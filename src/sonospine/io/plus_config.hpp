#pragma once
// PLUS device-set configuration (the XML file a PLUS application runs from):
// the parts a reconstruction needs, read as PLUS reads them.
//
//   <PlusConfiguration>
//     <CoordinateDefinitions>
//       <Transform From="Image" To="Probe" Matrix="16 numbers, row-major, mm" .../>
//     </CoordinateDefinitions>
//     <VolumeReconstruction OutputSpacing="0.5 0.5 0.5" ClipRectangleOrigin="0 0"
//       ClipRectangleSize="820 616" Interpolation="LINEAR" CompoundingMode="MEAN"
//       FillHoles="Off" ReferenceCoordinateFrame="Reference" ImageCoordinateFrame="Image"
//       OutputOrigin="x y z" OutputExtent="i0 i1 j0 j1 k0 k1">
//       <HoleFilling> <HoleFillingElement Type="STICK" .../> </HoleFilling>
//     </VolumeReconstruction>
//   </PlusConfiguration>
//
// Everything else (devices, data sources) is ignored. Errors are io::FileError
// naming the file, the line, the element and the attribute, and what was expected.
#include <array>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "sonospine/imaging/plus_reconstruction.hpp"
#include "sonospine/io/file_error.hpp"
#include "sonospine/io/sequence_file.hpp"

namespace sonospine::io {

/// One `<Transform From= To= Matrix=>`: points in `from` to points in `to`, mm.
struct PlusTransform {
  std::string from, to;
  Eigen::Matrix4d matrix = Eigen::Matrix4d::Identity();
  int line = 0;  ///< where it was defined
};

enum class PlusInterpolation { NearestNeighbor, Linear };
enum class PlusCompounding { Mean, Max, Latest };

/// One `<HoleFillingElement>` (PLUS vtkPlusFillHolesInVolume).
struct PlusHoleFillingElement {
  std::string type;          ///< "STICK", "GAUSSIAN", "GAUSSIAN_ACCUMULATION", "DISTANCE_WEIGHT_INVERSE", "NEAREST_NEIGHBOR"
  int size = 3;              ///< kernel size (voxels), or the stick length for STICK
  double stdev = 1.0;        ///< GAUSSIAN kernels
  double minimum_known_ratio = 0.0;  ///< share of known voxels the kernel needs (MinimumKnownVoxelsRatio)
  int stick_length_limit = 9;        ///< STICK: StickLengthLimit
  int number_of_sticks_to_use = 1;   ///< STICK: NumberOfSticksToUse
};

/// The `<VolumeReconstruction>` element; absent attributes take PLUS's defaults.
struct PlusReconstructionSettings {
  Eigen::Vector3d output_spacing_mm = Eigen::Vector3d::Ones();  ///< required in the file
  std::array<int, 2> clip_origin{0, 0};
  std::optional<std::array<int, 2>> clip_size;  ///< none: the whole image
  PlusInterpolation interpolation = PlusInterpolation::NearestNeighbor;
  /// CompoundingMode; without it, as PLUS: Calculation="MAXIMUM" -> Max,
  /// Compounding="Off" -> Latest, otherwise Mean.
  PlusCompounding compounding = PlusCompounding::Mean;
  bool fill_holes = false;
  std::vector<PlusHoleFillingElement> hole_filling;
  std::string reference_frame = "Reference";
  std::string image_frame = "Image";
  std::optional<Eigen::Vector3d> output_origin_mm;
  std::optional<std::array<int, 6>> output_extent;  ///< i0 i1 j0 j1 k0 k1, inclusive
  /// Attributes present but not honoured (fan clipping, pixel rejection, skip
  /// interval, ...), for a warning; Optimization and NumberOfThreads change only speed.
  std::vector<std::string> ignored_attributes;
  int line = 0;
};

struct PlusConfig {
  std::vector<PlusTransform> transforms;  ///< CoordinateDefinitions
  std::optional<PlusReconstructionSettings> reconstruction;
};

/// Reads a PLUS configuration file (at most 16 MiB). Throws FileError.
PlusConfig readPlusConfig(const std::filesystem::path& file);
/// The same from text (`source` names it in errors).
PlusConfig parsePlusConfig(const std::string& xml, const std::filesystem::path& source);

/// The reconstruction settings as imaging::reconstructAsPlus() takes them
/// (hole-filling kernels only when FillHoles is On).
imaging::PlusStyleConfig plusStyleConfig(const PlusReconstructionSettings& settings, std::uint64_t max_memory_bytes);

/// Each frame's ImageCoordinateFrame -> ReferenceCoordinateFrame, composed
/// from the configuration's transforms and the frame's own (read with
/// `transform_name` and keep_unusable_frames). A frame whose only chains run
/// through an INVALID transform, or whose image is not OK, is skipped; a frame
/// with no chain at all is an error (FileError naming the frame and the links
/// it has). The images point into `sequence`.
struct ReferencedFrames {
  std::vector<imaging::ReferencedImage> frames;
  std::size_t skipped_transform = 0, skipped_image = 0;
};
ReferencedFrames referencedFrames(const SequenceReadResult& sequence, const PlusConfig& config,
                                  const std::string& transform_name, const std::filesystem::path& file);

}  // namespace sonospine::io
