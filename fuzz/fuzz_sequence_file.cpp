// io::readSequenceFile: the PLUS sequence metafile (.seq.mha) reader used by
// sonospine reconstruct, and io::compressSequenceFile (scan --compress-frames)
// on the same bytes. Malformed input must come back as FileError; what
// compresses must read back as the same frames.
#include "fuzz_util.hpp"
#include "sonospine/io/sequence_file.hpp"

#include <optional>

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
  sonospine::io::SequenceReadOptions all;
  all.keep_unusable_frames = true;
  all.allow_truncated = false;
  std::optional<sonospine::io::SequenceReadResult> before;
  try {
    before = sonospine::io::readSequenceFile(file, all);
  } catch (const sonospine::io::FileError&) {
  }
  try {
    (void)sonospine::io::compressSequenceFile(file);
  } catch (const sonospine::io::FileError&) {
    return 0;
  }
  if (before) {
    const sonospine::io::SequenceReadResult after = sonospine::io::readSequenceFile(file, all);
    if (after.frames.size() != before->frames.size()) __builtin_trap();
    for (std::size_t k = 0; k < after.frames.size(); ++k)
      if (!(after.frames[k].image == before->frames[k].image)) __builtin_trap();
  }
  return 0;
}
