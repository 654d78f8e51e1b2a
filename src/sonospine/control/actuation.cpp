#include "sonospine/control/actuation.hpp"

#include <algorithm>
#include <cmath>

namespace sonospine::control {

VelocityCommandIntegrator::VelocityCommandIntegrator(const VelocityCommandConfig& cfg)
    : cfg_(cfg), steps_per_command_(std::max(1, static_cast<int>(std::lround(cfg.command_period_s / cfg.control_period_s)))) {}

void VelocityCommandIntegrator::reset(const VecN& qd_measured) {
  qd_cmd_ = qd_measured;
  step_ = 0;
}

bool VelocityCommandIntegrator::update(const VecN& qdd, VecN& qd_command) {
  qd_cmd_ += qdd * cfg_.control_period_s;
  qd_cmd_ = qd_cmd_.cwiseMax(-cfg_.max_speed_rad_per_s).cwiseMin(cfg_.max_speed_rad_per_s);
  if (++step_ < steps_per_command_) return false;
  step_ = 0;
  qd_command = qd_cmd_;
  return true;
}

}  // namespace sonospine::control
