// io::readSequenceFile: the PLUS sequence metafile (.seq.mha) reader used by
// sonospine reconstruct. Malformed input must come back as FileError.
#include "fuzz_util.hpp"
#include "sonospine/io/sequence_file.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static const std::filesystem::path file = fuzz::scratchFile("input.seq.mha");
  fuzz::writeScratch(file, data, size);
  for (bool keep : {false, true}) {
    sonospine::io::SequenceReadOptions opt;
    opt.keep_unusable_frames = keep;
    try {
      (void)sonospine::io::readSequenceFile(file, opt);
    } catch (const sonospine::io::FileError&) {
    }
  }
  return 0;
}
