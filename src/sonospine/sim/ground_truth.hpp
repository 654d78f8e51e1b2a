#pragma once
// Ground truth of a subject's anatomy as JSON, for evaluation (format: docs/subjects.md).
#include <nlohmann/json.hpp>

#include "sonospine/sim/anatomy.hpp"

namespace sonospine::sim {

/// The subject's parameters as JSON (the values in effect, defaults filled in).
nlohmann::json subjectJson(const Subject& subject);

/// Subject, world layout, vertebrae (pose, tilts, spinous tip), centreline,
/// measured curves and the true Cobb angle. Lengths in metres, angles in
/// degrees, rotations as 3x3 row-major matrices and quaternions [w, x, y, z].
nlohmann::json groundTruthJson(const Anatomy& anatomy, double centreline_spacing_m = 0.005);

}  // namespace sonospine::sim
