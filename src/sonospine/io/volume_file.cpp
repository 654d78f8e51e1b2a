#include "sonospine/io/volume_file.hpp"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <fstream>
#include <map>
#include <string>
#include <vector>

#include <Eigen/LU>

#include "sonospine/io/input_file.hpp"
#include "sonospine/io/metaio.hpp"

namespace sonospine::io {

namespace {

void checkVolume(const std::filesystem::path& path, const imaging::Volume& v) {
  for (int k = 0; k < 3; ++k)
    if (v.size[k] <= 0) throw FileError(path, "sizes", "volume size must be positive along every axis");
  if (v.voxels.size() != v.voxelCount()) throw FileError(path, "", "voxel buffer does not match the volume size");
  if (!v.spacing_mm.allFinite() || (v.spacing_mm.array() <= 0.0).any())
    throw FileError(path, "spacing", "spacing must be positive and finite");
  if (!v.origin_mm.allFinite() || !v.directions.allFinite())
    throw FileError(path, "origin", "origin and directions must be finite");
}

/// Geometry read from a file: finite positive spacing, finite origin, finite
/// axis directions that span space (S9: NaN or inf must not reach the measurement).
void checkReadGeometry(const std::filesystem::path& path, const imaging::Volume& v) {
  if (!v.spacing_mm.allFinite() || (v.spacing_mm.array() <= 0.0).any())
    throw FileError(path, "spacing", "expected finite positive spacings (mm)");
  if (!v.origin_mm.allFinite()) throw FileError(path, "origin", "expected a finite origin (mm)");
  if (!v.directions.allFinite() || !(std::abs(v.directions.determinant()) > 1e-6))
    throw FileError(path, "directions", "expected finite axis directions that span space");
}

/// Sizes from the header, each from 1 to kMaxVolumeAxis, kMaxVolumeVoxels in all.
void setSizes(const std::filesystem::path& path, const std::string& field, const std::string& text,
              const std::vector<std::uint64_t>& sizes, imaging::Volume& v) {
  double voxels = 1.0;
  for (int k = 0; k < 3; ++k) {
    const std::uint64_t n = sizes[static_cast<std::size_t>(k)];
    if (n == 0 || n > static_cast<std::uint64_t>(kMaxVolumeAxis))
      throw FileError(path, field, "expected sizes from 1 to " + std::to_string(kMaxVolumeAxis) + ", got " + text);
    v.size[k] = static_cast<int>(n);
    voxels *= static_cast<double>(n);
  }
  if (voxels > static_cast<double>(kMaxVolumeVoxels))
    throw FileError(path, field, "the volume " + text + " has " + std::to_string(static_cast<std::uint64_t>(voxels)) +
                                     " voxels, more than the cap of " + std::to_string(kMaxVolumeVoxels));
}

std::string lowerExt(const std::filesystem::path& p) {
  std::string e = p.extension().string();
  std::transform(e.begin(), e.end(), e.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return e;
}

void readAll(const std::filesystem::path& path, PayloadReader& payload, imaging::Volume& v, bool compressed) {
  // Check what the file can hold before allocating: a corrupt size must not allocate gigabytes.
  const double need = static_cast<double>(v.voxelCount());
  const double can = static_cast<double>(payload.availableRaw()) * (compressed ? 1032.0 : 1.0);  // deflate's limit
  if (can < need)
    throw FileError(path, "data", "truncated: the sizes need " + std::to_string(v.voxelCount()) +
                                      " voxel bytes but the file holds " + std::to_string(payload.availableRaw()) +
                                      (compressed ? " compressed bytes" : " bytes"));
  v.voxels.resize(v.voxelCount());
  const std::size_t got = payload.read(v.voxels.data(), v.voxels.size());
  if (got < v.voxels.size())
    throw FileError(path, "data", "truncated: expected " + std::to_string(v.voxels.size()) + " voxel bytes, got " +
                                      std::to_string(got) + " (" + payload.problem() + ")");
  if (compressed)
    if (const std::string problem = payload.verifyEnd(); !problem.empty()) throw FileError(path, "data", problem);
}

/// "(a,b,c)" -> 3 numbers.
Eigen::Vector3d parseVector(const std::filesystem::path& path, const std::string& field, std::string_view s) {
  s = trim(s);
  if (s.size() < 2 || s.front() != '(' || s.back() != ')')
    throw FileError(path, field, "expected a vector like (1,0,0), got '" + std::string(s) + "'");
  std::string inner(s.substr(1, s.size() - 2));
  std::replace(inner.begin(), inner.end(), ',', ' ');
  const std::vector<double> n = parseNumbers(path, field, trim(inner), 3);
  return {n[0], n[1], n[2]};
}

std::string vectorText(const Eigen::Vector3d& v) {
  std::string s(1, '(');
  for (int k = 0; k < 3; ++k) {
    if (k) s += ',';
    s += formatNumber(v[k]);
  }
  s += ')';
  return s;
}

}  // namespace

// ---------------------------------------------------------------- NRRD

void writeNrrd(const std::filesystem::path& path, const imaging::Volume& volume, const VolumeWriteOptions& options) {
  checkVolume(path, volume);
  std::string h = "NRRD0004\n";
  h += "# sonospine volume; format: http://teem.sourceforge.net/nrrd/format.html\n";
  h += "type: uint8\n";
  h += "dimension: 3\n";
  h += "space: left-posterior-superior\n";
  h += "sizes: " + std::to_string(volume.size[0]) + " " + std::to_string(volume.size[1]) + " " +
       std::to_string(volume.size[2]) + "\n";
  h += "space directions:";
  for (int k = 0; k < 3; ++k) {
    h += ' ';
    h += vectorText(volume.directions.col(k) * volume.spacing_mm[k]);
  }
  h += "\n";
  h += "kinds: domain domain domain\n";
  h += std::string("encoding: ") + (options.compress ? "gzip" : "raw") + "\n";
  h += "space origin: ";
  h += vectorText(volume.origin_mm);
  h += '\n';
  h += "space units: \"mm\" \"mm\" \"mm\"\n";
  h += "\n";
  writeFileAtomically(path, [&](std::ofstream& out) {
    out.write(h.data(), static_cast<std::streamsize>(h.size()));
    if (options.compress) {
      const std::vector<std::uint8_t> z = compressBytes(volume.voxels.data(), volume.voxels.size(), true);
      out.write(reinterpret_cast<const char*>(z.data()), static_cast<std::streamsize>(z.size()));
    } else {
      out.write(reinterpret_cast<const char*>(volume.voxels.data()), static_cast<std::streamsize>(volume.voxels.size()));
    }
  });
}

imaging::Volume readNrrd(const std::filesystem::path& path) {
  std::ifstream in = openInputFile(path);
  std::string line;
  bool too_long = false;
  if (!getBoundedLine(in, line, 64, too_long) || line.rfind("NRRD000", 0) != 0)
    throw FileError(path, "magic", "not a NRRD file (expected the first line 'NRRD000x')");
  std::uint64_t offset = line.size() + 1;
  std::map<std::string, std::string> f;
  bool ended = false;
  while (getBoundedLine(in, line, kMaxMetaLineChars, too_long)) {
    offset += line.size() + (in.eof() ? 0 : 1);
    if (offset > kMaxMetaHeaderBytes) throw FileError(path, "header", "longer than " + std::to_string(kMaxMetaHeaderBytes) + " bytes");
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty()) {
      ended = true;
      break;
    }
    if (line[0] == '#') continue;
    const auto kv = line.find(":=");
    const auto colon = line.find(": ");
    if (kv != std::string::npos && (colon == std::string::npos || kv < colon)) continue;  // key/value pairs
    if (colon == std::string::npos) throw FileError(path, "header", "expected 'field: value', got '" + line + "'");
    f[std::string(trim(line.substr(0, colon)))] = std::string(trim(line.substr(colon + 2)));
  }
  if (too_long) throw FileError(path, "header", "a line longer than " + std::to_string(kMaxMetaLineChars) + " characters");
  std::string data_file_field;
  if (auto it = f.find("data file"); it != f.end()) data_file_field = it->second;
  else if (auto it2 = f.find("datafile"); it2 != f.end()) data_file_field = it2->second;
  if (!ended && data_file_field.empty())
    throw FileError(path, "header", "the header does not end with an empty line (file truncated?)");
  const auto require = [&](const std::string& key) -> const std::string& {
    auto it = f.find(key);
    if (it == f.end()) throw FileError(path, key, "missing");
    return it->second;
  };
  const std::string& type = require("type");
  if (type != "uint8" && type != "uchar" && type != "unsigned char" && type != "uint8_t")
    throw FileError(path, "type", "expected uint8, got '" + type + "'");
  if (parseCounts(path, "dimension", require("dimension"), 1)[0] != 3)
    throw FileError(path, "dimension", "expected 3, got " + require("dimension"));
  const std::vector<std::uint64_t> sizes = parseCounts(path, "sizes", require("sizes"), 3);
  imaging::Volume v;
  setSizes(path, "sizes", require("sizes"), sizes, v);
  const std::string enc = require("encoding");
  bool gz = false;
  if (enc == "gzip" || enc == "gz")
    gz = true;
  else if (enc != "raw")
    throw FileError(path, "encoding", "expected raw or gzip, got '" + enc + "'");
  bool ras = false;
  if (auto it = f.find("space"); it != f.end()) {
    const std::string& s = it->second;
    if (s == "right-anterior-superior" || s == "RAS")
      ras = true;
    else if (s != "left-posterior-superior" && s != "LPS")
      throw FileError(path, "space", "expected left-posterior-superior or right-anterior-superior, got '" + s + "'");
  }
  if (auto it = f.find("space directions"); it != f.end()) {
    std::string s = it->second;
    // three "(a,b,c)" groups, possibly with spaces inside
    std::vector<std::string> groups;
    std::size_t p = 0;
    while ((p = s.find('(', p)) != std::string::npos) {
      const std::size_t q = s.find(')', p);
      if (q == std::string::npos) break;
      groups.push_back(s.substr(p, q - p + 1));
      p = q + 1;
    }
    if (groups.size() != 3)
      throw FileError(path, "space directions", "expected 3 vectors like (0.5,0,0), got '" + s + "'");
    for (int k = 0; k < 3; ++k) {
      const Eigen::Vector3d d = parseVector(path, "space directions", groups[static_cast<std::size_t>(k)]);
      const double n = d.norm();
      if (!(n > 0.0) || !std::isfinite(n)) throw FileError(path, "space directions", "axis " + std::to_string(k) + " has no length");
      v.spacing_mm[k] = n;
      v.directions.col(k) = d / n;
    }
  } else if (auto it2 = f.find("spacings"); it2 != f.end()) {
    const std::vector<double> s = parseNumbers(path, "spacings", it2->second, 3);
    for (int k = 0; k < 3; ++k) {
      if (!(s[k] > 0.0)) throw FileError(path, "spacings", "expected positive spacings, got '" + it2->second + "'");
      v.spacing_mm[k] = s[k];
    }
  }
  if (auto it = f.find("space origin"); it != f.end()) v.origin_mm = parseVector(path, "space origin", it->second);
  if (ras) {
    // RAS -> LPS: negate the first two world coordinates.
    v.origin_mm.head<2>() *= -1.0;
    v.directions.topRows<2>() *= -1.0;
  }
  std::filesystem::path data_path = path;
  if (!data_file_field.empty()) {
    if (data_file_field.rfind("LIST", 0) == 0 || data_file_field.find('%') != std::string::npos)
      throw FileError(path, "data file", "expected one detached data file, got '" + data_file_field + "'");
    data_path = path.parent_path() / data_file_field;
    offset = 0;
    if (!std::filesystem::exists(data_path))
      throw FileError(path, "data file", "'" + data_path.string() + "' does not exist");
  }
  in.close();
  checkReadGeometry(path, v);
  PayloadReader payload(data_path, offset, gz);
  readAll(path, payload, v, gz);
  return v;
}

// ---------------------------------------------------------------- MetaImage

void writeMetaImage(const std::filesystem::path& path, const imaging::Volume& volume, const VolumeWriteOptions& options) {
  checkVolume(path, volume);
  const bool local = lowerExt(path) != ".mhd";
  std::vector<std::uint8_t> z;
  if (options.compress) z = compressBytes(volume.voxels.data(), volume.voxels.size(), false);
  double tm[9];
  for (int k = 0; k < 3; ++k)
    for (int r = 0; r < 3; ++r) tm[3 * k + r] = volume.directions(r, k);  // axis k's direction, as ITK writes it
  std::string h;
  h += "ObjectType = Image\n";
  h += "NDims = 3\n";
  h += "BinaryData = True\n";
  h += "BinaryDataByteOrderMSB = False\n";
  h += std::string("CompressedData = ") + (options.compress ? "True" : "False") + "\n";
  if (options.compress) h += "CompressedDataSize = " + std::to_string(z.size()) + "\n";
  h += "TransformMatrix = " + formatNumbers(tm, 9) + "\n";
  h += "Offset = " + formatNumbers(volume.origin_mm.data(), 3) + "\n";
  h += "CenterOfRotation = 0 0 0\n";
  h += "ElementSpacing = " + formatNumbers(volume.spacing_mm.data(), 3) + "\n";
  h += "DimSize = " + std::to_string(volume.size[0]) + " " + std::to_string(volume.size[1]) + " " +
       std::to_string(volume.size[2]) + "\n";
  h += "ElementType = MET_UCHAR\n";
  const std::uint8_t* data = options.compress ? z.data() : volume.voxels.data();
  const std::size_t n = options.compress ? z.size() : volume.voxels.size();
  if (local) {
    h += "ElementDataFile = LOCAL\n";
    writeFileAtomically(path, [&](std::ofstream& out) {
      out.write(h.data(), static_cast<std::streamsize>(h.size()));
      out.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(n));
    });
    return;
  }
  std::filesystem::path raw = path;
  raw.replace_extension(options.compress ? ".zraw" : ".raw");
  h += "ElementDataFile = " + raw.filename().string() + "\n";
  writeFileAtomically(raw, [&](std::ofstream& out) { out.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(n)); });
  writeFileAtomically(path, [&](std::ofstream& out) { out.write(h.data(), static_cast<std::streamsize>(h.size())); });
}

namespace {

/// MetaImage `HeaderSize` of a detached data file: bytes to skip, from 0 to the
/// file's size, or -1 (the data is the last voxelCount() bytes, raw data only).
std::uint64_t headerSize(const std::filesystem::path& path, const std::string& text, const std::filesystem::path& data_path,
                         const imaging::Volume& v, bool compressed) {
  const double s = parseNumbers(path, "HeaderSize", text, 1)[0];
  const std::uint64_t fsz = checkInputFile(data_path);
  if (s == -1.0) {
    if (compressed) throw FileError(path, "HeaderSize", "-1 (data at the end) is only defined for raw data");
    if (fsz < v.voxelCount())
      throw FileError(path, "HeaderSize", "-1, but the data file holds " + std::to_string(fsz) + " bytes, fewer than " +
                                              std::to_string(v.voxelCount()) + " voxels");
    return fsz - v.voxelCount();
  }
  if (!(s >= 0.0) || s != std::floor(s) || s > static_cast<double>(fsz))
    throw FileError(path, "HeaderSize", "expected -1 or a whole number of bytes from 0 to the data file's " +
                                            std::to_string(fsz) + ", got '" + text + "'");
  return static_cast<std::uint64_t>(s);
}

}  // namespace

imaging::Volume readMetaImage(const std::filesystem::path& path) {
  std::ifstream in = openInputFile(path);
  const MetaHeader h = readMetaHeader(path, in);
  in.close();
  if (!h.complete) throw FileError(path, "ElementDataFile", "missing (header truncated, or not a MetaImage file)");
  const auto require = [&](const std::string& key) -> const std::string& {
    const std::string* v = h.find(key);
    if (!v) throw FileError(path, key, "missing");
    return *v;
  };
  if (const std::string* o = h.find("ObjectType"); o && !iequals(*o, "Image"))
    throw FileError(path, "ObjectType", "expected Image, got '" + *o + "'");
  if (parseCounts(path, "NDims", require("NDims"), 1)[0] != 3)
    throw FileError(path, "NDims", "expected 3, got " + require("NDims"));
  const std::vector<std::uint64_t> dims = parseCounts(path, "DimSize", require("DimSize"), 3);
  imaging::Volume v;
  setSizes(path, "DimSize", require("DimSize"), dims, v);
  if (require("ElementType") != "MET_UCHAR")
    throw FileError(path, "ElementType", "expected MET_UCHAR, got '" + require("ElementType") + "'");
  if (const std::string* ch = h.find("ElementNumberOfChannels"); ch && parseCounts(path, "ElementNumberOfChannels", *ch, 1)[0] != 1)
    throw FileError(path, "ElementNumberOfChannels", "expected 1, got " + *ch);
  if (const std::string* b = h.find("BinaryData"); b && !parseBool(path, "BinaryData", *b))
    throw FileError(path, "BinaryData", "ASCII data is not supported (expected True)");
  const std::string* sp = h.find("ElementSpacing");
  if (!sp) sp = h.find("ElementSize");
  if (sp) {
    const std::vector<double> s = parseNumbers(path, "ElementSpacing", *sp, 3);
    for (int k = 0; k < 3; ++k) {
      if (!(s[k] > 0.0)) throw FileError(path, "ElementSpacing", "expected positive values, got '" + *sp + "'");
      v.spacing_mm[k] = s[k];
    }
  }
  for (const char* key : {"Offset", "Position", "Origin"})
    if (const std::string* o = h.find(key)) {
      const std::vector<double> s = parseNumbers(path, key, *o, 3);
      v.origin_mm = Eigen::Vector3d(s[0], s[1], s[2]);
      break;
    }
  for (const char* key : {"TransformMatrix", "Rotation", "Orientation"})
    if (const std::string* o = h.find(key)) {
      const std::vector<double> s = parseNumbers(path, key, *o, 9);
      for (int k = 0; k < 3; ++k)
        for (int r = 0; r < 3; ++r) v.directions(r, k) = s[static_cast<std::size_t>(3 * k + r)];
      break;
    }
  bool compressed = false;
  std::uint64_t csize = 0;
  if (const std::string* c = h.find("CompressedData")) compressed = parseBool(path, "CompressedData", *c);
  if (const std::string* c = h.find("CompressedDataSize"); c && compressed)
    csize = parseCounts(path, "CompressedDataSize", *c, 1)[0];
  std::filesystem::path data_path = path;
  std::uint64_t offset = h.data_offset;
  const std::string& edf = require("ElementDataFile");
  if (edf != "LOCAL") {
    if (edf.rfind("LIST", 0) == 0 || edf.find('%') != std::string::npos)
      throw FileError(path, "ElementDataFile", "expected LOCAL or one data file name, got '" + edf + "'");
    data_path = path.parent_path() / edf;
    offset = 0;
    if (!std::filesystem::exists(data_path))
      throw FileError(path, "ElementDataFile", "data file '" + data_path.string() + "' does not exist");
    if (const std::string* hs = h.find("HeaderSize")) offset = headerSize(path, *hs, data_path, v, compressed);
  }
  checkReadGeometry(path, v);
  PayloadReader payload(data_path, offset, compressed, csize);
  readAll(path, payload, v, compressed);
  return v;
}

void writeVolume(const std::filesystem::path& path, const imaging::Volume& volume, const VolumeWriteOptions& options) {
  const std::string e = lowerExt(path);
  if (e == ".nrrd") return writeNrrd(path, volume, options);
  if (e == ".mha" || e == ".mhd") return writeMetaImage(path, volume, options);
  throw FileError(path, "", "unknown volume format (expected .nrrd, .mha or .mhd)");
}

imaging::Volume readVolume(const std::filesystem::path& path) {
  const std::string e = lowerExt(path);
  if (e == ".nrrd" || e == ".nhdr") return readNrrd(path);
  if (e == ".mha" || e == ".mhd") return readMetaImage(path);
  throw FileError(path, "", "unknown volume format (expected .nrrd, .nhdr, .mha or .mhd)");
}

}  // namespace sonospine::io
