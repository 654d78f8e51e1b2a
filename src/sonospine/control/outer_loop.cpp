#include "sonospine/control/outer_loop.hpp"

#include <algorithm>
#include <cmath>
#include <complex>
#include <numbers>

#include "sonospine/math/so3.hpp"

namespace sonospine::control {

VirtualInput OuterLoop::compute(const OuterLoopInput& in) {
  const auto& s = in.state;
  const auto& t = in.terms;
  const auto& r = in.ref;
  const auto& g = in.gains;
  VirtualInput v;

  v.qdd = r.qdd - g.kd_posture.cwiseProduct(s.qd - r.qd) - g.kp_posture.cwiseProduct(s.q - r.q);

  const Mat3& R = t.R_E;
  const Vec3 ep = t.p_E - r.p;
  const Vec3 ev = t.twist.head<3>() - r.pd;
  v.pdd = r.pdd - R * (g.kd_position * (R.transpose() * ev)) - R * (g.kp_position * (R.transpose() * ep));

  const Vec3 eR = math::rotationError(R, r.R);
  const Vec3 ew = t.twist.tail<3>() - r.w;
  v.wd = r.wd - R * (g.kd_orientation * (R.transpose() * ew)) - R * (g.kp_orientation * (R.transpose() * eR));

  // PI force: f* = f_d - Kp (f - f_d) - Ki int(f - f_d), anti-windup by clamping.
  const double ef = in.measured_force_N - r.force_N;
  if (in.in_contact && g.ki_force > 0.0) {
    force_integral_Ns_ += ef * in.dt_s;
    const double lim = g.force_integral_limit_N / g.ki_force;
    force_integral_Ns_ = std::clamp(force_integral_Ns_, -lim, lim);
  }
  // Damping on the fast part of the normal speed only: slow normal motion
  // (breathing, the curve of the back) is the skin moving, not ringing.
  const double vn = R.col(2).dot(t.twist.head<3>());  // speed into the body
  const double a_lp = 1.0 - std::exp(-in.dt_s / g.force_damping_highpass_s);
  vn_slow_ += a_lp * (vn - vn_slow_);
  v.force_N = r.force_N - g.kp_force * ef - g.ki_force * force_integral_Ns_ - g.kd_force_N_per_m_per_s * (vn - vn_slow_);

  // Admittance (velocity mode): normal velocity from the force error.
  const double efa = r.force_N - in.measured_force_N;
  if (in.in_contact) {
    // Integrated as a speed, so a new integral gain does not step it.
    admittance_integral_m_per_s_ += g.admittance_i_m_per_s2_per_N * efa * in.dt_s;
    admittance_integral_m_per_s_ = std::clamp(admittance_integral_m_per_s_, -g.admittance_max_speed_m_per_s, g.admittance_max_speed_m_per_s);
  }
  double vn_star = g.admittance_m_per_s_per_N * efa + admittance_integral_m_per_s_ + skinRate(in, vn) +
                   (in.in_contact ? r.normal_speed_m_per_s : 0.0);
  vn_star = std::clamp(vn_star, -g.admittance_max_speed_m_per_s, g.admittance_max_speed_m_per_s);
  // Tracking of v_n*: its error's integral (a normal position error) makes
  // up for the part of the commanded acceleration the QP gives to the other
  // tasks (posture damping takes about 5 % of the breathing speed). It serves
  // the breathing feed-forward, so it runs while that does: without
  // breathing it would only cost gain margin (nor after a fault, when the
  // feed-forward is off and only the force may move the probe).
  if (in.in_contact && g.contact_stiffness_N_per_m > 0.0 && breathing_.acquired()) {
    normal_track_error_m_ += (vn_star - vn) * in.dt_s;
    normal_track_error_m_ = std::clamp(normal_track_error_m_, -g.admittance_position_error_limit_m, g.admittance_position_error_limit_m);
  } else {
    normal_track_error_m_ = 0.0;
  }
  v.normal_acc = g.admittance_velocity_gain * (vn_star - vn) + g.admittance_position_gain_per_s2 * normal_track_error_m_;
  return v;
}

BreathingEstimator::Shaping throughNormalTracking(const ImpedanceGains& g, double w) {
  const std::complex<double> s(0.0, w);
  const double kv = g.admittance_velocity_gain, kx = g.admittance_position_gain_per_s2;
  const std::complex<double> T = (kv * s + kx) / (s * s + kv * s + kx) * std::exp(-s * g.velocity_servo_lag_s);
  return {g.force_lag_s - std::arg(T) / w, 1.0 / std::abs(T)};
}

/// The skin's breathing speed into the body, predicted over the loop's lag:
/// the skin position s = x_n - f / k (x_n the probe's travel along z_E,
/// lagged like the force so both describe the same instant; f / k the
/// indentation) feeds the breathing estimator. Zero out of contact or
/// before k is known.
double OuterLoop::skinRate(const OuterLoopInput& in, double vn) {
  const auto& g = in.gains;
  if (!in.in_contact || !(g.contact_stiffness_N_per_m > 0.0)) {
    skin_started_ = false;
    return 0.0;
  }
  if (!skin_started_) {
    breathing_.reset();
    probe_travel_m_ = probe_travel_lagged_m_ = 0.0;
    skin_started_ = true;
  } else if (g.contact_stiffness_N_per_m != skin_stiffness_N_per_m_) {
    // A new stiffness estimate rescales the indentation; shift the travel so
    // the skin position does not step (a step would ring in the estimator).
    const double shift = in.measured_force_N * (1.0 / g.contact_stiffness_N_per_m - 1.0 / skin_stiffness_N_per_m_);
    probe_travel_m_ += shift;
    probe_travel_lagged_m_ += shift;
  }
  skin_stiffness_N_per_m_ = g.contact_stiffness_N_per_m;
  probe_travel_m_ += vn * in.dt_s;
  probe_travel_lagged_m_ += (1.0 - std::exp(-in.dt_s / std::max(g.force_lag_s, in.dt_s))) * (probe_travel_m_ - probe_travel_lagged_m_);
  breathing_.update(in.dt_s, probe_travel_lagged_m_ - in.measured_force_N / g.contact_stiffness_N_per_m);
  const double w = 2.0 * std::numbers::pi * breathing_.rateHz();
  return breathing_.velocityAhead(throughNormalTracking(g, w), throughNormalTracking(g, 2.0 * w));
}

}  // namespace sonospine::control
