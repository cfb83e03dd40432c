// A rig's calibration: each camera's model and extrinsic, the IMU's extrinsic and noise, and their
// loaders (EuRoC ASL sensor.yaml, Kalibr camchain; core/src/calibration_io.cpp).
#pragma once

#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "sulvio/core/camera.hpp"
#include "sulvio/core/se3.hpp"
#include "sulvio/core/sensors.hpp"

namespace sulvio {

/// A camera of a rig: its model, its extrinsic T_b_c (camera -> body/IMU) and its frame rate.
struct CameraCalibration {
  std::string name;                          ///< "cam0", "cam1", ...
  std::shared_ptr<const CameraModel> model;  ///< never null once loaded
  SE3 T_b_c;                                 ///< maps camera-frame points into the body frame
  double rate_hz = 0.0;
};

/// The IMU of a rig: its extrinsic, rate and noise densities (imu0/sensor.yaml).
struct ImuCalibration {
  SE3 T_b_i;             ///< IMU -> body; identity on EuRoC (the body frame is the IMU)
  double rate_hz = 0.0;  ///< nominal sample rate
  ImuNoise noise;
};

/// Load an EuRoC ASL camera sensor.yaml (T_BS, intrinsics, distortion, rate, resolution). Throws
/// IoError naming the file and the missing or malformed key. A leading OpenCV "%YAML:1.0" line is
/// accepted.
CameraCalibration load_euroc_camera(const std::filesystem::path& sensor_yaml, const std::string& name);
/// Load an EuRoC ASL imu0/sensor.yaml.
ImuCalibration load_euroc_imu(const std::filesystem::path& sensor_yaml);
/// Load every camN of a Kalibr camchain (T_imu_cam or T_cam_imu, camera_model pinhole, distortion
/// radtan or equidistant).
std::vector<CameraCalibration> load_kalibr_camchain(const std::filesystem::path& camchain_yaml);

}  // namespace sulvio
