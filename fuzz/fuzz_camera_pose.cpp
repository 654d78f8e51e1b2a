// scan::parseCameraPose: `scan --camera-pose` as typed (x,y,z,qw,qx,qy,qz) or
// from a file (a 4x4 matrix, or JSON). The first byte picks the form (even: the
// text itself; odd: a file, .json if bit 1 is set). Malformed input must come
// back as std::invalid_argument or FileError; an accepted pose must be a
// rotation and a position within kMaxCameraDistanceM.
#include <cstdlib>
#include <string>

#include "fuzz_util.hpp"
#include "sonospine/scan/cloud_input.hpp"

namespace {

void checkPose(const sonospine::scan::CameraPose& p) {
  const bool rotation = p.R.allFinite() && (p.R.transpose() * p.R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() < 1e-6 &&
                        p.R.determinant() > 0.0;
  const bool near = p.t.allFinite() && p.t.cwiseAbs().maxCoeff() <= sonospine::scan::kMaxCameraDistanceM;
  if (!rotation || !near) std::abort();
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static const std::filesystem::path json = fuzz::scratchFile("pose.json");
  static const std::filesystem::path text = fuzz::scratchFile("pose.txt");
  if (size < 1) return 0;
  std::string spec;
  if (data[0] & 1) {
    const std::filesystem::path& file = (data[0] & 2) ? json : text;
    fuzz::writeScratch(file, data + 1, size - 1);
    spec = file.string();
  } else {
    spec.assign(reinterpret_cast<const char*>(data + 1), size - 1);
    if (spec.find('/') != std::string::npos) return 0;  // the text form only: no other file is read
  }
  try {
    checkPose(sonospine::scan::parseCameraPose(spec));
  } catch (const std::invalid_argument&) {
  } catch (const sonospine::io::FileError&) {
  }
  return 0;
}
