#pragma once
// Writes tiny single-node ONNX models (protobuf wire format by hand) to test
// the detector's model contract without a training toolchain.
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <string>
#include <utility>
#include <vector>

namespace sonospine::test {

class Proto {
 public:
  Proto& varint(int field, std::uint64_t v) {
    key(field, 0);
    raw(v);
    return *this;
  }
  Proto& bytes(int field, const std::string& s) {
    key(field, 2);
    raw(s.size());
    out_ += s;
    return *this;
  }
  Proto& message(int field, const Proto& m) { return bytes(field, m.out_); }
  const std::string& str() const { return out_; }

 private:
  void key(int field, int wire) { raw((static_cast<std::uint64_t>(field) << 3) | static_cast<std::uint64_t>(wire)); }
  void raw(std::uint64_t v) {
    while (v >= 0x80) {
      out_.push_back(static_cast<char>((v & 0x7f) | 0x80));
      v >>= 7;
    }
    out_.push_back(static_cast<char>(v));
  }
  std::string out_;
};

inline Proto tensorValue(const std::string& name, const std::vector<std::int64_t>& dims) {
  Proto shape;
  for (std::int64_t d : dims) {
    Proto dim;
    if (d >= 0) dim.varint(1, static_cast<std::uint64_t>(d));
    else dim.bytes(2, "N");
    shape.message(1, dim);
  }
  Proto tensor;
  tensor.varint(1, 1);  // FLOAT
  tensor.message(2, shape);
  Proto type;
  type.message(1, tensor);
  Proto vi;
  vi.bytes(1, name);
  vi.message(2, type);
  return vi;
}

/// A model "x" -> op_type -> "y" with the given input shape (and an optional int attribute).
inline void writeOnnx(const std::filesystem::path& file, const std::string& op_type,
                      const std::vector<std::int64_t>& input_dims, const std::vector<std::int64_t>& output_dims,
                      const std::vector<std::pair<std::string, std::int64_t>>& int_attributes = {}) {
  Proto node;
  node.bytes(1, "x").bytes(2, "y").bytes(3, "n0").bytes(4, op_type);
  for (const auto& [name, value] : int_attributes) {
    Proto a;
    a.bytes(1, name).varint(3, static_cast<std::uint64_t>(value)).varint(20, 2);  // type INT
    node.message(5, a);
  }
  Proto graph;
  graph.message(1, node).bytes(2, "g").message(11, tensorValue("x", input_dims)).message(12, tensorValue("y", output_dims));
  Proto opset;
  opset.bytes(1, "").varint(2, 11);
  Proto model;
  model.varint(1, 7).bytes(2, "sonospine-test").message(7, graph).message(8, opset);
  std::ofstream(file, std::ios::binary) << model.str();
}

}  // namespace sonospine::test
