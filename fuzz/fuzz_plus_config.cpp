// io::parsePlusConfig: a PLUS device-set configuration (sonospine reconstruct
// --plus-config), then the transform chain and a small reconstruction with its
// settings. Malformed input must come back as io::FileError (or, for settings
// the reconstruction cannot honour, imaging::ReconstructionError).
#include <string>

#include "fuzz_util.hpp"
#include "sonospine/imaging/transform_repository.hpp"
#include "sonospine/io/plus_config.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace sonospine;
  const std::string xml(reinterpret_cast<const char*>(data), size);
  try {
    const io::PlusConfig c = io::parsePlusConfig(xml, "fuzz.xml");
    if (!c.reconstruction) return 0;
    imaging::TransformRepository repo;
    for (const io::PlusTransform& t : c.transforms) repo.set(t.from, t.to, t.matrix);
    Eigen::Matrix4d probe_to_tracker = Eigen::Matrix4d::Identity();
    probe_to_tracker(2, 3) = 5.0;
    repo.set("Probe", "Tracker", probe_to_tracker);
    repo.set("Reference", "Tracker", Eigen::Matrix4d::Identity());
    const auto m = repo.find(c.reconstruction->image_frame, c.reconstruction->reference_frame);
    if (!m) return 0;
    imaging::PlusStyleConfig cfg = io::plusStyleConfig(*c.reconstruction, std::uint64_t{1} << 20);
    for (const imaging::HoleFillingKernel& k : cfg.hole_filling)
      if (k.size > 7 || k.stick_length_limit > 20) return 0;  // cost grows with the kernel's volume
    imaging::Image8 im(16, 12, 100);
    const imaging::ReferencedImage frames[] = {{&im, *m}};
    (void)imaging::reconstructAsPlus(frames, cfg);
  } catch (const io::FileError&) {
  } catch (const imaging::ReconstructionError&) {
  }
  return 0;
}
