// Initialization from stereo and IMU: the first state (gravity direction, velocity, gyro bias) and
// the first keyframes.
//
// Rest: over the last window_s the accelerometer and gyro vary less than their thresholds and the
// image features move less than static_max_motion_px (median). Then the mean specific force is -g in
// the body frame: roll and pitch follow (yaw is free, taken as 0), b_g is the mean gyro, and the
// accelerometer bias along gravity is |f| - g (the other two components cannot be told from a tilt
// at rest); velocity zero.
//
// Moving: stereo visual odometry (points triangulated in the first keyframe's stereo pair and in
// every new one, poses by P3P RANSAC and refinement) gives keyframes T_vo_b with metric scale every
// align_keyframe_dt_s. Once they span window_s, the IMU is aligned with them (as VINS-Mono's
// visual-inertial alignment, Qin, Li, Shen, T-RO 2018, sec. V-B, here with stereo scale known):
//   gyro bias: min sum |Log(dR_ij(b_g)' R_i' R_j)|^2, linear in b_g through d dR / d b_g;
//   velocities and gravity (VO frame) from, for each consecutive pair,
//     p_j = p_i + v_i dt + g dt^2 / 2 + R_i dp_ij,   v_j = v_i + g dt + R_i dv_ij,
//   linear least squares, then |g| fixed to the configured gravity and its direction refined on the
//   sphere (two tangent parameters). The result is accepted if |g| before fixing is within
//   align_gravity_tolerance and the position residual within align_max_residual_m; otherwise the
//   oldest keyframe is dropped and the alignment retried with the next one. The world frame is the VO
//   frame rotated so that gravity points along -z.
#pragma once

#include <deque>
#include <memory>
#include <string>
#include <unordered_map>
#include <vector>

#include "sulvio/estimator/imu_buffer.hpp"
#include "sulvio/estimator/options.hpp"
#include "sulvio/estimator/types.hpp"
#include "sulvio/learning/learner.hpp"

namespace sulvio::estimator {

/// The rotation R_w_b that takes the mean specific force at rest (body frame) to +z, with the
/// smallest rotation (no yaw added).
SO3 gravity_aligned_rotation(const Vec3& accel_mean_b);

struct AlignmentResult {
  bool ok = false;
  std::string why;              ///< why it was refused
  Vec3 b_g = Vec3::Zero();
  Vec3 g_vo = Vec3::Zero();     ///< gravity in the VO frame, |g| = gravity_m_s2
  std::vector<Vec3> v_vo;       ///< velocity of each keyframe, VO frame
  double gravity_norm = 0.0;    ///< |g| of the unconstrained solution
  double residual_m = 0.0;      ///< RMS position residual after fixing |g|
};

/// Visual-inertial alignment of keyframes with poses T_vo_b (body in the VO frame, metric) at stamps
/// t_ns, using the IMU between them. Contract: the IMU covers [t_ns.front(), t_ns.back()].
AlignmentResult align_visual_inertial(const std::vector<int64_t>& t_ns, const std::vector<SE3>& T_vo_b, const ImuBuffer& imu,
                                      const ImuNoise& noise, const InitOptions& options, double gravity_m_s2);

class Initializer {
 public:
  struct Keyframe {
    NavState state;
    std::vector<FeatureObservation> features;
  };
  struct Result {
    bool ready = false;
    bool at_rest = false;
    std::vector<Keyframe> keyframes;  ///< the first keyframes, world frame, oldest first
    std::string message;              ///< what was estimated (ready), or why an attempt failed
  };

  Initializer(const EstimatorOptions& options, std::shared_ptr<const learning::Rig> rig, const ImuNoise& noise);

  /// Feed every frame (after the frontend). The IMU must cover the frame's stamp.
  Result add_frame(int64_t t_ns, const std::vector<FeatureObservation>& features, const ImuBuffer& imu);
  void reset();
  /// Best gyro bias known so far (for the frontend's rotation prediction before initialization).
  const Vec3& gyro_bias() const { return gyro_bias_; }

 private:
  struct Frame {
    int64_t t_ns;
    std::vector<FeatureObservation> features;
  };
  struct VoKeyframe {
    int64_t t_ns;
    SE3 T_vo_b;
    std::vector<FeatureObservation> features;
  };
  bool try_static(int64_t t_ns, const std::vector<FeatureObservation>& features, const ImuBuffer& imu, Result* r);
  bool try_moving(int64_t t_ns, const std::vector<FeatureObservation>& features, const ImuBuffer& imu, Result* r);
  void add_vo_points(const VoKeyframe& k);

  EstimatorOptions o_;
  std::shared_ptr<const learning::Rig> rig_;
  ImuNoise noise_;
  Vec3 gyro_bias_ = Vec3::Zero();
  std::deque<Frame> frames_;
  std::vector<VoKeyframe> vo_;
  std::unordered_map<std::uint64_t, Vec3> vo_points_;
};

}  // namespace sulvio::estimator
