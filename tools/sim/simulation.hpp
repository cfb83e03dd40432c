// A simulated EuRoC sequence: a smooth spline through a real trajectory, the real rig's calibration,
// a generated scene, and everything needed to render it again. It writes a complete ASL folder
// (readable by any EuRoC tool) and records in mav0/sim/ what the truth API needs to be rebuilt from
// the folder alone: the scene, the spline's control points, the seed and the preset's values.
//
// Time: the IMU samples at t0 + k / rate_imu, the cameras at every (rate_imu / rate_cam)-th IMU
// stamp (or on their own grid when the rates do not divide). An image's stamp is the middle of its
// exposure; the truth API answers at that instant. The ground truth written out is the spline itself
// at the IMU stamps, with the true biases, so that images, IMU and ground truth agree exactly.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <utility>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "sim/imu_synthesis.hpp"
#include "sim/renderer.hpp"
#include "sim/scene.hpp"
#include "sulvio/core/calibration.hpp"
#include "sulvio/core/spline.hpp"

namespace YAML {
class Node;
}

namespace sulvio::sim {

/// What a preset sets. Every value is recorded in mav0/sim/scene.yaml.
struct Preset {
  std::string name = "easy";
  double imu_noise_scale = 1.0;    ///< multiplies the sensor.yaml densities
  double bias_gyro_rad_s = 0.01;   ///< std of each initial gyro bias component
  double bias_accel_m_s2 = 0.05;   ///< std of each initial accelerometer bias component
  double exposure_s = 0.002;       ///< motion blur integrates over this
  double gain_amplitude = 0.05;    ///< relative amplitude of the slow exposure-gain changes
  double gain_period_s = 20.0;
  double contrast_scale = 1.0;     ///< multiplies every texture patch's contrast
  PhotometricOptions photometric;
};
/// "easy", "medium" or "hard"; throws std::invalid_argument otherwise.
Preset preset(const std::string& name);

struct SimulationOptions {
  double start_s = 0.0;    ///< from the first pose of the input trajectory
  double seconds = 0.0;    ///< 0: to the end of the input
  std::uint64_t seed = 1;
  Preset preset;
  int64_t knot_spacing_ns = 50'000'000;
  SceneGenerationOptions scene;
  /// Use this scene instead of generating one (tests, hand-made worlds); its contrast_scale is kept.
  std::optional<SceneDescription> scene_override;
};

struct SurfacePoint {
  Vec3 p_w = Vec3::Zero();
  double range_m = 0.0;   ///< along the pixel's ray
  double depth_m = 0.0;   ///< z in the camera frame
  int face = -1;
};

struct WriteStats {
  std::size_t frames = 0, imu_samples = 0;
  double seconds_total = 0.0;
  RenderTimings render;        ///< summed over both cameras
  double encode_ms = 0.0;      ///< PNG encoding, both cameras
  double write_ms = 0.0;       ///< file output of the images
  double imu_ms = 0.0;         ///< IMU synthesis and csv files
  std::vector<float> depth_samples_m;  ///< cam0 ranges on a pixel grid of every 10th frame (a summary of the scene's depths)
};

class Simulation {
 public:
  /// Build from a body trajectory (T_w_b, e.g. EuRoC ground truth) and a calibration folder holding
  /// cam0/, cam1/ and imu0/ sensor.yaml (the folder itself or its mav0/). `trajectory_file` and
  /// `source_lines` (from read_trajectory) name the input in errors: gaps longer than 0.1 s inside
  /// the simulated window are rejected with the file and line.
  static Simulation create(const Trajectory& trajectory, const std::filesystem::path& trajectory_file,
                           const std::vector<std::size_t>& source_lines, const std::filesystem::path& calibration_dir,
                           const SimulationOptions& options);
  /// Rebuild from a folder written by write(): mav0/sim/ and the cameras' sensor.yaml.
  static Simulation load(const std::filesystem::path& dataset_root);

  const SplineTrajectory& motion() const { return *motion_; }
  const Scene& scene() const { return *scene_; }
  const CameraCalibration& camera(int c) const { return cams_[c]; }
  const ImuCalibration& imu_calibration() const { return imu_; }
  const Preset& preset() const { return preset_; }
  std::uint64_t seed() const { return seed_; }
  int64_t start_ns() const { return t0_; }
  int64_t end_ns() const { return t1_; }
  const std::vector<int64_t>& frame_times() const { return frame_times_; }
  const std::vector<int64_t>& imu_times() const { return imu_times_; }

  SE3 T_w_b(int64_t t_ns) const;
  SE3 T_w_c(int cam, int64_t t_ns) const;
  /// Exposure gain of the frame at t_ns (1: nominal).
  double gain(int64_t t_ns) const;

  /// The surface seen at pixel uv (pixel centres at integers) of camera cam at time t_ns.
  std::optional<SurfacePoint> point_at(int cam, int64_t t_ns, const Vec2& uv) const;
  /// The scene point an image feature at uv stands for: the surface under the pixel centre, except at
  /// a depth edge, where a corner belongs to the nearer (occluding) surface seen within half a pixel.
  std::optional<Vec3> feature_point(int cam, int64_t t_ns, const Vec2& uv) const;
  /// The projection of a world point into camera cam at t_ns; nullopt when it is behind the camera,
  /// outside the image, or (with check_visible) hidden behind another surface.
  std::optional<Vec2> project(int cam, int64_t t_ns, const Vec3& p_w, bool check_visible = true) const;

  /// Render image `frame` (index into frame_times()) of camera cam. range_m: see CameraRenderer.
  GrayImage render(int cam, std::size_t frame, std::vector<float>* range_m = nullptr, RenderTimings* timings = nullptr) const;
  /// Radiance (before blur and photometric effects, white = 1) and range of camera cam at any t_ns.
  void render_sharp(int cam, int64_t t_ns, std::vector<float>* radiance, std::vector<float>* range_m) const;
  /// The IMU and the true states at imu_times() (same seed, same samples). add_noise = false gives
  /// the ideal samples plus the constant initial biases.
  SynthesizedImu imu(bool add_noise = true) const;

  using Progress = std::function<void(std::size_t frames_done, std::size_t frames_total)>;
  /// Write the ASL folder <out>/mav0. Refuses an existing <out>/mav0 unless overwrite, and always
  /// refuses one that holds this simulation's inputs. Writes into <out>/mav0.partial and renames it
  /// at the end, so a failed run leaves a previous mav0 intact. Two threads, one per camera.
  WriteStats write(const std::filesystem::path& out, bool overwrite, const Progress& progress = {}) const;

 private:
  Simulation() = default;
  void finish_setup();
  void read_sensor_files(const std::filesystem::path& mav0, bool imu_already_scaled);
  static Simulation load_record(const YAML::Node& record, const std::filesystem::path& file, const std::filesystem::path& mav0);
  const CameraRenderer& renderer(int cam) const;
  const TextureBank& bank() const;

  std::shared_ptr<const SplineTrajectory> motion_;
  std::shared_ptr<const Scene> scene_;
  CameraCalibration cams_[2];
  ImuCalibration imu_;
  /// sensor.yaml (and body.yaml) texts to write, relative path -> bytes.
  std::vector<std::pair<std::string, std::string>> sensor_files_;
  std::vector<std::filesystem::path> inputs_;  ///< canonical input paths write() must never delete
  Preset preset_;
  std::uint64_t seed_ = 1;
  int64_t t0_ = 0, t1_ = 0;
  Vec3 bias_gyro0_ = Vec3::Zero(), bias_accel0_ = Vec3::Zero();
  double gain_phase_[2] = {0.0, 0.0};
  std::vector<int64_t> frame_times_, imu_times_;
  mutable std::shared_ptr<const TextureBank> bank_;
  mutable std::shared_ptr<const CameraRenderer> renderers_[2];
};

}  // namespace sulvio::sim
