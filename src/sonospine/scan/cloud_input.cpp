#include "sonospine/scan/cloud_input.hpp"

#include <pcl/io/pcd_io.h>
#include <pcl/io/ply_io.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>

#include <algorithm>
#include <bit>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <stdexcept>

#include "sonospine/perception/back_surface.hpp"

namespace sonospine::scan {

namespace {

/// Text from a file or the command line, safe to print: at most 40 characters, others as '?'.
std::string printable(std::string_view text) {
  std::string out;
  for (const char c : text.substr(0, 40)) out += (c >= 0x20 && c < 0x7f) ? c : '?';
  if (text.size() > 40) out += "...";
  return out;
}

std::string lowerExtension(const std::filesystem::path& file) {
  std::string e = file.extension().string();
  std::transform(e.begin(), e.end(), e.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return e;
}

std::vector<double> numbers(std::string text) {
  std::replace(text.begin(), text.end(), ',', ' ');
  std::istringstream in(text);
  std::vector<double> v;
  std::string tok;
  while (in >> tok) {
    std::size_t used = 0;
    double x = 0;
    try {
      x = std::stod(tok, &used);
    } catch (const std::exception&) {
      used = 0;
    }
    if (used != tok.size() || !std::isfinite(x)) throw std::invalid_argument("'" + printable(tok) + "' is not a finite number");
    v.push_back(x);
  }
  return v;
}

/// The camera must be near the robot: a position beyond kMaxCameraDistanceM is a typo or a unit error.
Eigen::Vector3d checkedPosition(const Eigen::Vector3d& t, const std::string& what) {
  if (!(t.cwiseAbs().maxCoeff() <= kMaxCameraDistanceM)) {
    std::ostringstream os;
    os << what << ": position " << t.x() << "," << t.y() << "," << t.z() << " m is not within " << kMaxCameraDistanceM
       << " m of the robot base (expected metres, each coordinate from -" << kMaxCameraDistanceM << " to " << kMaxCameraDistanceM << ")";
    throw std::invalid_argument(os.str());
  }
  return t;
}

CameraPose fromPositionQuaternion(const std::vector<double>& v, const std::string& what) {
  if (v.size() != 7) throw std::invalid_argument(what + ": expected 7 numbers x,y,z,qw,qx,qy,qz, got " + std::to_string(v.size()));
  Eigen::Quaterniond q(v[3], v[4], v[5], v[6]);
  const double n = q.norm();
  if (!(std::abs(n - 1.0) <= 0.01)) {
    throw std::invalid_argument(what + ": the quaternion (qw,qx,qy,qz) must have unit length, has " + std::to_string(n));
  }
  q.normalize();
  CameraPose p;
  p.R = q.toRotationMatrix();
  p.t = checkedPosition(Eigen::Vector3d(v[0], v[1], v[2]), what);
  return p;
}

CameraPose fromMatrix(const std::vector<double>& m, const std::string& what) {
  if (m.size() != 16) throw std::invalid_argument(what + ": expected a 4x4 matrix (16 numbers), got " + std::to_string(m.size()));
  Eigen::Matrix4d T;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) T(r, c) = m[static_cast<std::size_t>(4 * r + c)];
  if (!(std::abs(T(3, 0)) + std::abs(T(3, 1)) + std::abs(T(3, 2)) + std::abs(T(3, 3) - 1.0) <= 1e-6)) {
    throw std::invalid_argument(what + ": the last row of the 4x4 matrix must be 0 0 0 1");
  }
  const Eigen::Matrix3d R = T.topLeftCorner<3, 3>();
  // Entries first: huge ones would overflow R^T R to inf - inf = NaN, which no comparison refuses.
  if (!(R.cwiseAbs().maxCoeff() <= 1.001) || !((R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() <= 1e-3) ||
      !(R.determinant() >= 0.99)) {
    throw std::invalid_argument(what + ": the upper-left 3x3 block must be a rotation (orthonormal, determinant +1)");
  }
  CameraPose p;
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(R, Eigen::ComputeFullU | Eigen::ComputeFullV);
  p.R = svd.matrixU() * svd.matrixV().transpose();  // re-orthonormalised
  p.t = checkedPosition(T.topRightCorner<3, 1>(), what);
  return p;
}

}  // namespace

// ---- Cloud files: our own PCD and PLY readers -------------------------------
// Every count and size in a header is checked against the format and against
// the bytes that follow it before anything is allocated, so a hostile header
// can neither overrun the data nor reserve memory the file cannot fill.
namespace {

constexpr std::size_t kMaxFields = 1024;       // fields (PCD) or properties (PLY) per point
constexpr std::uint64_t kMaxCount = 4096;      // values per PCD field (a VFH descriptor has 308)
constexpr std::uint64_t kMaxHeaderNumber = 0xffffffffULL;
constexpr std::uint64_t kLzfMaxExpansion = 88;  // 3 compressed bytes expand to at most 264

[[noreturn]] void fail(const std::filesystem::path& file, int line, const std::string& message) {
  throw io::FileError(file, line > 0 ? "line " + std::to_string(line) : std::string(), message);
}

std::string readCloudFile(const std::filesystem::path& file) {
  std::error_code ec;
  const std::uintmax_t size = std::filesystem::file_size(file, ec);
  if (ec) throw io::FileError(file, "", "cannot read the file size: " + ec.message());
  if (size > kMaxCloudFileBytes) {
    throw io::FileError(file, "", std::to_string(size) + " bytes; a point cloud may have at most " +
                                      std::to_string(kMaxCloudFileBytes) + " bytes");
  }
  std::ifstream in(file, std::ios::binary);
  std::string data(static_cast<std::size_t>(size), '\0');
  if (!in.read(data.data(), static_cast<std::streamsize>(size))) throw io::FileError(file, "", "cannot read the file");
  return data;
}

std::vector<std::string_view> splitWords(std::string_view line) {
  std::vector<std::string_view> words;
  std::size_t i = 0;
  while (i < line.size()) {
    while (i < line.size() && std::isspace(static_cast<unsigned char>(line[i]))) ++i;
    const std::size_t b = i;
    while (i < line.size() && !std::isspace(static_cast<unsigned char>(line[i]))) ++i;
    if (i > b) words.push_back(line.substr(b, i - b));
  }
  return words;
}

/// The line starting at `pos` (without its newline or a trailing CR); pos moves past it.
std::string_view nextLine(std::string_view data, std::size_t& pos) {
  const std::size_t nl = data.find('\n', pos);
  const std::size_t end = nl == std::string_view::npos ? data.size() : nl;
  std::string_view line = data.substr(pos, end - pos);
  pos = nl == std::string_view::npos ? data.size() : nl + 1;
  if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
  return line;
}

bool parseUnsigned(std::string_view word, std::uint64_t max, std::uint64_t& out) {
  const auto r = std::from_chars(word.data(), word.data() + word.size(), out);
  return r.ec == std::errc() && r.ptr == word.data() + word.size() && out <= max;
}

bool parseDouble(std::string_view word, double& out) {
  const auto r = std::from_chars(word.data(), word.data() + word.size(), out);
  return r.ec == std::errc() && r.ptr == word.data() + word.size();
}

/// A scalar type: 'F' float, 'I' signed or 'U' unsigned integer, of `size` bytes.
struct ScalarType {
  char kind = 'F';
  int size = 4;
};

template <typename T>
double decodeAs(const unsigned char* b) {
  T v;
  std::memcpy(&v, b, sizeof v);
  return static_cast<double>(v);
}

/// One value of type t at p (little-endian unless big_endian).
double decodeScalar(const unsigned char* p, ScalarType t, bool big_endian) {
  static_assert(std::endian::native == std::endian::little, "the cloud readers assume a little-endian host");
  unsigned char b[8];
  for (int i = 0; i < t.size; ++i) b[i] = big_endian ? p[t.size - 1 - i] : p[i];
  if (t.kind == 'F') return t.size == 4 ? decodeAs<float>(b) : decodeAs<double>(b);
  const bool s = t.kind == 'I';
  switch (t.size) {
    case 1: return s ? decodeAs<std::int8_t>(b) : decodeAs<std::uint8_t>(b);
    case 2: return s ? decodeAs<std::int16_t>(b) : decodeAs<std::uint16_t>(b);
    case 4: return s ? decodeAs<std::int32_t>(b) : decodeAs<std::uint32_t>(b);
    default: return s ? decodeAs<std::int64_t>(b) : decodeAs<std::uint64_t>(b);
  }
}

std::string describe(ScalarType t) { return std::string("TYPE ") + t.kind + " SIZE " + std::to_string(t.size); }

/// x, y, z must be one float or double each: metres, not pixels or millimetres in integers.
void checkCoordinate(const std::filesystem::path& file, int line, const std::string& name, ScalarType t,
                     const std::string& format_name) {
  if (t.kind != 'F') {
    fail(file, line, name + " is " + format_name + " (expected a float or double coordinate in metres)");
  }
}

/// LZF (liblzf's format, as PCD's binary_compressed uses): literal runs and
/// back-references. False if the input is malformed or does not fill `out` exactly.
bool lzfDecompress(std::string_view in, std::vector<unsigned char>& out) {
  std::size_t ip = 0, op = 0;
  while (ip < in.size()) {
    const unsigned ctrl = static_cast<unsigned char>(in[ip++]);
    if (ctrl < 32) {  // ctrl + 1 literal bytes
      const std::size_t n = ctrl + 1;
      if (n > in.size() - ip || n > out.size() - op) return false;
      std::memcpy(out.data() + op, in.data() + ip, n);
      ip += n;
      op += n;
      continue;
    }
    std::size_t len = ctrl >> 5;  // a back-reference of len + 2 bytes
    if (len == 7) {
      if (ip >= in.size()) return false;
      len += static_cast<unsigned char>(in[ip++]);
    }
    if (ip >= in.size()) return false;
    const std::size_t back = ((ctrl & 0x1fu) << 8) + static_cast<unsigned char>(in[ip++]) + 1;
    len += 2;
    if (back > op || len > out.size() - op) return false;
    for (std::size_t i = 0; i < len; ++i, ++op) out[op] = out[op - back];
  }
  return op == out.size();
}

// ---- PCD --------------------------------------------------------------------

struct PcdField {
  std::string name;
  ScalarType type;
  std::size_t count = 1;
};

struct PcdHeader {
  std::vector<std::string> names;
  std::vector<std::string_view> sizes, types, counts;
  std::uint64_t width = 0, height = 1, points = 0;
  bool has_width = false, has_points = false;
  std::string encoding;
  int data_line = 0;
  std::size_t data_offset = 0;  ///< first byte after the DATA line
  std::vector<PcdField> fields;
  std::size_t xyz[3] = {0, 0, 0};  ///< indices of x, y, z in fields
};

std::uint64_t headerNumber(const std::filesystem::path& file, int line, const std::vector<std::string_view>& w) {
  std::uint64_t v = 0;
  if (w.size() != 2 || !parseUnsigned(w[1], kMaxHeaderNumber, v)) {
    fail(file, line, std::string(w[0]) + ": expected one whole number from 0 to " + std::to_string(kMaxHeaderNumber));
  }
  return v;
}

void pcdHeaderLine(const std::filesystem::path& file, int line, const std::vector<std::string_view>& w, PcdHeader& h) {
  const std::string_view key = w[0];
  const std::vector<std::string_view> values(w.begin() + 1, w.end());
  if (values.size() > kMaxFields) fail(file, line, std::string(key) + ": more than " + std::to_string(kMaxFields) + " values");
  if (key == "VERSION" || key == "VIEWPOINT") return;
  if (key == "FIELDS" || key == "COLUMNS") {
    h.names.assign(values.begin(), values.end());
  } else if (key == "SIZE") {
    h.sizes = values;
  } else if (key == "TYPE") {
    h.types = values;
  } else if (key == "COUNT") {
    h.counts = values;
  } else if (key == "WIDTH") {
    h.width = headerNumber(file, line, w);
    h.has_width = true;
  } else if (key == "HEIGHT") {
    h.height = headerNumber(file, line, w);
  } else if (key == "POINTS") {
    h.points = headerNumber(file, line, w);
    h.has_points = true;
  } else if (key == "DATA") {
    if (values.size() != 1) fail(file, line, "DATA: expected ascii, binary or binary_compressed");
    h.encoding = values[0];
  } else {
    fail(file, line, "not a PCD point cloud: '" + printable(key) +
                         "' is not a PCD header keyword (expected VERSION, FIELDS, SIZE, TYPE, COUNT, WIDTH, HEIGHT, "
                         "VIEWPOINT, POINTS, DATA)");
  }
}

ScalarType pcdType(const std::filesystem::path& file, int line, std::string_view type, std::string_view size) {
  std::uint64_t n = 0;
  const bool size_ok = parseUnsigned(size, 8, n) && (n == 1 || n == 2 || n == 4 || n == 8);
  const bool type_ok = type == "F" || type == "I" || type == "U";
  if (!size_ok || !type_ok || (type == "F" && n != 4 && n != 8)) {
    fail(file, line, "TYPE '" + printable(type) + "' with SIZE '" + printable(size) +
                         "' (expected TYPE F with SIZE 4 or 8, or TYPE I or U with SIZE 1, 2, 4 or 8)");
  }
  return {type[0], static_cast<int>(n)};
}

void buildPcdFields(const std::filesystem::path& file, PcdHeader& h) {
  const int line = h.data_line;
  const std::size_t n = h.names.size();
  if (n == 0) fail(file, line, "no FIELDS line before DATA (expected FIELDS x y z ...)");
  if (h.sizes.size() != n || h.types.size() != n || (!h.counts.empty() && h.counts.size() != n)) {
    fail(file, line, "FIELDS has " + std::to_string(n) + " names but SIZE " + std::to_string(h.sizes.size()) + ", TYPE " +
                         std::to_string(h.types.size()) + " and COUNT " + std::to_string(h.counts.size()) +
                         " values (expected one each per field)");
  }
  for (std::size_t i = 0; i < n; ++i) {
    PcdField f{h.names[i], pcdType(file, line, h.types[i], h.sizes[i]), 1};
    std::uint64_t c = 1;
    if (!h.counts.empty() && (!parseUnsigned(h.counts[i], kMaxCount, c) || c == 0)) {
      fail(file, line, "COUNT '" + printable(h.counts[i]) + "' of field " + printable(f.name) + " (expected 1 to " +
                           std::to_string(kMaxCount) + ")");
    }
    f.count = static_cast<std::size_t>(c);
    h.fields.push_back(std::move(f));
  }
  const char* names[3] = {"x", "y", "z"};
  for (int k = 0; k < 3; ++k) {
    const auto it = std::find_if(h.fields.begin(), h.fields.end(), [&](const PcdField& f) { return f.name == names[k]; });
    if (it == h.fields.end()) throw io::FileError(file, names[k], "field missing (expected x, y, z in metres, camera frame)");
    checkCoordinate(file, line, names[k], it->type, describe(it->type));
    if (it->count != 1) fail(file, line, std::string(names[k]) + " has COUNT " + std::to_string(it->count) + " (expected 1)");
    h.xyz[k] = static_cast<std::size_t>(it - h.fields.begin());
  }
}

void checkPcdPoints(const std::filesystem::path& file, const PcdHeader& h) {
  const int line = h.data_line;
  if (!h.has_width || !h.has_points) fail(file, line, "WIDTH and POINTS must come before DATA");
  if (h.width * h.height != h.points) {
    fail(file, line, "WIDTH x HEIGHT (" + std::to_string(h.width) + " x " + std::to_string(h.height) + ") must equal POINTS (" +
                         std::to_string(h.points) + ")");
  }
  if (h.points == 0) fail(file, line, "POINTS 0 (expected a cloud with points)");
  if (h.points > kMaxCloudPoints) {
    fail(file, line, "POINTS " + std::to_string(h.points) + " (at most " + std::to_string(kMaxCloudPoints) + ")");
  }
  if (h.encoding != "ascii" && h.encoding != "binary" && h.encoding != "binary_compressed") {
    fail(file, line, "DATA '" + printable(h.encoding) + "' (expected ascii, binary or binary_compressed)");
  }
}

PcdHeader parsePcdHeader(std::string_view data, const std::filesystem::path& file) {
  PcdHeader h;
  std::size_t pos = 0;
  int line = 0;
  while (h.encoding.empty()) {
    if (pos >= data.size()) {
      throw io::FileError(file, "", "not a PCD point cloud (expected a PCD header with FIELDS x y z, POINTS > 0 and a DATA line)");
    }
    const std::string_view text = nextLine(data, pos);
    ++line;
    const std::vector<std::string_view> w = splitWords(text);
    if (w.empty() || w[0][0] == '#') continue;
    pcdHeaderLine(file, line, w, h);
  }
  h.data_line = line;
  h.data_offset = pos;
  buildPcdFields(file, h);
  checkPcdPoints(file, h);
  return h;
}

std::size_t pcdPointBytes(const PcdHeader& h) {
  std::size_t n = 0;
  for (const PcdField& f : h.fields) n += static_cast<std::size_t>(f.type.size) * f.count;
  return n;
}

/// Byte offset of each field in a point (binary) and value index (ascii).
std::vector<std::size_t> pcdOffsets(const PcdHeader& h, bool in_bytes) {
  std::vector<std::size_t> off;
  std::size_t o = 0;
  for (const PcdField& f : h.fields) {
    off.push_back(o);
    o += f.count * (in_bytes ? static_cast<std::size_t>(f.type.size) : 1);
  }
  return off;
}

std::vector<Eigen::Vector3d> readPcdBinary(std::string_view body, const PcdHeader& h, const std::filesystem::path& file) {
  const std::size_t point_bytes = pcdPointBytes(h);
  const std::uint64_t need = h.points * point_bytes;
  if (need > body.size()) {
    fail(file, h.data_line, "DATA binary: POINTS " + std::to_string(h.points) + " of " + std::to_string(point_bytes) +
                                " bytes need " + std::to_string(need) + " bytes, the file has " + std::to_string(body.size()) +
                                " after the header");
  }
  const std::vector<std::size_t> off = pcdOffsets(h, true);
  const auto* base = reinterpret_cast<const unsigned char*>(body.data());
  std::vector<Eigen::Vector3d> pts(static_cast<std::size_t>(h.points));
  for (std::size_t i = 0; i < pts.size(); ++i) {
    for (int k = 0; k < 3; ++k) {
      const std::size_t f = h.xyz[k];
      pts[i][k] = decodeScalar(base + i * point_bytes + off[f], h.fields[f].type, false);
    }
  }
  return pts;
}

std::uint32_t readU32le(std::string_view b, std::size_t at) {
  std::uint32_t v = 0;
  for (int i = 3; i >= 0; --i) v = (v << 8) | static_cast<unsigned char>(b[at + static_cast<std::size_t>(i)]);
  return v;
}

/// binary_compressed: u32 compressed size, u32 uncompressed size, LZF data;
/// uncompressed, each field's values for every point are stored together.
std::vector<Eigen::Vector3d> readPcdCompressed(std::string_view body, const PcdHeader& h, const std::filesystem::path& file) {
  const int line = h.data_line;
  if (body.size() < 8) fail(file, line, "DATA binary_compressed: the 8 bytes of the compressed and uncompressed sizes are missing");
  const std::uint64_t packed = readU32le(body, 0), unpacked = readU32le(body, 4);
  const std::uint64_t need = h.points * pcdPointBytes(h);
  const std::string sizes = "compressed size " + std::to_string(packed) + ", uncompressed size " + std::to_string(unpacked);
  if (packed == 0 || packed > body.size() - 8) {
    fail(file, line, "DATA binary_compressed: " + sizes + " (expected a compressed size from 1 to the " +
                         std::to_string(body.size() - 8) + " bytes that follow)");
  }
  if (unpacked != need || unpacked > kLzfMaxExpansion * packed) {
    fail(file, line, "DATA binary_compressed: " + sizes + " (expected " + std::to_string(need) + " uncompressed bytes for POINTS " +
                         std::to_string(h.points) + ", at most " + std::to_string(kLzfMaxExpansion) + " times the compressed size)");
  }
  std::vector<unsigned char> raw(static_cast<std::size_t>(unpacked));
  if (!lzfDecompress(body.substr(8, static_cast<std::size_t>(packed)), raw)) {
    fail(file, line, "DATA binary_compressed: the compressed data is corrupt (it does not expand to " + std::to_string(unpacked) +
                         " bytes)");
  }
  std::vector<std::size_t> block;  // where each field's values start
  std::size_t o = 0;
  for (const PcdField& f : h.fields) {
    block.push_back(o);
    o += static_cast<std::size_t>(h.points) * f.count * static_cast<std::size_t>(f.type.size);
  }
  std::vector<Eigen::Vector3d> pts(static_cast<std::size_t>(h.points));
  for (std::size_t i = 0; i < pts.size(); ++i) {
    for (int k = 0; k < 3; ++k) {
      const std::size_t f = h.xyz[k];
      const std::size_t s = static_cast<std::size_t>(h.fields[f].type.size);
      pts[i][k] = decodeScalar(raw.data() + block[f] + i * s, h.fields[f].type, false);
    }
  }
  return pts;
}

std::vector<Eigen::Vector3d> readPcdAscii(std::string_view body, const PcdHeader& h, const std::filesystem::path& file) {
  const std::vector<std::size_t> idx = pcdOffsets(h, false);
  std::size_t values = 0;
  for (const PcdField& f : h.fields) values += f.count;
  if (h.points * values * 2 > body.size() + 1) {  // each value at least a digit and a separator
    fail(file, h.data_line, "DATA ascii: POINTS " + std::to_string(h.points) + " of " + std::to_string(values) +
                                " values need at least " + std::to_string(h.points * values * 2 - 1) + " bytes, the file has " +
                                std::to_string(body.size()) + " after the header");
  }
  std::vector<Eigen::Vector3d> pts;
  pts.reserve(static_cast<std::size_t>(h.points));
  std::size_t pos = 0;
  int line = h.data_line;
  while (pts.size() < h.points && pos < body.size()) {
    const std::string_view text = nextLine(body, pos);
    ++line;
    const std::vector<std::string_view> w = splitWords(text);
    if (w.empty()) continue;
    if (w.size() != values) {
      fail(file, line, std::to_string(w.size()) + " values (expected " + std::to_string(values) + ", one per FIELDS entry and COUNT)");
    }
    Eigen::Vector3d p;
    for (int k = 0; k < 3; ++k) {
      const std::string_view word = w[idx[h.xyz[k]]];
      if (!parseDouble(word, p[k])) fail(file, line, "'" + printable(word) + "' is not a number");
    }
    pts.push_back(p);
  }
  if (pts.size() < h.points) {
    fail(file, line, "POINTS " + std::to_string(h.points) + " but only " + std::to_string(pts.size()) + " points in the data");
  }
  return pts;
}

std::vector<Eigen::Vector3d> readPcd(std::string_view data, const std::filesystem::path& file) {
  const PcdHeader h = parsePcdHeader(data, file);
  const std::string_view body = data.substr(h.data_offset);
  if (h.encoding == "binary") return readPcdBinary(body, h, file);
  if (h.encoding == "binary_compressed") return readPcdCompressed(body, h, file);
  return readPcdAscii(body, h, file);
}

// ---- PLY --------------------------------------------------------------------

struct PlyProperty {
  std::string name;
  ScalarType type;
  bool is_list = false;
  ScalarType count_type;  ///< of a list's length
};

struct PlyElement {
  std::string name;
  std::uint64_t count = 0;
  std::vector<PlyProperty> properties;
  int line = 0;
};

enum class PlyEncoding { Ascii, Little, Big };

struct PlyHeader {
  PlyEncoding encoding = PlyEncoding::Ascii;
  bool has_format = false;
  std::vector<PlyElement> elements;
  std::size_t data_offset = 0;
  std::size_t vertex = 0;          ///< index of the vertex element
  std::size_t xyz[3] = {0, 0, 0};  ///< indices of x, y, z in its properties
};

bool plyType(std::string_view name, ScalarType& t) {
  static constexpr std::pair<std::string_view, ScalarType> kTypes[] = {
      {"char", {'I', 1}},   {"int8", {'I', 1}},   {"uchar", {'U', 1}},   {"uint8", {'U', 1}},
      {"short", {'I', 2}},  {"int16", {'I', 2}},  {"ushort", {'U', 2}},  {"uint16", {'U', 2}},
      {"int", {'I', 4}},    {"int32", {'I', 4}},  {"uint", {'U', 4}},    {"uint32", {'U', 4}},
      {"float", {'F', 4}},  {"float32", {'F', 4}}, {"double", {'F', 8}}, {"float64", {'F', 8}}};
  for (const auto& [n, type] : kTypes) {
    if (n == name) {
      t = type;
      return true;
    }
  }
  return false;
}

PlyProperty plyProperty(const std::filesystem::path& file, int line, const std::vector<std::string_view>& w) {
  const std::string expected = " (expected 'property TYPE NAME' or 'property list COUNT_TYPE TYPE NAME'; TYPE char, uchar, "
                               "short, ushort, int, uint, float, double or their sized names)";
  PlyProperty p;
  if (w.size() == 3 && plyType(w[1], p.type)) {
    p.name = w[2];
    return p;
  }
  if (w.size() == 5 && w[1] == "list" && plyType(w[2], p.count_type) && plyType(w[3], p.type)) {
    if (p.count_type.kind == 'F') fail(file, line, "a list length of type '" + printable(w[2]) + "' (expected an integer type)");
    p.is_list = true;
    p.name = w[4];
    return p;
  }
  std::string text;
  for (const auto& word : w) {
    if (!text.empty()) text += ' ';
    text.append(word);
  }
  fail(file, line, "'" + printable(text) + "'" + expected);
}

void plyHeaderLine(const std::filesystem::path& file, int line, const std::vector<std::string_view>& w, PlyHeader& h) {
  const std::string_view key = w[0];
  if (key == "comment" || key == "obj_info") return;
  if (key == "format") {
    if (w.size() != 3 || w[2] != "1.0") fail(file, line, "expected 'format ascii|binary_little_endian|binary_big_endian 1.0'");
    if (w[1] == "ascii") h.encoding = PlyEncoding::Ascii;
    else if (w[1] == "binary_little_endian") h.encoding = PlyEncoding::Little;
    else if (w[1] == "binary_big_endian") h.encoding = PlyEncoding::Big;
    else fail(file, line, "format '" + printable(w[1]) + "' (expected ascii, binary_little_endian or binary_big_endian)");
    h.has_format = true;
  } else if (key == "element") {
    PlyElement e;
    if (w.size() != 3 || !parseUnsigned(w[2], kMaxHeaderNumber, e.count)) {
      fail(file, line, "expected 'element NAME COUNT' with COUNT from 0 to " + std::to_string(kMaxHeaderNumber));
    }
    if (h.elements.size() >= kMaxFields) fail(file, line, "more than " + std::to_string(kMaxFields) + " elements");
    e.name = w[1];
    e.line = line;
    h.elements.push_back(std::move(e));
  } else if (key == "property") {
    if (h.elements.empty()) fail(file, line, "a property before any element (expected 'element vertex COUNT' first)");
    auto& props = h.elements.back().properties;
    if (props.size() >= kMaxFields) fail(file, line, "more than " + std::to_string(kMaxFields) + " properties");
    props.push_back(plyProperty(file, line, w));
  } else {
    fail(file, line, "'" + printable(key) + "' is not a PLY header keyword (expected format, comment, element, property, end_header)");
  }
}

void findPlyVertex(const std::filesystem::path& file, PlyHeader& h) {
  const auto it = std::find_if(h.elements.begin(), h.elements.end(), [](const PlyElement& e) { return e.name == "vertex"; });
  if (it == h.elements.end()) throw io::FileError(file, "vertex", "element missing (expected 'element vertex COUNT')");
  h.vertex = static_cast<std::size_t>(it - h.elements.begin());
  if (it->count == 0) fail(file, it->line, "element vertex 0 (expected a cloud with points)");
  if (it->count > kMaxCloudPoints) {
    fail(file, it->line, "element vertex " + std::to_string(it->count) + " (at most " + std::to_string(kMaxCloudPoints) + ")");
  }
  const char* names[3] = {"x", "y", "z"};
  for (int k = 0; k < 3; ++k) {
    const auto p = std::find_if(it->properties.begin(), it->properties.end(), [&](const PlyProperty& q) { return q.name == names[k]; });
    if (p == it->properties.end()) throw io::FileError(file, names[k], "field missing (expected x, y, z in metres, camera frame)");
    if (p->is_list) fail(file, it->line, std::string("vertex property ") + names[k] + " is a list (expected a scalar float or double)");
    checkCoordinate(file, it->line, std::string("vertex property ") + names[k], p->type, "an integer");
    h.xyz[k] = static_cast<std::size_t>(p - it->properties.begin());
  }
}

PlyHeader parsePlyHeader(std::string_view data, const std::filesystem::path& file) {
  PlyHeader h;
  std::size_t pos = 0;
  if (nextLine(data, pos) != "ply") throw io::FileError(file, "", "not a PLY point cloud (expected 'ply' on the first line)");
  int line = 1;
  for (;;) {
    if (pos >= data.size()) fail(file, line, "the header has no end_header line");
    const std::string_view text = nextLine(data, pos);
    ++line;
    const std::vector<std::string_view> w = splitWords(text);
    if (w.empty()) continue;
    if (w[0] == "end_header") break;
    plyHeaderLine(file, line, w, h);
  }
  if (!h.has_format) fail(file, line, "no format line (expected 'format ascii 1.0' or a binary format)");
  h.data_offset = pos;
  findPlyVertex(file, h);
  return h;
}

/// The PLY body as a stream of values: binary (either byte order) or ASCII words.
class PlyBody {
 public:
  PlyBody(std::string_view data, PlyEncoding enc, const std::filesystem::path& file, int line)
      : data_(data), enc_(enc), file_(file), line_(line + 1) {}

  std::size_t remaining() const { return data_.size() - pos_; }
  bool ascii() const { return enc_ == PlyEncoding::Ascii; }

  double scalar(ScalarType t) {
    if (ascii()) return word();
    if (static_cast<std::size_t>(t.size) > remaining()) fail(file_, 0, "the data ends early (truncated binary body)");
    const double v = decodeScalar(reinterpret_cast<const unsigned char*>(data_.data()) + pos_, t, enc_ == PlyEncoding::Big);
    pos_ += static_cast<std::size_t>(t.size);
    return v;
  }

  void property(const PlyProperty& p) {
    if (!p.is_list) {
      (void)scalar(p.type);
      return;
    }
    const double n = scalar(p.count_type);
    const std::size_t min_bytes = ascii() ? 2 : static_cast<std::size_t>(p.type.size);
    if (!(n >= 0) || n != std::floor(n) || n > static_cast<double>(remaining() / min_bytes)) {
      char len[32];
      std::snprintf(len, sizeof len, "%.17g", n);
      fail(file_, ascii() ? line_ : 0, "list property " + printable(p.name) + " has length " + len +
                                           " (expected a whole number the remaining data can hold)");
    }
    for (std::size_t i = 0; i < static_cast<std::size_t>(n); ++i) (void)scalar(p.type);
  }

 private:
  double word() {
    while (pos_ < data_.size() && std::isspace(static_cast<unsigned char>(data_[pos_]))) {
      if (data_[pos_] == '\n') ++line_;
      ++pos_;
    }
    if (pos_ >= data_.size()) fail(file_, line_, "the data ends early (fewer values than the header declares)");
    const std::size_t b = pos_;
    while (pos_ < data_.size() && !std::isspace(static_cast<unsigned char>(data_[pos_]))) ++pos_;
    double v = 0;
    const std::string_view w = data_.substr(b, pos_ - b);
    if (!parseDouble(w, v)) fail(file_, line_, "'" + printable(w) + "' is not a number");
    return v;
  }

  std::string_view data_;
  std::size_t pos_ = 0;
  PlyEncoding enc_;
  const std::filesystem::path& file_;
  int line_;
};

/// The fewest bytes one instance of e can take (lists empty).
std::size_t plyMinBytes(const PlyElement& e, bool ascii) {
  std::size_t n = 0;
  for (const PlyProperty& p : e.properties) n += ascii ? 2 : static_cast<std::size_t>(p.is_list ? p.count_type.size : p.type.size);
  return n;
}

void checkPlySizes(const PlyHeader& h, std::size_t body_bytes, const std::filesystem::path& file) {
  const bool ascii = h.encoding == PlyEncoding::Ascii;
  std::uint64_t need = 0;
  for (std::size_t i = 0; i <= h.vertex; ++i) {
    const PlyElement& e = h.elements[i];
    if (e.count > 0 && e.properties.empty()) fail(file, e.line, "element " + printable(e.name) + " has no properties");
    need += e.count * plyMinBytes(e, ascii);
    if (need > body_bytes + (ascii ? 1 : 0)) {
      fail(file, e.line, "element " + printable(e.name) + " " + std::to_string(e.count) + ": the elements up to the vertices need at least " +
                             std::to_string(need) + " bytes, the file has " + std::to_string(body_bytes) + " after the header");
    }
  }
}

std::vector<Eigen::Vector3d> readPly(std::string_view data, const std::filesystem::path& file) {
  const PlyHeader h = parsePlyHeader(data, file);
  const std::string_view body = data.substr(h.data_offset);
  checkPlySizes(h, body.size(), file);
  int header_lines = 0;
  for (std::size_t i = 0; i < h.data_offset; ++i) header_lines += data[i] == '\n';
  PlyBody in(body, h.encoding, file, header_lines);
  for (std::size_t e = 0; e < h.vertex; ++e) {  // elements before the vertices are skipped
    for (std::uint64_t i = 0; i < h.elements[e].count; ++i)
      for (const PlyProperty& p : h.elements[e].properties) in.property(p);
  }
  const PlyElement& v = h.elements[h.vertex];
  std::vector<Eigen::Vector3d> pts(static_cast<std::size_t>(v.count));
  for (Eigen::Vector3d& pt : pts) {
    for (std::size_t j = 0; j < v.properties.size(); ++j) {
      const PlyProperty& p = v.properties[j];
      const int k = j == h.xyz[0] ? 0 : j == h.xyz[1] ? 1 : j == h.xyz[2] ? 2 : -1;
      if (k >= 0) pt[k] = in.scalar(p.type);
      else in.property(p);
    }
  }
  return pts;
}

}  // namespace

std::vector<Eigen::Vector3d> parseCloud(std::string_view data, CloudFormat format, const std::filesystem::path& file) {
  return format == CloudFormat::Pcd ? readPcd(data, file) : readPly(data, file);
}

CameraPose parseCameraPose(const std::string& spec) {
  const std::filesystem::path file(spec);
  std::error_code ec;
  if (!std::filesystem::is_regular_file(file, ec)) {
    if (spec.find(',') == std::string::npos) {
      throw std::invalid_argument("--camera-pose '" + printable(spec) + "': neither x,y,z,qw,qx,qy,qz nor an existing file");
    }
    return fromPositionQuaternion(numbers(spec), "--camera-pose '" + printable(spec) + "'");
  }
  std::ifstream in(file);
  std::stringstream buf;
  buf << in.rdbuf();
  if (!in) throw io::FileError(file, "", "cannot read the camera pose file");
  const std::string text = buf.str();
  try {
    if (lowerExtension(file) == ".json") {
      const nlohmann::json j = nlohmann::json::parse(text);
      if (j.contains("matrix")) {
        std::vector<double> m;
        for (const auto& row : j.at("matrix"))
          for (const auto& x : row) m.push_back(x.get<double>());
        return fromMatrix(m, "matrix");
      }
      if (!j.contains("position") || !j.contains("quaternion_wxyz")) {
        throw std::invalid_argument("expected {\"position\": [x,y,z], \"quaternion_wxyz\": [w,x,y,z]} or {\"matrix\": 4x4}");
      }
      std::vector<double> v = j.at("position").get<std::vector<double>>();
      if (v.size() != 3) throw std::invalid_argument("position: expected 3 numbers (m)");
      const std::vector<double> q = j.at("quaternion_wxyz").get<std::vector<double>>();
      if (q.size() != 4) throw std::invalid_argument("quaternion_wxyz: expected 4 numbers");
      v.insert(v.end(), q.begin(), q.end());
      return fromPositionQuaternion(v, "position, quaternion_wxyz");
    }
    return fromMatrix(numbers(text), "4x4 matrix");
  } catch (const nlohmann::json::exception& e) {
    throw io::FileError(file, "", std::string("not a camera pose JSON: ") + e.what());
  } catch (const std::invalid_argument& e) {
    throw io::FileError(file, "", e.what());
  }
}

std::vector<Eigen::Vector3d> loadCloud(const std::filesystem::path& file) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(file, ec)) throw io::FileError(file, "", "no such file (expected a .pcd or .ply point cloud)");
  const std::string ext = lowerExtension(file);
  if (ext != ".pcd" && ext != ".ply") {
    throw io::FileError(file, "", "unknown point cloud format '" + printable(ext) + "' (expected .pcd or .ply)");
  }
  const std::vector<Eigen::Vector3d> all = parseCloud(readCloudFile(file), ext == ".pcd" ? CloudFormat::Pcd : CloudFormat::Ply, file);
  std::vector<Eigen::Vector3d> pts;
  pts.reserve(all.size());
  for (const Eigen::Vector3d& p : all) {
    if (p.allFinite() && p.z() > 0.0) pts.push_back(p);
  }
  if (pts.empty()) {
    throw io::FileError(file, "", "no finite point in front of the camera (" + std::to_string(all.size()) +
                                      " points; expected z > 0 in metres, camera frame)");
  }
  std::vector<double> z;
  z.reserve(pts.size());
  for (const auto& p : pts) z.push_back(p.z());
  std::nth_element(z.begin(), z.begin() + static_cast<long>(z.size() / 2), z.end());
  const double median_z = z[z.size() / 2];
  if (median_z > 10.0) {
    throw io::FileError(file, "z", "median depth " + std::to_string(median_z) +
                                       " looks like millimetres (expected metres; a depth camera sees 0.2 to 3 m)");
  }
  return pts;
}

void saveCloud(const std::filesystem::path& file, const std::vector<Eigen::Vector3d>& points_cam) {
  pcl::PointCloud<pcl::PointXYZ> cloud;
  cloud.reserve(points_cam.size());
  for (const auto& p : points_cam) cloud.push_back(pcl::PointXYZ(static_cast<float>(p.x()), static_cast<float>(p.y()), static_cast<float>(p.z())));
  const std::string ext = lowerExtension(file);
  int rc = -1;
  if (ext == ".pcd") {
    rc = pcl::io::savePCDFileBinary(file.string(), cloud);
  } else if (ext == ".ply") {
    rc = pcl::io::savePLYFileBinary(file.string(), cloud);
  } else {
    throw io::FileError(file, "", "unknown point cloud format '" + ext + "' (expected .pcd or .ply)");
  }
  if (rc < 0) throw io::FileError(file, "", "write failed");
}

std::vector<Eigen::Vector3d> toBase(const std::vector<Eigen::Vector3d>& points_cam, const CameraPose& pose) {
  std::vector<Eigen::Vector3d> out;
  out.reserve(points_cam.size());
  for (const auto& p : points_cam) out.push_back(pose.R * p + pose.t);
  return out;
}

std::vector<Eigen::Vector3d> toCamera(const std::vector<Eigen::Vector3d>& points_base, const CameraPose& pose) {
  std::vector<Eigen::Vector3d> out;
  out.reserve(points_base.size());
  for (const auto& p : points_base) out.push_back(pose.R.transpose() * (p - pose.t));
  return out;
}

ScanPath planPathFromCloud(const std::vector<Eigen::Vector3d>& points_base, const Eigen::Vector3d& viewpoint,
                           const ScanPathConfig& cfg) {
  perception::BackSurfaceConfig bc;
  bc.viewpoint = viewpoint;
  const perception::BackSurface surface = perception::BackSurface::fromCloud(points_base, bc);
  return ScanPath::fromSurface(surface, cfg);
}

ScanPathConfig pathRangeFromAnatomy(const sim::Anatomy& anatomy) {
  const Eigen::Vector3d start = anatomy.sweepStartSkin();
  ScanPathConfig pc;
  pc.start_y_m = start.y();
  pc.end_y_m = anatomy.sweepEndSkin().y();
  pc.midline_guess_x_m = start.x();
  return pc;
}

sim::DepthCameraConfig planningCamera(const sim::Twin& twin) {
  sim::DepthCameraConfig camera = twin.config().camera;
  camera.width = 424;
  camera.height = 240;
  return camera;
}

CameraPose cameraPoseOf(const sim::DepthCameraConfig& camera) {
  CameraPose p;
  p.R = camera.R;
  p.t = camera.position;
  return p;
}

}  // namespace sonospine::scan
