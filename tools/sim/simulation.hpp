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

/// The rig that renders differs from the calibration written to sensor.yaml by these errors (1-sigma
/// per component; 0: exact). Drawn from the seed; the draws are recorded in mav0/sim/scene.yaml.
struct CalibrationErrorOptions {
  double focal_rel = 0.0;        ///< relative error of fx and fy
  double principal_px = 0.0;     ///< error of cx and cy, px
  double distortion_rel = 0.0;   ///< relative error of each distortion coefficient
  double rig_rot_deg = 0.0;      ///< body -> camera rig rotation (both cameras), per axis
  double rig_trans_m = 0.0;      ///< body -> camera rig translation, per axis
  double stereo_rot_deg = 0.0;   ///< cam1 relative to cam0, per axis
  double stereo_trans_m = 0.0;
  bool any() const {
    return focal_rel > 0.0 || principal_px > 0.0 || distortion_rel > 0.0 || rig_rot_deg > 0.0 || rig_trans_m > 0.0 || stereo_rot_deg > 0.0 ||
           stereo_trans_m > 0.0;
  }
};

/// IMU errors beyond white noise and bias random walk (0: none). Drawn from the seed and recorded.
struct ImuErrorOptions {
  double gyro_scale = 0.0, accel_scale = 0.0;                  ///< 1-sigma scale-factor error per axis
  double gyro_misalignment_deg = 0.0, accel_misalignment_deg = 0.0;  ///< 1-sigma of each off-diagonal term
  double time_offset_s = 0.0;            ///< the IMU sample stamped t measures the motion at t + offset
  double gyro_instability_rad_s = 0.0;   ///< std of a first-order Gauss-Markov bias component
  double accel_instability_m_s2 = 0.0;
  double instability_tau_s = 1.0;        ///< its correlation time
};

/// Auto-exposure: each camera's gain follows its own metering of the scene towards a target mean.
/// The metering is the mean of a coarse grid of the sharp image (one ray per 16 x 16 tile, clipped at
/// 255 DN as the sensor would be) at the frame before. The controller keeps a continuous exposure,
/// corrected by `rate` of the log error every `update_frames` frames; the sensor applies it rounded
/// to a whole number of `step_rel` steps (an exposure time of whole row times: on EuRoC's MT9V034,
/// one row of about 32 us is 1.6% of a 2 ms exposure), on a grid offset per camera by the seed.
/// Near a rounding midpoint the brightness jitter makes it step one row and back: the real V1_01
/// frames show steps of 1.4-1.9% of the mid-tones, 3 frames apart (docs/simulator.md).
struct AutoExposureOptions {
  bool enabled = false;
  double target_dn[2] = {128.0, 128.0};  ///< metered mean each camera settles at
  double rate = 0.3;                     ///< fraction of the log error corrected per update
  double min_gain = 0.1, max_gain = 10.0;
  int update_frames = 1;                 ///< the controller acts on every N-th frame
  double step_rel = 0.0;                 ///< applied exposure quantized in relative steps (0: continuous)
};

/// Frame-to-frame jitter of the brightness: the room's light (shared by both cameras) and each
/// camera's own response, relative, drawn per frame from the seed; and the flicker of the vehicle's
/// body where each camera sees it (its radiance alone, drawn per frame and camera: the part of the
/// body one camera sees may lie in the rotors' shadows and the other's not). All reach the metering.
struct BrightnessJitter {
  double light_rel = 0.0;
  double camera_rel[2] = {0.0, 0.0};  ///< cam0, cam1
  double body_rel[2] = {0.0, 0.0};    ///< the vehicle body's radiance, as cam0 and cam1 see it
  bool any() const { return light_rel > 0.0 || camera_rel[0] > 0.0 || camera_rel[1] > 0.0 || body_rel[0] > 0.0 || body_rel[1] > 0.0; }
};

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
  SceneMaterials materials;        ///< large plain surfaces and light sources (off by default)
  SceneGenerationOptions layout;   ///< the room and how densely boxes and pillars fill it
  /// The room encloses the whole input trajectory rather than the simulated window alone, so that a
  /// render of a sequence's first seconds stands in the room that a render of all of it does (with a
  /// window, a MAV at rest gets a room of min_extent_m around it, whatever the sequence).
  bool room_encloses_trajectory = false;
  PhotometricOptions photometric;
  /// Per camera, where its vignetting is centred, px from its principal point (CameraRenderer); zero
  /// in the presets easy to hard.
  double vignetting_centre_px[2][2] = {{0.0, 0.0}, {0.0, 0.0}};
  bool vignetting_displaced() const {
    return vignetting_centre_px[0][0] != 0.0 || vignetting_centre_px[0][1] != 0.0 || vignetting_centre_px[1][0] != 0.0 || vignetting_centre_px[1][1] != 0.0;
  }
  AutoExposureOptions auto_exposure;
  BrightnessJitter jitter;
  CalibrationErrorOptions calibration_error;
  ImuErrorOptions imu_errors;
  VehicleBody vehicle_body;        ///< the vehicle's own body in view (off by default)
};
/// "easy", "medium", "hard" or "euroc"; throws std::invalid_argument otherwise.
Preset preset(const std::string& name);

struct SimulationOptions {
  double start_s = 0.0;    ///< from the first pose of the input trajectory
  double seconds = 0.0;    ///< 0: to the end of the input
  std::uint64_t seed = 1;
  Preset preset;
  int64_t knot_spacing_ns = 50'000'000;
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
  /// Rebuild from a folder written by write(): mav0/sim/ and the cameras' sensor.yaml. A record of version 2, 3 or 4 (euroc,
  /// before the changes of 2026-12-17) rebuilds the same truth, but its plain surfaces (and a version 2's edges) re-render
  /// differently from its images.
  static Simulation load(const std::filesystem::path& dataset_root);
  /// The format_version of a folder's record (0: no mav0/sim/scene.yaml); IoError if unreadable.
  static int record_format_version(const std::filesystem::path& dataset_root);
  /// The format_version write() gives a record with (true) or without (false) the euroc preset's keys.
  static int current_format_version(bool euroc_keys);

  const SplineTrajectory& motion() const { return *motion_; }
  const Scene& scene() const { return *scene_; }
  /// The calibration written to sensor.yaml: what a VIO is given.
  const CameraCalibration& camera(int c) const { return cams_[c]; }
  /// The rig that renders the images: camera(c) plus the preset's calibration error. The truth API
  /// (T_w_c, point_at, project) answers for this rig.
  const CameraCalibration& true_camera(int c) const { return rig_[c]; }
  /// The IMU's true sensor matrices (measured = M * true + bias + noise) and time offset.
  const Mat3& gyro_matrix() const { return gyro_matrix_; }
  const Mat3& accel_matrix() const { return accel_matrix_; }
  int64_t imu_time_offset_ns() const { return imu_offset_ns_; }
  const ImuCalibration& imu_calibration() const { return imu_; }
  const Preset& preset() const { return preset_; }
  std::uint64_t seed() const { return seed_; }
  int64_t start_ns() const { return t0_; }
  int64_t end_ns() const { return t1_; }
  const std::vector<int64_t>& frame_times() const { return frame_times_; }
  const std::vector<int64_t>& imu_times() const { return imu_times_; }

  SE3 T_w_b(int64_t t_ns) const;
  SE3 T_w_c(int cam, int64_t t_ns) const;
  /// The slow exposure-gain changes at t_ns (1: nominal), shared by both cameras.
  double gain(int64_t t_ns) const;
  /// The brightness jitter of camera cam at image `frame` (1: none).
  double jitter(int cam, std::size_t frame) const;
  /// The gain image `frame` of camera cam is rendered at: gain() times jitter() times the auto-exposure's.
  double exposure_gain(int cam, std::size_t frame) const;
  /// The factor on the vehicle body's radiance in image `frame` of camera cam (1: no flicker).
  double body_flicker(int cam, std::size_t frame) const;
  /// The auto-exposure's gain of camera cam per frame (computed once). Only with the preset's auto-exposure on.
  const std::vector<double>& auto_exposure(int cam) const;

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
  void draw_errors();
  void build_true_rig();
  void read_sensor_files(const std::filesystem::path& mav0, bool imu_already_scaled);
  /// version: the record's format_version, already checked by load().
  static Simulation load_record(const YAML::Node& record, int version, const std::filesystem::path& file, const std::filesystem::path& mav0);
  const CameraRenderer& renderer(int cam) const;
  /// Where the ray along d_c (camera cam's frame) meets the vehicle's body, placed by the written
  /// calibration (VehicleBody); t in units of |d_c|.
  std::optional<VehicleBody::Hit> body_hit(int cam, const Vec3& d_c) const;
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
  // Calibration error draws (unit-free: multiplied by the preset's sigmas when drawn), and the rig they give.
  Vec2 focal_scale_[2] = {Vec2::Ones(), Vec2::Ones()};
  Vec2 principal_offset_[2] = {Vec2::Zero(), Vec2::Zero()};
  Vec4 distortion_scale_[2] = {Vec4::Ones(), Vec4::Ones()};
  Vec3 rig_rot_ = Vec3::Zero(), rig_trans_ = Vec3::Zero(), stereo_rot_ = Vec3::Zero(), stereo_trans_ = Vec3::Zero();
  CameraCalibration rig_[2];
  Mat3 gyro_matrix_ = Mat3::Identity(), accel_matrix_ = Mat3::Identity();
  int64_t imu_offset_ns_ = 0;
  mutable std::vector<double> ae_[2];  ///< auto-exposure gain per frame, computed once when needed
  std::vector<int64_t> frame_times_, imu_times_;
  mutable std::shared_ptr<const TextureBank> bank_;
  mutable std::shared_ptr<const CameraRenderer> renderers_[2];
};

}  // namespace sulvio::sim
