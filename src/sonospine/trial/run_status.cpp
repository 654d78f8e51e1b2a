#include "sonospine/trial/run_status.hpp"

#include "sonospine/io/atomic_file.hpp"

#include <unistd.h>

#include <fstream>
#include <nlohmann/json.hpp>
#include <stdexcept>

namespace sonospine::trial {

void writeRunStatus(const std::filesystem::path& run_dir, const RunStatus& s) {
  const nlohmann::json j = {{"exit_code", s.exit_code}, {"signal", s.signal}, {"wall_s", s.wall_s},
                            {"backend", s.backend},     {"host", s.host},     {"command", s.command}};
  io::writeFileAtomically(run_dir / "status.json", j.dump(2, ' ', false, nlohmann::json::error_handler_t::replace) + "\n");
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
