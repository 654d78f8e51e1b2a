#pragma once
// PLUS-compatible sequence metafile (`.seq.mha`): tracked 2D frames stacked as
// a 3D MetaImage with per-frame fields in the header (DESIGN.md section 8).
//
// Writer layout (crash-safe, see docs/imaging.md "Crash safety"):
//   [global fields, DimSize frame count as a fixed-width patchable field]
//   [capacity x slot_bytes reserved header slots, one per frame; unused slots
//    are a single padding line `SonospinePadding = <spaces>`]
//   ElementDataFile = LOCAL
//   [pixel data, frame after frame]
// Appending a frame writes its pixels, then its slot (one write within one
// page), then patches the count; a reader trusts only the count, so frames
// already appended survive a kill at any instant. When the slots run out the
// file is rewritten with twice the capacity into `<path>.tmp` and renamed over.
#include <cstdint>
#include <filesystem>
#include <functional>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "sonospine/imaging/tracked_frame.hpp"
#include "sonospine/io/file_error.hpp"

namespace sonospine::io {

struct SequenceWriterOptions {
  int width = imaging::kImageWidth;
  int height = imaging::kImageHeight;
  /// Frame transform name: fields `Seq_FrameNNNN_<name>Transform[Status]`.
  std::string transform_name = "ProbeToTracker";
  /// Written as the global field `ImageToProbeTransform` (16 values, row-major)
  /// so the calibration travels with the frames; not written when empty.
  std::optional<Eigen::Matrix4d> image_to_probe = imaging::defaultImageToProbe();
  /// Frames whose fields fit in the header before the file is regrown (doubling).
  std::size_t initial_capacity = 2048;
  /// Bytes reserved per frame for its fields: a power of two from 256 to 4096,
  /// so each slot lies within one 4 KiB page and is written in one piece.
  std::size_t slot_bytes = 1024;
  /// fdatasync after the pixels + slot and after the count, so the order also
  /// holds across a power loss (a kill -9 needs no sync: the page cache survives it).
  bool sync_each_frame = false;
  /// Extra global header fields (key = value), written after the standard ones.
  std::map<std::string, std::string> global_fields;
};

class SequenceFileWriter {
 public:
  /// Creates (atomically replaces) `path` with an empty sequence (DimSize N = 0).
  explicit SequenceFileWriter(const std::filesystem::path& path, SequenceWriterOptions options = {});
  ~SequenceFileWriter();
  SequenceFileWriter(const SequenceFileWriter&) = delete;
  SequenceFileWriter& operator=(const SequenceFileWriter&) = delete;

  /// Appends one frame; on return it is durable against a process kill.
  /// Throws FileError on a size mismatch, fields too long for a slot, bad
  /// field names, or an I/O failure.
  void append(const imaging::TrackedFrame& frame);
  std::size_t frameCount() const { return count_; }
  std::size_t capacity() const { return capacity_; }
  const std::filesystem::path& path() const { return path_; }
  /// Flushes and closes; idempotent. append() after close() throws.
  void close();

 private:
  std::string globalHeader(std::size_t count) const;
  std::string frameSlot(std::size_t index, const imaging::TrackedFrame& frame) const;
  std::string emptySlot() const;
  void createFile(const std::filesystem::path& file, std::size_t capacity, int& fd) const;
  void grow();
  void patchCount();

  std::filesystem::path path_;
  SequenceWriterOptions opt_;
  int fd_ = -1;
  std::size_t count_ = 0;
  std::size_t capacity_ = 0;
  std::uint64_t global_bytes_ = 0;  // size of the global block (multiple of slot_bytes)
  std::uint64_t count_offset_ = 0;  // byte offset of the fixed-width frame count
  std::uint64_t frame_bytes_ = 0;
};

struct SequenceReadOptions {
  /// The frame transform read into probe_to_tracker and transform_ok. Empty:
  /// none (every transform stays in `fields`; a PLUS configuration chooses the chain).
  std::string transform_name = "ProbeToTracker";
  /// Return frames with a non-OK status too (flags set) instead of skipping them.
  bool keep_unusable_frames = false;
  /// Recover the complete frames of a truncated file (with a warning) instead of failing.
  bool allow_truncated = true;
  /// Cap on the pixel data of the frames returned (frames x width x height
  /// bytes): a frame larger than it is refused before anything is allocated,
  /// and reading stops with an error when the next frame would pass it. 2 GiB,
  /// about 7000 frames of 640 x 480 (docs/safety.md, "Hostile inputs").
  std::uint64_t max_pixel_bytes = std::uint64_t{2} << 30;
  /// false: the frames' fields only (poses, statuses, timestamps), each image with
  /// its width and height but no pixels (the pixel data is skipped, not read).
  bool read_pixels = true;
  /// When set, each kept frame goes to it as soon as it is read, and `frames` stays
  /// empty: the pixel data is never all in memory (max_pixel_bytes then caps one frame).
  std::function<void(const imaging::TrackedFrame&)> on_frame;
};

struct SequenceReadResult {
  std::vector<imaging::TrackedFrame> frames;  ///< images in MF orientation
  int width = 0;
  int height = 0;
  std::size_t frames_declared = 0;   ///< DimSize
  std::size_t frames_complete = 0;   ///< with complete pixel data and fields
  std::size_t skipped_transform = 0; ///< transform status not OK
  std::size_t skipped_image = 0;     ///< image status not OK
  bool truncated = false;
  std::vector<std::string> warnings;
  std::optional<Eigen::Matrix4d> image_to_probe;     ///< global ImageToProbeTransform, if present
  std::map<std::string, std::string> global_fields;  ///< every non-frame field
  std::size_t skipped() const { return skipped_transform + skipped_image; }
};

/// Reads a `.seq.mha` / `.seq.mhd` (+ raw, zlib-compressed or not) written by
/// this writer or by PLUS: fields in any order, images flipped to MF. Throws
/// FileError (file, field, what was expected) on malformed input: not a
/// regular file, pixel data over `max_pixel_bytes`, a zlib stream that does
/// not end with a correct checksum after the declared frames.
SequenceReadResult readSequenceFile(const std::filesystem::path& path, const SequenceReadOptions& options = {});

/// One transform a frame records: `Seq_FrameNNNN_<From>To<To>Transform` with
/// its `...TransformStatus` (valid when OK or absent).
struct RecordedTransform {
  std::string from, to;
  Eigen::Matrix4d matrix = Eigen::Matrix4d::Identity();
  bool valid = true;
};

/// Every transform of a frame read by readSequenceFile(): the one it was read
/// with (`transform_name`, in probe_to_tracker and transform_ok; none when
/// empty) and the others kept in `fields`. `file` and `frame_index` name the field in errors
/// (FileError: not 16 numbers).
std::vector<RecordedTransform> recordedTransforms(const imaging::TrackedFrame& frame, const std::string& transform_name,
                                                  const std::filesystem::path& file, std::size_t frame_index);

struct SequenceCompression {
  std::size_t frames = 0;
  std::uint64_t bytes_before = 0;
  std::uint64_t bytes_after = 0;
};

/// Rewrites an uncompressed single-file sequence (`ElementDataFile = LOCAL`,
/// MET_UCHAR; this writer's or PLUS's) with its pixel data zlib-compressed
/// (`CompressedData = True`, `CompressedDataSize`), as PLUS writes compressed
/// sequences; the header's padding is dropped, every field kept in order.
/// Streams through `<path>.tmp` (writeFileAtomically), then renames it over
/// `path`: on any failure the original file is left as it was. zlib `level` 1 (fastest) to 9.
/// Throws FileError: not a sequence, already compressed, data shorter than DimSize.
SequenceCompression compressSequenceFile(const std::filesystem::path& path, int level = 1);

}  // namespace sonospine::io
