// io::readNrrd / io::readMetaImage: NRRD and MetaImage (.mha) volume readers
// (header and payload). The first byte chooses the format; malformed input
// must come back as FileError.
#include "fuzz_util.hpp"
#include "sonospine/io/volume_file.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static const std::filesystem::path nrrd = fuzz::scratchFile("input.nrrd");
  static const std::filesystem::path mha = fuzz::scratchFile("input.mha");
  if (size < 1) return 0;
  const bool as_nrrd = (data[0] & 1) == 0;
  const std::filesystem::path& file = as_nrrd ? nrrd : mha;
  fuzz::writeScratch(file, data + 1, size - 1);
  try {
    (void)(as_nrrd ? sonospine::io::readNrrd(file) : sonospine::io::readMetaImage(file));
  } catch (const sonospine::io::FileError&) {
  }
  return 0;
}
