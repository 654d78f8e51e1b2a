#pragma once
// Variable impedance along the scan, learned from demonstrations (paper section
// III): the outer-loop gains of eq. (7) as functions of the scan progress d in
// [0, 1], from the GMR covariance of the demonstrations (docs/impedance.md).
//
// Gains are acceleration-level, as eq. (7) uses them:
//   p_u''* = p_d'' + K_D,p (p_d' - p_u') + K_P,p (p_d - p_u)    K_P,p in 1/s^2, K_D,p in 1/s
//   w_E'*  = w_d'  + K_D,o (w_d - w_E)   - K_P,o e_o            (e_o the eq. (8) error)
// Mapping for one output group (position p_u: 2x2 in x_E, y_E; orientation r: 3x3):
//   1. Sigma(d): GMR covariance of the group at each grid point d_i.
//   2. Normalised inverse covariance: with D = diag of a reference variance per
//      axis (the `reference_quantile` of Sigma_aa(d) over the scan, default the
//      median), K_raw(d) = sqrt(K_min K_max) D^1/2 Sigma(d)^-1 D^1/2: an axis at its
//      reference variance gets the geometric middle of the range, 3.9x less
//      variance (for 100..1500) reaches K_max. With `scale` > 0 instead
//      K_raw = scale * Sigma^-1 literally (scale in m^2/s^2 or rad^2/s^2).
//   3. Clamp: eigenvalues of K_raw limited to [K_min, K_max].
//   4. Smooth along d with a Gaussian kernel (std `smoothing`, in progress units);
//      a weighted mean of matrices with eigenvalues in [K_min, K_max] keeps them there.
//   5. Damping: K_D = 2 zeta(d) K_P^1/2 (same eigenvectors, every mode with damping
//      ratio zeta). zeta = 1 (critical) unless the velocity covariance is used
//      (p_u' for position, w_E for orientation): with p(d) the geometric mean of
//      the eigenvalues of the per-axis normalised inverse velocity covariance
//      (smoothed in log along d) and p10, p90 its 10% and 90% quantiles,
//        c(d) = clamp(log(p / p10) / log(p90 / p10), 0, 1),
//        zeta(d) = zeta_min + (zeta_max - zeta_min) c(d):
//      less damping where the demonstrated velocities vary, more where they
//      agree. In `automatic` mode the velocity covariance of a group is used
//      only when it is informative, p90 / p10 > `velocity_informative_ratio`.
// Queries between grid points interpolate the stored gains linearly (again
// keeping the eigenvalue bounds).
#include <Eigen/Core>
#include <cstdint>
#include <filesystem>
#include <map>
#include <nlohmann/json_fwd.hpp>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "sonospine/lfd/gmm.hpp"

namespace sonospine::lfd {

/// A malformed impedance file. what() is one line: "SOURCE: key 'a.b[i]': expected ...".
class ImpedanceFileError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// Largest impedance file read: 64 MiB (learn writes well under 1 MiB).
inline constexpr std::uintmax_t kMaxImpedanceFileBytes = std::uintmax_t{64} << 20;

enum class DampingMode { Critical, Velocity, Automatic };
const char* toString(DampingMode m);
/// "critical", "velocity" or "automatic"; throws std::invalid_argument.
DampingMode dampingModeFromString(const std::string& s);

/// How one output group's covariance becomes stiffness (steps 2-4 above).
struct StiffnessMapping {
  double kp_min = 100.0;             ///< 1/s^2
  double kp_max = 1500.0;            ///< 1/s^2
  double scale = 0.0;                ///< > 0: K = scale Sigma^-1; 0: normalised per axis
  double reference_quantile = 0.5;   ///< quantile of each axis' variance used as its reference
  double smoothing = 0.02;           ///< Gaussian kernel std along progress; 0 disables
};

struct ScheduleOptions {
  int grid_points = 201;  ///< progress values 0, 1/(n-1), .., 1
  StiffnessMapping position{100.0, 1500.0};
  StiffnessMapping orientation{50.0, 600.0};
  DampingMode damping = DampingMode::Automatic;
  double zeta_min = 0.7, zeta_max = 1.5;      ///< damping-ratio range when the velocity covariance is used
  double velocity_informative_ratio = 2.0;    ///< see step 5
};

/// Eigenvalue bounds of the gain matrices of one group.
struct GainBounds {
  double kp_min_per_s2, kp_max_per_s2;  ///< stiffness K_P, 1/s^2
  double kd_min_per_s, kd_max_per_s;    ///< damping K_D, 1/s
};

/// Gains a schedule loaded from a file may hold (docs/impedance.md, "Safe gain
/// range"): what `learn` produces with the default ScheduleOptions (K_P 100..1500
/// position, 50..600 orientation; K_D = 2 zeta K_P^1/2, zeta 0.7..1.5) with a margin
/// of 2x below and 4/3 above. A file outside them (a hand-edited kp = 1e4 presses
/// the probe to 268 N) is refused at load, before a scan starts.
struct SafeGainRanges {
  GainBounds position{50.0, 2000.0, 5.0, 140.0};
  GainBounds orientation{25.0, 800.0, 2.5, 90.0};
};

/// Gains at one progress value. Position gains act along (x_E, y_E); orientation
/// gains are expressed in the frame the demonstrations' r and w are given in (the
/// probe frame at the start of the scan): for an error e_o in the base frame I use
/// R_0 K R_0^T, R_0 the probe orientation at the start of the scan in I.
struct ImpedanceGains {
  Eigen::Matrix2d kp_position, kd_position;        ///< 1/s^2, 1/s
  Eigen::Matrix3d kp_orientation, kd_orientation;  ///< 1/s^2, 1/s
};

/// Steps 2-4 for one group: stiffness at each progress value (strictly increasing)
/// from the covariances there. Throws std::invalid_argument.
std::vector<Eigen::MatrixXd> stiffnessFromCovariance(const Eigen::VectorXd& progress,
                                                     const std::vector<Eigen::MatrixXd>& cov,
                                                     const StiffnessMapping& mapping);
/// Normalised velocity certainty c(d) in [0, 1] (0: velocities vary most, 1: agree
/// best) and whether it is informative (step 5).
struct VelocityCertainty {
  Eigen::VectorXd certainty;
  double ratio = 1.0;  ///< 90% / 10% quantile of the normalised precision
  bool informative = false;
};
VelocityCertainty velocityCertainty(const Eigen::VectorXd& progress, const std::vector<Eigen::MatrixXd>& vel_cov,
                                    double smoothing, double informative_ratio);
/// K_D = 2 zeta K_P^1/2.
Eigen::MatrixXd dampingFromStiffness(const Eigen::MatrixXd& kp, double zeta = 1.0);

/// The learned output distribution of one group along the scan.
struct OutputBand {
  std::string name;                  ///< "p_u", "p_u_dot", "w_E", "r"
  Eigen::MatrixXd mean;              ///< P x n
  std::vector<Eigen::MatrixXd> cov;  ///< P of n x n
};

/// How the number of components of a learned mixture was chosen (kept in its file).
struct ComponentChoice {
  std::string criterion = "given";       ///< "held_out" (model_selection.hpp), "bic" or "given"
  std::map<int, double> bic;             ///< K -> BIC for every K tried (may be empty)
  double bic_samples = 0.0;              ///< n_eff used by BIC
  std::map<int, double> held_out_score;  ///< K -> mean held-out log-likelihood per sample (may be empty)
};

/// One learned mixture of a schedule: a GMM over the progress d and the
/// dimensions of some output groups. `learn` fits one for position (p_u, p_u')
/// and one for orientation (w_E, r); the paper's single joint model covers all four.
struct GroupModel {
  std::vector<std::string> groups;  ///< names from kOutputGroups, in any order (the dimensions follow kOutputGroups' order)
  Gmm gmm;                          ///< dimensions: d, then each group's columns (joint layout order)
  ComponentChoice choice;
};

/// Joint-layout columns (demonstration.hpp) of a model over `groups`: 0 (d), then
/// each group's columns in kOutputGroups order. Throws std::invalid_argument for
/// an unknown or repeated group name.
std::vector<int> jointColumns(const std::vector<std::string>& groups);

class ImpedanceSchedule {
 public:
  /// Gains from GMMs of the joint samples [d, p_u, p_u', w_E, r] (demonstration.hpp's
  /// layout): GMR of each model at `grid_points` progress values, then the mapping.
  /// Every output group must be in exactly one model. Throws std::invalid_argument.
  static ImpedanceSchedule fromModels(std::vector<GroupModel> models, const ScheduleOptions& options = {});
  /// One joint model over all 11 dimensions (the paper's form).
  static ImpedanceSchedule fromGmm(const Gmm& joint, const ScheduleOptions& options = {}, ComponentChoice choice = {});
  /// Fixed gains for comparison scans (critically damped).
  static ImpedanceSchedule constant(const Eigen::Matrix2d& kp_position, const Eigen::Matrix3d& kp_orientation);
  static ImpedanceSchedule constant(double kp_position = 400.0, double kp_orientation = 200.0);

  /// Gains at progress d (clamped to [0, 1]), linearly interpolated.
  ImpedanceGains at(double progress) const;

  bool isConstant() const { return models_.empty(); }
  /// The learned mixtures (empty for a constant schedule).
  const std::vector<GroupModel>& models() const { return models_; }
  /// The damping actually used for each group: critical or velocity.
  DampingMode dampingPosition() const { return damping_pos_; }
  DampingMode dampingOrientation() const { return damping_ori_; }

  const Eigen::VectorXd& progress() const { return progress_; }
  const std::vector<Eigen::Matrix2d>& kpPosition() const { return kp_pos_; }
  const std::vector<Eigen::Matrix2d>& kdPosition() const { return kd_pos_; }
  const std::vector<Eigen::Matrix3d>& kpOrientation() const { return kp_ori_; }
  const std::vector<Eigen::Matrix3d>& kdOrientation() const { return kd_ori_; }
  /// GMR mean and covariance of each output group (empty when constant).
  const std::vector<OutputBand>& outputs() const { return outputs_; }

  /// Keys: type ("gmr" or "constant"); models [{groups, dimensions, k, selection
  /// ("held_out", "bic" or "given"), bic (object "K" -> BIC), bic_samples,
  /// held_out_score (object "K" -> score, optional), priors, means, covariances}]
  /// (files without "models" hold one joint model as top-level k, bic,
  /// bic_samples and gmm {priors, means, covariances}); schedule {progress,
  /// kp_position, kd_position, kp_orientation, kd_orientation, damping {position,
  /// orientation}, mean {group: P x n}, cov {group: P of n x n}}. A constant
  /// schedule has no models.
  nlohmann::json toJson() const;
  /// Throws ImpedanceFileError naming `source` and the offending key, also for
  /// a gain matrix with an eigenvalue outside `safe` (the range in the message).
  static ImpedanceSchedule fromJson(const nlohmann::json& j, const std::string& source = "impedance",
                                    const SafeGainRanges& safe = {});
  void save(const std::filesystem::path& file) const;
  /// fromJson() of a regular file of at most kMaxImpedanceFileBytes.
  static ImpedanceSchedule load(const std::filesystem::path& file, const SafeGainRanges& safe = {});

 private:
  ImpedanceSchedule() = default;
  Eigen::VectorXd progress_;
  std::vector<Eigen::Matrix2d> kp_pos_, kd_pos_;
  std::vector<Eigen::Matrix3d> kp_ori_, kd_ori_;
  std::vector<OutputBand> outputs_;
  std::vector<GroupModel> models_;
  DampingMode damping_pos_ = DampingMode::Critical;
  DampingMode damping_ori_ = DampingMode::Critical;
};

}  // namespace sonospine::lfd
