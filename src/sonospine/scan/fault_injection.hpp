#pragma once
// Fault injection for `sonospine scan --fault SPEC` and the safety tests.
//
// FaultInjector is a ScanIo decorator: it corrupts the streams the session
// reads from the world (F/T samples, joint state), moves the patient through
// a hook (the twin's TwinScanIo::setPatientOffset), records what reaches the
// actuators, and attaches to the session's hooks for the faults outside
// ScanIo (image dropouts, QP failures, an operator stop). The session code
// knows nothing about it.
//
// SPEC is KIND@T[+D]: T seconds after the sweep starts (or KIND@scan:T, T
// seconds after the scan starts), lasting D seconds (a default per kind).
// Kinds and defaults are in docs/safety.md.
#include <Eigen/Core>
#include <cmath>
#include <cstdint>
#include <functional>
#include <random>
#include <string>
#include <vector>

#include "sonospine/scan/scan_io.hpp"
#include "sonospine/scan/scan_session.hpp"

namespace sonospine::scan {

enum class FaultKind {
  FtDropout,     ///< no F/T samples
  FtStale,       ///< the last sample before the fault is delivered again and again
  FtSpike,       ///< +spike_N on the samples (default one sample)
  FtBias,        ///< the reading drifts by bias_N over D, then stays
  FtNan,         ///< NaN readings (flagged valid)
  ImageDropout,  ///< no images
  JointNoise,    ///< Gaussian noise on the joint positions and velocities
  PatientShift,  ///< the back moves by shift_m in D (min-jerk), then stays
  Cough,         ///< a push of cough_m towards the probe and back within D
  QpFail,        ///< every solve fails
  Stop,          ///< operator stop
};
/// "ft-dropout", "ft-stale", ... as in the SPEC.
const char* faultKindName(FaultKind k);
/// Default duration of a kind (s).
double defaultFaultDuration_s(FaultKind k);

struct FaultSpec {
  FaultKind kind = FaultKind::Stop;
  double at_s = 0.0;          ///< start, on the clock below
  bool scan_clock = false;    ///< false: from the sweep start; true: from the scan start
  double duration_s = 0.0;
  std::string text;           ///< as given
};

/// Parses KIND@T[+D] or KIND@scan:T[+D]; throws std::invalid_argument with the reason.
FaultSpec parseFaultSpec(const std::string& spec);

/// Magnitudes of the faults.
struct FaultProfile {
  double spike_N = 200.0;
  double bias_N = -5.0;              ///< negative: the sensor reads low, so the force loop pushes harder
  double joint_noise_rad = 0.002;
  double joint_noise_rad_per_s = 0.05;
  Eigen::Vector3d shift_m{0.02, 0.0, 0.0};  ///< patient shift (world): 2 cm sideways
  double cough_m = 0.01;             ///< along the skin normal at the probe, towards it
  double cough_rise_fraction = 0.375;  ///< share of D for the rise (raised cosine up, then down)
};

/// The patient motions for which docs/safety.md's force criteria are
/// claimed (measured on the stiffest built-in back, the phantom at 4.4 N/mm,
/// in both actuation modes): a push towards the probe of up to 10 mm at a peak
/// speed of up to 0.14 m/s (a 10 mm cough lasting 0.3 s or longer), and a
/// sideways shift of up to 20 mm at up to 0.19 m/s (20 mm in 0.2 s). Faster
/// motion of a stiff back outruns the arm: the force peaks above the limit
/// before the probe can leave, whatever the watchdogs do.
struct PatientMotionEnvelope {
  double max_normal_m = 0.01;
  double max_normal_speed_m_per_s = 0.14;
  double max_lateral_m = 0.02;
  double max_lateral_speed_m_per_s = 0.19;
};

/// Peak speed of a fault's patient motion (0 for faults that do not move the patient).
double patientMotionPeakSpeed_m_per_s(const FaultSpec& f, const FaultProfile& profile = {});
/// Empty when the fault's patient motion lies inside the envelope, else why not.
std::string outsideEnvelope(const FaultSpec& f, const FaultProfile& profile = {}, const PatientMotionEnvelope& envelope = {});

/// Displaces the patient: offset (world, m) and its rate (m/s).
using PatientMover = std::function<void(const Eigen::Vector3d& offset_m, const Eigen::Vector3d& rate_m_per_s)>;

class FaultInjector final : public ScanIo {
 public:
  FaultInjector(ScanIo& inner, std::vector<FaultSpec> faults, const FaultProfile& profile = {}, std::uint64_t seed = 1);
  /// Required for patient-shift and cough (throws at the fault otherwise).
  void setPatientMover(PatientMover mover) { mover_ = std::move(mover); }
  /// Chains the injector into the session's hooks: phase times, image
  /// dropouts (and the moved patient in the images), QP failures, stop.
  SessionHooks attach(SessionHooks hooks);

  // ScanIo.
  double time() const override { return inner_.time(); }
  double controlPeriod_s() const override { return inner_.controlPeriod_s(); }
  robot::RobotState jointState() const override;
  std::optional<robot::VecN> jointTorque() const override { return inner_.jointTorque(); }
  std::optional<ForceSample> takeForceSample() override;
  void setMode(control::ActuationMode mode) override { inner_.setMode(mode); }
  void commandTorque(const robot::VecN& tau) override;
  void commandVelocity(const robot::VecN& qd) override;
  void step() override;
  std::optional<TruthSample> truth() const override { return inner_.truth(); }

  /// Start of a fault on the ScanIo clock (NaN while its clock has not started).
  double startTime(const FaultSpec& f) const;
  bool active(FaultKind kind, double t) const;
  const std::vector<FaultSpec>& faults() const { return faults_; }
  /// Earliest start of any fault (NaN if none has started).
  double firstStart() const;
  /// Commands that reached the actuators, and how many had a NaN/inf entry.
  long commands() const { return commands_; }
  long nonFiniteCommands() const { return non_finite_commands_; }
  /// The patient's current displacement.
  const Eigen::Vector3d& patientOffset() const { return offset_; }

 private:
  void onPhase(Phase p, double t);
  bool activeSpec(const FaultSpec& f, double t) const;
  void updatePatient(double t);

  ScanIo& inner_;
  std::vector<FaultSpec> faults_;
  FaultProfile profile_;
  PatientMover mover_;
  std::mt19937_64 rng_;
  double scan_t0_ = std::nan(""), sweep_t0_ = std::nan("");
  std::optional<ForceSample> frozen_;   ///< ft-stale: what the stuck sensor repeats
  std::optional<ForceSample> last_delivered_;
  robot::VecN noise_q_ = robot::VecN::Zero(), noise_qd_ = robot::VecN::Zero();
  Eigen::Vector3d offset_ = Eigen::Vector3d::Zero();
  std::vector<Eigen::Vector3d> cough_dir_;  ///< per fault: the direction fixed at its start
  long commands_ = 0, non_finite_commands_ = 0;
};

}  // namespace sonospine::scan
