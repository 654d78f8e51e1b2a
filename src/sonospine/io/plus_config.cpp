#include "sonospine/io/plus_config.hpp"

#include <tinyxml2.h>

#include <Eigen/LU>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <sstream>

#include "sonospine/imaging/transform_repository.hpp"
#include "sonospine/io/input_file.hpp"
#include "sonospine/io/metaio.hpp"

namespace sonospine::io {

namespace {

constexpr std::uint64_t kMaxConfigBytes = std::uint64_t{16} << 20;

// Errors name the line, the element and the attribute.
struct Where {
  const std::filesystem::path& file;
  [[noreturn]] void fail(const tinyxml2::XMLElement* e, const std::string& attribute, const std::string& expected) const {
    std::string field = "line " + std::to_string(e->GetLineNum()) + ": <" + e->Name() + ">";
    if (!attribute.empty()) field += " " + attribute;
    throw FileError(file, field, expected);
  }
};

std::vector<double> numbers(const Where& w, const tinyxml2::XMLElement* e, const char* attribute, std::size_t n) {
  const char* text = e->Attribute(attribute);
  std::vector<double> v;
  std::istringstream in(text ? text : "");
  in.imbue(std::locale::classic());
  std::string tok;
  while (in >> tok) {
    char* end = nullptr;
    const double x = std::strtod(tok.c_str(), &end);
    if (end != tok.c_str() + tok.size() || !std::isfinite(x))
      w.fail(e, attribute, "expected " + std::to_string(n) + " finite numbers, got '" + printable(tok, 40) + "'");
    v.push_back(x);
  }
  if (v.size() != n) w.fail(e, attribute, "expected " + std::to_string(n) + " numbers, got " + std::to_string(v.size()));
  return v;
}

std::vector<int> wholeNumbers(const Where& w, const tinyxml2::XMLElement* e, const char* attribute, std::size_t n, int lo) {
  std::vector<int> out;
  for (double x : numbers(w, e, attribute, n)) {
    if (x != std::floor(x) || x < lo || x > 1e8)
      w.fail(e, attribute, "expected " + std::to_string(n) + " whole numbers >= " + std::to_string(lo));
    out.push_back(static_cast<int>(x));
  }
  return out;
}

std::string text(const tinyxml2::XMLElement* e, const char* attribute) {
  const char* t = e->Attribute(attribute);
  return t ? std::string(t) : std::string();
}

// One of `choices` (as PLUS writes them, upper case); returns its index.
int choice(const Where& w, const tinyxml2::XMLElement* e, const char* attribute, const std::vector<std::string>& choices) {
  const std::string v = text(e, attribute);
  for (std::size_t i = 0; i < choices.size(); ++i)
    if (v == choices[i]) return static_cast<int>(i);
  std::string list;
  for (const std::string& c : choices) list += (list.empty() ? "" : ", ") + c;
  w.fail(e, attribute, "expected one of " + list + ", got '" + printable(v, 40) + "'");
}

bool onOff(const Where& w, const tinyxml2::XMLElement* e, const char* attribute) {
  const std::string v = text(e, attribute);
  if (v == "On" || v == "ON" || v == "on" || v == "TRUE" || v == "true") return true;
  if (v == "Off" || v == "OFF" || v == "off" || v == "FALSE" || v == "false") return false;
  w.fail(e, attribute, "expected On or Off, got '" + printable(v, 40) + "'");
}

PlusTransform readTransform(const Where& w, const tinyxml2::XMLElement* e) {
  PlusTransform t;
  t.from = text(e, "From");
  t.to = text(e, "To");
  t.line = e->GetLineNum();
  if (t.from.empty()) w.fail(e, "From", "expected the name of a coordinate frame (missing)");
  if (t.to.empty()) w.fail(e, "To", "expected the name of a coordinate frame (missing)");
  if (t.from == t.to) w.fail(e, "To", "expected a frame other than From ('" + printable(t.from, 40) + "')");
  if (!e->Attribute("Matrix")) w.fail(e, "Matrix", "expected 16 numbers, row-major (missing)");
  t.matrix = matrixFromRowMajor(numbers(w, e, "Matrix", 16));
  if (t.matrix.row(3) != Eigen::RowVector4d(0, 0, 0, 1))
    w.fail(e, "Matrix", "expected a last row 0 0 0 1 (an affine transform)");
  if (!(std::abs(t.matrix.topLeftCorner<3, 3>().determinant()) > 1e-12))
    w.fail(e, "Matrix", "expected an invertible transform (its 3x3 part is singular)");
  return t;
}

PlusHoleFillingElement readHoleFillingElement(const Where& w, const tinyxml2::XMLElement* e) {
  PlusHoleFillingElement h;
  h.type = text(e, "Type");
  static const std::vector<std::string> kTypes = {"STICK", "GAUSSIAN", "GAUSSIAN_ACCUMULATION", "DISTANCE_WEIGHT_INVERSE",
                                                  "NEAREST_NEIGHBOR"};
  choice(w, e, "Type", kTypes);
  if (e->Attribute("Size")) h.size = wholeNumbers(w, e, "Size", 1, 1)[0];
  if (e->Attribute("Stdev")) h.stdev = numbers(w, e, "Stdev", 1)[0];
  if (e->Attribute("MinimumKnownVoxelsRatio")) h.minimum_known_ratio = numbers(w, e, "MinimumKnownVoxelsRatio", 1)[0];
  if (e->Attribute("StickLengthLimit")) h.stick_length_limit = wholeNumbers(w, e, "StickLengthLimit", 1, 1)[0];
  if (e->Attribute("NumberOfSticksToUse")) h.number_of_sticks_to_use = wholeNumbers(w, e, "NumberOfSticksToUse", 1, 1)[0];
  // The cost is (kernel volume) per hole: capped so that a configuration cannot stall the reconstruction.
  if (h.size > 25) w.fail(e, "Size", "expected a kernel of at most 25 voxels");
  if (h.stick_length_limit > 100) w.fail(e, "StickLengthLimit", "expected at most 100 voxels");
  if (!(h.stdev > 0)) w.fail(e, "Stdev", "expected a positive number");
  if (h.minimum_known_ratio < 0 || h.minimum_known_ratio > 1) w.fail(e, "MinimumKnownVoxelsRatio", "expected a number in [0, 1]");
  return h;
}

PlusReconstructionSettings readReconstruction(const Where& w, const tinyxml2::XMLElement* e) {
  PlusReconstructionSettings s;
  s.line = e->GetLineNum();
  if (!e->Attribute("OutputSpacing")) w.fail(e, "OutputSpacing", "expected three positive numbers (mm) (missing; PLUS requires it)");
  const std::vector<double> sp = numbers(w, e, "OutputSpacing", 3);
  s.output_spacing_mm = Eigen::Vector3d(sp[0], sp[1], sp[2]);
  if (!(s.output_spacing_mm.minCoeff() > 0)) w.fail(e, "OutputSpacing", "expected three positive numbers (mm)");
  if (e->Attribute("ClipRectangleOrigin")) {
    const std::vector<int> v = wholeNumbers(w, e, "ClipRectangleOrigin", 2, 0);
    s.clip_origin = {v[0], v[1]};
  }
  if (e->Attribute("ClipRectangleSize")) {
    const std::vector<int> v = wholeNumbers(w, e, "ClipRectangleSize", 2, 0);
    if (v[0] > 0 && v[1] > 0) s.clip_size = std::array<int, 2>{v[0], v[1]};
  }
  if (e->Attribute("Interpolation"))
    s.interpolation = choice(w, e, "Interpolation", {"NEAREST_NEIGHBOR", "LINEAR"}) == 0 ? PlusInterpolation::NearestNeighbor
                                                                                         : PlusInterpolation::Linear;
  if (e->Attribute("CompoundingMode")) {
    const int c = choice(w, e, "CompoundingMode", {"MEAN", "MAXIMUM", "LATEST", "IMPORTANCE_MASK", "MAX"});
    if (c == 3) w.fail(e, "CompoundingMode", "IMPORTANCE_MASK needs PLUS's importance mask image, which is not supported");
    s.compounding = c == 0 ? PlusCompounding::Mean : c == 2 ? PlusCompounding::Latest : PlusCompounding::Max;
  }
  else if (e->Attribute("Calculation") && text(e, "Calculation") == "MAXIMUM")
    s.compounding = PlusCompounding::Max;
  else if (e->Attribute("Compounding") && !onOff(w, e, "Compounding"))
    s.compounding = PlusCompounding::Latest;
  static const std::vector<std::string> kKnown = {
      "OutputSpacing", "ClipRectangleOrigin", "ClipRectangleSize", "Interpolation", "CompoundingMode", "Calculation",
      "Compounding", "FillHoles", "ReferenceCoordinateFrame", "ImageCoordinateFrame", "OutputOrigin", "OutputExtent",
      "Optimization", "NumberOfThreads"};
  for (const tinyxml2::XMLAttribute* a = e->FirstAttribute(); a; a = a->Next())
    if (std::find(kKnown.begin(), kKnown.end(), a->Name()) == kKnown.end()) s.ignored_attributes.emplace_back(a->Name());
  if (e->Attribute("FillHoles")) s.fill_holes = onOff(w, e, "FillHoles");
  if (e->Attribute("ReferenceCoordinateFrame")) s.reference_frame = text(e, "ReferenceCoordinateFrame");
  if (e->Attribute("ImageCoordinateFrame")) s.image_frame = text(e, "ImageCoordinateFrame");
  if (s.reference_frame.empty()) w.fail(e, "ReferenceCoordinateFrame", "expected a frame name");
  if (s.image_frame.empty()) w.fail(e, "ImageCoordinateFrame", "expected a frame name");
  if (e->Attribute("OutputOrigin")) {
    const std::vector<double> v = numbers(w, e, "OutputOrigin", 3);
    s.output_origin_mm = Eigen::Vector3d(v[0], v[1], v[2]);
  }
  if (e->Attribute("OutputExtent")) {
    const std::vector<int> v = wholeNumbers(w, e, "OutputExtent", 6, -100000000);
    for (int a = 0; a < 3; ++a)
      if (v[static_cast<std::size_t>(2 * a + 1)] < v[static_cast<std::size_t>(2 * a)])
        w.fail(e, "OutputExtent", "expected i0 i1 j0 j1 k0 k1 with each upper index at least the lower one");
    s.output_extent = std::array<int, 6>{v[0], v[1], v[2], v[3], v[4], v[5]};
  }
  if (const tinyxml2::XMLElement* hf = e->FirstChildElement("HoleFilling"))
    for (const tinyxml2::XMLElement* h = hf->FirstChildElement("HoleFillingElement"); h; h = h->NextSiblingElement("HoleFillingElement"))
      s.hole_filling.push_back(readHoleFillingElement(w, h));
  if (s.fill_holes && s.hole_filling.empty())
    w.fail(e, "FillHoles", "is On but no <HoleFilling><HoleFillingElement .../></HoleFilling> says how");
  return s;
}

}  // namespace

PlusConfig parsePlusConfig(const std::string& xml, const std::filesystem::path& source) {
  tinyxml2::XMLDocument doc;
  if (doc.Parse(xml.data(), xml.size()) != tinyxml2::XML_SUCCESS)
    throw FileError(source, "line " + std::to_string(doc.ErrorLineNum()), std::string("not well-formed XML (") +
                                                                               printable(doc.ErrorStr(), 200) + ")");
  const tinyxml2::XMLElement* root = doc.RootElement();
  if (!root || std::strcmp(root->Name(), "PlusConfiguration") != 0)
    throw FileError(source, "", std::string("expected a PLUS configuration (root element <PlusConfiguration>), got <") +
                                    printable(root ? root->Name() : "", 40) + ">");
  const Where w{source};
  PlusConfig cfg;
  // CoordinateDefinitions elements of the root (PLUS puts them there).
  for (const tinyxml2::XMLElement* d = root->FirstChildElement("CoordinateDefinitions"); d; d = d->NextSiblingElement("CoordinateDefinitions"))
    for (const tinyxml2::XMLElement* t = d->FirstChildElement("Transform"); t; t = t->NextSiblingElement("Transform")) {
      PlusTransform tr = readTransform(w, t);
      for (const PlusTransform& o : cfg.transforms)
        if ((o.from == tr.from && o.to == tr.to) || (o.from == tr.to && o.to == tr.from))
          w.fail(t, "", "defines " + tr.from + " -> " + tr.to + " again (first on line " + std::to_string(o.line) + ")");
      cfg.transforms.push_back(std::move(tr));
    }
  if (const tinyxml2::XMLElement* vr = root->FirstChildElement("VolumeReconstruction")) cfg.reconstruction = readReconstruction(w, vr);
  return cfg;
}

PlusConfig readPlusConfig(const std::filesystem::path& file) {
  return parsePlusConfig(readInputText(file, kMaxConfigBytes), file);
}

imaging::PlusStyleConfig plusStyleConfig(const PlusReconstructionSettings& rs, std::uint64_t max_memory_bytes) {
  imaging::PlusStyleConfig c;
  c.spacing_mm = rs.output_spacing_mm;
  c.clip_origin = rs.clip_origin;
  c.clip_size = rs.clip_size;
  c.interpolation = rs.interpolation == PlusInterpolation::Linear ? imaging::PasteInterpolation::Linear
                                                                  : imaging::PasteInterpolation::NearestNeighbor;
  c.compounding = rs.compounding == PlusCompounding::Max      ? imaging::PasteCompounding::Max
                  : rs.compounding == PlusCompounding::Latest ? imaging::PasteCompounding::Latest
                                                              : imaging::PasteCompounding::Mean;
  using T = imaging::HoleFillingKernel::Type;
  for (const PlusHoleFillingElement& h : rs.fill_holes ? rs.hole_filling : std::vector<PlusHoleFillingElement>{}) {
    imaging::HoleFillingKernel k;
    k.type = h.type == "STICK"                     ? T::Stick
             : h.type == "GAUSSIAN_ACCUMULATION"   ? T::GaussianAccumulation
             : h.type == "NEAREST_NEIGHBOR"        ? T::NearestNeighbor
             : h.type == "DISTANCE_WEIGHT_INVERSE" ? T::DistanceWeightInverse
                                                   : T::Gaussian;
    k.size = h.size;
    k.stdev_vox = h.stdev;
    k.minimum_known_ratio = h.minimum_known_ratio;
    k.stick_length_limit = h.stick_length_limit;
    k.number_of_sticks = h.number_of_sticks_to_use;
    c.hole_filling.push_back(k);
  }
  if (rs.output_origin_mm && rs.output_extent) {
    c.origin_mm = rs.output_origin_mm;
    c.extent = rs.output_extent;
  }
  c.max_memory_bytes = max_memory_bytes;
  return c;
}

ReferencedFrames referencedFrames(const SequenceReadResult& seq, const PlusConfig& pc, const std::string& primary,
                                  const std::filesystem::path& file) {
  if (!pc.reconstruction) throw std::invalid_argument("referencedFrames: the configuration has no VolumeReconstruction element");
  const PlusReconstructionSettings& rs = *pc.reconstruction;
  ReferencedFrames out;
  for (std::size_t k = 0; k < seq.frames.size(); ++k) {
    const imaging::TrackedFrame& f = seq.frames[k];
    if (!f.image_ok) {
      ++out.skipped_image;
      continue;
    }
    imaging::TransformRepository repo;
    for (const PlusTransform& t : pc.transforms) repo.set(t.from, t.to, t.matrix);
    for (const RecordedTransform& t : recordedTransforms(f, primary, file, k)) repo.set(t.from, t.to, t.matrix, t.valid);
    if (const auto m = repo.find(rs.image_frame, rs.reference_frame)) {
      out.frames.push_back({&f.image, *m});
    } else if (repo.connects(rs.image_frame, rs.reference_frame)) {
      ++out.skipped_transform;  // only through an INVALID transform: this frame is not usable
    } else {
      try {
        repo.get(rs.image_frame, rs.reference_frame);
      } catch (const imaging::TransformChainError& e) {
        throw FileError(file, frameLabel(k), e.what());
      }
    }
  }
  return out;
}

}  // namespace sonospine::io
