#pragma once
// Outer loop (eq. 7): PD posture, PD position, PD orientation with the SO(3)
// error of eq. (8) (sign corrected, see math/so3.hpp), PI force with
// anti-windup; in velocity mode an admittance along z_E instead of the force
// task. The only state is the force integrators.
#include "sonospine/control/tasks.hpp"

namespace sonospine::control {

struct OuterLoopInput {
  const robot::RobotState& state;
  const robot::RobotTerms& terms;
  const TaskReferences& ref;
  const ImpedanceGains& gains;
  double measured_force_N;  ///< normal contact force estimate (>= 0 pushes on the probe)
  double dt_s;
  bool in_contact;          ///< integrate the force error only in contact
};

class OuterLoop {
 public:
  VirtualInput compute(const OuterLoopInput& in);
  void reset() { force_integral_Ns_ = 0.0; admittance_integral_ = 0.0; vn_slow_ = 0.0; }
  double forceIntegral() const { return force_integral_Ns_; }

 private:
  double force_integral_Ns_ = 0.0;    ///< integral of (f - f_d)
  double admittance_integral_ = 0.0;  ///< integral of (f_d - f), velocity mode
  double vn_slow_ = 0.0;              ///< low-passed normal speed (the skin's own motion)
};

}  // namespace sonospine::control
