// perception::HeatmapDetector: loading an ONNX model file (our protobuf scan
// of the declared input, then OpenCV's importer). A malformed model must come
// back as DetectorError.
#include "fuzz_util.hpp"
#include "sonospine/perception/spinous_detector.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static const std::filesystem::path file = fuzz::scratchFile("model.onnx");
  fuzz::writeScratch(file, data, size);
  try {
    sonospine::perception::HeatmapDetector d(file);
  } catch (const sonospine::perception::DetectorError&) {
  }
  return 0;
}
