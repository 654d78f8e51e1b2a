// lfd::ImpedanceSchedule::load: the impedance schedule JSON (sonospine scan
// --impedance), then a lookup along the scan. Malformed input must come back
// as ImpedanceFileError.
#include "fuzz_util.hpp"
#include "sonospine/lfd/impedance_schedule.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static const std::filesystem::path file = fuzz::scratchFile("impedance.json");
  fuzz::writeScratch(file, data, size);
  try {
    const auto s = sonospine::lfd::ImpedanceSchedule::load(file);
    for (double d : {-0.5, 0.0, 0.3, 1.0, 2.0}) (void)s.at(d);
  } catch (const sonospine::lfd::ImpedanceFileError&) {
  }
  return 0;
}
