#include "sonospine/perception/spinous_detector.hpp"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <fstream>
#include <iterator>
#include <nlohmann/json.hpp>
#include <set>
#include <vector>

namespace sonospine::perception {

namespace {

// ---------------------------------------------------------------------------
// Just enough of the protobuf wire format to read the declared input shapes of
// an ONNX ModelProto (onnx.proto: ModelProto.graph = 7; GraphProto.input = 11,
// initializer = 5; ValueInfoProto.name = 1, type = 2; TypeProto.tensor_type =
// 1; Tensor.shape = 2; TensorShapeProto.dim = 1; Dimension.dim_value = 1,
// dim_param = 2; TensorProto.name = 8).

struct Span {
  const std::uint8_t* p = nullptr;
  const std::uint8_t* end = nullptr;
  bool empty() const { return p >= end; }
};

class WireError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

std::uint64_t varint(Span& s) {
  std::uint64_t v = 0;
  for (int shift = 0; shift < 64; shift += 7) {
    if (s.empty()) throw WireError("truncated varint");
    const std::uint8_t b = *s.p++;
    v |= static_cast<std::uint64_t>(b & 0x7f) << shift;
    if (!(b & 0x80)) return v;
  }
  throw WireError("varint too long");
}

struct Field {
  int number = 0;
  int wire = 0;
  std::uint64_t value = 0;  ///< varint value
  Span bytes;               ///< length-delimited payload
};

/// Next field of a message, or false at its end.
bool nextField(Span& s, Field& f) {
  if (s.empty()) return false;
  const std::uint64_t key = varint(s);
  f.number = static_cast<int>(key >> 3);
  f.wire = static_cast<int>(key & 7);
  if (f.number == 0) throw WireError("field number 0");
  switch (f.wire) {
    case 0: f.value = varint(s); break;
    case 1:
      if (s.end - s.p < 8) throw WireError("truncated fixed64");
      s.p += 8;
      break;
    case 2: {
      const std::uint64_t n = varint(s);
      if (n > static_cast<std::uint64_t>(s.end - s.p)) throw WireError("length beyond the end of the data");
      f.bytes = Span{s.p, s.p + n};
      s.p += n;
      break;
    }
    case 5:
      if (s.end - s.p < 4) throw WireError("truncated fixed32");
      s.p += 4;
      break;
    default: throw WireError("unsupported wire type " + std::to_string(f.wire));
  }
  return true;
}

/// Calls fn(payload) for every length-delimited field `number` of a message.
template <typename Fn>
void forEachMessage(Span message, int number, Fn&& fn) {
  Field f;
  while (nextField(message, f))
    if (f.number == number && f.wire == 2) fn(f.bytes);
}

struct DeclaredInput {
  std::string name;
  std::vector<std::int64_t> dims;  ///< -1 where the model leaves a dimension free
};

/// The graph inputs that are not initializers, in order.
std::vector<DeclaredInput> declaredInputs(const std::vector<std::uint8_t>& data) {
  Span model{data.data(), data.data() + data.size()};
  Field f;
  Span graph;
  bool has_graph = false;
  while (nextField(model, f)) {
    if (f.number == 7 && f.wire == 2) {
      graph = f.bytes;
      has_graph = true;
    }
  }
  if (!has_graph) throw WireError("no graph in the model");
  std::vector<DeclaredInput> inputs;
  std::set<std::string> initializers;
  while (nextField(graph, f)) {
    if (f.number == 5 && f.wire == 2) {
      Span t = f.bytes;
      Field g;
      while (nextField(t, g)) {
        if (g.number == 8 && g.wire == 2) initializers.emplace(reinterpret_cast<const char*>(g.bytes.p), g.bytes.end - g.bytes.p);
      }
    } else if (f.number == 11 && f.wire == 2) {
      DeclaredInput in;
      Span vi = f.bytes;
      Field g;
      while (nextField(vi, g)) {
        if (g.number == 1 && g.wire == 2) {
          in.name.assign(reinterpret_cast<const char*>(g.bytes.p), static_cast<size_t>(g.bytes.end - g.bytes.p));
        } else if (g.number == 2 && g.wire == 2) {
          // type -> tensor_type -> shape -> dim -> dim_value
          forEachMessage(g.bytes, 1, [&](Span tensor) {
            forEachMessage(tensor, 2, [&](Span shape) {
              forEachMessage(shape, 1, [&](Span dim) {
                Field e;
                std::int64_t value = -1;
                while (nextField(dim, e))
                  if (e.number == 1 && e.wire == 0) value = static_cast<std::int64_t>(e.value);
                in.dims.push_back(value);
              });
            });
          });
        }
      }
      inputs.push_back(in);
    }
  }
  std::vector<DeclaredInput> out;
  for (const DeclaredInput& in : inputs) {
    if (!initializers.count(in.name)) out.push_back(in);
  }
  return out;
}

// TensorProto: dims = 1, data_type = 2, float_data = 4, int32_data = 5,
// string_data = 6, int64_data = 7, name = 8, raw_data = 9, double_data = 10,
// uint64_data = 11, data_location = 14. Bytes per element of a data_type (0: not checked).
std::size_t elementBytes(std::uint64_t data_type) {
  switch (data_type) {
    case 1: case 6: case 12: return 4;  // FLOAT, INT32, UINT32
    case 2: case 3: case 9: return 1;   // UINT8, INT8, BOOL
    case 4: case 5: case 10: case 16: return 2;  // UINT16, INT16, FLOAT16, BFLOAT16
    case 7: case 11: case 13: return 8;  // INT64, DOUBLE, UINT64
    default: return 0;                  // STRING, complex, undefined
  }
}

/// Number of values in a repeated numeric field (packed or not) of one wire type.
std::uint64_t countValues(const Field& f, int fixed_bytes) {
  if (f.wire != 2) return 1;  // one unpacked value
  if (fixed_bytes > 0) {
    if ((f.bytes.end - f.bytes.p) % fixed_bytes != 0) throw WireError("packed values cut short");
    return static_cast<std::uint64_t>((f.bytes.end - f.bytes.p) / fixed_bytes);
  }
  Span v = f.bytes;
  std::uint64_t n = 0;
  while (!v.empty()) {
    varint(v);
    ++n;
  }
  return n;
}

/// A tensor whose data does not hold as many elements as its dims say (which
/// OpenCV's importer would copy past the end of), or stored outside the file.
void checkTensor(Span t) {
  std::uint64_t elements = 1, data_type = 0, values = 0, raw_bytes = 0;
  bool has_raw = false, external = false;
  Field f;
  while (nextField(t, f)) {
    switch (f.number) {
      case 1: {  // dims
        Span d = f.bytes;
        const auto mul = [&](std::uint64_t dim) {
          if (dim > (std::uint64_t{1} << 40) || __builtin_mul_overflow(elements, dim, &elements) || elements > (std::uint64_t{1} << 40))
            throw WireError("tensor dimensions too large");
        };
        if (f.wire == 0) mul(f.value);
        else if (f.wire == 2) while (!d.empty()) mul(varint(d));
        break;
      }
      case 2: data_type = f.value; break;
      case 4: case 5: case 7: case 10: case 11:
        values += countValues(f, f.number == 4 ? 4 : f.number == 10 ? 8 : 0);
        break;
      case 9:
        has_raw = true;
        raw_bytes += static_cast<std::uint64_t>(f.bytes.end - f.bytes.p);
        break;
      case 14: external = f.value == 1; break;
      default: break;
    }
  }
  if (external) throw WireError("tensor data stored outside the model file");
  const std::size_t eb = elementBytes(data_type);
  if (eb == 0) return;
  if (has_raw && raw_bytes != elements * eb)
    throw WireError("tensor raw data holds " + std::to_string(raw_bytes) + " bytes, its dims need " + std::to_string(elements * eb));
  if (!has_raw && values != elements)
    throw WireError("tensor holds " + std::to_string(values) + " values, its dims need " + std::to_string(elements));
}

/// Every tensor of the graph: initializers (GraphProto.initializer = 5) and the
/// tensor attributes of its nodes (GraphProto.node = 1, NodeProto.attribute = 5,
/// AttributeProto.t = 5, tensors = 10).
void checkTensors(const std::vector<std::uint8_t>& data) {
  forEachMessage(Span{data.data(), data.data() + data.size()}, 7, [](Span graph) {
    forEachMessage(graph, 5, checkTensor);
    forEachMessage(graph, 1, [](Span node) {
      forEachMessage(node, 5, [](Span attribute) {
        forEachMessage(attribute, 5, checkTensor);
        forEachMessage(attribute, 10, checkTensor);
      });
    });
  });
}

std::string shapeString(const std::vector<std::int64_t>& dims) {
  std::string s;
  for (size_t i = 0; i < dims.size(); ++i) {
    if (i) s += "x";
    s += dims[i] < 0 ? std::string("?") : std::to_string(dims[i]);
  }
  return s.empty() ? std::string("(no shape)") : s;
}

void checkImage(const cv::Mat& image, const imaging::BModeGeometry& g) {
  if (image.empty()) throw DetectorError("image: empty");
  if (image.type() != CV_8UC1) {
    throw DetectorError("image: expected a grey 8-bit image (CV_8UC1), got type " + std::to_string(image.type()) +
                        " with " + std::to_string(image.channels()) + " channel(s)");
  }
  if (image.cols != g.width_px || image.rows != g.height_px) {
    throw DetectorError("image: expected " + std::to_string(g.width_px) + "x" + std::to_string(g.height_px) +
                        " pixels, got " + std::to_string(image.cols) + "x" + std::to_string(image.rows));
  }
}

void fillPosition(SpinousDetection& d, double u, double v, const imaging::BModeGeometry& g) {
  d.u = u;
  d.v = v;
  d.lateral_offset_mm = g.lateral_mm(u);
  d.depth_mm = g.depth_mm(v);
}

/// Vertex offset of a parabola through (-1, a), (0, b), (1, c), within +-0.5.
double parabolaOffset(double a, double b, double c) {
  const double den = a - 2.0 * b + c;
  if (!(den < 0.0)) return 0.0;
  return std::clamp(0.5 * (a - c) / den, -0.5, 0.5);
}

}  // namespace

std::filesystem::path defaultDetectorModelPath() {
  return std::filesystem::path(SONOSPINE_MODEL_DIR) / "detector" / "spinous_heatmap.onnx";
}

// ---------------------------------------------------------------------------
// HeatmapDetector

namespace {

/// The dims of the model's one input, checked to be 1x1xHxW (H, W may be -1: free).
std::vector<std::int64_t> declaredImageInput(const std::filesystem::path& onnx) {
  const std::string file = onnx.string();
  std::error_code ec;
  if (!std::filesystem::is_regular_file(onnx, ec)) throw DetectorError(file + ": no such model file");
  std::vector<std::uint8_t> data;
  {
    std::ifstream in(onnx, std::ios::binary);
    if (!in) throw DetectorError(file + ": cannot be read");
    data.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
  }
  if (data.empty()) throw DetectorError(file + ": empty file, not an ONNX model");
  std::vector<DeclaredInput> inputs;
  try {
    inputs = declaredInputs(data);
    checkTensors(data);
  } catch (const WireError& e) {
    throw DetectorError(file + ": not a valid ONNX model (" + e.what() + ")");
  }
  if (inputs.size() != 1) {
    throw DetectorError(file + ": the model must have exactly one input (a 1x1xHxW grey image), it has " +
                        std::to_string(inputs.size()));
  }
  const std::vector<std::int64_t>& dims = inputs.front().dims;
  if (dims.size() != 4 || (dims[0] != 1 && dims[0] != -1) || dims[1] != 1) {
    throw DetectorError(file + ": the input '" + inputs.front().name +
                        "' must be 1x1xHxW (one grey image), the model declares " + shapeString(dims));
  }
  return dims;
}

/// The settings next to a model (<model>.json): threshold, and the input size
/// when the model leaves it free (-1: not given).
struct DetectorSettings {
  std::filesystem::path path;
  int input_width = -1, input_height = -1;
  double threshold = 0.5;
};

DetectorSettings detectorSettings(const std::filesystem::path& onnx) {
  DetectorSettings st;
  st.path = onnx;
  st.path.replace_extension(".json");
  std::error_code ec;
  if (!std::filesystem::is_regular_file(st.path, ec)) return st;
  try {
    std::ifstream in(st.path);
    const nlohmann::json j = nlohmann::json::parse(in);
    if (j.contains("input_width")) st.input_width = j.at("input_width").get<int>();
    if (j.contains("input_height")) st.input_height = j.at("input_height").get<int>();
    if (j.contains("threshold")) st.threshold = j.at("threshold").get<double>();
  } catch (const std::exception& e) {
    throw DetectorError(st.path.string() + ": malformed detector settings (" + e.what() + ")");
  }
  return st;
}

/// The network from the ONNX file on OpenCV's CPU backend.
cv::dnn::Net loadNetwork(const std::string& file) {
  cv::dnn::Net net;
  try {
    net = cv::dnn::readNetFromONNX(file);
  } catch (const cv::Exception& e) {
    throw DetectorError(file + ": OpenCV DNN cannot load the model (" + e.msg + ")");
  }
  if (net.empty()) throw DetectorError(file + ": OpenCV DNN loaded an empty network");
  net.setPreferableBackend(cv::dnn::DNN_BACKEND_OPENCV);
  net.setPreferableTarget(cv::dnn::DNN_TARGET_CPU);
  return net;
}

}  // namespace

HeatmapDetector::HeatmapDetector(const std::filesystem::path& onnx, const HeatmapDetectorOptions& options)
    : path_(onnx), options_(options) {
  const std::string file = onnx.string();
  const std::vector<std::int64_t> dims = declaredImageInput(onnx);
  const DetectorSettings settings = detectorSettings(onnx);
  const int json_w = settings.input_width, json_h = settings.input_height;
  in_h_ = static_cast<int>(dims[2]);
  in_w_ = static_cast<int>(dims[3]);
  if (in_w_ < 0 || in_h_ < 0) {
    if (json_w <= 0 || json_h <= 0) {
      throw DetectorError(file + ": the model leaves its input size free (" + shapeString(dims) +
                          ") and no settings file gives input_width and input_height");
    }
    in_w_ = json_w;
    in_h_ = json_h;
  } else if ((json_w > 0 && json_w != in_w_) || (json_h > 0 && json_h != in_h_)) {
    throw DetectorError(file + ": the model's input is " + std::to_string(in_w_) + "x" + std::to_string(in_h_) +
                        " (W x H) but " + settings.path.filename().string() + " says " + std::to_string(json_w) + "x" +
                        std::to_string(json_h));
  }
  if (in_w_ < 8 || in_h_ < 8 || in_w_ > options_.geometry.width_px || in_h_ > options_.geometry.height_px) {
    throw DetectorError(file + ": input size " + std::to_string(in_w_) + "x" + std::to_string(in_h_) +
                        " is outside 8x8 .. " + std::to_string(options_.geometry.width_px) + "x" +
                        std::to_string(options_.geometry.height_px));
  }
  if (std::isnan(options_.threshold)) options_.threshold = settings.threshold;
  net_ = loadNetwork(file);
  checkOutputContract(file);
}

void HeatmapDetector::checkOutputContract(const std::string& file) {
  // One pass on a blank frame checks the output contract.
  cv::Mat out;
  try {
    out = forward(cv::Mat::zeros(options_.geometry.height_px, options_.geometry.width_px, CV_8UC1));
  } catch (const cv::Exception& e) {
    throw DetectorError(file + ": the model does not run on a 1x1x" + std::to_string(in_h_) + "x" +
                        std::to_string(in_w_) + " input (" + e.msg + ")");
  }
  if (out.dims != 4 || out.size[0] != 1 || out.size[1] != 1 || out.size[2] < 2 || out.size[3] < 2) {
    std::string shape;
    for (int i = 0; i < out.dims; ++i) {
      if (i) shape += 'x';
      shape += std::to_string(out.size[i]);
    }
    throw DetectorError(file + ": the output must be a 1x1xhxw heatmap, the model gives " + shape);
  }
  out_h_ = out.size[2];
  out_w_ = out.size[3];
}

cv::Mat HeatmapDetector::forward(const cv::Mat& image) {
  cv::resize(image, resized_, cv::Size(in_w_, in_h_), 0, 0, cv::INTER_AREA);
  const int shape[4] = {1, 1, in_h_, in_w_};
  input_.create(4, shape, CV_32F);
  cv::Mat plane(in_h_, in_w_, CV_32F, input_.ptr<float>());
  resized_.convertTo(plane, CV_32F, 1.0 / 255.0);
  net_.setInput(input_);
  return net_.forward();
}

SpinousDetection HeatmapDetector::detect(const cv::Mat& image) {
  checkImage(image, options_.geometry);
  cv::Mat out;
  try {
    out = forward(image);
  } catch (const cv::Exception& e) {
    throw DetectorError(path_.string() + ": inference failed (" + e.msg + ")");
  }
  if (out.dims != 4 || out.size[2] != out_h_ || out.size[3] != out_w_) {
    throw DetectorError(path_.string() + ": the heatmap changed shape between calls");
  }
  cv::Mat(out_h_, out_w_, CV_32F, out.ptr<float>()).copyTo(heatmap_);

  double peak = 0.0;
  cv::Point at;
  cv::minMaxLoc(heatmap_, nullptr, &peak, nullptr, &at);
  auto logv = [&](int r, int c) {
    r = std::clamp(r, 0, out_h_ - 1);
    c = std::clamp(c, 0, out_w_ - 1);
    return std::log(std::max(1e-6f, heatmap_.at<float>(r, c)));
  };
  double cx = at.x, cy = at.y;
  if (at.x > 0 && at.x < out_w_ - 1) cx += parabolaOffset(logv(at.y, at.x - 1), logv(at.y, at.x), logv(at.y, at.x + 1));
  if (at.y > 0 && at.y < out_h_ - 1) cy += parabolaOffset(logv(at.y - 1, at.x), logv(at.y, at.x), logv(at.y + 1, at.x));
  const imaging::BModeGeometry& g = options_.geometry;
  SpinousDetection d;
  fillPosition(d, (cx + 0.5) * g.width_px / out_w_ - 0.5, (cy + 0.5) * g.height_px / out_h_ - 0.5, g);
  d.confidence = std::clamp(peak, 0.0, 1.0);
  d.detected = d.confidence >= options_.threshold;
  return d;
}

// ---------------------------------------------------------------------------
// ClassicalDetector

ClassicalDetector::ClassicalDetector(const ClassicalDetectorOptions& options) : options_(options) {
  if (options_.downsample < 1 || options_.geometry.width_px % options_.downsample ||
      options_.geometry.height_px % options_.downsample) {
    throw std::invalid_argument("classical detector: the downsampling factor must divide the image size");
  }
}

namespace {

/// The top-most echo with a shadow below it in each column of the reduced
/// frame (row -1: none) and its contrast against the shadow.
struct ColumnEchoes {
  std::vector<int> row;
  std::vector<float> strength;
};

ColumnEchoes columnEchoes(const cv::Mat& small, double mm, const ClassicalDetectorOptions& o) {
  const int W = small.cols, H = small.rows;
  // Column prefix sums for the mean below an echo.
  cv::Mat prefix(H + 1, W, CV_32F, cv::Scalar(0));
  for (int r = 0; r < H; ++r) {
    const float* s = small.ptr<float>(r);
    const float* p0 = prefix.ptr<float>(r);
    float* p1 = prefix.ptr<float>(r + 1);
    for (int c = 0; c < W; ++c) p1[c] = p0[c] + s[c];
  }
  const int b0 = std::max(1, static_cast<int>(std::lround(1.5 / mm)));
  const int b1 = std::max(b0 + 1, static_cast<int>(std::lround(7.0 / mm)));
  const int r_min = std::max(1, static_cast<int>(std::lround(o.min_depth_mm / mm)));
  ColumnEchoes e;
  e.row.assign(static_cast<size_t>(W), -1);
  e.strength.assign(static_cast<size_t>(W), 0.0f);
  for (int c = 0; c < W; ++c) {
    for (int r = r_min; r + b1 < H; ++r) {
      const float v = small.at<float>(r, c);
      if (v < o.ridge_min_grey) continue;
      // Local maximum along the scan line.
      if (small.at<float>(r + 1, c) > v) continue;
      const float below = (prefix.at<float>(r + b1 + 1, c) - prefix.at<float>(r + b0, c)) / static_cast<float>(b1 - b0 + 1);
      if (below > o.shadow_max_grey || v - below < o.contrast_min_grey) continue;
      e.row[static_cast<size_t>(c)] = r;
      e.strength[static_cast<size_t>(c)] = v - below;
      break;
    }
  }
  return e;
}

/// Adjacent columns with echoes at similar depth: their extent, summit
/// (shallowest row, mean column of the summit rows) and mean strength.
struct EchoSegment {
  int c0, c1;
  double summit_row, summit_col, strength;
};

std::vector<EchoSegment> echoSegments(const ColumnEchoes& e, double mm) {
  const std::vector<int>& row = e.row;
  const int W = static_cast<int>(row.size());
  std::vector<EchoSegment> segs;
  const int jump = std::max(1, static_cast<int>(std::lround(1.5 / mm)));
  for (int c = 0; c < W;) {
    if (row[static_cast<size_t>(c)] < 0) {
      ++c;
      continue;
    }
    int end = c;
    while (end + 1 < W && row[static_cast<size_t>(end + 1)] >= 0 &&
           std::abs(row[static_cast<size_t>(end + 1)] - row[static_cast<size_t>(end)]) <= jump) {
      ++end;
    }
    EchoSegment s{c, end, 1e9, 0.0, 0.0};
    for (int k = c; k <= end; ++k) s.summit_row = std::min<double>(s.summit_row, row[static_cast<size_t>(k)]);
    double n = 0.0;
    for (int k = c; k <= end; ++k) {
      s.strength += e.strength[static_cast<size_t>(k)];
      if (row[static_cast<size_t>(k)] <= s.summit_row + 0.5) {
        s.summit_col += k;
        n += 1.0;
      }
    }
    s.summit_col /= n;
    s.strength /= (end - c + 1);
    segs.push_back(s);
    c = end + 1;
  }
  return segs;
}

/// Prominence: how much deeper (or absent) the echoes are 3..8 mm beside the segment (mm, at most 12 a side).
double segmentProminence_mm(const EchoSegment& s, const std::vector<int>& row, int H, double mm) {
  const int W = static_cast<int>(row.size());
  const int near = static_cast<int>(std::lround(3.0 / mm)), far = static_cast<int>(std::lround(8.0 / mm));
  double beside = 0.0;
  int counted = 0;
  for (int side : {-1, 1}) {
    const int edge = side < 0 ? s.c0 : s.c1;
    double shallowest = H;  // absent bone counts as the bottom of the image
    bool inside = false;
    for (int d = near; d <= far; ++d) {
      const int c = edge + side * d;
      if (c < 0 || c >= W) continue;
      inside = true;
      if (row[static_cast<size_t>(c)] >= 0) shallowest = std::min<double>(shallowest, row[static_cast<size_t>(c)]);
    }
    if (!inside) continue;
    beside += std::min(12.0, (shallowest - s.summit_row) * mm);
    ++counted;
  }
  return counted ? beside / counted : 0.0;
}

/// Score of a segment (NaN: too narrow or too wide for a spinous process): a
/// convex cap (summit inside the segment, both ends deeper), strong echo,
/// prominent over the bone beside it, near the centre line (`centre`, reduced
/// columns), shallow.
double segmentScore(const EchoSegment& s, const std::vector<int>& row, int H, double mm, double centre,
                    const ClassicalDetectorOptions& o) {
  const double width_mm = (s.c1 - s.c0 + 1) * mm;
  if (width_mm < o.min_width_mm || width_mm > o.max_width_mm) return std::numeric_limits<double>::quiet_NaN();
  const double prominence_mm = segmentProminence_mm(s, row, H, mm);
  // Cap: the echo falls away on both sides of an interior summit.
  const double drop0 = (row[static_cast<size_t>(s.c0)] - s.summit_row) * mm;
  const double drop1 = (row[static_cast<size_t>(s.c1)] - s.summit_row) * mm;
  const double cap = std::clamp(std::min(drop0, drop1) / o.cap_min_drop_mm, 0.0, 1.0) *
                     std::clamp(std::max(drop0, drop1) / o.cap_max_drop_mm, 0.0, 1.0);
  const double lateral_mm = std::abs(s.summit_col - centre) * mm;
  return o.w_cap * cap + o.w_prominence * prominence_mm + o.w_strength * (s.strength - 100.0) -
         o.w_lateral * lateral_mm - o.w_depth * s.summit_row * mm;
}

/// The echo's row on the full frame near reduced row `summit_row`: the peak of
/// the rows' grey averaged over +-0.5 mm of columns around column u0 (sub-pixel).
double echoRowOnFrame(const cv::Mat& image, double u0, double summit_row, int f, const imaging::BModeGeometry& g) {
  const int uc = static_cast<int>(std::lround(u0));
  const int half = std::max(1, static_cast<int>(std::lround(0.5 / g.pixel_mm)));
  const int c0 = std::max(0, uc - half), c1 = std::min(g.width_px - 1, uc + half);
  const int rc = static_cast<int>(std::lround((summit_row + 0.5) * f - 0.5));
  const int r0 = std::max(1, rc - 2 * f), r1 = std::min(g.height_px - 2, rc + 2 * f);
  std::vector<double> prof(static_cast<size_t>(g.height_px), 0.0);
  int peak = r0;
  for (int r = r0 - 1; r <= r1 + 1; ++r) {
    double s = 0.0;
    for (int c = c0; c <= c1; ++c) s += image.at<std::uint8_t>(r, c);
    prof[static_cast<size_t>(r)] = s;
  }
  for (int r = r0; r <= r1; ++r) {
    if (prof[static_cast<size_t>(r)] > prof[static_cast<size_t>(peak)]) peak = r;
  }
  return peak + parabolaOffset(prof[static_cast<size_t>(peak - 1)], prof[static_cast<size_t>(peak)],
                               prof[static_cast<size_t>(peak + 1)]);
}

}  // namespace

SpinousDetection ClassicalDetector::detect(const cv::Mat& image) {
  const ClassicalDetectorOptions& o = options_;
  const imaging::BModeGeometry& g = o.geometry;
  checkImage(image, g);
  const int f = o.downsample;
  const int W = g.width_px / f, H = g.height_px / f;
  const double mm = g.pixel_mm * f;  // per reduced pixel
  cv::Mat small;
  cv::resize(image, small, cv::Size(W, H), 0, 0, cv::INTER_AREA);
  small.convertTo(small, CV_32F);

  const ColumnEchoes echoes = columnEchoes(small, mm, o);
  const std::vector<EchoSegment> segs = echoSegments(echoes, mm);
  const double centre = (g.centre_column + 0.5) / f - 0.5;
  double best_score = -1e9;
  const EchoSegment* best = nullptr;
  for (const EchoSegment& s : segs) {
    const double score = segmentScore(s, echoes.row, H, mm, centre, o);
    if (score > best_score) {
      best_score = score;
      best = &s;
    }
  }
  SpinousDetection d;
  if (!best) return d;
  // Refine on the full frame.
  const double u0 = (best->summit_col + 0.5) * f - 0.5;
  fillPosition(d, u0, echoRowOnFrame(image, u0, best->summit_row, f, g), g);
  d.confidence = 1.0 / (1.0 + std::exp(-o.confidence_gain * (best_score - o.score_offset)));
  d.detected = d.confidence >= o.threshold;
  return d;
}

// ---------------------------------------------------------------------------
// Evaluation

double DetectionEvaluator::add(bool visible, double u, double v, const SpinousDetection& d, double ms) {
  ++frames_;
  ms_ += ms;
  if (!visible) {
    ++invisible_;
    if (d.detected) ++false_positives_;
    return std::numeric_limits<double>::quiet_NaN();
  }
  ++visible_;
  if (!d.detected) return std::numeric_limits<double>::quiet_NaN();
  ++hits_;
  const double du = d.u - u, dv = d.v - v;
  errors_.push_back(std::hypot(du, dv) * geometry_.pixel_mm);
  lateral_errors_.push_back(std::abs(du) * geometry_.pixel_mm);
  return errors_.back();
}

namespace {
double quantile(std::vector<double> x, double q) {
  if (x.empty()) return std::numeric_limits<double>::quiet_NaN();
  std::sort(x.begin(), x.end());
  const double pos = q * static_cast<double>(x.size() - 1);
  const size_t i = static_cast<size_t>(pos);
  const double w = pos - static_cast<double>(i);
  return i + 1 < x.size() ? (1.0 - w) * x[i] + w * x[i + 1] : x[i];
}
}  // namespace

DetectionStats DetectionEvaluator::stats(const std::string& detector) const {
  DetectionStats s;
  s.detector = detector;
  s.frames = frames_;
  s.visible = visible_;
  s.invisible = invisible_;
  s.detected_visible = hits_;
  s.false_positives = false_positives_;
  s.detection_rate = visible_ ? static_cast<double>(hits_) / visible_ : 0.0;
  s.false_positive_rate = invisible_ ? static_cast<double>(false_positives_) / invisible_ : 0.0;
  s.median_error_mm = quantile(errors_, 0.5);
  s.p95_error_mm = quantile(errors_, 0.95);
  s.median_lateral_error_mm = quantile(lateral_errors_, 0.5);
  s.p95_lateral_error_mm = quantile(lateral_errors_, 0.95);
  s.mean_ms = frames_ ? ms_ / frames_ : 0.0;
  return s;
}

}  // namespace sonospine::perception
