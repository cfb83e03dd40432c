// Sensor and state records shared by every layer.
#pragma once

#include <cstdint>
#include <vector>

#include "sulvio/core/se3.hpp"

namespace sulvio {

/// One IMU sample in the IMU frame (EuRoC: w_RS_S, a_RS_S).
struct ImuSample {
  int64_t t_ns = 0;
  Vec3 gyro_rad_s = Vec3::Zero();    ///< angular velocity, rad/s
  Vec3 accel_m_s2 = Vec3::Zero();    ///< specific force, m/s^2
};

/// Continuous-time IMU noise densities (imu0/sensor.yaml).
struct ImuNoise {
  double gyro_noise_density = 0.0;   ///< rad/s/sqrt(Hz)
  double accel_noise_density = 0.0;  ///< m/s^2/sqrt(Hz)
  double gyro_random_walk = 0.0;     ///< rad/s^2/sqrt(Hz)
  double accel_random_walk = 0.0;    ///< m/s^3/sqrt(Hz)
};

/// Full ground-truth state as in EuRoC's state_groundtruth_estimate0/data.csv.
struct GroundTruthState {
  int64_t t_ns = 0;
  SE3 T_w_b;                     ///< body (IMU) pose in the world
  Vec3 v_w = Vec3::Zero();       ///< body velocity in world, m/s
  Vec3 b_g = Vec3::Zero();       ///< gyro bias, rad/s
  Vec3 b_a = Vec3::Zero();       ///< accelerometer bias, m/s^2
};

/// A pose with its timestamp.
struct StampedPose {
  int64_t t_ns = 0;
  SE3 T_w_b;
};

/// A trajectory: poses sorted by strictly increasing time.
using Trajectory = std::vector<StampedPose>;

}  // namespace sulvio
