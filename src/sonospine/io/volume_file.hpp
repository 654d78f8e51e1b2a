#pragma once
// Volumes on disk: NRRD (`.nrrd`, attached header, raw or gzip) and MetaImage
// (`.mha` with the data LOCAL, `.mhd` + `.raw`/`.zraw`), 8-bit scalar, with
// spacing, origin and axis directions. Files are written via a temporary file
// and a rename. Coordinates are the tracker frame's, declared as LPS (as ITK,
// Slicer and PLUS treat MetaImage); a RAS NRRD is converted on reading.
#include <cstdint>
#include <filesystem>

#include "sonospine/imaging/volume.hpp"
#include "sonospine/io/file_error.hpp"

namespace sonospine::io {

/// Caps on a volume read from a file (docs/safety.md, "Hostile inputs"): at
/// most 16384 voxels along an axis and 2 GiB of voxels in all, checked on the
/// header before anything is allocated.
inline constexpr int kMaxVolumeAxis = 16384;
inline constexpr std::uint64_t kMaxVolumeVoxels = std::uint64_t{2} << 30;

struct VolumeWriteOptions {
  bool compress = false;  ///< NRRD `encoding: gzip`; MetaImage `CompressedData = True` (zlib)
};

void writeNrrd(const std::filesystem::path& path, const imaging::Volume& volume, const VolumeWriteOptions& options = {});
imaging::Volume readNrrd(const std::filesystem::path& path);

void writeMetaImage(const std::filesystem::path& path, const imaging::Volume& volume,
                    const VolumeWriteOptions& options = {});
imaging::Volume readMetaImage(const std::filesystem::path& path);

/// By extension: .nrrd -> NRRD, .mha/.mhd -> MetaImage; anything else throws FileError.
void writeVolume(const std::filesystem::path& path, const imaging::Volume& volume, const VolumeWriteOptions& options = {});
imaging::Volume readVolume(const std::filesystem::path& path);

}  // namespace sonospine::io
