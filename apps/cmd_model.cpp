// sonospine model: load the robot description and print frame E, the Jacobian,
// M and h at a joint configuration, as JSON.
#include <iostream>
#include <nlohmann/json.hpp>

#include "cli_checks.hpp"
#include "commands.hpp"
#include "sonospine/robot/robot_model.hpp"

namespace sonospine::app {

namespace {
template <typename M>
nlohmann::json rows(const M& m) {
  nlohmann::json out = nlohmann::json::array();
  for (int r = 0; r < m.rows(); ++r) {
    nlohmann::json row = nlohmann::json::array();
    for (int c = 0; c < m.cols(); ++c) row.push_back(m(r, c));
    out.push_back(row);
  }
  return out;
}
}  // namespace

void addModelCommand(CLI::App& app, CommandContext& ctx) {
  struct Opts {
    std::string file = robot::defaultRobotModelPath().string();
    std::vector<double> q = std::vector<double>(robot::kDof, 0.0);
    std::vector<double> qd = std::vector<double>(robot::kDof, 0.0);
  };
  auto opts = std::make_shared<Opts>();
  CLI::App* cmd = app.add_subcommand("model", "Robot description: pose of the probe frame E, Jacobian, M and h at q");
  cmd->add_option("--model", opts->file, "MJCF (or URDF) file of the robot")->capture_default_str()->check(inputFile());
  cmd->add_option("--q", opts->q, "Joint angles (rad), 6 values")
      ->expected(robot::kDof)
      ->delimiter(',')
      ->check(finiteRange(-100.0, 100.0));
  cmd->add_option("--qd", opts->qd, "Joint velocities (rad/s), 6 values")
      ->expected(robot::kDof)
      ->delimiter(',')
      ->check(finiteRange(-1000.0, 1000.0));
  cmd->callback([opts, &ctx] {
    try {
      const robot::RobotModel model = robot::RobotModel::load(opts->file);
      robot::RobotWorkspace ws(model);
      robot::RobotState s;
      s.q = Eigen::Map<const robot::VecN>(opts->q.data());
      s.qd = Eigen::Map<const robot::VecN>(opts->qd.data());
      robot::RobotTerms t;
      robot::updateRobotTerms(model, s, ws, t);
      nlohmann::json j;
      j["model"] = opts->file;
      j["p_E_m"] = {t.p_E.x(), t.p_E.y(), t.p_E.z()};
      j["R_E"] = rows(t.R_E);
      j["J"] = rows(t.J);
      j["Jdot_qdot"] = rows(t.Jdot_qdot.transpose());
      j["M"] = rows(t.M);
      j["h"] = rows(t.h.transpose());
      j["armature_kg_m2"] = rows(model.armature().transpose());
      j["frame_E"] = model.probeSite() >= 0 ? "site probe_face" : "body probe_face";
      if (model.armature().isZero())
        j["note"] = "this model holds no drive armature (a URDF has no such field): M lacks the reflected rotor inertia "
                    "that the MJCF (models/xarm6/xarm6.xml) adds on its diagonal";
      std::cout << j.dump(2) << "\n";
    } catch (const robot::ModelError& e) {
      printError(e.what());
      ctx.exit_code = kExitFailure;
    }
  });
}

}  // namespace sonospine::app
