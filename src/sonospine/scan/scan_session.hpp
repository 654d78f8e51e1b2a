#pragma once
// The closed-loop scan: approach -> contact -> sweep -> retract, at the
// control rate of the back-end (1 kHz on the twin), with the F/T stream at
// its own rate and images at 10 fps. It records a log and the figures of the
// summary.
#include <atomic>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "sonospine/control/contact_force_observer.hpp"
#include "sonospine/control/controller.hpp"
#include "sonospine/control/supervisor.hpp"
#include "sonospine/lfd/impedance_schedule.hpp"
#include "sonospine/scan/scan_io.hpp"
#include "sonospine/scan/scan_planner.hpp"
#include "sonospine/scan/session_state.hpp"
#include "sonospine/scan/spine_line_tracker.hpp"

namespace sonospine::scan {

struct ScanSessionConfig {
  control::ActuationMode mode = control::ActuationMode::Torque;
  control::TaskWeights weights = control::TaskWeights::human();
  double force_max_N = 25.0;
  double approach_time_s = 2.0;            ///< min-jerk move from the start pose to the hover pose
  double hover_m = 0.01;                   ///< hover height above the skin before contact
  double tare_time_s = 0.5;                ///< still in free space: the F/T offset is averaged
  /// The tare needs at least this share of the F/T samples expected in
  /// tare_time_s; fewer is a force_stream fault (no descent on a dead sensor).
  double tare_min_sample_share = 0.5;
  double descent_speed_m_per_s = 0.004;
  /// No contact this far below the planned skin point: the descent stops and
  /// the probe retracts (the commanded motion bounds the indentation when the
  /// force reading cannot be believed).
  double descent_max_below_skin_m = 0.015;
  /// Retract: the force rising this much above its lowest level since the
  /// retract began is a retract_force fault; the arm then leaves by the
  /// QP-free lift (velocity mode) or floats on gravity compensation (torque mode).
  double retract_force_rise_N = 5.0;
  double contact_threshold_N = 1.0;        ///< contact when the force exceeds this ...
  int contact_samples = 3;                 ///< ... on this many consecutive samples
  double force_ramp_N_per_s = 5.0;         ///< force reference ramp after contact
  double settle_tolerance_N = 0.5;
  double settle_time_s = 0.5;              ///< within tolerance this long before sweeping
  double settle_breaths = 0.5;             ///< velocity mode: and within settle_breath_tolerance_N for this many breaths
  double settle_breath_tolerance_N = 0.8;  ///< (under the 1 N the velocity mode holds; an unconverged breathing feed-forward leaves several N)
  double settle_timeout_s = 20.0;
  double settle_timeout_breaths = 7.0;     ///< velocity mode: the timeout is at least this many breaths ...
  double settle_timeout_max_s = 60.0;      ///< ... and at most this long
  std::optional<double> sweep_limit_s;     ///< shorten the sweep (tests); default the whole path
  double release_time_s = 1.0;             ///< force ramp down to 0 before lifting (at least)
  double release_speed_margin = 1.5;       ///< velocity mode: the ramp takes this times the indentation over the admittance's top speed
  double retract_m = 0.05;
  double retract_time_s = 1.5;
  double retract_start_speed_m_per_s = 0.01;  ///< the lift starts this much faster than the probe moves out (then a quintic to rest)
  /// Velocity mode, the QP-free exit after a retract_force fault: on top of
  /// the min-jerk lift (which starts from rest) the probe leaves faster the
  /// harder the patient pushes, this fast per newton of contact force, up to
  /// retract_escape_max_m_per_s. 10 mm/s per N outruns a 40 mm/s push from
  /// 4 N on (the F/T's lag, about 40 ms, still lets a faster push through first).
  double retract_escape_m_per_s_per_N = 0.010;
  double retract_escape_max_m_per_s = 0.15;
  /// Velocity mode: when the abort's lift has waited this long for a valid
  /// joint state (a lost link), the scan ends with a safety event; the arm
  /// was last commanded to stop and its deadman holds it still.
  double lift_wait_max_s = 3.0;
  /// The safety supervisor (docs/safety.md). Its force limit is capped by
  /// force_max_N; its image period is image_period_s; an empty workspace
  /// box is set from the path: the stations' bounding box widened by
  /// workspace_margin_m sideways and along, from workspace_below_m under the
  /// lowest skin point to workspace_above_m over the highest, plus the start pose.
  control::SupervisorConfig safety{};
  /// The contact force from the joint torques (back-ends that report them):
  /// the supervisor's fast force channel, logged as force_estimate_N.
  control::ContactForceObserverConfig force_observer{};
  /// Torque mode: the joint friction a torque-controlled drive leaves after
  /// compensating its own, as a share of the description's (the twin's drive
  /// model: sim::TwinConfig::torque_mode_friction_fraction).
  double torque_drive_friction_share = 0.1;
  double workspace_margin_m = 0.08;
  double workspace_below_m = 0.04;
  double workspace_above_m = 0.15;
  double force_filter_hz = 5.0;            ///< low-pass of the force sensor reading
  double image_period_s = 0.1;             ///< 10 fps
  double log_period_s = 0.01;
  /// The spinous process estimated from the accepted detections, which the
  /// lateral reference follows with time constant lateral_filter_s.
  SpineLineTrackerConfig spine_line{};
  double lateral_filter_s = 0.3;           ///< time constant of the lateral correction
  /// ... and its largest speed: a sideways jump over the sloped back (the
  /// first detections of a sweep) moves the skin along the probe axis too,
  /// and in velocity mode that shows as force error (1.5 N on the phantom at 13 mm/s).
  double lateral_max_speed_m_per_s = 0.004;
  /// Integral of the lateral tracking error added to the reference (time
  /// constant, clamp; a clamp of 0 turns it off): the slope of the skin under
  /// the force pushes the probe sideways.
  double lateral_integral_s = 0.5;
  double lateral_integral_max_m = 0.004;
  double min_confidence = 0.3;             ///< detections below this are ignored
  /// Detections farther than this from the surface midline are ignored, and
  /// the lateral reference stays within it (plus the lateral integral).
  double max_lateral_correction_m = 0.015;
  control::ImpedanceGains base_gains{};    ///< posture and force gains; position/orientation from the schedule
  /// Velocity mode: the admittance gain is scheduled by the tissue stiffness k
  /// (first the ramp's fit of force against indentation, then the dither's
  /// measurement), so the force loop has the same bandwidth on a stiff phantom
  /// and on soft tissue: admittance = this / k, clamped to the range below
  /// (0: keep base_gains.admittance_m_per_s_per_N).
  double admittance_loop_gain_per_s = 8.0;
  double admittance_min_m_per_s_per_N = 0.0004;  ///< 8 1/s at 20 N/mm, the schema's stiffest
  double admittance_max_m_per_s_per_N = 0.015;
  /// The admittance's integral gain as a multiple of its proportional gain
  /// (the PI's zero, rad/s): removes the steady force error a constant
  /// normal speed leaves (the back's slope, the QP's other tasks).
  double admittance_integral_per_s = 1.5;
  double stiffness_min_span_N = 2.0;       ///< force range of the ramp needed for a stiffness estimate
  /// Velocity mode: once the ramp is done, the stiffness is measured again by
  /// a dither at a frequency breathing does not reach (control/stiffness_dither.hpp)
  /// and the admittance rescheduled from it; the ramp's force-against-depth
  /// fit takes the skin's breathing for indentation. Its low-pass is set to
  /// force_filter_hz.
  bool stiffness_dither = true;
  control::StiffnessDitherConfig dither{};
  /// Velocity mode: feed the breathing motion forward into the admittance
  /// from the first stiffness estimate on (control::ImpedanceGains::contact_stiffness_N_per_m).
  bool breathing_feedforward = true;
  /// The feed-forward takes the tissue this much stiffer than measured: it
  /// converges for any stiffness estimate above 1/2 of this times the true
  /// one (an underestimate by more would make it amplify breathing), and an
  /// overestimate only slows it.
  double breathing_stiffness_margin = 1.5;
};

/// What the imaging pipeline reports for one frame.
struct FrameObservation {
  bool received = true;           ///< false: the frame was dropped (no image this period)
  bool detected = false;
  double lateral_offset_m = 0.0;  ///< spinous process from the image centre, along x_E
  double confidence = 0.0;
};
/// Called at the image rate during the sweep with the probe pose and the
/// force; returns the detection (or nothing when no detector runs).
using ImageCallback = std::function<std::optional<FrameObservation>(double t, const Eigen::Matrix3d& R_E,
                                                                    const Eigen::Vector3d& p_E, double force_N)>;
/// Progress: fraction of the sweep done, elapsed simulated time, phase.
using ProgressCallback = std::function<void(double fraction, double t_s, Phase phase)>;

struct LogRow {
  double t = 0;
  Phase phase = Phase::Approach;
  robot::VecN q, qd;
  Eigen::Vector3d p, p_ref;
  Eigen::Vector3d rotvec, rotvec_ref;  ///< orientation of E and its reference as rotation vectors
  double force_true_N = 0, force_sensor_N = 0, force_ref_N = 0;
  double force_estimate_N = 0;  ///< from the joint torques (NaN when the back-end reports none)
  double kp_x = 0, kp_y = 0, kp_rot = 0;
  double lateral_offset_mm = 0, confidence = 0;
  double lateral_error_mm = 0, orientation_error_deg = 0;
};

/// Everything a run can be given besides the world (all optional).
struct SessionHooks {
  ImageCallback on_image;
  ProgressCallback on_progress;
  /// Called on entering each phase (and with Approach at the start), with the ScanIo time.
  std::function<void(Phase phase, double t)> on_phase;
  /// Polled every control period: true stops the scan (operator stop).
  std::function<bool(double t)> stop_requested;
  /// Fault injection: true makes this period's solve count as failed (its
  /// solution is discarded and the QP-free hold command is used).
  std::function<bool(double t)> qp_fault;
  /// Called at the end of every control period with the whole session state
  /// (not in the last, which only enters Done).
  std::function<void(const SessionState& state)> on_step;
  /// Called with every log row as it is recorded (log_period_s), e.g. to stream log.csv.
  std::function<void(const LogRow& row)> on_log_row;
};


/// Who raised a safety event: one of the supervisor's watchdogs (its
/// control::Fault says which, None for a ride-through notice), or the session.
enum class EventKind { Supervisor, NoContact, ForceNotSettled, LiftWaitExceeded, AdmittanceCut };
/// Notice: a glitch the scan rode through; Warning: the scan went on in a
/// degraded way; Fault: the scan stops (or, after the first, was stopping).
enum class EventSeverity { Notice, Warning, Fault };
/// "notice", "warning", "fault".
const char* severityName(EventSeverity s);

struct SafetyEvent {
  double t = 0;  ///< scan clock, s
  EventKind kind = EventKind::Supervisor;
  EventSeverity severity = EventSeverity::Fault;
  control::Fault fault = control::Fault::None;  ///< the supervisor's watchdog (kind Supervisor)
  std::string cause;   ///< what happened
  std::string action;  ///< what was done about it
  /// One line for people and summary.json: "force_rate: <cause>" for a
  /// supervisor fault, "notice: <cause>" for a notice, the cause otherwise.
  std::string text() const;
};

struct ScanFigures {
  double force_rms_error_N = 0, force_max_abs_error_N = 0, force_max_N = 0;
  double sensor_rms_error_N = 0, sensor_max_abs_error_N = 0, sensor_max_N = 0;
  double lateral_rms_mm = 0, orientation_rms_deg = 0;
  double centering_offset_rms_mm = 0, detected_fraction = 0;
  /// Wall time of the session (the whole scan, images included) and of its
  /// parts: the back-end's step (the twin's physics, or the hardware's I/O),
  /// the controller, and the image callback (rendering, detection, recording).
  double session_wall_s = 0, physics_wall_s = 0, control_wall_s = 0, image_wall_s = 0;
  /// simulated_s / session_wall_s: the scan's speed as a user sees it, images included.
  double real_time_factor = 0;
  /// simulated_s / (session_wall_s - image_wall_s): without the image callback.
  double control_real_time_factor = 0;
  double control_step_us_median = 0, qp_us_median = 0, qp_us_p99 = 0;
  /// What was swept: the planned sweep when it completed, else from its start
  /// to where it stopped (0 when it never started).
  double sweep_duration_s = 0, sweep_length_m = 0, simulated_s = 0;
  double planned_sweep_duration_s = 0, planned_sweep_length_m = 0;
  bool sweep_completed = false;
  double contact_stiffness_N_per_mm = 0;  ///< by the dither, else the force ramp's fit (0: not measured)
  bool stiffness_by_dither = false;       ///< velocity mode: the stiffness is the dither's, not the ramp's fit
  int admittance_cuts = 0;                ///< velocity mode: gain cuts by the ringing monitor
  double admittance_m_per_s_per_N = 0;    ///< velocity mode: the admittance gain used in the sweep
  int frames = 0;
  int qp_failures = 0;
  bool aborted = false;
  std::vector<SafetyEvent> events;
  bool has_truth = false;
};

struct ScanResult {
  ScanFigures figures;
  std::vector<LogRow> log;
};

class ScanSession {
 public:
  ScanSession(const robot::RobotModel& model, ScanIo& io, const ScanPlanner& planner,
              const lfd::ImpedanceSchedule& schedule, const ScanSessionConfig& cfg);
  ScanResult run(const ImageCallback& on_image = {}, const ProgressCallback& on_progress = {});
  ScanResult run(const SessionHooks& hooks);
  /// Operator stop from any thread (or a signal handler): the running scan
  /// retracts and ends; a later run() starts cleared.
  void requestStop() { stop_.store(true); }

 private:
  const robot::RobotModel& model_;
  ScanIo& io_;
  const ScanPlanner& planner_;
  const lfd::ImpedanceSchedule schedule_;  // a copy: callers often pass a temporary
  ScanSessionConfig cfg_;
  std::atomic<bool> stop_{false};
};

/// Control gains at scan progress d from the schedule (z_E rows keep the base gains).
control::ImpedanceGains gainsAt(const lfd::ImpedanceSchedule& schedule, double progress,
                                const control::ImpedanceGains& base);

}  // namespace sonospine::scan
