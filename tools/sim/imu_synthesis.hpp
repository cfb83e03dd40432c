// IMU synthesis for the simulator: ideal samples of a SplineTrajectory, plus white noise discretized
// as sigma / sqrt(dt) and bias random walks b_k+1 = b_k + sigma_rw sqrt(dt) n, from the densities of
// imu0/sensor.yaml (scaled by a preset). Deterministic for a given seed (sim/random.hpp).
#pragma once

#include <cstdint>
#include <vector>

#include "sulvio/core/spline.hpp"
#include "sulvio/factors/imu_preintegration.hpp"

namespace sulvio::sim {

struct ImuSynthesisOptions {
  double rate_hz = 200.0;
  ImuNoise noise;               ///< densities; see ImuNoise for units
  double noise_scale = 1.0;     ///< multiplies every density (presets)
  Vec3 initial_bias_gyro = Vec3::Zero();   ///< rad/s
  Vec3 initial_bias_accel = Vec3::Zero();  ///< m/s^2
  bool add_noise = true;        ///< false: ideal samples plus the constant initial biases
  Vec3 gravity_w = Vec3(0.0, 0.0, -9.81);
  std::uint64_t seed = 1;
};

struct SynthesizedImu {
  std::vector<ImuSample> samples;         ///< what imu0/data.csv gets
  std::vector<GroundTruthState> truth;    ///< state and true biases at every sample
};

/// Samples at t0_ns, t0_ns + period, ... <= t1_ns. Contract: [t0, t1] inside the spline.
SynthesizedImu synthesize_imu(const SplineTrajectory& motion, int64_t t0_ns, int64_t t1_ns, const ImuSynthesisOptions& options);

}  // namespace sulvio::sim
