// sim::parseSubject: subject YAML (sonospine scan --subject-file). A malformed
// file must come back as SubjectError; anything else escaping is a finding.
#include <cstddef>
#include <cstdint>
#include <string>

#include "sonospine/sim/subject.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  try {
    (void)sonospine::sim::parseSubject(text, "fuzz.yaml");
  } catch (const sonospine::sim::SubjectError&) {
  }
  return 0;
}
