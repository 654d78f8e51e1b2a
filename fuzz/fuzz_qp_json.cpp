// The `sonospine qp` input path: JSON text -> parseProblem -> QpSolver::solve.
// Bad input must come back as the command's InputError (exit code 2) or a
// solver status; anything else escaping is a finding.
#include "../apps/cmd_qp.cpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace sonospine;
  const std::string text(reinterpret_cast<const char*>(data), size);
  control::QpProblem p;
  try {
    nlohmann::json j;
    try {
      j = nlohmann::json::parse(text);
    } catch (const nlohmann::json::exception&) {  // as the command: parse_error, out_of_range (number overflow)
      return 0;
    }
    p = app::parseProblem(j);
  } catch (const app::InputError&) {
    return 0;
  }
  control::QpSolver solver(control::QpSettings{});
  (void)solver.solve(p);
  return 0;
}
