#include "sonospine/robot/robot_model.hpp"

#include <mujoco/mujoco.h>

#include <array>
#include <fstream>

namespace sonospine::robot {

std::filesystem::path defaultRobotModelPath() {
  return std::filesystem::path(SONOSPINE_MODEL_DIR) / "xarm6" / "xarm6.xml";
}

RobotModel RobotModel::load(const std::filesystem::path& file, const std::string& probe_frame) {
  const std::string name = file.string();
  if (!std::filesystem::is_regular_file(file)) {
    throw ModelError(name + ": no such file");
  }
  std::array<char, 1000> err{};
  mjModel* m = mj_loadXML(name.c_str(), nullptr, err.data(), static_cast<int>(err.size()));
  if (m == nullptr) {
    std::string reason(err.data());
    for (char& c : reason) if (c == '\n') c = ' ';
    throw ModelError(name + ": " + (reason.empty() ? "cannot be compiled" : reason));
  }
  RobotModel rm;
  rm.model_ = std::shared_ptr<const mjModel>(m, [](const mjModel* p) { mj_deleteModel(const_cast<mjModel*>(p)); });
  rm.file_ = file;
  if (m->nv != kDof || m->nq != kDof) {
    throw ModelError(name + ": expected a " + std::to_string(kDof) + "-DoF arm, found nq=" + std::to_string(m->nq) +
                     " nv=" + std::to_string(m->nv));
  }
  rm.probe_site_ = mj_name2id(m, mjOBJ_SITE, probe_frame.c_str());
  rm.probe_body_ = rm.probe_site_ >= 0 ? m->site_bodyid[rm.probe_site_] : mj_name2id(m, mjOBJ_BODY, probe_frame.c_str());
  if (rm.probe_body_ < 0) {
    throw ModelError(name + ": no site or body named '" + probe_frame +
                     "' (frame E; in a URDF a link, kept by <mujoco><compiler fusestatic=\"false\"/></mujoco>)");
  }
  for (int j = 0; j < kDof; ++j) {
    rm.limits_.q_min_rad[j] = m->jnt_limited[j] ? m->jnt_range[2 * j] : -1e10;
    rm.limits_.q_max_rad[j] = m->jnt_limited[j] ? m->jnt_range[2 * j + 1] : 1e10;
    rm.armature_[j] = m->dof_armature[j];
    rm.friction_Nm_[j] = m->dof_frictionloss[j];
    rm.damping_Nm_s_[j] = m->dof_damping[j];
    rm.limits_.tau_max_Nm[j] = 1e10;
    rm.limits_.qd_max_rad_per_s[j] = kJointSpeedLimit_rad_per_s;
  }
  for (int a = 0; a < m->nu; ++a) {
    const int j = m->actuator_trnid[2 * a];
    if (j >= 0 && j < kDof && m->actuator_ctrllimited[a]) {
      rm.limits_.tau_max_Nm[j] = m->actuator_ctrlrange[2 * a + 1] * m->actuator_gear[6 * a];
    }
  }
  return rm;
}

RobotWorkspace::RobotWorkspace(const RobotModel& model)
    : data_(mj_makeData(model.mj())),
      jacp_(3 * kDof),
      jacr_(3 * kDof),
      fullM_(kDof * kDof) {}

RobotWorkspace::~RobotWorkspace() {
  if (data_ != nullptr) mj_deleteData(data_);
}
RobotWorkspace::RobotWorkspace(RobotWorkspace&& o) noexcept
    : data_(o.data_), jacp_(std::move(o.jacp_)), jacr_(std::move(o.jacr_)), fullM_(std::move(o.fullM_)) {
  o.data_ = nullptr;
}
RobotWorkspace& RobotWorkspace::operator=(RobotWorkspace&& o) noexcept {
  if (this != &o) {
    if (data_ != nullptr) mj_deleteData(data_);
    data_ = o.data_;
    o.data_ = nullptr;
    jacp_ = std::move(o.jacp_);
    jacr_ = std::move(o.jacr_);
    fullM_ = std::move(o.fullM_);
  }
  return *this;
}

namespace {
using RowJac = Eigen::Map<const Eigen::Matrix<double, 3, kDof, Eigen::RowMajor>>;
using Vec3Map = Eigen::Map<const Eigen::Vector3d>;

// Frame E's pose: the site's, or the body's when frame E is a body.
void readProbePose(const RobotModel& model, const mjData* d, Eigen::Matrix3d& R, Eigen::Vector3d& p) {
  const int site = model.probeSite(), body = model.probeBody();
  p = Vec3Map(site >= 0 ? d->site_xpos + 3 * site : d->xpos + 3 * body);
  R = Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(site >= 0 ? d->site_xmat + 9 * site : d->xmat + 9 * body);
}
}  // namespace

void probePose(const RobotModel& model, const VecN& q, RobotWorkspace& ws, Eigen::Matrix3d& R_E, Eigen::Vector3d& p_E) {
  const mjModel* m = model.mj();
  mjData* d = ws.data();
  for (int i = 0; i < kDof; ++i) d->qpos[i] = q[i];
  mj_kinematics(m, d);
  readProbePose(model, d, R_E, p_E);
}

void updateRobotTerms(const RobotModel& model, const RobotState& state, RobotWorkspace& ws, RobotTerms& out) {
  const mjModel* m = model.mj();
  mjData* d = ws.data_;
  for (int i = 0; i < kDof; ++i) {
    d->qpos[i] = state.q[i];
    d->qvel[i] = state.qd[i];
  }
  mj_kinematics(m, d);
  mj_comPos(m, d);
  mj_crb(m, d);     // joint-space inertia (sparse qM), includes armature
  mj_comVel(m, d);  // cvel and cdof_dot
  mj_rne(m, d, 0, out.h.data());  // q'' = 0: c + g
  mj_fullM(m, ws.fullM_.data(), d->qM);
  out.M = Eigen::Map<const Eigen::Matrix<double, kDof, kDof, Eigen::RowMajor>>(ws.fullM_.data());

  readProbePose(model, d, out.R_E, out.p_E);
  if (model.probeSite() >= 0)
    mj_jacSite(m, d, ws.jacp_.data(), ws.jacr_.data(), model.probeSite());
  else
    mj_jacBody(m, d, ws.jacp_.data(), ws.jacr_.data(), model.probeBody());
  out.J.topRows<3>() = RowJac(ws.jacp_.data());
  out.J.bottomRows<3>() = RowJac(ws.jacr_.data());
  out.twist.noalias() = out.J * state.qd;

  // J' q': spatial acceleration of the site's body at q'' = 0 is sum over its
  // ancestor dofs of cdof_dot * q' (MuJoCo's com-based spatial vectors, about
  // the point c = subtree_com of the root). The classical acceleration of the
  // point p is a = a_lin + alpha x (p - c) + w x v_p.
  const int body = model.probeBody();
  Eigen::Vector3d alpha = Eigen::Vector3d::Zero(), acc_lin = Eigen::Vector3d::Zero();
  for (int b = body; b > 0; b = m->body_parentid[b]) {
    for (int k = 0; k < m->body_dofnum[b]; ++k) {
      const int j = m->body_dofadr[b] + k;
      const double* cd = d->cdof_dot + 6 * j;
      alpha += Vec3Map(cd) * d->qvel[j];
      acc_lin += Vec3Map(cd + 3) * d->qvel[j];
    }
  }
  const Eigen::Vector3d c = Vec3Map(d->subtree_com + 3 * m->body_rootid[body]);
  const Eigen::Vector3d r = out.p_E - c;
  const Eigen::Vector3d w = out.twist.tail<3>();
  const Eigen::Vector3d v = out.twist.head<3>();
  out.Jdot_qdot.head<3>() = acc_lin + alpha.cross(r) + w.cross(v);
  out.Jdot_qdot.tail<3>() = alpha;
}

}  // namespace sonospine::robot
