// IMU synthesis for the simulator: ideal samples of a SplineTrajectory, plus white noise discretized
// as sigma / sqrt(dt) and bias random walks b_k+1 = b_k + sigma_rw sqrt(dt) n, from the densities of
// imu0/sensor.yaml (scaled by a preset). Optionally (preset euroc) sensor matrices (scale factor and
// misalignment), a time offset of the IMU stamps and a Gauss-Markov bias instability, none of which
// sensor.yaml describes. Deterministic for a given seed (sim/random.hpp).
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
  bool add_noise = true;        ///< false: ideal samples plus the constant initial biases (no walk, no instability)
  Vec3 gravity_w = Vec3(0.0, 0.0, -9.81);
  std::uint64_t seed = 1;
  /// Errors beyond white noise and random walk (defaults: none, and then the samples are exactly
  /// those of a synthesis without these fields). measured = M * true + bias + noise.
  Mat3 gyro_matrix = Mat3::Identity(), accel_matrix = Mat3::Identity();
  int64_t time_offset_ns = 0;            ///< the sample stamped t measures the motion at t + offset
  double gyro_instability_rad_s = 0.0;   ///< first-order Gauss-Markov bias component, std
  double accel_instability_m_s2 = 0.0;
  double instability_tau_s = 1.0;
  std::uint64_t instability_seed = 2;    ///< its own stream
};

struct SynthesizedImu {
  std::vector<ImuSample> samples;         ///< what imu0/data.csv gets
  std::vector<GroundTruthState> truth;    ///< state and true biases at every sample
};

/// Samples at t0_ns, t0_ns + period, ... <= t1_ns. Contract: [t0, t1] inside the spline.
SynthesizedImu synthesize_imu(const SplineTrajectory& motion, int64_t t0_ns, int64_t t1_ns, const ImuSynthesisOptions& options);

}  // namespace sulvio::sim
