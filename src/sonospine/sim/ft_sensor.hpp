#pragma once
// Simulated 6-axis force/torque sensor (Robotiq FT300-like) and the gravity
// compensation of its readings.
//
// Reading convention: the wrench the tool (probe) exerts on the sensor, in the
// sensor frame (site ft_frame, axes parallel to frame E, origin at the tool
// face of the FT300), force first. A probe hanging straight down reads
// +m g along z; pressing the probe onto the skin drives F_z negative.
#include <Eigen/Core>
#include <cstdint>
#include <deque>
#include <random>

namespace sonospine::sim {

using Wrench = Eigen::Matrix<double, 6, 1>;

struct FtSensorConfig {
  double rate_hz = 100.0;
  double latency_s = 0.010;  ///< age of the measured state when a sample arrives
  Eigen::Vector3d force_noise_std_N{1.2, 1.2, 0.5};
  Eigen::Vector3d torque_noise_std_Nm{0.02, 0.02, 0.01};
  /// Bias drawn once per sensor (per reset) with these standard deviations ...
  Eigen::Vector3d force_bias_std_N{1.0, 1.0, 1.0};
  Eigen::Vector3d torque_bias_std_Nm{0.02, 0.02, 0.02};
  /// ... plus this fixed offset.
  Wrench bias_offset = Wrench::Zero();
};

struct FtSample {
  std::uint64_t sequence = 0;
  double arrival_s = 0.0;   ///< simulation time at which the sample became available
  double measured_s = 0.0;  ///< simulation time of the state it measures (arrival - latency)
  Wrench wrench = Wrench::Zero();
};

/// Turns the true sensor wrench (pushed every physics step) into samples at
/// the sensor rate with latency, bias and Gaussian noise. Deterministic for a seed.
class FtSensorModel {
 public:
  FtSensorModel(const FtSensorConfig& config, std::uint64_t seed);
  const FtSensorConfig& config() const { return config_; }
  /// Clears the history and draws a new bias.
  void reset(std::uint64_t seed);
  /// The true wrench at simulation time t; samples due by t are produced here.
  void push(double t, const Wrench& true_wrench);
  /// True once when a new sample arrived since the last call.
  bool takeNew(FtSample& out);
  bool hasSample() const { return sequence_ > 0; }
  const FtSample& latest() const { return latest_; }
  /// The bias of this sensor instance (ground truth for tests).
  const Wrench& bias() const { return bias_; }

 private:
  FtSensorConfig config_;
  std::mt19937_64 rng_;
  Wrench bias_ = Wrench::Zero();
  std::deque<std::pair<double, Wrench>> history_;
  FtSample latest_;
  std::uint64_t sequence_ = 0, taken_ = 0;
  double next_arrival_s_ = 0.0;
};

/// Mass and centre of mass (in the sensor frame) of what hangs below the sensor.
struct ToolLoad {
  double mass_kg = 0.25;
  Eigen::Vector3d com_m{0.0, 0.0, 0.06};
};

/// Removes the tool's weight from a reading taken with the sensor at
/// orientation R_S (sensor axes in the world frame) and the known bias:
/// returns the external wrench on the tool, in the sensor frame, about the
/// sensor origin (static estimate: the tool's inertia is ignored).
Wrench compensateGravity(const Wrench& reading, const Eigen::Matrix3d& R_S, const ToolLoad& tool,
                         const Wrench& bias = Wrench::Zero(),
                         const Eigen::Vector3d& gravity = Eigen::Vector3d(0.0, 0.0, -9.81));

/// Contact force along -z_E (f_c of DESIGN section 3) estimated from a
/// reading: the compensated force's component along -z of the sensor frame
/// (parallel to z_E).
double contactForceEstimate_N(const Wrench& reading, const Eigen::Matrix3d& R_S, const ToolLoad& tool,
                              const Wrench& bias = Wrench::Zero(),
                              const Eigen::Vector3d& gravity = Eigen::Vector3d(0.0, 0.0, -9.81));

}  // namespace sonospine::sim
