#include "sonospine/sim/twin.hpp"

#include <mujoco/mujoco.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <stdexcept>
#include <vector>

namespace sonospine::sim {

using Eigen::Matrix3d;
using Eigen::Vector3d;

namespace {

/// Independent stream seeds from one seed (splitmix64).
std::uint64_t streamSeed(std::uint64_t seed, std::uint64_t stream) {
  std::uint64_t z = seed + 0x9E3779B97F4A7C15ULL * (stream + 1);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
  return z ^ (z >> 31);
}

Matrix3d mat3(const double* m) { return Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(m); }

int requireId(const mjModel* m, int type, const char* name, const std::string& file) {
  const int id = mj_name2id(m, type, name);
  if (id < 0) throw robot::ModelError(file + ": no object named '" + name + "'");
  return id;
}

/// The surface translated by a rigid offset moving at a constant rate (the
/// patient displaced, see Twin::setSurfaceOffset).
class ShiftedSurface final : public TissueSurface {
 public:
  ShiftedSurface(const TissueSurface& base, const Vector3d& offset, const Vector3d& rate)
      : base_(base), o_(offset), v_(rate) {}
  SkinSample skin(double x, double y, double t) const override { return shift(base_.skin(x - o_.x(), y - o_.y(), t)); }
  double stiffness_N_per_m(double x, double y) const override { return base_.stiffness_N_per_m(x - o_.x(), y - o_.y()); }
  double damping_s() const override { return base_.damping_s(); }
  double maxSlope() const override { return base_.maxSlope(); }
  double maxHeight() const override { return base_.maxHeight() + std::max(0.0, o_.z()); }
  void sampleTissue(const Vector3d* points, int n, double t, TissuePoint* out) const override {
    shifted_.resize(static_cast<std::size_t>(n));
    for (int i = 0; i < n; ++i) shifted_[static_cast<std::size_t>(i)] = points[i] - Vector3d(o_.x(), o_.y(), 0.0);
    base_.sampleTissue(shifted_.data(), n, t, out);
    for (int i = 0; i < n; ++i) out[i].skin = shift(out[i].skin);
  }

 private:
  SkinSample shift(SkinSample s) const {
    s.z += o_.z();
    s.dz_dt += v_.z() - s.dz_dx * v_.x() - s.dz_dy * v_.y();
    return s;
  }
  const TissueSurface& base_;
  Vector3d o_, v_;
  mutable std::vector<Vector3d> shifted_;
};

}  // namespace

std::filesystem::path defaultSceneModelPath() {
  return std::filesystem::path(SONOSPINE_MODEL_DIR) / "scene" / "twin.xml";
}

Twin::Twin(const TwinConfig& config, std::shared_ptr<const Anatomy> anatomy)
    : Twin(config, std::shared_ptr<const TissueSurface>(anatomy), anatomy) {}

Twin::Twin(const TwinConfig& config, std::shared_ptr<const TissueSurface> surface)
    : Twin(config, std::move(surface), nullptr) {}

Twin::Twin(const TwinConfig& config, std::shared_ptr<const TissueSurface> surface, std::shared_ptr<const Anatomy> anatomy)
    : config_(config),
      surface_(std::move(surface)),
      anatomy_(std::move(anatomy)),
      robot_(robot::RobotModel::load(config.scene)),
      tissue_(config.contact),
      ft_(config.ft, streamSeed(config.seed, 0)),
      camera_rng_(streamSeed(config.seed, 1)),
      mode_(config.mode) {
  if (!surface_) throw std::invalid_argument("Twin: no surface");
  model_ = mj_copyModel(nullptr, robot_.mj());
  data_ = mj_makeData(model_);
  const std::string file = config.scene.string();
  probe_site_ = robot_.probeSite();
  if (probe_site_ < 0) throw robot::ModelError(file + ": the twin's scene needs frame E as a site named probe_face (it has a body)");
  probe_body_ = model_->site_bodyid[probe_site_];
  ft_site_ = requireId(model_, mjOBJ_SITE, "ft_frame", file);
  const int fs = requireId(model_, mjOBJ_SENSOR, "ft_force", file);
  const int ts = requireId(model_, mjOBJ_SENSOR, "ft_torque", file);
  force_adr_ = model_->sensor_adr[fs];
  torque_adr_ = model_->sensor_adr[ts];
  if (model_->site_bodyid[ft_site_] != probe_body_) {
    throw robot::ModelError(file + ": the F/T site must be on the probe body");
  }
  const double dt = model_->opt.timestep;
  servo_period_steps_ = std::max(1, static_cast<int>(std::lround(1.0 / (config_.velocity.rate_hz * dt))));
  fillHeightfield();
  applyJointFriction();
  reset(probeDownSeed());
}

void Twin::applyJointFriction() {
  const double share = mode_ == ActuationMode::Torque ? config_.torque_mode_friction_fraction : 1.0;
  for (int j = 0; j < model_->nv; ++j) model_->dof_frictionloss[j] = robot_.mj()->dof_frictionloss[j] * share;
}

Twin::~Twin() {
  if (data_ != nullptr) mj_deleteData(data_);
  if (model_ != nullptr) mj_deleteModel(model_);
}

void Twin::fillHeightfield() {
  // Visual only: the heightfield and table follow the surface so that a viewer shows the back.
  const int hf = mj_name2id(model_, mjOBJ_HFIELD, "back");
  const int geom = mj_name2id(model_, mjOBJ_GEOM, "back");
  if (hf < 0 || geom < 0) return;
  const int nr = model_->hfield_nrow[hf], nc = model_->hfield_ncol[hf];
  const double* size = model_->hfield_size + 4 * hf;
  double* pos = model_->geom_pos + 3 * geom;
  double base = 1e9;
  for (int r = 0; r < nr; r += 4) {
    for (int c = 0; c < nc; c += 4) {
      const double x = pos[0] + size[0] * (2.0 * c / (nc - 1) - 1.0), y = pos[1] + size[1] * (2.0 * r / (nr - 1) - 1.0);
      base = std::min(base, surface_->skin(x, y, 0.0).z);
    }
  }
  pos[2] = base;
  float* data = model_->hfield_data + model_->hfield_adr[hf];
  for (int r = 0; r < nr; ++r) {
    for (int c = 0; c < nc; ++c) {
      const double x = pos[0] + size[0] * (2.0 * c / (nc - 1) - 1.0), y = pos[1] + size[1] * (2.0 * r / (nr - 1) - 1.0);
      const double e = (surface_->skin(x, y, 0.0).z - base) / size[2];
      data[r * nc + c] = static_cast<float>(std::clamp(e, 0.0, 1.0));
    }
  }
  const int table = mj_name2id(model_, mjOBJ_GEOM, "table");
  if (table >= 0) model_->geom_pos[3 * table + 2] = base - model_->geom_size[3 * table + 2];
}

double Twin::time() const { return data_->time; }
double Twin::timestep() const { return model_->opt.timestep; }

void Twin::reset(const robot::VecN& q, const robot::VecN& qd) {
  mj_resetData(model_, data_);
  for (int i = 0; i < robot::kDof; ++i) {
    data_->qpos[i] = q[i];
    data_->qvel[i] = qd[i];
  }
  mj_forward(model_, data_);
  tau_cmd_.setZero();
  pending_.clear();
  qd_latched_.setZero();
  q_ref_ = q;
  step_count_ = 0;
  contact_ = ContactState{};
  surface_offset_.setZero();
  surface_offset_rate_.setZero();
  true_ft_.setZero();
  ft_.reset(streamSeed(config_.seed, 0));
  camera_rng_.seed(streamSeed(config_.seed, 1));
}

void Twin::setMode(ActuationMode mode) {
  if (mode == mode_) return;
  mode_ = mode;
  applyJointFriction();
  pending_.clear();
  qd_latched_.setZero();
  for (int i = 0; i < robot::kDof; ++i) q_ref_[i] = data_->qpos[i];
}

void Twin::setTorque(const robot::VecN& tau) { tau_cmd_ = tau; }

void Twin::setSurfaceOffset(const Vector3d& offset_m, const Vector3d& rate_m_per_s) {
  surface_offset_ = offset_m;
  surface_offset_rate_ = rate_m_per_s;
}

void Twin::setJointVelocityCommand(const robot::VecN& qd) {
  const double vmax = config_.velocity.max_speed_rad_per_s;
  pending_.emplace_back(data_->time + config_.velocity.latency_s, qd.cwiseMax(-vmax).cwiseMin(vmax));
}

void Twin::servoTorque(robot::VecN& tau) {
  const VelocityServoConfig& vc = config_.velocity;
  const double dt = model_->opt.timestep;
  if (step_count_ % servo_period_steps_ == 0) {
    // Servo tick: latch the newest command that has arrived.
    while (!pending_.empty() && pending_.front().first <= data_->time + 1e-9) {
      qd_latched_ = pending_.front().second;
      pending_.pop_front();
    }
  }
  for (int i = 0; i < robot::kDof; ++i) {
    const double q = data_->qpos[i];
    q_ref_[i] = std::clamp(q_ref_[i] + qd_latched_[i] * dt, q - vc.max_lead_rad, q + vc.max_lead_rad);
    scratch_a_[i] = vc.kp_per_s2 * (q_ref_[i] - q) + vc.kd_per_s * (qd_latched_[i] - data_->qvel[i]);
  }
  mj_mulM(model_, data_, scratch_b_.data(), scratch_a_.data());  // qM is current after mj_step1
  for (int i = 0; i < robot::kDof; ++i) tau[i] = scratch_b_[i] + data_->qfrc_bias[i];
}

void Twin::step() {
  mjModel* m = model_;
  mjData* d = data_;
  mj_step1(m, d);

  // Tissue contact on the probe face.
  const Vector3d p_E = Eigen::Map<const Vector3d>(d->site_xpos + 3 * probe_site_);
  const Matrix3d R_E = mat3(d->site_xmat + 9 * probe_site_);
  std::array<double, 6> vel{};
  mj_objectVelocity(m, d, mjOBJ_SITE, probe_site_, vel.data(), 0);  // [angular; linear] in world axes
  const Vector3d w(vel[0], vel[1], vel[2]), v(vel[3], vel[4], vel[5]);
  if (surface_offset_.isZero() && surface_offset_rate_.isZero()) {
    tissue_.compute(*surface_, d->time, R_E, p_E, v, w, contact_);
  } else {
    tissue_.compute(ShiftedSurface(*surface_, surface_offset_, surface_offset_rate_), d->time, R_E, p_E, v, w, contact_);
  }
  const Vector3d com = Eigen::Map<const Vector3d>(d->xipos + 3 * probe_body_);
  const Vector3d torque_com = contact_.torque_Nm + (p_E - com).cross(contact_.force_N);
  double* xf = d->xfrc_applied + 6 * probe_body_;
  for (int i = 0; i < 3; ++i) {
    xf[i] = contact_.force_N[i];
    xf[3 + i] = torque_com[i];
  }

  // Actuation (the motors' ctrlrange limits the torque).
  robot::VecN tau = tau_cmd_;
  if (mode_ == ActuationMode::Velocity) servoTorque(tau);
  for (int a = 0; a < m->nu; ++a) {
    const int j = m->actuator_trnid[2 * a];
    d->ctrl[a] = (j >= 0 && j < robot::kDof) ? tau[j] : 0.0;
  }
  const double t = d->time;
  mj_step2(m, d);
  ++step_count_;
  mj_kinematics(m, d);  // poses at the new state for probePose() and sensorRotation()

  // MuJoCo's force/torque sensors report what the parent exerts on the probe;
  // the reading convention is the reverse (the tool's load on the sensor).
  for (int i = 0; i < 3; ++i) {
    true_ft_[i] = -d->sensordata[force_adr_ + i];
    true_ft_[3 + i] = -d->sensordata[torque_adr_ + i];
  }
  ft_.push(t, true_ft_);
}

void Twin::advance(double seconds) {
  const long n = std::lround(seconds / model_->opt.timestep);
  for (long i = 0; i < n; ++i) step();
}

robot::RobotState Twin::jointState() const {
  robot::RobotState s;
  for (int i = 0; i < robot::kDof; ++i) {
    s.q[i] = data_->qpos[i];
    s.qd[i] = data_->qvel[i];
  }
  return s;
}

robot::VecN Twin::appliedTorque() const {
  robot::VecN tau = robot::VecN::Zero();
  for (int a = 0; a < model_->nu; ++a) {
    const int j = model_->actuator_trnid[2 * a];
    if (j >= 0 && j < robot::kDof) tau[j] = data_->actuator_force[a];
  }
  return tau;
}

void Twin::probePose(Matrix3d& R_E, Vector3d& p_E) const {
  p_E = Eigen::Map<const Vector3d>(data_->site_xpos + 3 * probe_site_);
  R_E = mat3(data_->site_xmat + 9 * probe_site_);
}

Matrix3d Twin::sensorRotation() const { return mat3(data_->site_xmat + 9 * ft_site_); }

ToolLoad Twin::toolLoad() const {
  // The probe body (nothing hangs below it in the scene), in the sensor frame.
  ToolLoad load;
  load.mass_kg = model_->body_mass[probe_body_];
  std::array<double, 9> Rs{};
  mju_quat2Mat(Rs.data(), model_->site_quat + 4 * ft_site_);
  const Vector3d offset = Eigen::Map<const Vector3d>(model_->body_ipos + 3 * probe_body_) -
                          Eigen::Map<const Vector3d>(model_->site_pos + 3 * ft_site_);
  load.com_m = mat3(Rs.data()).transpose() * offset;
  return load;
}

PointCloud Twin::captureDepth() { return captureDepth(config_.camera); }

PointCloud Twin::captureDepth(const DepthCameraConfig& camera) {
  return sim::captureDepth(camera, *surface_, data_->time, camera_rng_);
}

IkResult Twin::placeProbeOnSkin(double x, double y, double depth_m) {
  const SkinSample sk = surface_->skin(x, y, data_->time);
  const Vector3d n = sk.normal();
  const Vector3d target = Vector3d(x, y, sk.z) - depth_m * n;
  const Matrix3d R = probeOrientationOnSkin(n);
  robot::RobotWorkspace ws(robot_);
  IkResult res = solveProbeIk(robot_, ws, R, target, probeDownSeed());
  if (!res.converged) {
    // Retry from the current configuration.
    const IkResult again = solveProbeIk(robot_, ws, R, target, jointState().q);
    if (again.converged) res = again;
  }
  if (res.converged) reset(res.q);
  return res;
}

}  // namespace sonospine::sim
