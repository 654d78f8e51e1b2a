#include "sonospine/lfd/demonstration.hpp"

#include <algorithm>
#include <charconv>
#include <complex>
#include <cmath>
#include <fstream>
#include <sstream>

#include <unsupported/Eigen/FFT>

#include "sonospine/io/input_file.hpp"

namespace sonospine::lfd {

namespace {

std::string describe(const std::filesystem::path& file, long line, long row, const std::string& reason) {
  std::string s = file.string();
  if (line > 0) {
    s += ": line " + std::to_string(line);
    if (row > 0) s += " (data row " + std::to_string(row) + ")";
  }
  s += ": " + reason;
  // what() is one line of printable ASCII, whatever the file holds.
  return io::printable(s, 600);
}

std::string_view trim(std::string_view s) {
  const auto first = s.find_first_not_of(" \t\r\n");
  if (first == std::string_view::npos) return {};
  const auto last = s.find_last_not_of(" \t\r\n");
  return s.substr(first, last - first + 1);
}

std::vector<std::string_view> splitFields(std::string_view line) {
  std::vector<std::string_view> out;
  size_t start = 0;
  while (true) {
    const size_t comma = line.find(',', start);
    out.push_back(trim(line.substr(start, comma == std::string_view::npos ? std::string_view::npos : comma - start)));
    if (comma == std::string_view::npos) break;
    start = comma + 1;
  }
  return out;
}

// Short form of a field for an error message.
std::string quoted(std::string_view s) {
  std::string q(s.substr(0, 40));
  if (s.size() > 40) q += "...";
  return "\"" + q + "\"";
}

}  // namespace

DemoError::DemoError(const std::filesystem::path& file, long line, long row, const std::string& reason)
    : std::runtime_error(describe(file, line, row, reason)), file_(file), line_(line), row_(row) {}

void Demonstration::resize(int n) {
  t_s.resize(n);
  p_m.resize(n, 2);
  v_mps.resize(n, 2);
  w_radps.resize(n, 3);
  r_rad.resize(n, 3);
  fz_N.resize(n);
}

Eigen::VectorXd Demonstration::progress() const {
  const int n = samples();
  Eigen::VectorXd d(n);
  if (n == 0) return d;
  const double t0 = t_s[0], span = t_s[n - 1] - t_s[0];
  for (int i = 0; i < n; ++i) d[i] = span > 0.0 ? (t_s[i] - t0) / span : 0.0;
  d[n - 1] = n > 1 ? 1.0 : 0.0;
  return d;
}

Demonstration readDemonstration(const std::filesystem::path& file) {
  std::ifstream in;
  try {
    in = io::openInputFile(file, kMaxDemoFileBytes);
  } catch (const io::FileError& e) {
    throw DemoError(file, 0, 0, e.message());
  }
  std::string line;
  long line_no = 0;
  // Header: first non-empty line.
  std::vector<std::string_view> header;
  std::string header_line;
  while (std::getline(in, line)) {
    ++line_no;
    if (line_no == 1 && line.rfind("\xEF\xBB\xBF", 0) == 0) line.erase(0, 3);  // UTF-8 BOM
    if (!trim(line).empty()) {
      header_line = line;
      header = splitFields(header_line);
      break;
    }
  }
  if (header.empty()) throw DemoError(file, 0, 0, "empty file (expected the header t,px,py,vx,vy,wx,wy,wz,rx,ry,rz,fz)");
  const long header_line_no = line_no;
  std::array<int, kDemoColumns.size()> col{};
  for (size_t c = 0; c < kDemoColumns.size(); ++c) {
    int found = -1;
    for (size_t h = 0; h < header.size(); ++h) {
      if (header[h] != kDemoColumns[c]) continue;
      if (found >= 0)
        throw DemoError(file, header_line_no, 0, "column '" + std::string(kDemoColumns[c]) + "' appears twice in the header");
      found = static_cast<int>(h);
    }
    if (found < 0)
      throw DemoError(file, header_line_no, 0,
                      "missing column '" + std::string(kDemoColumns[c]) +
                          "' (header must name t,px,py,vx,vy,wx,wy,wz,rx,ry,rz,fz)");
    col[c] = found;
  }

  std::vector<std::array<double, kDemoColumns.size()>> rows;
  long row_no = 0;
  while (std::getline(in, line)) {
    ++line_no;
    if (trim(line).empty()) continue;
    ++row_no;
    const auto fields = splitFields(line);
    if (fields.size() != header.size())
      throw DemoError(file, line_no, row_no,
                      "has " + std::to_string(fields.size()) + " fields, the header has " + std::to_string(header.size()));
    std::array<double, kDemoColumns.size()> values{};
    for (size_t c = 0; c < kDemoColumns.size(); ++c) {
      std::string_view f = fields[col[c]];
      const std::string name(kDemoColumns[c]);
      if (f.empty()) throw DemoError(file, line_no, row_no, "column '" + name + "' is empty");
      std::string_view num = f;
      if (num.front() == '+') num.remove_prefix(1);
      double v = 0.0;
      const auto [end, ec] = std::from_chars(num.data(), num.data() + num.size(), v);
      if (ec == std::errc::result_out_of_range)
        throw DemoError(file, line_no, row_no, "column '" + name + "' is out of the range of a double: " + quoted(f));
      if (ec != std::errc() || end != num.data() + num.size())
        throw DemoError(file, line_no, row_no, "column '" + name + "' is not a number: " + quoted(f));
      if (!std::isfinite(v)) throw DemoError(file, line_no, row_no, "column '" + name + "' is not finite: " + quoted(f));
      values[c] = v;
    }
    if (!rows.empty() && !(values[0] > rows.back()[0])) {
      std::ostringstream os;
      os.precision(17);
      os << "time is not increasing (t = " << values[0] << " s after t = " << rows.back()[0] << " s)";
      throw DemoError(file, line_no, row_no, os.str());
    }
    rows.push_back(values);
  }
  if (in.bad()) throw DemoError(file, line_no, 0, "read error");
  if (rows.size() < 2)
    throw DemoError(file, 0, 0, "has " + std::to_string(rows.size()) + " data rows, at least 2 are needed");

  Demonstration d;
  d.file = file;
  d.resize(static_cast<int>(rows.size()));
  for (int i = 0; i < d.samples(); ++i) {
    const auto& v = rows[i];
    d.t_s[i] = v[0];
    d.p_m.row(i) << v[1], v[2];
    d.v_mps.row(i) << v[3], v[4];
    d.w_radps.row(i) << v[5], v[6], v[7];
    d.r_rad.row(i) << v[8], v[9], v[10];
    d.fz_N[i] = v[11];
  }
  return d;
}

std::vector<Demonstration> readDemonstrations(const std::filesystem::path& dir) {
  std::error_code ec;
  if (!std::filesystem::is_directory(dir, ec)) throw DemoError(dir, 0, 0, "not a folder");
  std::vector<std::filesystem::path> files;
  for (const auto& e : std::filesystem::directory_iterator(dir, ec)) {
    const std::string name = e.path().filename().string();
    if (name.size() > 9 && name.rfind("demo_", 0) == 0 && name.compare(name.size() - 4, 4, ".csv") == 0 &&
        !e.is_directory())
      files.push_back(e.path());
  }
  if (ec) throw DemoError(dir, 0, 0, "cannot list folder: " + ec.message());
  if (files.empty()) throw DemoError(dir, 0, 0, "no demo_*.csv file in folder");
  std::sort(files.begin(), files.end());
  std::vector<Demonstration> demos;
  demos.reserve(files.size());
  for (const auto& f : files) {
    demos.push_back(readDemonstration(f));
    const Demonstration& first = demos.front();
    const Demonstration& cur = demos.back();
    if (cur.samples() != first.samples()) {
      const std::string reason = "has " + std::to_string(cur.samples()) + " data rows, " +
                                 first.file.filename().string() + " has " + std::to_string(first.samples()) +
                                 " (all demonstrations must have the same number of samples)";
      // Name the first row that one file has and the other lacks.
      const long row = std::min(cur.samples(), first.samples()) + 1;
      throw DemoError(f, 0, row, reason + "; first unmatched data row " + std::to_string(row));
    }
  }
  return demos;
}

void writeDemonstration(const std::filesystem::path& file, const Demonstration& d) {
  std::ofstream out(file, std::ios::binary);
  if (!out) throw std::runtime_error(file.string() + ": cannot write file");
  for (size_t c = 0; c < kDemoColumns.size(); ++c) out << (c ? "," : "") << kDemoColumns[c];
  out << "\n";
  char buf[64];
  auto put = [&](double v, bool comma) {
    if (comma) out << ',';
    const auto res = std::to_chars(buf, buf + sizeof buf, v);
    out.write(buf, res.ptr - buf);
  };
  for (int i = 0; i < d.samples(); ++i) {
    put(d.t_s[i], false);
    put(d.p_m(i, 0), true);
    put(d.p_m(i, 1), true);
    put(d.v_mps(i, 0), true);
    put(d.v_mps(i, 1), true);
    for (int k = 0; k < 3; ++k) put(d.w_radps(i, k), true);
    for (int k = 0; k < 3; ++k) put(d.r_rad(i, k), true);
    put(d.fz_N[i], true);
    out << "\n";
  }
  out.flush();
  if (!out) throw std::runtime_error(file.string() + ": write failed");
}

Eigen::MatrixXd jointSamples(const std::vector<Demonstration>& demos) {
  Eigen::Index total = 0;
  for (const auto& d : demos) total += d.samples();
  Eigen::MatrixXd X(total, kJointDim);
  Eigen::Index r = 0;
  for (const auto& d : demos) {
    const int n = d.samples();
    X.block(r, 0, n, 1) = d.progress();
    X.block(r, 1, n, 2) = d.p_m;
    X.block(r, 3, n, 2) = d.v_mps;
    X.block(r, 5, n, 3) = d.w_radps;
    X.block(r, 8, n, 3) = d.r_rad;
    r += n;
  }
  return X;
}

namespace {

/// sum over the demonstrations x of sum_i x(i, j) x(i + l, j), for lags l = 0..max_lag,
/// by FFT (Wiener-Khinchin, zero-padded to a power of two >= 2n, so the circular
/// correlation equals the linear one): O(n log n) instead of the O(n^2) direct sum.
/// Two demonstrations share one complex transform Z = F(a + i b): the sum of their
/// power spectra is (|Z[k]|^2 + |Z[-k]|^2) / 2.
Eigen::VectorXd pooledAutocovariance(Eigen::FFT<double>& fft, const std::vector<Eigen::MatrixXd>& e, int j, int max_lag) {
  const Eigen::Index n = e.front().rows();
  std::size_t size = 1;
  while (size < 2 * static_cast<std::size_t>(n)) size *= 2;
  std::vector<std::complex<double>> packed(size), spectrum;
  std::vector<std::complex<double>> power(size, 0.0);
  for (std::size_t d = 0; d < e.size(); d += 2) {
    const bool pair = d + 1 < e.size();
    std::fill(packed.begin(), packed.end(), std::complex<double>(0.0, 0.0));
    for (Eigen::Index i = 0; i < n; ++i)
      packed[static_cast<std::size_t>(i)] = {e[d](i, j), pair ? e[d + 1](i, j) : 0.0};
    fft.fwd(spectrum, packed);
    for (std::size_t k = 0; k < size; ++k)
      power[k] += 0.5 * (std::norm(spectrum[k]) + std::norm(spectrum[(size - k) % size]));
  }
  std::vector<std::complex<double>> acov;
  fft.inv(acov, power);
  Eigen::VectorXd out(max_lag + 1);
  for (int l = 0; l <= max_lag; ++l) out[l] = acov[static_cast<std::size_t>(l)].real();
  return out;
}

}  // namespace

EffectiveSamples effectiveSampleCount(const std::vector<Demonstration>& demos) {
  EffectiveSamples out;
  const int m = static_cast<int>(demos.size());
  if (m == 0) return out;
  const int n = demos.front().samples();
  for (const auto& d : demos)
    if (d.samples() != n) throw std::invalid_argument("effectiveSampleCount: demonstrations of different lengths");
  out.per_demo = n;
  out.total = static_cast<double>(m) * n;
  if (m < 2 || n < 3) return out;

  // Deviations from the mean over demonstrations at each sample index, per output.
  std::vector<Eigen::MatrixXd> e;  // one n x (kJointDim - 1) per demo
  Eigen::VectorXd ref = Eigen::VectorXd::Zero(kJointDim - 1);  // largest |value| of each output
  for (const auto& d : demos) {
    e.push_back(jointSamples({d}).rightCols(kJointDim - 1));
    ref = ref.cwiseMax(e.back().cwiseAbs().colwise().maxCoeff().transpose());
  }
  Eigen::MatrixXd mean = Eigen::MatrixXd::Zero(n, kJointDim - 1);
  for (const auto& x : e) mean += x;
  mean /= m;
  for (auto& x : e) x -= mean;

  // Autocorrelation of each output, pooled over demonstrations, averaged over
  // the outputs that deviate at all.
  const int max_lag = n - 2;
  Eigen::VectorXd rho = Eigen::VectorXd::Zero(max_lag + 1);
  Eigen::FFT<double> fft;  // keeps its plan for the size across the outputs
  int used = 0;
  for (int j = 0; j < kJointDim - 1; ++j) {
    double c0 = 0.0, scale = 0.0;
    for (const auto& x : e) {
      c0 += x.col(j).squaredNorm();
      scale = std::max(scale, x.col(j).cwiseAbs().maxCoeff());
    }
    if (!(c0 > 0.0) || scale < 1e-300) continue;
    if (scale <= 1e-12 * ref[j]) continue;  // rounding noise only
    rho += pooledAutocovariance(fft, e, j, max_lag) / c0;
    ++used;
  }
  if (used == 0) return out;
  rho /= used;
  // Integrated autocorrelation time, summing lag pairs while their sum stays
  // positive (Geyer's initial positive sequence).
  double tau = 1.0;
  for (int l = 1; l + 1 <= max_lag; l += 2) {
    const double pair = rho[l] + rho[l + 1];
    if (pair <= 0.0) break;
    tau += 2.0 * pair;
  }
  out.tau_samples = tau;
  out.per_demo = std::clamp(n / tau, 1.0, static_cast<double>(n));
  out.total = m * out.per_demo;
  return out;
}

}  // namespace sonospine::lfd
