// scan::parseCloud: the PCD (ascii, binary, binary_compressed) and PLY (ascii,
// binary either byte order) readers of `scan --cloud`. The first byte picks the
// format. Malformed input must come back as FileError with a printable message,
// and nothing larger than the documented point limit may come back.
#include <cstdlib>
#include <string_view>

#include "sonospine/scan/cloud_input.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace sonospine::scan;
  if (size < 1) return 0;
  const CloudFormat format = (data[0] & 1) ? CloudFormat::Ply : CloudFormat::Pcd;
  const std::string_view bytes(reinterpret_cast<const char*>(data + 1), size - 1);
  try {
    if (parseCloud(bytes, format, "input").size() > kMaxCloudPoints) std::abort();
  } catch (const sonospine::io::FileError& e) {
    for (const char c : std::string_view(e.what()))
      if (c < 0x20 || c > 0x7e) std::abort();  // an error message must be printable
  }
  return 0;
}
