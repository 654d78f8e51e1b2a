// lfd::readDemonstration: the demonstration CSV (sonospine learn). Malformed
// input must come back as DemoError.
#include "fuzz_util.hpp"
#include "sonospine/lfd/demonstration.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static const std::filesystem::path file = fuzz::scratchFile("demo_fuzz.csv");
  fuzz::writeScratch(file, data, size);
  try {
    (void)sonospine::lfd::readDemonstration(file);
  } catch (const sonospine::lfd::DemoError&) {
  }
  return 0;
}
