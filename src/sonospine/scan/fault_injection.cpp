#include "sonospine/scan/fault_injection.hpp"

#include <algorithm>
#include <cstdio>
#include <limits>
#include <numbers>
#include <stdexcept>

#include "sonospine/math/min_jerk.hpp"

namespace sonospine::scan {

namespace {

struct KindName {
  FaultKind kind;
  const char* name;
  double default_s;
};
constexpr KindName kKinds[] = {
    {FaultKind::FtDropout, "ft-dropout", 0.01},   {FaultKind::FtStale, "ft-stale", 0.5},
    {FaultKind::FtSpike, "ft-spike", 0.01},       {FaultKind::FtBias, "ft-bias", 1.0},
    {FaultKind::FtNan, "ft-nan", 0.01},           {FaultKind::ImageDropout, "image-dropout", 0.1},
    {FaultKind::JointNoise, "joint-noise", 0.5},  {FaultKind::PatientShift, "patient-shift", 0.2},
    {FaultKind::Cough, "cough", 0.4},             {FaultKind::QpFail, "qp-fail", 0.1},
    {FaultKind::Stop, "stop", 0.0},
};

double parseSeconds(const std::string& text, const std::string& spec, const char* what) {
  std::size_t used = 0;
  double v = 0.0;
  try {
    v = std::stod(text, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  if (text.empty() || used != text.size() || !std::isfinite(v) || v < 0.0) {
    throw std::invalid_argument("fault '" + spec + "': " + what + " '" + text + "' is not a time in seconds >= 0");
  }
  return v;
}

/// Holds a state for the time a step lasts: a window [a, b) evaluated at step
/// times, with half a step of tolerance so that it holds a whole number of steps.
bool inWindow(double t, double a, double b, double half_step) { return t >= a - half_step && t < b - half_step; }

}  // namespace

const char* faultKindName(FaultKind k) {
  for (const auto& e : kKinds)
    if (e.kind == k) return e.name;
  return "?";
}

double defaultFaultDuration_s(FaultKind k) {
  for (const auto& e : kKinds)
    if (e.kind == k) return e.default_s;
  return 0.0;
}

double patientMotionPeakSpeed_m_per_s(const FaultSpec& f, const FaultProfile& profile) {
  const double D = std::max(f.duration_s, 1e-6);
  if (f.kind == FaultKind::PatientShift) return 1.875 * profile.shift_m.norm() / D;  // min-jerk peak: 15/8 of the mean
  if (f.kind == FaultKind::Cough) {
    const double r = std::clamp(profile.cough_rise_fraction, 0.05, 0.95);
    return std::numbers::pi * profile.cough_m / (2.0 * r * D);  // the raised cosine's rise, towards the probe
  }
  return 0.0;
}

std::string outsideEnvelope(const FaultSpec& f, const FaultProfile& profile, const PatientMotionEnvelope& envelope) {
  const bool normal = f.kind == FaultKind::Cough;
  if (!normal && f.kind != FaultKind::PatientShift) return "";
  const double amplitude_m = normal ? profile.cough_m : profile.shift_m.norm();
  const double speed = patientMotionPeakSpeed_m_per_s(f, profile);
  const double max_m = normal ? envelope.max_normal_m : envelope.max_lateral_m;
  const double max_speed = normal ? envelope.max_normal_speed_m_per_s : envelope.max_lateral_speed_m_per_s;
  if (amplitude_m <= max_m && speed <= max_speed) return "";
  char buf[240];
  std::snprintf(buf, sizeof buf, "%s: %.0f mm %s at up to %.0f mm/s, outside the patient-motion envelope (%.0f mm at %.0f mm/s)",
                f.text.c_str(), amplitude_m * 1e3, normal ? "towards the probe" : "sideways", speed * 1e3, max_m * 1e3,
                max_speed * 1e3);
  return buf;
}

FaultSpec parseFaultSpec(const std::string& spec) {
  const auto at = spec.find('@');
  if (at == std::string::npos) throw std::invalid_argument("fault '" + spec + "': expected KIND@T[+D] (for example ft-spike@3)");
  const std::string name = spec.substr(0, at);
  FaultSpec f;
  f.text = spec;
  bool known = false;
  for (const auto& e : kKinds) {
    if (name == e.name) {
      f.kind = e.kind;
      f.duration_s = e.default_s;
      known = true;
    }
  }
  if (!known) {
    std::string list;
    for (const auto& e : kKinds) list += std::string(list.empty() ? "" : ", ") + e.name;
    throw std::invalid_argument("fault '" + spec + "': unknown kind '" + name + "' (" + list + ")");
  }
  std::string rest = spec.substr(at + 1);
  if (rest.rfind("scan:", 0) == 0) {
    f.scan_clock = true;
    rest = rest.substr(5);
  }
  const auto plus = rest.find('+');
  f.at_s = parseSeconds(rest.substr(0, plus), spec, "start");
  if (plus != std::string::npos) {
    f.duration_s = parseSeconds(rest.substr(plus + 1), spec, "duration");
    if (f.duration_s <= 0.0) throw std::invalid_argument("fault '" + spec + "': the duration must be > 0");
  }
  return f;
}

FaultInjector::FaultInjector(ScanIo& inner, std::vector<FaultSpec> faults, const FaultProfile& profile, std::uint64_t seed)
    : inner_(inner), faults_(std::move(faults)), profile_(profile), rng_(seed), cough_dir_(faults_.size(), Eigen::Vector3d::Zero()) {}

SessionHooks FaultInjector::attach(SessionHooks hooks) {
  auto phase_cb = hooks.on_phase;
  hooks.on_phase = [this, phase_cb](Phase p, double t) {
    onPhase(p, t);
    if (phase_cb) phase_cb(p, t);
  };
  if (hooks.on_image) {
    auto image_cb = hooks.on_image;
    hooks.on_image = [this, image_cb](double t, const Eigen::Matrix3d& R, const Eigen::Vector3d& p,
                                      double f) -> std::optional<FrameObservation> {
      if (active(FaultKind::ImageDropout, t)) {
        FrameObservation dropped;
        dropped.received = false;
        return dropped;
      }
      // The images show the anatomy where the patient now is.
      return image_cb(t, R, p - offset_, f);
    };
  }
  auto qp_cb = hooks.qp_fault;
  hooks.qp_fault = [this, qp_cb](double t) { return active(FaultKind::QpFail, t) || (qp_cb && qp_cb(t)); };
  auto stop_cb = hooks.stop_requested;
  hooks.stop_requested = [this, stop_cb](double t) { return active(FaultKind::Stop, t) || (stop_cb && stop_cb(t)); };
  return hooks;
}

void FaultInjector::onPhase(Phase p, double t) {
  if (std::isnan(scan_t0_)) scan_t0_ = t;
  if (p == Phase::Sweep && std::isnan(sweep_t0_)) sweep_t0_ = t;
}

double FaultInjector::startTime(const FaultSpec& f) const { return (f.scan_clock ? scan_t0_ : sweep_t0_) + f.at_s; }

double FaultInjector::firstStart() const {
  double first = std::numeric_limits<double>::quiet_NaN();
  for (const auto& f : faults_) {
    const double s = startTime(f);
    if (!std::isnan(s) && (std::isnan(first) || s < first)) first = s;
  }
  return first;
}

bool FaultInjector::activeSpec(const FaultSpec& f, double t) const {
  const double s = startTime(f);
  if (std::isnan(s)) return false;
  const double half = 0.5 * inner_.controlPeriod_s();
  switch (f.kind) {
    case FaultKind::FtBias:
    case FaultKind::Stop:
    case FaultKind::PatientShift: return t >= s - half;  // lasting
    default: return inWindow(t, s, s + f.duration_s, half);
  }
}

bool FaultInjector::active(FaultKind kind, double t) const {
  for (const auto& f : faults_)
    if (f.kind == kind && activeSpec(f, t)) return true;
  return false;
}

robot::RobotState FaultInjector::jointState() const {
  robot::RobotState s = inner_.jointState();
  s.q += noise_q_;
  s.qd += noise_qd_;
  return s;
}

std::optional<ForceSample> FaultInjector::takeForceSample() {
  const double t = inner_.time();
  std::optional<ForceSample> s = inner_.takeForceSample();
  if (!active(FaultKind::FtStale, t)) frozen_.reset();
  if (!s) return s;
  if (active(FaultKind::FtDropout, t)) return std::nullopt;
  if (active(FaultKind::FtStale, t)) {
    if (!frozen_) frozen_ = last_delivered_;
    return frozen_;  // the stuck sensor repeats its last sample, time stamp and all
  }
  for (const auto& f : faults_) {
    if (!activeSpec(f, t)) continue;
    switch (f.kind) {
      case FaultKind::FtSpike: s->force_N += profile_.spike_N; break;
      case FaultKind::FtBias:
        s->force_N += profile_.bias_N * std::clamp((t - startTime(f)) / std::max(f.duration_s, 1e-9), 0.0, 1.0);
        break;
      case FaultKind::FtNan: s->force_N = std::numeric_limits<double>::quiet_NaN(); break;
      default: break;
    }
  }
  last_delivered_ = s;
  return s;
}

void FaultInjector::commandTorque(const robot::VecN& tau) {
  ++commands_;
  if (!tau.allFinite()) ++non_finite_commands_;
  inner_.commandTorque(tau);
}

void FaultInjector::commandVelocity(const robot::VecN& qd) {
  ++commands_;
  if (!qd.allFinite()) ++non_finite_commands_;
  inner_.commandVelocity(qd);
}

void FaultInjector::updatePatient(double t) {
  Eigen::Vector3d offset = Eigen::Vector3d::Zero(), rate = Eigen::Vector3d::Zero();
  bool any = false;
  for (std::size_t i = 0; i < faults_.size(); ++i) {
    const FaultSpec& f = faults_[i];
    if (f.kind != FaultKind::PatientShift && f.kind != FaultKind::Cough) continue;
    const double s0 = startTime(f);
    if (std::isnan(s0) || t < s0) continue;
    any = true;
    const double D = std::max(f.duration_s, 1e-6);
    const double u = (t - s0) / D;
    if (f.kind == FaultKind::PatientShift) {
      const math::MinJerk m = math::minJerk(u);
      offset += profile_.shift_m * m.s;
      rate += profile_.shift_m * (m.ds / D);
    } else if (u < 1.0) {
      if (cough_dir_[i].isZero()) {
        const std::optional<TruthSample> truth = inner_.truth();
        cough_dir_[i] = truth ? truth->skin_normal_out.normalized() : Eigen::Vector3d::UnitZ();
      }
      // Raised cosine up over the rise, down over the rest.
      const double r = std::clamp(profile_.cough_rise_fraction, 0.05, 0.95);
      double a, da;
      if (u < r) {
        a = 0.5 * (1.0 - std::cos(std::numbers::pi * u / r));
        da = 0.5 * std::numbers::pi / (r * D) * std::sin(std::numbers::pi * u / r);
      } else {
        const double w = (u - r) / (1.0 - r);
        a = 0.5 * (1.0 + std::cos(std::numbers::pi * w));
        da = -0.5 * std::numbers::pi / ((1.0 - r) * D) * std::sin(std::numbers::pi * w);
      }
      offset += cough_dir_[i] * (profile_.cough_m * a);
      rate += cough_dir_[i] * (profile_.cough_m * da);
    }
  }
  if (!any) return;
  if (!mover_) throw std::logic_error("fault injection: patient motion needs a patient mover (the twin)");
  offset_ = offset;
  mover_(offset, rate);
}

void FaultInjector::step() {
  updatePatient(inner_.time());
  inner_.step();
  const double t = inner_.time();
  if (active(FaultKind::JointNoise, t)) {
    std::normal_distribution<double> n(0.0, 1.0);
    for (int i = 0; i < robot::kDof; ++i) {
      noise_q_[i] = profile_.joint_noise_rad * n(rng_);
      noise_qd_[i] = profile_.joint_noise_rad_per_s * n(rng_);
    }
  } else {
    noise_q_.setZero();
    noise_qd_.setZero();
  }
}

}  // namespace sonospine::scan
