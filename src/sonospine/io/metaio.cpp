#include "sonospine/io/metaio.hpp"

#include "sonospine/io/input_file.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstring>

#include <zlib.h>

namespace sonospine::io {

std::string_view trim(std::string_view s) {
  const auto ws = [](char c) { return c == ' ' || c == '\t' || c == '\r' || c == '\n'; };
  while (!s.empty() && ws(s.front())) s.remove_prefix(1);
  while (!s.empty() && ws(s.back())) s.remove_suffix(1);
  return s;
}

bool iequals(std::string_view a, std::string_view b) {
  if (a.size() != b.size()) return false;
  for (std::size_t i = 0; i < a.size(); ++i) {
    const auto lower = [](char c) { return (c >= 'A' && c <= 'Z') ? static_cast<char>(c - 'A' + 'a') : c; };
    if (lower(a[i]) != lower(b[i])) return false;
  }
  return true;
}

bool getBoundedLine(std::istream& in, std::string& line, std::size_t max_chars, bool& too_long) {
  line.clear();
  too_long = false;
  std::streambuf* sb = in.rdbuf();
  if (!in.good() || !sb) return false;
  for (;;) {
    const int c = sb->sbumpc();
    if (c == std::char_traits<char>::eof()) {
      in.setstate(std::ios::eofbit);
      return !line.empty();
    }
    if (c == '\n') return true;
    if (line.size() >= max_chars) {
      too_long = true;
      return false;
    }
    line.push_back(static_cast<char>(c));
  }
}

MetaHeader readMetaHeader(const std::filesystem::path& file, std::istream& in) {
  MetaHeader h;
  std::string line;
  std::uint64_t offset = 0;
  int line_no = 0;
  bool too_long = false;
  while (getBoundedLine(in, line, kMaxMetaLineChars, too_long)) {
    ++line_no;
    const bool had_newline = !in.eof();
    offset += line.size() + (had_newline ? 1 : 0);
    if (offset > kMaxMetaHeaderBytes)
      throw FileError(file, "header", "longer than " + std::to_string(kMaxMetaHeaderBytes) +
                                          " bytes without 'ElementDataFile' (not a MetaImage file?)");
    const std::string_view t = trim(line);
    if (t.empty()) continue;
    const auto eq = t.find('=');
    if (eq == std::string_view::npos) {
      // A line cut by the end of the file is a truncation, not a syntax error.
      if (!had_newline) break;
      throw FileError(file, "line " + std::to_string(line_no),
                      "expected 'Key = Value', got '" + std::string(t.substr(0, 60)) + "'");
    }
    std::string key(trim(t.substr(0, eq)));
    std::string value(trim(t.substr(eq + 1)));
    if (key.empty()) throw FileError(file, "line " + std::to_string(line_no), "empty key before '='");
    if (key == "ElementDataFile") {
      // The value is only trusted when its line ended: a cut "LOC" is no "LOCAL".
      if (!had_newline && value != "LOCAL") break;
      h.fields.emplace_back(key, value);
      h.values[key] = value;
      h.complete = true;
      h.data_offset = offset;
      return h;
    }
    h.fields.emplace_back(key, value);
    h.values[key] = std::move(value);
  }
  if (too_long)
    throw FileError(file, "line " + std::to_string(line_no + 1),
                    "longer than " + std::to_string(kMaxMetaLineChars) + " characters (not a MetaImage header?)");
  return h;
}

std::vector<double> parseNumbers(const std::filesystem::path& file, const std::string& field, std::string_view value,
                                 int expected) {
  std::vector<double> out;
  std::size_t i = 0;
  while (i < value.size()) {
    while (i < value.size() && (value[i] == ' ' || value[i] == '\t')) ++i;
    if (i >= value.size()) break;
    std::size_t j = i;
    while (j < value.size() && value[j] != ' ' && value[j] != '\t') ++j;
    const std::string_view tok = value.substr(i, j - i);
    double v = 0.0;
    const char* first = tok.data();
    if (!tok.empty() && tok.front() == '+') ++first;
    const auto [ptr, ec] = std::from_chars(first, tok.data() + tok.size(), v);
    if (ec != std::errc() || ptr != tok.data() + tok.size())
      throw FileError(file, field, "expected a number, got '" + std::string(tok) + "'");
    out.push_back(v);
    i = j;
  }
  if (expected >= 0 && static_cast<int>(out.size()) != expected)
    throw FileError(file, field,
                    "expected " + std::to_string(expected) + " numbers, got " + std::to_string(out.size()) + " ('" +
                        std::string(value.substr(0, 80)) + "')");
  return out;
}

std::vector<std::uint64_t> parseCounts(const std::filesystem::path& file, const std::string& field,
                                       std::string_view value, int expected) {
  const std::vector<double> v = parseNumbers(file, field, value, expected);
  std::vector<std::uint64_t> out;
  for (double d : v) {
    if (!(d >= 0.0) || d != std::floor(d) || d > 1e15)
      throw FileError(file, field, "expected non-negative integers, got '" + std::string(value) + "'");
    out.push_back(static_cast<std::uint64_t>(d));
  }
  return out;
}

bool parseBool(const std::filesystem::path& file, const std::string& field, std::string_view value) {
  if (iequals(value, "true") || value == "1") return true;
  if (iequals(value, "false") || value == "0") return false;
  throw FileError(file, field, "expected True or False, got '" + std::string(value) + "'");
}

std::string formatNumber(double v) {
  if (v == 0.0) return "0";  // also folds -0
  char buf[64];
  const auto [ptr, ec] = std::to_chars(buf, buf + sizeof buf, v);
  return std::string(buf, ec == std::errc() ? ptr : buf);
}

std::string formatNumbers(const double* v, int n) {
  std::string s;
  for (int i = 0; i < n; ++i) {
    if (i) s += ' ';
    s += formatNumber(v[i]);
  }
  return s;
}

struct Deflater::Z {
  z_stream zs{};
};

Deflater::Deflater(bool gzip, int level, Sink sink) : z_(std::make_unique<Z>()), sink_(std::move(sink)), buf_(1 << 16) {
  if (deflateInit2(&z_->zs, level, Z_DEFLATED, gzip ? 15 + 16 : 15, 8, Z_DEFAULT_STRATEGY) != Z_OK)
    throw std::runtime_error("zlib: deflateInit2 failed");
}

Deflater::~Deflater() { deflateEnd(&z_->zs); }

void Deflater::feed(const std::uint8_t* data, std::size_t n, bool last) {
  if (finished_) throw std::logic_error("zlib: input after the last piece");
  constexpr std::size_t kChunk = std::size_t{1} << 30;  // zlib counts in 32 bits
  std::size_t consumed = 0;
  do {
    const std::size_t chunk = std::min(n - consumed, kChunk);
    const bool flush_end = last && consumed + chunk == n;
    z_->zs.next_in = const_cast<Bytef*>(data + consumed);
    z_->zs.avail_in = static_cast<uInt>(chunk);
    int rc = Z_OK;
    do {
      z_->zs.next_out = buf_.data();
      z_->zs.avail_out = static_cast<uInt>(buf_.size());
      rc = deflate(&z_->zs, flush_end ? Z_FINISH : Z_NO_FLUSH);
      if (rc == Z_STREAM_ERROR) throw std::runtime_error("zlib: deflate failed");
      const std::size_t made = buf_.size() - z_->zs.avail_out;
      if (made > 0) sink_(buf_.data(), made);
    } while (z_->zs.avail_out == 0 || (flush_end && rc != Z_STREAM_END));
    consumed += chunk;
  } while (consumed < n);
  finished_ = last;
}

std::vector<std::uint8_t> compressBytes(const std::uint8_t* data, std::size_t n, bool gzip, int level) {
  std::vector<std::uint8_t> out;
  Deflater d(gzip, level, [&](const std::uint8_t* p, std::size_t k) { out.insert(out.end(), p, p + k); });
  d.feed(data, n, true);
  return out;
}

struct PayloadReader::Z {
  z_stream zs{};
  bool init = false;
  ~Z() {
    if (init) inflateEnd(&zs);
  }
};

PayloadReader::PayloadReader(const std::filesystem::path& file, std::uint64_t offset, bool compressed,
                             std::uint64_t compressed_size)
    : file_(file), compressed_(compressed), compressed_left_(compressed_size) {
  const std::uint64_t size = checkInputFile(file);
  in_.open(file, std::ios::binary);
  if (!in_) throw FileError(file, "", "cannot open for reading");
  available_ = size > offset ? size - offset : 0;
  if (compressed_ && compressed_left_ > 0) available_ = std::min(available_, compressed_left_);
  if (offset > size) problem_ = "pixel data should start at byte " + std::to_string(offset) + " but the file has only " +
                                std::to_string(size) + " bytes";
  in_.seekg(static_cast<std::streamoff>(std::min(offset, size)));
  if (compressed_) {
    z_ = std::make_unique<Z>();
    // 15 + 32: accept both zlib (MetaIO) and gzip (NRRD) framing.
    if (inflateInit2(&z_->zs, 15 + 32) != Z_OK) throw FileError(file, "", "zlib: inflateInit2 failed");
    z_->init = true;
    inbuf_.resize(1 << 16);
  }
}

PayloadReader::~PayloadReader() = default;

std::size_t PayloadReader::read(std::uint8_t* dst, std::size_t n) {
  if (ended_ || n == 0) return 0;
  constexpr std::size_t kChunk = std::size_t{1} << 30;  // zlib counts in 32 bits
  if (n > kChunk) {
    std::size_t done = 0;
    while (done < n) {
      const std::size_t k = read(dst + done, std::min(kChunk, n - done));
      done += k;
      if (k == 0 || ended_) break;
    }
    return done;
  }
  if (!compressed_) {
    in_.read(reinterpret_cast<char*>(dst), static_cast<std::streamsize>(n));
    const auto got = static_cast<std::size_t>(in_.gcount());
    if (got < n) {
      ended_ = true;
      if (problem_.empty()) problem_ = "the file ends inside the pixel data";
    }
    return got;
  }
  z_stream& zs = z_->zs;
  zs.next_out = dst;
  zs.avail_out = static_cast<uInt>(n);
  while (zs.avail_out > 0) {
    if (zs.avail_in == 0 && !refillCompressedInput()) {
      ended_ = true;
      problem_ = "the compressed pixel data ends early (file truncated?)";
      break;
    }
    const int rc = inflate(&zs, Z_NO_FLUSH);
    if (rc == Z_STREAM_END) {
      ended_ = true;
      if (zs.avail_out > 0) problem_ = "the compressed pixel data holds fewer bytes than the header declares";
      break;
    }
    if (rc != Z_OK && rc != Z_BUF_ERROR) {
      ended_ = true;
      problem_ = std::string("corrupt compressed pixel data (zlib: ") + (zs.msg ? zs.msg : "error") + ")";
      break;
    }
  }
  return n - zs.avail_out;
}

/// zlib's input refilled from the file, at most to the end of CompressedDataSize;
/// false when the file has nothing more.
bool PayloadReader::refillCompressedInput() {
  std::size_t want = inbuf_.size();
  if (compressed_left_ > 0) want = static_cast<std::size_t>(std::min<std::uint64_t>(want, compressed_left_));
  in_.read(reinterpret_cast<char*>(inbuf_.data()), static_cast<std::streamsize>(want));
  const auto got = static_cast<std::size_t>(in_.gcount());
  if (compressed_left_ > 0) compressed_left_ -= got;
  if (got == 0) return false;
  z_->zs.next_in = inbuf_.data();
  z_->zs.avail_in = static_cast<uInt>(got);
  return true;
}

std::string PayloadReader::verifyEnd() {
  if (!compressed_) return problem_;
  if (ended_) return problem_;
  // Inflate on to the end of the stream: zlib checks the Adler-32 (gzip: CRC-32
  // and length) only there. Any further output is data the header does not declare.
  std::uint8_t extra = 0;
  z_stream& zs = z_->zs;
  for (;;) {
    if (zs.avail_in == 0 && !refillCompressedInput()) {
      problem_ = "the compressed pixel data ends before its checksum (file truncated?)";
      break;
    }
    zs.next_out = &extra;
    zs.avail_out = 1;
    const int rc = inflate(&zs, Z_NO_FLUSH);
    if (rc == Z_STREAM_END && zs.avail_out == 1) break;
    if (zs.avail_out == 0) {
      problem_ = "the compressed pixel data holds more bytes than the header declares";
      break;
    }
    if (rc != Z_OK && rc != Z_BUF_ERROR) {
      problem_ = std::string("corrupt compressed pixel data (zlib: ") + (zs.msg ? zs.msg : "error") + ")";
      break;
    }
  }
  ended_ = true;
  return problem_;
}

std::size_t PayloadReader::skip(std::size_t n) {
  std::vector<std::uint8_t> scratch(std::min<std::size_t>(n, 1 << 20));
  std::size_t done = 0;
  while (done < n) {
    const std::size_t k = read(scratch.data(), std::min(scratch.size(), n - done));
    done += k;
    if (k == 0) break;
  }
  return done;
}

}  // namespace sonospine::io
