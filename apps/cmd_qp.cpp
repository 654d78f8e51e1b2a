// sonospine qp: solve one convex QP given as JSON on stdin with the control
// stage's dense solver (control/qp_solver.hpp), print the result as JSON.
//
// Input:  {"P": [[..]], "q": [..], "A_eq": [[..]], "b_eq": [..], "A": [[..]],
//          "lA": [..], "uA": [..], "lb": [..], "ub": [..]}
//         P and q are required, every constraint key is optional; in lA, uA,
//         lb, ub an entry null (or |v| >= 1e20) means that side is unbounded.
// Output: {"status": .., "x": [..] | null, "objective": v | null,
//          "iterations": n, "y_eq": [..], "y_A": [..], "y_bounds": [..]}
// Exit codes: 0 optimal, 1 solved but not optimal (infeasible, max_iterations,
// non_convex; the JSON is still printed), 2 malformed JSON, inconsistent
// sizes (one line on stderr naming the key and the expected size) or a linear
// program (P all zeros: the solver needs P positive definite; the line starts
// "linear program:").
// The iteration cap grows with the problem unless --max-iterations is given:
// max(200, 10 (n + equalities + rows of A)) (control::scaledIterationLimit).
#include <sys/stat.h>
#include <unistd.h>

#include <cmath>
#include <iostream>
#include <iterator>
#include <limits>
#include <memory>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>

#include "commands.hpp"
#include "sonospine/control/qp_solver.hpp"
#include "sonospine/io/input_file.hpp"

namespace sonospine::app {

namespace {

using Json = nlohmann::json;

struct InputError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

bool present(const Json& j, const char* key) { return j.contains(key) && !j.at(key).is_null(); }

std::string describe(const Json& v) {
  if (v.is_array()) return "an array of " + std::to_string(v.size());
  return std::string("a ") + v.type_name();
}

double number(const Json& v, const std::string& where, bool null_allowed, double null_value) {
  if (v.is_number()) return v.get<double>();
  if (null_allowed && v.is_null()) return null_value;
  throw InputError(where + " must be a number" + (null_allowed ? " or null" : "") + ", got " + describe(v));
}

// A vector under `key` with `size` entries (size < 0: any).
Eigen::VectorXd vectorOf(const Json& j, const char* key, Eigen::Index size, const std::string& why,
                         bool null_allowed = false, double null_value = 0.0) {
  const Json& v = j.at(key);
  if (!v.is_array()) throw InputError(std::string("key '") + key + "' must be an array, got " + describe(v));
  if (size >= 0 && static_cast<Eigen::Index>(v.size()) != size)
    throw InputError(std::string("key '") + key + "' has " + std::to_string(v.size()) + " entries, expected " +
                     std::to_string(size) + " (" + why + ")");
  Eigen::VectorXd out(static_cast<Eigen::Index>(v.size()));
  for (size_t i = 0; i < v.size(); ++i)
    out[static_cast<Eigen::Index>(i)] =
        number(v[i], std::string("key '") + key + "' entry " + std::to_string(i), null_allowed, null_value);
  return out;
}

// A matrix under `key`: an array of rows, each with `cols` numbers; `rows` < 0: any.
Eigen::MatrixXd matrixOf(const Json& j, const char* key, Eigen::Index rows, Eigen::Index cols, const std::string& why) {
  const Json& v = j.at(key);
  if (!v.is_array()) throw InputError(std::string("key '") + key + "' must be an array of rows, got " + describe(v));
  if (rows >= 0 && static_cast<Eigen::Index>(v.size()) != rows)
    throw InputError(std::string("key '") + key + "' has " + std::to_string(v.size()) + " rows, expected " +
                     std::to_string(rows) + " (" + why + ")");
  Eigen::MatrixXd out(static_cast<Eigen::Index>(v.size()), cols);
  for (size_t r = 0; r < v.size(); ++r) {
    const Json& row = v[r];
    if (!row.is_array() || static_cast<Eigen::Index>(row.size()) != cols)
      throw InputError(std::string("key '") + key + "' row " + std::to_string(r) + " is " + describe(row) +
                       ", expected an array of " + std::to_string(cols) + " numbers (" + why + ")");
    for (size_t c = 0; c < row.size(); ++c)
      out(static_cast<Eigen::Index>(r), static_cast<Eigen::Index>(c)) = number(
          row[c], std::string("key '") + key + "' row " + std::to_string(r) + " entry " + std::to_string(c), false, 0.0);
  }
  return out;
}

control::QpProblem parseProblem(const Json& j) {
  constexpr double kInf = std::numeric_limits<double>::infinity();
  if (!j.is_object()) throw InputError("stdin: expected a JSON object with keys P, q, ..., got " + describe(j));
  static const char* const kKeys[] = {"P", "q", "A_eq", "b_eq", "A", "lA", "uA", "lb", "ub"};
  for (const auto& item : j.items()) {
    bool known = false;
    for (const char* k : kKeys) known = known || item.key() == k;
    if (!known) throw InputError("unknown key '" + item.key() + "' (expected P, q, A_eq, b_eq, A, lA, uA, lb, ub)");
  }
  if (!present(j, "q")) throw InputError("key 'q' is required (the linear term; its size sets n)");
  if (!present(j, "P")) throw InputError("key 'P' is required (the n x n quadratic term)");
  control::QpProblem p;
  p.q = vectorOf(j, "q", -1, "");
  const Eigen::Index n = p.q.size();
  if (n == 0) throw InputError("key 'q' is empty, expected at least 1 entry");
  const std::string n_is = "n = " + std::to_string(n) + " from q";
  p.P = matrixOf(j, "P", n, n, n_is);
  const double scale = p.P.cwiseAbs().maxCoeff();
  if (scale == 0.0)
    throw InputError("linear program: key 'P' is all zeros (" + n_is +
                     "); sonospine qp solves strictly convex QPs and needs P positive definite");
  for (Eigen::Index c = 0; c < n; ++c)
    for (Eigen::Index r = c + 1; r < n; ++r)
      if (std::abs(p.P(r, c) - p.P(c, r)) > 1e-10 * scale)
        throw InputError("key 'P' is not symmetric: P[" + std::to_string(r) + "][" + std::to_string(c) + "] = " +
                         std::to_string(p.P(r, c)) + " but P[" + std::to_string(c) + "][" + std::to_string(r) +
                         "] = " + std::to_string(p.P(c, r)));
  if (present(j, "A_eq")) {
    p.A_eq = matrixOf(j, "A_eq", -1, n, n_is);
    const Eigen::Index m = p.A_eq.rows();
    if (m > 0 && !present(j, "b_eq"))
      throw InputError("key 'b_eq' is required with A_eq (" + std::to_string(m) + " entries, one per row of A_eq)");
    if (present(j, "b_eq")) p.b_eq = vectorOf(j, "b_eq", m, "one per row of A_eq");
  } else if (present(j, "b_eq")) {
    throw InputError("key 'b_eq' is given without A_eq");
  }
  const bool has_A = present(j, "A");
  if (has_A) p.A = matrixOf(j, "A", -1, n, n_is);
  const Eigen::Index m = p.A.rows();
  for (const char* side : {"lA", "uA"}) {
    if (!present(j, side)) continue;
    if (!has_A) throw InputError(std::string("key '") + side + "' is given without A");
    const double unbounded = side[0] == 'l' ? -kInf : kInf;
    (side[0] == 'l' ? p.lA : p.uA) = vectorOf(j, side, m, "one per row of A", true, unbounded);
  }
  if (present(j, "lb")) p.lb = vectorOf(j, "lb", n, n_is, true, -kInf);
  if (present(j, "ub")) p.ub = vectorOf(j, "ub", n, n_is, true, kInf);
  if (p.A.rows() == 0) p.A.resize(0, 0);
  if (p.A_eq.rows() == 0) p.A_eq.resize(0, 0);
  return p;
}

nlohmann::ordered_json array(const Eigen::VectorXd& v) {
  nlohmann::ordered_json a = nlohmann::ordered_json::array();
  for (Eigen::Index i = 0; i < v.size(); ++i) a.push_back(v[i]);
  return a;
}

/// stdin as text: a terminal or a character device (/dev/zero) is refused
/// at once, and at most io::kMaxTextInputBytes are read from a pipe or a file.
std::string readStdinBounded() {
  struct stat st {};
  if (::fstat(STDIN_FILENO, &st) == 0 && S_ISCHR(st.st_mode))
    throw InputError("stdin: a character device or terminal, expected a JSON problem from a file or a pipe");
  std::string text;
  char buf[1 << 16];
  while (std::cin.read(buf, sizeof buf) || std::cin.gcount() > 0) {
    text.append(buf, static_cast<std::size_t>(std::cin.gcount()));
    if (text.size() > io::kMaxTextInputBytes)
      throw InputError("stdin: more than " + std::to_string(io::kMaxTextInputBytes >> 20) + " MiB, expected a JSON problem");
  }
  return text;
}

}  // namespace

void addQpCommand(CLI::App& app, CommandContext& ctx) {
  auto settings = std::make_shared<control::QpSettings>();
  settings->max_iterations = 0;  // 0: scaled with the problem (control::scaledIterationLimit)
  CLI::App* cmd = app.add_subcommand(
      "qp",
      "Solve a convex QP given as JSON on stdin (Goldfarb-Idnani dual active set): keys P, q and optionally "
      "A_eq, b_eq, A, lA, uA, lb, ub (null or +-1e20: unbounded). Exit 0 optimal, 1 not optimal, 2 bad input or a "
      "linear program (P = 0)");
  cmd->add_option("--max-iterations", settings->max_iterations,
                  "Cap on active-set changes (default: max(200, 10 x (n + equalities + rows of A)))")
      ->check(CLI::PositiveNumber);
  cmd->add_option("--tol", settings->feasibility_tol, "Feasibility tolerance (relative to max(1, |bound|))")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  cmd->callback([settings, &ctx] {
    control::QpProblem p;
    try {
      const std::string text = readStdinBounded();
      Json j;
      try {
        j = Json::parse(text);
      } catch (const Json::exception& e) {  // parse_error, and out_of_range for a number overflow (1e999)
        throw InputError(std::string("stdin: malformed JSON: ") + e.what());
      }
      p = parseProblem(j);
    } catch (const InputError& e) {
      std::string msg = e.what();
      for (char& c : msg)
        if (c == '\n') c = ' ';
      std::cerr << "error: " << msg << "\n";
      ctx.exit_code = 2;
      return;
    }
    control::QpSettings solver_settings = *settings;
    if (solver_settings.max_iterations <= 0) solver_settings.max_iterations = control::scaledIterationLimit(p);
    control::QpSolver solver(solver_settings);
    const control::QpResult& r = solver.solve(p);
    if (r.status == control::QpStatus::InvalidInput) {
      std::cerr << "error: the solver rejected the problem as invalid input\n";
      ctx.exit_code = 2;
      return;
    }
    nlohmann::ordered_json out;
    const bool ok = r.status == control::QpStatus::Optimal;
    out["status"] = control::toString(r.status);
    out["x"] = ok ? array(r.x) : nlohmann::ordered_json(nullptr);
    out["objective"] = ok ? nlohmann::ordered_json(r.objective) : nlohmann::ordered_json(nullptr);
    out["iterations"] = r.iterations;
    if (ok) {
      out["y_eq"] = array(r.y_eq);
      out["y_A"] = array(r.y_A);
      out["y_bounds"] = array(r.y_bounds);
    }
    std::cout << out.dump(2) << "\n";
    ctx.exit_code = ok ? 0 : 1;
  });
}

}  // namespace sonospine::app
