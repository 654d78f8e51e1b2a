#pragma once
// Simulated 6-axis force/torque sensor (Robotiq FT300-like). Its readings
// follow robot/tool_load.hpp's convention (site ft_frame, axes parallel to
// frame E, origin at the tool face of the FT300).
#include <Eigen/Core>
#include <cstdint>
#include <deque>
#include <random>

#include "sonospine/robot/tool_load.hpp"

namespace sonospine::sim {

using robot::Wrench;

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

// The tool load and the gravity compensation live with the robot (the real
// sensor's readings are compensated the same way).
using robot::compensateGravity;
using robot::contactForceEstimate_N;
using robot::ToolLoad;

}  // namespace sonospine::sim
