#include "sonospine/trial/run_status.hpp"

#include <unistd.h>

#include <fstream>
#include <nlohmann/json.hpp>
#include <stdexcept>

namespace sonospine::trial {

void writeRunStatus(const std::filesystem::path& run_dir, const RunStatus& s) {
  const nlohmann::json j = {{"exit_code", s.exit_code}, {"signal", s.signal}, {"wall_s", s.wall_s},
                            {"backend", s.backend},     {"host", s.host},     {"command", s.command}};
  const std::filesystem::path tmp = run_dir / "status.json.tmp";
  {
    std::ofstream out(tmp, std::ios::trunc);
    if (!(out << j.dump(2) << "\n") || !out.flush()) throw std::runtime_error(tmp.string() + ": cannot write");
  }
  std::error_code ec;
  std::filesystem::rename(tmp, run_dir / "status.json", ec);
  if (ec) throw std::runtime_error((run_dir / "status.json").string() + ": cannot write (" + ec.message() + ")");
}

std::optional<RunStatus> readRunStatus(const std::filesystem::path& run_dir) {
  std::ifstream in(run_dir / "status.json");
  if (!in) return std::nullopt;
  try {
    const nlohmann::json j = nlohmann::json::parse(in);
    RunStatus s;
    s.exit_code = j.at("exit_code").get<int>();
    s.signal = j.value("signal", 0);
    s.wall_s = j.at("wall_s").get<double>();
    s.backend = j.value("backend", "");
    s.host = j.value("host", "");
    s.command = j.at("command").get<std::string>();
    return s;
  } catch (const nlohmann::json::exception&) {
    return std::nullopt;
  }
}

std::string hostName() {
  char buf[256] = {};
  if (::gethostname(buf, sizeof buf - 1) != 0) return "";
  return buf;
}

}  // namespace sonospine::trial
