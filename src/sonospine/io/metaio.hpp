#pragma once
// MetaIO (MetaImage) header parsing and the pieces shared by the sequence
// metafile and volume readers/writers: number formatting that round-trips,
// zlib (de)compression, streamed pixel payloads, atomic file replacement.
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <functional>
#include <fstream>
#include <map>
#include <memory>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "sonospine/io/file_error.hpp"

namespace sonospine::io {

/// "Key = Value" lines up to and including `ElementDataFile`.
struct MetaHeader {
  std::vector<std::pair<std::string, std::string>> fields;  ///< in file order
  std::map<std::string, std::string> values;                ///< last occurrence wins (as PLUS and ITK)
  std::uint64_t data_offset = 0;  ///< first byte after the ElementDataFile line
  bool complete = false;          ///< ElementDataFile was found

  const std::string* find(const std::string& key) const {
    auto it = values.find(key);
    return it == values.end() ? nullptr : &it->second;
  }
};

/// Longest header line and header accepted (a hostile file without line
/// breaks or without ElementDataFile must not fill the memory).
inline constexpr std::size_t kMaxMetaLineChars = std::size_t{1} << 20;        // 1 MiB
inline constexpr std::uint64_t kMaxMetaHeaderBytes = std::uint64_t{1} << 30;  // 1 GiB

/// std::getline that gives up (returns false with `too_long` set) on a line
/// longer than `max_chars`, so a header without line breaks cannot fill the memory.
bool getBoundedLine(std::istream& in, std::string& line, std::size_t max_chars, bool& too_long);

/// Reads the header from the start of `in`. Throws FileError on a line that is
/// not "Key = Value"; a header without ElementDataFile (truncated file) comes
/// back with complete == false.
MetaHeader readMetaHeader(const std::filesystem::path& file, std::istream& in);

/// Trims spaces, tabs and CR/LF at both ends.
std::string_view trim(std::string_view s);

/// Parses whitespace-separated numbers; throws FileError naming `field` when a
/// token is not a number or the count differs from `expected` (if >= 0).
std::vector<double> parseNumbers(const std::filesystem::path& file, const std::string& field, std::string_view value,
                                 int expected = -1);
/// A sequence file's per-frame field prefix: "Seq_Frame0042".
inline std::string frameLabel(std::size_t index) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "Seq_Frame%04zu", index);
  return buf;
}
/// 16 numbers (as parseNumbers(..., 16) returns them), row-major, as a 4 x 4 matrix.
inline Eigen::Matrix4d matrixFromRowMajor(const std::vector<double>& v16) {
  return Eigen::Map<const Eigen::Matrix<double, 4, 4, Eigen::RowMajor>>(v16.data());
}
/// Same for non-negative integers.
std::vector<std::uint64_t> parseCounts(const std::filesystem::path& file, const std::string& field,
                                       std::string_view value, int expected = -1);
/// "True"/"False" (case-insensitive, also 1/0); throws otherwise.
bool parseBool(const std::filesystem::path& file, const std::string& field, std::string_view value);

/// Shortest decimal text that reads back to the same double ("0.125", "1e-300").
std::string formatNumber(double v);
/// Numbers joined by single spaces.
std::string formatNumbers(const double* v, int n);

/// zlib deflate of a buffer; gzip framing when `gzip` (NRRD) or zlib (MetaIO).
std::vector<std::uint8_t> compressBytes(const std::uint8_t* data, std::size_t n, bool gzip, int level = 6);

/// Streaming zlib deflate: feed() the input in pieces (the last with
/// `last` = true); every piece of output is handed to `sink` as it is made.
class Deflater {
 public:
  using Sink = std::function<void(const std::uint8_t* data, std::size_t n)>;
  Deflater(bool gzip, int level, Sink sink);
  ~Deflater();
  Deflater(const Deflater&) = delete;
  Deflater& operator=(const Deflater&) = delete;
  void feed(const std::uint8_t* data, std::size_t n, bool last);

 private:
  struct Z;
  std::unique_ptr<Z> z_;
  Sink sink_;
  std::vector<std::uint8_t> buf_;
  bool finished_ = false;
};

/// Streams the pixel payload of an image file, raw or zlib/gzip-compressed
/// (detected from the stream), from a byte offset. read() returns fewer bytes
/// than asked only at the end of the data (a truncated or corrupt file);
/// problem() then says why.
class PayloadReader {
 public:
  PayloadReader(const std::filesystem::path& file, std::uint64_t offset, bool compressed,
                std::uint64_t compressed_size = 0);
  ~PayloadReader();
  PayloadReader(const PayloadReader&) = delete;
  PayloadReader& operator=(const PayloadReader&) = delete;

  std::size_t read(std::uint8_t* dst, std::size_t n);
  /// Skips n bytes; returns the number skipped.
  std::size_t skip(std::size_t n);
  const std::string& problem() const { return problem_; }
  /// After the declared bytes were read: for compressed data, inflates to the
  /// end of the stream, so that zlib checks its checksum. Returns problem():
  /// empty when the data ended exactly there with a correct checksum.
  std::string verifyEnd();
  /// Bytes of the file from the payload offset to its end (or, for compressed
  /// data, to the end of CompressedDataSize when that is smaller).
  std::uint64_t availableRaw() const { return available_; }

 private:
  bool refillCompressedInput();
  struct Z;
  std::filesystem::path file_;
  std::ifstream in_;
  bool compressed_ = false;
  std::uint64_t compressed_left_ = 0;  // 0 = until end of file
  std::uint64_t available_ = 0;
  std::unique_ptr<Z> z_;
  std::vector<std::uint8_t> inbuf_;
  std::string problem_;
  bool ended_ = false;
};

/// Writes `path` through `path.tmp` + rename, so a reader never sees half a file.
/// `write` gets the open stream; a FileError or stream failure leaves `path` untouched.
template <typename Fn>
void writeFileAtomically(const std::filesystem::path& path, Fn&& write);

/// Case-insensitive ASCII comparison.
bool iequals(std::string_view a, std::string_view b);

}  // namespace sonospine::io

#include "sonospine/io/metaio_impl.hpp"
