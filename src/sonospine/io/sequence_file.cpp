#include "sonospine/io/sequence_file.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <optional>

#include "sonospine/imaging/transform_repository.hpp"
#include "sonospine/io/input_file.hpp"
#include "sonospine/io/metaio.hpp"

namespace sonospine::io {

namespace {

constexpr std::size_t kCountWidth = 10;  // digits reserved for the frame count in DimSize
constexpr std::string_view kPadName = "SonospinePadding";
constexpr std::string_view kPadKey = "SonospinePadding =";
constexpr std::string_view kDataLine = "ElementDataFile = LOCAL\n";
constexpr std::size_t kPage = 4096;

std::string paddingLine(std::size_t bytes) {
  // bytes >= kPadKey.size() + 1
  std::string s(kPadKey);
  s.append(bytes - kPadKey.size() - 1, ' ');
  s += '\n';
  return s;
}

std::string errnoText() { return std::strerror(errno); }

void pwriteAll(const std::filesystem::path& file, int fd, const void* data, std::size_t n, std::uint64_t off) {
  const auto* p = static_cast<const char*>(data);
  while (n > 0) {
    const ssize_t k = ::pwrite(fd, p, n, static_cast<off_t>(off));
    if (k < 0) {
      if (errno == EINTR) continue;
      throw FileError(file, "", "write failed: " + errnoText());
    }
    p += k;
    n -= static_cast<std::size_t>(k);
    off += static_cast<std::uint64_t>(k);
  }
}

void preadAll(const std::filesystem::path& file, int fd, void* data, std::size_t n, std::uint64_t off) {
  auto* p = static_cast<char*>(data);
  while (n > 0) {
    const ssize_t k = ::pread(fd, p, n, static_cast<off_t>(off));
    if (k < 0) {
      if (errno == EINTR) continue;
      throw FileError(file, "", "read failed: " + errnoText());
    }
    if (k == 0) throw FileError(file, "", "unexpected end of file while regrowing the header");
    p += k;
    n -= static_cast<std::size_t>(k);
    off += static_cast<std::uint64_t>(k);
  }
}

void syncFd(const std::filesystem::path& file, int fd) {
  if (::fdatasync(fd) != 0) throw FileError(file, "", "fdatasync failed: " + errnoText());
}

void syncDirOf(const std::filesystem::path& file) {
  const std::filesystem::path dir = file.has_parent_path() ? file.parent_path() : std::filesystem::path(".");
  const int d = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (d >= 0) {
    ::fsync(d);
    ::close(d);
  }
}

bool validFieldName(std::string_view k) {
  if (k.empty()) return false;
  return std::all_of(k.begin(), k.end(), [](char c) {
    return (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '_' || c == '-' ||
           c == '.';
  });
}

bool validFieldValue(std::string_view v) {
  return v.find_first_of("\r\n") == std::string_view::npos && trim(v).size() == v.size();
}

std::filesystem::path tmpPath(const std::filesystem::path& p) {
  std::filesystem::path t = p;
  t += ".tmp";
  return t;
}

}  // namespace

SequenceFileWriter::SequenceFileWriter(const std::filesystem::path& path, SequenceWriterOptions options)
    : path_(path), opt_(std::move(options)) {
  const std::size_t s = opt_.slot_bytes;
  if (s < 256 || s > kPage || (s & (s - 1)) != 0)
    throw FileError(path_, "slot_bytes", "expected a power of two from 256 to 4096, got " + std::to_string(s));
  if (opt_.width <= 0 || opt_.height <= 0)
    throw FileError(path_, "DimSize", "frame size must be positive, got " + std::to_string(opt_.width) + " x " +
                                          std::to_string(opt_.height));
  if (!validFieldName(opt_.transform_name)) throw FileError(path_, "transform_name", "invalid name '" + opt_.transform_name + "'");
  for (const auto& [k, v] : opt_.global_fields)
    if (!validFieldName(k) || !validFieldValue(v) || k.rfind("Seq_Frame", 0) == 0 || k == "ElementDataFile")
      throw FileError(path_, k, "invalid global field (name [A-Za-z0-9_.-], value on one line)");
  if (opt_.image_to_probe && !opt_.image_to_probe->allFinite())
    throw FileError(path_, "ImageToProbeTransform", "calibration has non-finite entries");
  frame_bytes_ = static_cast<std::uint64_t>(opt_.width) * static_cast<std::uint64_t>(opt_.height);
  capacity_ = std::max<std::size_t>(1, opt_.initial_capacity);
  const std::string g = globalHeader(0);
  global_bytes_ = g.size();
  count_offset_ = g.find("DimSize = ") + std::string("DimSize = ").size() + std::to_string(opt_.width).size() + 1 +
                  std::to_string(opt_.height).size() + 1;
  if (count_offset_ / kPage != (count_offset_ + kCountWidth - 1) / kPage)
    throw FileError(path_, "DimSize", "internal: frame count field straddles a page");
  std::error_code ec;
  std::filesystem::remove(tmpPath(path_), ec);  // left over from a crash while regrowing
  createFile(path_, capacity_, fd_);
}

SequenceFileWriter::~SequenceFileWriter() {
  try {
    close();
  } catch (...) {
  }
}

std::string SequenceFileWriter::globalHeader(std::size_t count) const {
  std::string h;
  h += "ObjectType = Image\n";
  h += "NDims = 3\n";
  h += "BinaryData = True\n";
  h += "BinaryDataByteOrderMSB = False\n";
  h += "CompressedData = False\n";
  std::string n = std::to_string(count);
  n.resize(kCountWidth, ' ');
  h += "DimSize = " + std::to_string(opt_.width) + " " + std::to_string(opt_.height) + " " + n + "\n";
  h += "ElementSpacing = 1 1 1\n";
  h += "Kinds = domain domain list\n";
  h += "ElementType = MET_UCHAR\n";
  h += "UltrasoundImageOrientation = MF\n";
  h += "UltrasoundImageType = BRIGHTNESS\n";
  if (opt_.image_to_probe) {
    double v[16];
    for (int r = 0; r < 4; ++r)
      for (int c = 0; c < 4; ++c) v[4 * r + c] = (*opt_.image_to_probe)(r, c);
    h += "ImageToProbeTransform = " + formatNumbers(v, 16) + "\n";
  }
  for (const auto& [k, v] : opt_.global_fields) h += k + " = " + v + "\n";
  const std::size_t s = opt_.slot_bytes;
  const std::size_t padded = (h.size() + kPadKey.size() + 1 + s - 1) / s * s;
  h += paddingLine(padded - h.size());
  return h;
}

std::string SequenceFileWriter::emptySlot() const { return paddingLine(opt_.slot_bytes); }

std::string SequenceFileWriter::frameSlot(std::size_t index, const imaging::TrackedFrame& f) const {
  const std::string label = frameLabel(index);
  const std::string& t = opt_.transform_name;
  const bool finite = f.probe_to_tracker.allFinite();
  double v[16];
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) v[4 * r + c] = finite ? f.probe_to_tracker(r, c) : (r == c ? 1.0 : 0.0);
  std::string s;
  s += label + "_" + t + "Transform = " + formatNumbers(v, 16) + "\n";
  s += label + "_" + t + "TransformStatus = " + ((f.transform_ok && finite) ? "OK" : "INVALID") + "\n";
  s += label + "_Timestamp = " + formatNumber(std::isfinite(f.timestamp_s) ? f.timestamp_s : 0.0) + "\n";
  s += label + "_ImageStatus = " + (f.image_ok ? "OK" : "INVALID") + "\n";
  for (const auto& [k, val] : f.fields) {
    if (!validFieldName(k) || !validFieldValue(val))
      throw FileError(path_, label + "_" + k, "invalid frame field (name [A-Za-z0-9_.-], value on one line)");
    if (k == "Timestamp" || k == "ImageStatus" || k == t + "Transform" || k == t + "TransformStatus")
      throw FileError(path_, label + "_" + k, "reserved field name; set it through the TrackedFrame members");
    s += label + "_" + k + " = " + val + "\n";
  }
  const std::size_t room = opt_.slot_bytes - kPadKey.size() - 1;
  if (s.size() > room)
    throw FileError(path_, label, "frame fields take " + std::to_string(s.size()) + " bytes, more than the " +
                                      std::to_string(room) + " a slot of " + std::to_string(opt_.slot_bytes) +
                                      " bytes holds (raise slot_bytes)");
  s += paddingLine(opt_.slot_bytes - s.size());
  return s;
}

void SequenceFileWriter::createFile(const std::filesystem::path& file, std::size_t capacity, int& fd) const {
  const std::filesystem::path tmp = tmpPath(file);
  const int f = ::open(tmp.c_str(), O_RDWR | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (f < 0) throw FileError(file, "", "cannot create " + tmp.string() + ": " + errnoText());
  try {
    std::string h = globalHeader(0);
    const std::string slot = emptySlot();
    h.reserve(h.size() + capacity * slot.size() + kDataLine.size());
    for (std::size_t i = 0; i < capacity; ++i) h += slot;
    h += kDataLine;
    pwriteAll(file, f, h.data(), h.size(), 0);
    if (opt_.sync_each_frame) syncFd(file, f);
    if (::rename(tmp.c_str(), file.c_str()) != 0) throw FileError(file, "", "cannot create the file: " + errnoText());
    if (opt_.sync_each_frame) syncDirOf(file);
  } catch (...) {
    ::close(f);
    ::unlink(tmp.c_str());
    throw;
  }
  fd = f;
}

void SequenceFileWriter::grow() {
  const std::size_t new_cap = capacity_ * 2;
  const std::filesystem::path tmp = tmpPath(path_);
  const int f = ::open(tmp.c_str(), O_RDWR | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (f < 0) throw FileError(path_, "", "cannot create " + tmp.string() + ": " + errnoText());
  try {
    const std::size_t s = opt_.slot_bytes;
    std::string h = globalHeader(count_);
    std::string slots(count_ * s, '\0');
    preadAll(path_, fd_, slots.data(), slots.size(), global_bytes_);
    h += slots;
    const std::string empty = emptySlot();
    for (std::size_t i = count_; i < new_cap; ++i) h += empty;
    h += kDataLine;
    pwriteAll(path_, f, h.data(), h.size(), 0);
    const std::uint64_t old_data = global_bytes_ + capacity_ * s + kDataLine.size();
    const std::uint64_t new_data = h.size();
    std::vector<char> buf(std::size_t{4} << 20);
    const std::uint64_t total = count_ * frame_bytes_;
    for (std::uint64_t done = 0; done < total;) {
      const std::size_t k = static_cast<std::size_t>(std::min<std::uint64_t>(buf.size(), total - done));
      preadAll(path_, fd_, buf.data(), k, old_data + done);
      pwriteAll(path_, f, buf.data(), k, new_data + done);
      done += k;
    }
    if (opt_.sync_each_frame) syncFd(path_, f);
    if (::rename(tmp.c_str(), path_.c_str()) != 0) throw FileError(path_, "", "cannot replace the file: " + errnoText());
    if (opt_.sync_each_frame) syncDirOf(path_);
  } catch (...) {
    ::close(f);
    ::unlink(tmp.c_str());
    throw;
  }
  ::close(fd_);
  fd_ = f;
  capacity_ = new_cap;
}

void SequenceFileWriter::patchCount() {
  std::string n = std::to_string(count_);
  n.resize(kCountWidth, ' ');
  pwriteAll(path_, fd_, n.data(), n.size(), count_offset_);
}

void SequenceFileWriter::append(const imaging::TrackedFrame& frame) {
  if (fd_ < 0) throw FileError(path_, "", "append after close");
  if (frame.image.width != opt_.width || frame.image.height != opt_.height ||
      frame.image.pixels.size() != frame_bytes_)
    throw FileError(path_, frameLabel(count_),
                    "frame is " + std::to_string(frame.image.width) + " x " + std::to_string(frame.image.height) +
                        ", the sequence is " + std::to_string(opt_.width) + " x " + std::to_string(opt_.height));
  const std::string slot = frameSlot(count_, frame);  // validates before touching the file
  if (count_ == capacity_) grow();
  const std::uint64_t data = global_bytes_ + capacity_ * opt_.slot_bytes + kDataLine.size();
  // 1. pixels beyond the counted frames, 2. the slot (one single-page write),
  // 3. the count. A kill between any two steps leaves a valid file with count_ frames.
  pwriteAll(path_, fd_, frame.image.pixels.data(), frame_bytes_, data + count_ * frame_bytes_);
  pwriteAll(path_, fd_, slot.data(), slot.size(), global_bytes_ + count_ * opt_.slot_bytes);
  if (opt_.sync_each_frame) syncFd(path_, fd_);
  ++count_;
  patchCount();
  if (opt_.sync_each_frame) syncFd(path_, fd_);
}

void SequenceFileWriter::close() {
  if (fd_ < 0) return;
  const int f = fd_;
  fd_ = -1;
  const bool sync_failed = opt_.sync_each_frame && ::fsync(f) != 0;
  if (::close(f) != 0 || sync_failed) throw FileError(path_, "", "closing failed: " + errnoText());
}

// ---------------------------------------------------------------------------

namespace {

/// The global fields of a sequence: frame size and count, pixel encoding and
/// where the pixel data is.
struct SequenceLayout {
  int width = 0;
  int height = 0;
  std::size_t frames_declared = 0;
  bool compressed = false;
  std::uint64_t compressed_size = 0;
  bool flip_x = false, flip_y = false;  // image orientation to MF
  std::filesystem::path data_file;
  std::uint64_t data_offset = 0;
  std::uint64_t frameBytes() const { return static_cast<std::uint64_t>(width) * static_cast<std::uint64_t>(height); }
};

using FieldMap = std::map<std::string, std::string>;

const std::string& requireField(const std::filesystem::path& path, const MetaHeader& h, const std::string& key) {
  const std::string* v = h.find(key);
  if (!v) throw FileError(path, key, "missing");
  return *v;
}

/// Step 1a: ObjectType, NDims, DimSize (frame size and count), checked against the caps.
void parseDimensions(const std::filesystem::path& path, const MetaHeader& h, const SequenceReadOptions& options,
                     SequenceLayout& lay) {
  if (!iequals(requireField(path, h, "ObjectType"), "Image"))
    throw FileError(path, "ObjectType", "expected Image, got '" + requireField(path, h, "ObjectType") + "'");
  const std::uint64_t ndims = parseCounts(path, "NDims", requireField(path, h, "NDims"), 1)[0];
  if (ndims != 3 && ndims != 4)
    throw FileError(path, "NDims", "expected 3 (2D frames + time) or 4, got " + std::to_string(ndims));
  const std::string& dim_text = requireField(path, h, "DimSize");
  const std::vector<std::uint64_t> dims = parseCounts(path, "DimSize", dim_text, static_cast<int>(ndims));
  if (ndims == 4 && dims[2] != 1)
    throw FileError(path, "DimSize", "expected 2D frames (third size 1 with NDims = 4), got " + dim_text);
  if (dims[0] == 0 || dims[1] == 0 || dims[0] > 65536 || dims[1] > 65536)
    throw FileError(path, "DimSize", "expected a frame size from 1 x 1 to 65536 x 65536, got " + dim_text);
  lay.width = static_cast<int>(dims[0]);
  lay.height = static_cast<int>(dims[1]);
  lay.frames_declared = static_cast<std::size_t>(dims.back());
  // One frame must fit the cap before anything is allocated (a 1 KB header may
  // declare a 4 GB frame, a small zlib stream inflate to it). The frame count is
  // not checked here: a corrupt count is recovered from as a truncation.
  if (lay.frameBytes() > options.max_pixel_bytes)
    throw FileError(path, "DimSize",
                    "declares frames of " + std::to_string(lay.width) + " x " + std::to_string(lay.height) + " pixels = " +
                        std::to_string(lay.frameBytes()) + " bytes, more than the cap of " +
                        std::to_string(options.max_pixel_bytes) + " bytes of pixel data (SequenceReadOptions::max_pixel_bytes)");
}

/// Step 1b: element type, channels, binary and compressed data, image orientation and type.
void parseEncoding(const std::filesystem::path& path, const MetaHeader& h, SequenceLayout& lay) {
  if (const std::string* et = h.find("ElementType"); !et || *et != "MET_UCHAR")
    throw FileError(path, "ElementType", "expected MET_UCHAR (8-bit B-mode frames), got '" + (et ? *et : "") + "'");
  if (const std::string* ch = h.find("ElementNumberOfChannels"); ch && parseCounts(path, "ElementNumberOfChannels", *ch, 1)[0] != 1)
    throw FileError(path, "ElementNumberOfChannels", "expected 1, got " + *ch);
  if (const std::string* b = h.find("BinaryData"); b && !parseBool(path, "BinaryData", *b))
    throw FileError(path, "BinaryData", "ASCII pixel data is not supported (expected True)");
  if (const std::string* c = h.find("CompressedData")) lay.compressed = parseBool(path, "CompressedData", *c);
  if (const std::string* c = h.find("CompressedDataSize"); c && lay.compressed)
    lay.compressed_size = parseCounts(path, "CompressedDataSize", *c, 1)[0];
  std::string orientation = "MF";
  if (const std::string* o = h.find("UltrasoundImageOrientation")) orientation = *o;
  // PLUS writes two letters (MF: the marked side of the transducer at the first
  // column, the transducer at the first row) or, in its newer files, three: the
  // third (A, D or N) orders the slices of a 3D frame, which a sequence of 2D
  // frames does not have, so it is checked and has no effect here.
  const bool third_ok = orientation.size() == 2 ||
                        (orientation.size() == 3 && (orientation[2] == 'A' || orientation[2] == 'D' || orientation[2] == 'N'));
  if ((orientation.size() != 2 && orientation.size() != 3) || !third_ok || (orientation[0] != 'M' && orientation[0] != 'U') ||
      (orientation[1] != 'F' && orientation[1] != 'N'))
    throw FileError(path, "UltrasoundImageOrientation",
                    "expected MF, MN, UF or UN, optionally followed by A, D or N (PLUS's slice order), got '" + orientation + "'");
  lay.flip_x = orientation[0] == 'U';
  lay.flip_y = orientation[1] == 'N';
  if (const std::string* t = h.find("UltrasoundImageType"); t && *t != "BRIGHTNESS")
    throw FileError(path, "UltrasoundImageType", "expected BRIGHTNESS (B-mode), got '" + *t + "'");
}

/// Step 1c: ElementDataFile: LOCAL (after the header) or one detached file beside it.
void parseDataLocation(const std::filesystem::path& path, const MetaHeader& h, SequenceLayout& lay) {
  lay.data_file = path;
  lay.data_offset = h.data_offset;
  const std::string& edf = requireField(path, h, "ElementDataFile");
  if (edf == "LOCAL") return;
  if (edf.rfind("LIST", 0) == 0 || edf.find('%') != std::string::npos)
    throw FileError(path, "ElementDataFile", "expected LOCAL or one data file name, got '" + edf + "'");
  lay.data_file = path.parent_path() / edf;
  lay.data_offset = 0;
  if (!std::filesystem::exists(lay.data_file))
    throw FileError(path, "ElementDataFile", "data file '" + lay.data_file.string() + "' does not exist");
}

/// Step 1: the header fields of the sequence.
SequenceLayout parseSequenceHeader(const std::filesystem::path& path, const MetaHeader& h, const SequenceReadOptions& options) {
  SequenceLayout lay;
  parseDimensions(path, h, options, lay);
  parseEncoding(path, h, lay);
  parseDataLocation(path, h, lay);
  return lay;
}

/// Step 2: per-frame fields by frame index (frames past DimSize counted in a
/// warning), the rest into res.global_fields, and the calibration.
std::map<std::size_t, FieldMap> splitFields(const std::filesystem::path& path, const MetaHeader& h, SequenceReadResult& res) {
  std::map<std::size_t, FieldMap> frames;
  std::size_t beyond = 0;
  for (const auto& [key, value] : h.fields) {
    if (key.rfind("Seq_Frame", 0) == 0) {
      std::size_t i = 9, idx = 0;
      while (i < key.size() && key[i] >= '0' && key[i] <= '9' && i < 19) idx = idx * 10 + static_cast<std::size_t>(key[i++] - '0');
      if (i > 9 && i < key.size() && key[i] == '_' && i + 1 < key.size()) {
        if (idx < res.frames_declared)
          frames[idx][key.substr(i + 1)] = value;
        else
          ++beyond;
        continue;
      }
    }
    if (key == "SonospinePadding" || key == "ElementDataFile") continue;
    res.global_fields[key] = value;
  }
  if (beyond > 0)
    res.warnings.push_back(std::to_string(beyond) + " frame fields belong to frames past DimSize (" +
                           std::to_string(res.frames_declared) + " frames) and were ignored");
  if (const std::string* c = h.find("ImageToProbeTransform")) {
    const Eigen::Matrix4d m = matrixFromRowMajor(parseNumbers(path, "ImageToProbeTransform", *c, 16));
    if (!m.allFinite()) throw FileError(path, "ImageToProbeTransform", "expected 16 finite numbers, got '" + *c + "'");
    res.image_to_probe = m;
  }
  return frames;
}

/// Step 3: one frame's fields (transform, status, timestamp, extra fields).
/// A bad field is returned, not thrown: it only counts when the frame's pixels are there.
struct FrameParse {
  imaging::TrackedFrame frame;
  std::optional<FileError> error;
  bool no_timestamp = false;
};

// The frame's own transform `tname` (value and status) into probe_to_tracker and transform_ok.
void parseFrameTransform(const std::filesystem::path& path, const std::string& label, const std::string& tname,
                         const std::string* value, const std::string* status, imaging::TrackedFrame& f) {
  if (status) f.transform_ok = *status == "OK";
  if (value) {
    f.probe_to_tracker = matrixFromRowMajor(parseNumbers(path, label + "_" + tname, *value, 16));
  } else if (f.transform_ok) {
    throw FileError(path, label + "_" + tname, "missing (expected 16 numbers, row-major, mm; is the transform named differently?)");
  }
}

FrameParse parseFrameFields(const std::filesystem::path& path, const std::string& label, const FieldMap& fv,
                            const std::string& tname) {
  FrameParse out;
  imaging::TrackedFrame& f = out.frame;
  const auto get = [&](const std::string& name) -> const std::string* {
    auto j = fv.find(name);
    return j == fv.end() ? nullptr : &j->second;
  };
  try {
    // With no transform name of its own, every transform stays in `fields` (recordedTransforms()).
    if (!tname.empty()) parseFrameTransform(path, label, tname, get(tname), get(tname + "Status"), f);
    if (const std::string* ts = get("Timestamp"))
      f.timestamp_s = parseNumbers(path, label + "_Timestamp", *ts, 1)[0];
    else
      out.no_timestamp = true;
    if (const std::string* is = get("ImageStatus")) f.image_ok = *is == "OK";
    for (const auto& [name, value] : fv)
      if (name != tname && name != tname + "Status" && name != "Timestamp" && name != "ImageStatus")
        f.fields[name] = value;
  } catch (const FileError& e) {
    out.error = e;
  }
  return out;
}

/// Whether the rest of the payload can still hold `need` more bytes: raw data
/// byte for byte, zlib data at most 1032:1 (deflate's limit). Checked before a
/// frame is allocated.
bool payloadCanHold(const PayloadReader& payload, const SequenceLayout& lay, std::uint64_t used, std::uint64_t need) {
  const double can = static_cast<double>(payload.availableRaw()) * (lay.compressed ? 1032.0 : 1.0);
  return static_cast<double>(used) + static_cast<double>(need) <= can;
}

/// Step 4: one frame's pixels, read (kept frames) or skipped. False: the data ends first.
bool readFramePixels(PayloadReader& payload, const SequenceLayout& lay, std::size_t index, bool keep, bool read_pixels,
                     imaging::TrackedFrame& f) {
  const std::uint64_t frame_bytes = lay.frameBytes();
  if (!payloadCanHold(payload, lay, index * frame_bytes, frame_bytes)) return false;
  if (!keep || !read_pixels) {
    f.image.width = lay.width;  // the geometry without the pixels
    f.image.height = lay.height;
    return payload.skip(static_cast<std::size_t>(frame_bytes)) == frame_bytes;
  }
  f.image = imaging::Image8(lay.width, lay.height);
  return payload.read(f.image.pixels.data(), static_cast<std::size_t>(frame_bytes)) == frame_bytes;
}

/// Step 5: the image flipped to MF orientation.
void flipToMF(imaging::Image8& im, bool flip_x, bool flip_y) {
  if (flip_x)
    for (int r = 0; r < im.height; ++r) {
      auto row = im.pixels.begin() + static_cast<std::ptrdiff_t>(r) * im.width;
      std::reverse(row, row + im.width);
    }
  if (flip_y)
    for (int r = 0; r < im.height / 2; ++r)
      std::swap_ranges(im.pixels.begin() + static_cast<std::ptrdiff_t>(r) * im.width,
                       im.pixels.begin() + static_cast<std::ptrdiff_t>(r + 1) * im.width,
                       im.pixels.begin() + static_cast<std::ptrdiff_t>(im.height - 1 - r) * im.width);
}

void countUnusable(const imaging::TrackedFrame& f, SequenceReadResult& res) {
  if (f.usable()) return;
  if (!f.transform_ok)
    ++res.skipped_transform;
  else
    ++res.skipped_image;
}

}  // namespace

SequenceReadResult readSequenceFile(const std::filesystem::path& path, const SequenceReadOptions& options) {
  const std::uint64_t file_size = checkInputFile(path);
  std::ifstream in(path, std::ios::binary);
  if (!in) throw FileError(path, "", "cannot open for reading");
  const MetaHeader h = readMetaHeader(path, in);
  in.close();
  if (!h.complete)
    throw FileError(path, "ElementDataFile",
                    "the header ends at byte " + std::to_string(file_size) +
                        " without 'ElementDataFile' (file truncated, or not a MetaImage file)");
  const SequenceLayout lay = parseSequenceHeader(path, h, options);
  SequenceReadResult res;
  res.width = lay.width;
  res.height = lay.height;
  res.frames_declared = lay.frames_declared;
  const std::map<std::size_t, FieldMap> frames = splitFields(path, h, res);

  // Frame by frame: fields, then pixels; a short read ends the valid prefix.
  // (Nothing is allocated per declared frame up front: DimSize may be corrupt.)
  const std::string tname = options.transform_name.empty() ? std::string() : options.transform_name + "Transform";
  bool missing_timestamp = false;
  PayloadReader payload(lay.data_file, lay.data_offset, lay.compressed, lay.compressed_size);
  static const FieldMap kNone;
  for (std::size_t k = 0; k < res.frames_declared; ++k) {
    auto it = frames.find(k);
    FrameParse fp = parseFrameFields(path, frameLabel(k), it == frames.end() ? kNone : it->second, tname);
    imaging::TrackedFrame& f = fp.frame;
    const bool keep = !fp.error && (options.keep_unusable_frames || f.usable());
    if (keep && options.read_pixels && static_cast<double>(res.frames.size() + 1) * static_cast<double>(lay.frameBytes()) >
                    static_cast<double>(options.max_pixel_bytes))
      throw FileError(path, "DimSize",
                      "frame " + std::to_string(k) + " takes the pixel data read past the cap of " +
                          std::to_string(options.max_pixel_bytes) +
                          " bytes (more than the cap; SequenceReadOptions::max_pixel_bytes)");
    if (!readFramePixels(payload, lay, k, keep, options.read_pixels, f)) {
      res.truncated = true;
      break;
    }
    if (fp.error) throw *fp.error;
    ++res.frames_complete;
    missing_timestamp = missing_timestamp || fp.no_timestamp;
    countUnusable(f, res);
    if (!keep) continue;
    if (!f.image.pixels.empty()) flipToMF(f.image, lay.flip_x, lay.flip_y);
    if (options.on_frame) {
      options.on_frame(f);
      continue;
    }
    res.frames.push_back(std::move(f));
  }
  if (!res.truncated && lay.compressed) {
    // Every declared byte is there: the stream must end here, with a good checksum.
    if (const std::string problem = payload.verifyEnd(); !problem.empty())
      throw FileError(path, "ElementDataFile", problem);
  }
  if (missing_timestamp) res.warnings.push_back("some frames have no Timestamp field; their timestamp is 0");
  if (res.truncated) {
    std::string problem = payload.problem();
    if (problem.empty())
      problem = lay.compressed ? "the compressed data cannot hold the next frame" : "the file ends inside the pixel data";
    const std::string msg = "pixel data truncated: DimSize declares " + std::to_string(res.frames_declared) +
                            " frames of " + std::to_string(res.width) + " x " + std::to_string(res.height) +
                            " bytes, only " + std::to_string(res.frames_complete) + " are complete (" + problem + ")";
    if (!options.allow_truncated) throw FileError(path, "ElementDataFile", msg);
    res.warnings.push_back(msg);
  }
  return res;
}

std::vector<RecordedTransform> recordedTransforms(const imaging::TrackedFrame& frame, const std::string& transform_name,
                                                  const std::filesystem::path& file, std::size_t frame_index) {
  std::vector<RecordedTransform> out;
  const auto split = imaging::splitTransformName;
  if (const auto ft = transform_name.empty() ? std::nullopt : split(transform_name))
    out.push_back({ft->first, ft->second, frame.probe_to_tracker, frame.transform_ok});
  const std::string suffix = "Transform";
  for (const auto& [key, value] : frame.fields) {
    if (key.size() <= suffix.size() || key.compare(key.size() - suffix.size(), suffix.size(), suffix) != 0) continue;
    const auto ft = split(key.substr(0, key.size() - suffix.size()));
    if (!ft) continue;
    RecordedTransform t{ft->first, ft->second, Eigen::Matrix4d::Identity(), true};
    const auto status = frame.fields.find(key + "Status");
    t.valid = status == frame.fields.end() || status->second == "OK";
    t.matrix = matrixFromRowMajor(parseNumbers(file, frameLabel(frame_index) + "_" + key, value, 16));
    out.push_back(std::move(t));
  }
  return out;
}

// ---------------------------------------------------------------------------

namespace {

constexpr std::size_t kSizeWidth = 20;  // digits reserved for CompressedDataSize

}  // namespace

SequenceCompression compressSequenceFile(const std::filesystem::path& path, int level) {
  if (level < 1 || level > 9) throw FileError(path, "", "zlib level must be 1 to 9, got " + std::to_string(level));
  std::ifstream in = openInputFile(path);
  // The reader's own header parser, so both agree on what the file holds.
  const MetaHeader h = readMetaHeader(path, in);
  if (!h.complete) throw FileError(path, "ElementDataFile", "missing: the header never ends");
  if (const std::string* c = h.find("CompressedData"); c && parseBool(path, "CompressedData", *c))
    throw FileError(path, "CompressedData", "already compressed");
  if (const std::string* d = h.find("ElementDataFile"); *d != "LOCAL")
    throw FileError(path, "ElementDataFile", "expected LOCAL (pixel data in the same file), got '" + *d + "'");
  const std::string* dim = h.find("DimSize");
  if (!dim) throw FileError(path, "DimSize", "missing (expected width height frames)");
  const std::vector<std::uint64_t> dims = parseCounts(path, "DimSize", *dim, 3);
  if (const std::string* t = h.find("ElementType"); !t || *t != "MET_UCHAR")
    throw FileError(path, "ElementType", "expected MET_UCHAR, got '" + (t ? *t : std::string()) + "'");
  if (const std::string* n = h.find("ElementNumberOfChannels"); n && *n != "1")
    throw FileError(path, "ElementNumberOfChannels", "expected 1, got '" + *n + "'");
  // Every field in order, but the padding and the data lines; the compression fields before the data.
  std::string header;
  for (const auto& [key, value] : h.fields) {
    if (key == kPadName || key == "CompressedData" || key == "CompressedDataSize" || key == "ElementDataFile") continue;
    header += key + " = " + value + "\n";
  }
  header += "CompressedData = True\n";
  const std::uint64_t data_offset = h.data_offset;
  std::uint64_t data_bytes = 0;
  if (__builtin_mul_overflow(dims[0], dims[1], &data_bytes) || __builtin_mul_overflow(data_bytes, dims[2], &data_bytes))
    throw FileError(path, "DimSize", "too large: '" + *dim + "'");
  std::error_code ec;
  const std::uint64_t size = std::filesystem::file_size(path, ec);
  if (ec) throw FileError(path, "", "cannot get the file size: " + ec.message());
  if (size < data_offset + data_bytes)
    throw FileError(path, "DimSize", "declares " + std::to_string(dims[2]) + " frames of " + std::to_string(dims[0]) + " x " +
                                         std::to_string(dims[1]) + " but the file holds " +
                                         std::to_string(size > data_offset ? size - data_offset : 0) +
                                         " bytes of pixel data (truncated?)");
  header += "CompressedDataSize = " + std::string(kSizeWidth, ' ') + "\n";
  const std::uint64_t size_offset = header.size() - kSizeWidth - 1;
  header += kDataLine;

  SequenceCompression result;
  writeFileAtomically(path, [&](std::ofstream& out) {
    out.write(header.data(), static_cast<std::streamsize>(header.size()));
    std::uint64_t compressed = 0;
    Deflater deflater(false, level, [&](const std::uint8_t* p, std::size_t k) {
      out.write(reinterpret_cast<const char*>(p), static_cast<std::streamsize>(k));
      compressed += k;
    });
    in.clear();
    in.seekg(static_cast<std::streamoff>(data_offset));
    std::vector<std::uint8_t> buf(std::size_t{4} << 20);
    std::uint64_t done = 0;
    do {
      const std::size_t k = static_cast<std::size_t>(std::min<std::uint64_t>(buf.size(), data_bytes - done));
      if (!in.read(reinterpret_cast<char*>(buf.data()), static_cast<std::streamsize>(k)))
        throw FileError(path, "", "read failed at byte " + std::to_string(data_offset + done));
      done += k;
      deflater.feed(buf.data(), k, done == data_bytes);
    } while (done < data_bytes);
    std::string n = std::to_string(compressed);
    n.resize(kSizeWidth, ' ');
    out.seekp(static_cast<std::streamoff>(size_offset));
    out.write(n.data(), static_cast<std::streamsize>(n.size()));
    result.bytes_after = header.size() + compressed;
  });
  result.frames = static_cast<std::size_t>(dims[2]);
  result.bytes_before = size;
  return result;
}

}  // namespace sonospine::io
