#pragma once
// World layout of the digital twin (docs/subjects.md, "World layout").
//
// The robot base frame I is the world frame, at the origin, z up (as in
// models/xarm6/xarm6.xml). The patient lies prone on a table beside the robot,
// back up (+z), spine along +y (waist at -y, neck at +y); the patient's right
// side is +x. Every subject is placed by the same three rules, so the scan
// planner can rely on them:
//   - the mean x of the T1 and S1 spinous-process tips is kMidlineX_m,
//   - the midpoint in y of the T1 and L5 tips is kSpineCentreY_m,
//   - the highest spinous-process tip lies fat_thickness below z = kSkinTopZ_m
//     (so the top of the back, exhaled, is there), a little below the base.
// With these, frame E reaches every point of the back from below L5 (midway to
// S1, where the sweep starts) to T1 with the probe normal to the skin
// (tests/sim: WholeSpineIsReachable...).
namespace sonospine::sim {

inline constexpr double kMidlineX_m = 0.40;
inline constexpr double kSpineCentreY_m = 0.0;
inline constexpr double kSkinTopZ_m = -0.03;

/// Distance from the flange to frame E along z_E (FT300 stack + probe).
inline constexpr double kFlangeToProbeFace_m = 0.0415 + 0.120;

}  // namespace sonospine::sim
