#pragma once
// How the arm is driven. One definition for the stages above robot/: the
// controller (control::ActuationMode) chooses its QP by it and the twin
// (sim::ActuationMode) simulates the drives by it; both names refer to this
// type.
namespace sonospine::robot {

/// torque: the joints take torque commands. velocity: the joints take
/// joint-velocity commands (the real xArm 6, mode 4), tracked by the arm's
/// own servo.
enum class ActuationMode { Torque, Velocity };

}  // namespace sonospine::robot
