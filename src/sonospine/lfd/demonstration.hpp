#pragma once
// Kinesthetic demonstrations for learning the impedance (DESIGN.md section 5).
//
// One CSV file per demonstration, named demo_*.csv, header
//   t,px,py,vx,vy,wx,wy,wz,rx,ry,rz,fz
// SI units: t time (s); px, py probe position along x_E, y_E relative to the
// start of the demonstration (m); vx, vy its velocity (m/s); wx, wy, wz the
// probe's angular velocity (rad/s) and rx, ry, rz the orientation relative to the
// start as exponential coordinates w*theta (rad, see orientation.hpp), both in
// the probe frame at the start of the demonstration; fz the normal contact force
// (N). The file format is described in docs/impedance.md.
#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <filesystem>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

namespace sonospine::lfd {

/// Column names of a demonstration file, in the order written.
inline constexpr std::array<std::string_view, 12> kDemoColumns = {"t",  "px", "py", "vx", "vy", "wx",
                                                                  "wy", "wz", "rx", "ry", "rz", "fz"};

/// A demonstration file (or folder) that cannot be used. what() is one line:
/// "FILE: line L (data row R): reason", or "FILE: reason" when no row is at fault.
class DemoError : public std::runtime_error {
 public:
  DemoError(const std::filesystem::path& file, long line, long row, const std::string& reason);
  const std::filesystem::path& file() const { return file_; }
  /// 1-based line number in the file (the header is line 1); 0 when not about a line.
  long line() const { return line_; }
  /// 1-based data row (the first sample is row 1); 0 when not about a row.
  long row() const { return row_; }

 private:
  std::filesystem::path file_;
  long line_ = 0;
  long row_ = 0;
};

/// One demonstration: N samples, time strictly increasing.
struct Demonstration {
  std::filesystem::path file;  ///< where it was read from (empty when built in memory)
  Eigen::VectorXd t_s;         ///< time (s)
  Eigen::MatrixX2d p_m;        ///< position (x_E, y_E) relative to the start (m)
  Eigen::MatrixX2d v_mps;      ///< velocity of p (m/s)
  Eigen::MatrixX3d w_radps;    ///< angular velocity (rad/s)
  Eigen::MatrixX3d r_rad;      ///< orientation relative to the start, w*theta (rad)
  Eigen::VectorXd fz_N;        ///< normal contact force (N)

  int samples() const { return static_cast<int>(t_s.size()); }
  /// Allocates every column for n samples (values uninitialised).
  void resize(int n);
  /// Scan progress d = (t - t_0) / (t_end - t_0) in [0, 1].
  Eigen::VectorXd progress() const;
};

/// Reads one demonstration file. The header must name the twelve columns of
/// kDemoColumns (in any order; further columns are ignored); every row must have
/// as many fields as the header, every value must be a finite number, and t must
/// be strictly increasing, with at least two rows. Tolerates a UTF-8 byte-order
/// mark, CRLF line ends, spaces around fields and empty lines. Throws DemoError,
/// also for a file that is not a regular file (a device, a FIFO, a folder) or
/// is larger than kMaxDemoFileBytes.
Demonstration readDemonstration(const std::filesystem::path& file);
/// Largest demonstration file read: 256 MiB, about 2.5 million rows.
inline constexpr std::uint64_t kMaxDemoFileBytes = std::uint64_t{256} << 20;

/// Reads DIR/demo_*.csv in name order; all must have the same number of rows.
/// Throws DemoError (also when the folder is missing or holds no demo file).
std::vector<Demonstration> readDemonstrations(const std::filesystem::path& dir);

/// Writes a demonstration with the header above, values in shortest round-trip
/// form. Throws std::runtime_error when the file cannot be written.
void writeDemonstration(const std::filesystem::path& file, const Demonstration& demo);

/// Layout of the joint samples the impedance is learned from: the input d
/// (scan progress) followed by the outputs p_u, p_u', w_E and r.
inline constexpr int kJointDim = 11;
inline constexpr std::array<std::string_view, kJointDim> kJointNames = {"d",  "px", "py", "vx", "vy", "wx",
                                                                        "wy", "wz", "rx", "ry", "rz"};
/// An output group of the joint samples: columns [first, first + size).
struct OutputGroup {
  std::string_view name;
  int first;
  int size;
};
inline constexpr std::array<OutputGroup, 4> kOutputGroups = {
    OutputGroup{"p_u", 1, 2}, OutputGroup{"p_u_dot", 3, 2}, OutputGroup{"w_E", 5, 3}, OutputGroup{"r", 8, 3}};

/// All samples of all demonstrations as rows [d, px, py, vx, vy, wx, wy, wz, rx, ry, rz]
/// (demonstration after demonstration), M*N x kJointDim.
Eigen::MatrixXd jointSamples(const std::vector<Demonstration>& demos);

/// Effective number of independent samples for BIC (docs/impedance.md): the
/// number of demonstrations times N / tau, tau the integrated autocorrelation
/// time (in samples) of the deviations of each demonstration from the mean of
/// all demonstrations at the same sample index, averaged over the outputs.
/// Requires demonstrations of equal length; returns M*N when the demonstrations
/// do not deviate from each other at all.
struct EffectiveSamples {
  double tau_samples = 1.0;     ///< integrated autocorrelation time
  double per_demo = 0.0;        ///< N / tau, in [1, N]
  double total = 0.0;           ///< M * per_demo
};
EffectiveSamples effectiveSampleCount(const std::vector<Demonstration>& demos);

}  // namespace sonospine::lfd
