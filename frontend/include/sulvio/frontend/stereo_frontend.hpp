// The image layer of the VIO: Shi-Tomasi corners with grid bucketing, pyramidal KLT tracking with a
// forward-backward check (optionally predicted by the gyro rotation), then an affine-photometric
// alignment of each track with its reference patch against drift (src/patch_refiner.hpp; a failed
// alignment drops the track: typically a corner made by an occlusion), left-to-right stereo KLT
// seeded from the rig geometry (cam1 gain-compensated) with epipolar, depth and right-to-left
// checks, RANSAC (2-point with a gyro rotation, or 5-point essential), persistent ids, and
// per-observation quality signals for the uncertainty learners. It sees images and the calibration
// only; OpenCV stays inside. Measurements: docs/frontend.md.
//
// References: Shi, Tomasi, "Good features to track", CVPR 1994; Bouguet, "Pyramidal implementation
// of the Lucas Kanade feature tracker", Intel 2000 (OpenCV's calcOpticalFlowPyrLK); Kneip, Chli,
// Siegwart, "Robust real-time visual odometry with a single camera and an IMU", BMVC 2011 (2-point
// RANSAC given the rotation); Nister, "An efficient solution to the five-point relative pose
// problem", PAMI 2004 (OpenCV's findEssentialMat).
#pragma once

#include <array>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <limits>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "sulvio/core/calibration.hpp"
#include "sulvio/core/image.hpp"
#include "sulvio/core/quality.hpp"

namespace sulvio {

/// One feature in one stereo frame.
struct FeatureObservation {
  std::uint64_t id = 0;        ///< persistent over the track
  Vec2 px0 = Vec2::Zero();     ///< cam0 pixel (distorted, pixel centres at integers)
  Vec2 xy0 = Vec2::Zero();     ///< cam0 undistorted normalized coordinates (z = 1)
  bool stereo = false;         ///< matched in cam1
  Vec2 px1 = Vec2::Zero();     ///< cam1 pixel, when stereo
  Vec2 xy1 = Vec2::Zero();     ///< cam1 undistorted normalized coordinates, when stereo
  int age = 0;                 ///< frames since detection
  QualitySignals quality;
};

struct FrontendTimings {
  double pyramid_ms = 0, temporal_ms = 0, ransac_ms = 0, detect_ms = 0, stereo_ms = 0, signals_ms = 0, total_ms = 0;
};

/// The check that refused a feature's stereo match (FrameRecord::stereo_failures).
enum class StereoCheck { kKltLost, kRightToLeft, kEpipolar, kDepth };

/// One feature of the frame whose stereo match failed: where cam1's KLT ended and why it was refused.
struct StereoFailure {
  std::uint64_t id = 0;
  bool is_new = false;   ///< detected in this frame (its cam1 guess from the default depth), else tracked
  StereoCheck check = StereoCheck::kKltLost;
  Vec2 px0 = Vec2::Zero();
  Vec2 px1 = Vec2::Zero();  ///< where cam1's KLT ended (meaningless when lost)
  double epipolar_px = std::numeric_limits<double>::quiet_NaN();  ///< distance to the epipolar line, px in cam1; NaN when the check was not reached
};

struct FrameRecord {
  int64_t t_ns = 0;
  std::vector<FeatureObservation> features;
  std::size_t tracked = 0;         ///< features carried over from the previous frame
  std::size_t detected = 0;        ///< new features
  std::size_t rejected_fb = 0;     ///< lost to the forward-backward check or KLT failure
  std::size_t rejected_ransac = 0;
  std::size_t rejected_refinement = 0;  ///< alignment with the reference patch failed
  /// The brightness ratio to the previous frame that the temporal KLT compensated (1: none).
  double temporal_gain = 1.0;
  std::size_t stereo_matches = 0;
  /// Stereo failures by check: KLT lost or outside cam1, right-to-left check, epipolar distance,
  /// depth out of range.
  std::size_t stereo_lost = 0, stereo_lr = 0, stereo_epipolar = 0, stereo_depth = 0;
  std::vector<StereoFailure> stereo_failures;  ///< one per failure counted above
  FrontendTimings timings;
};

enum class RansacModel { kAuto, kTwoPointGyro, kEssential5pt, kNone };

struct FrontendOptions {
  // Preprocessing.
  enum class Equalization { kNone, kHistogram, kClahe } equalization = Equalization::kNone;
  double clahe_clip = 3.0;
  // Detection.
  int target_features = 200;
  double min_distance_px = 15.0;
  int grid_cols = 8, grid_rows = 6;
  double quality_level = 0.001;    ///< GFTT: corners weaker than this fraction of the strongest in a cell are dropped
  double min_detector_score = 2.0; ///< absolute floor on the min eigenvalue (mean over the window, DN^2/px^2)
  /// A candidate whose smaller eigenvalue (the score) is below this fraction of the larger one (the
  /// same 7x7 structure tensor) is a straight edge with faint texture along it, not a corner: dropped.
  /// Such a point slides along its edge and the reference alignment drops it within 1-3 frames
  /// (docs/frontend.md, detection). 0: off.
  double min_corner_ratio = 0.05;
  int border_px = 8;
  /// Detect this many times the corners a cell needs; the stereo stage keeps matched ones first.
  int detection_candidates = 2;
  // KLT.
  int klt_window = 11;
  int pyramid_levels = 2;          ///< levels above the base (OpenCV maxLevel); 2 measured as accurate as 3 and 15% faster
  int klt_iterations = 10;          ///< temporal KLT (the patch alignment then refines)
  double klt_epsilon = 0.01;
  int stereo_klt_window = 11;
  int stereo_klt_iterations = 20;   ///< stereo KLT
  double stereo_klt_epsilon = 0.003;
  double max_fb_error_px = 0.5;
  /// Compensate an exposure change between frames before the temporal KLT: when the median brightness
  /// ratio of the tracks' patches (those that passed the KLT checks, at least 20) differs from 1 by
  /// temporal_gain_min_change or more and by more than the patches' median absolute deviation (both
  /// in log), the previous image is scaled by it and KLT runs again (EuRoC's steps are 1.4-1.9%; the
  /// light's drift and the frames' jitter stay below 0.2% per frame).
  bool temporal_gain_compensation = true;
  double temporal_gain_min_change = 0.008;
  /// Align tracked features with their reference patch (affine, gain and bias; patch_refiner.hpp),
  /// re-anchored every reference_max_age frames or when an alignment fails or is implausible.
  bool reference_refinement = true;
  int reference_max_age = 1000;
  double refinement_max_shift_px = 0.5;
  double refinement_max_rms_dn = 10.0;  ///< re-anchor when the aligned patch differs more than this
  int refinement_radius_px = 5;         ///< patch (2r+1)^2
  bool drop_on_refinement_failure = true;  ///< drop (true) or re-anchor (false) a track whose alignment fails
  // Stereo.
  double stereo_max_epipolar_px = 1.5;
  double stereo_min_depth_m = 0.1, stereo_max_depth_m = 100.0;
  double stereo_default_depth_m = 3.0;  ///< seeds the right KLT of a feature without a disparity guess
  /// A tracked feature without a stereo match in the last frame (lost, or never matched) seeds the
  /// right KLT with the median disparity of the stereo-matched tracks within this radius (0: always the default depth), when there are at
  /// least stereo_guess_min_neighbours of them.
  double stereo_guess_radius_px = 60.0;
  int stereo_guess_min_neighbours = 3;
  double stereo_max_lr_error_px = 0.7;  ///< right-to-left check
  /// Match cam1's brightness to cam0's (mean and standard deviation) before the stereo KLT: EuRoC's
  /// two cameras expose independently, and brightness constancy is KLT's assumption.
  bool stereo_gain_compensation = true;
  /// Match the stereo pair on high-passed images: each pyramid level minus its mean over a box of
  /// this side (px of that level, odd), so that a brightness ratio between the cameras that varies
  /// across the image (their vignettes, which the global gain above cannot match) does not bias
  /// cam1's KLT. 0: the images as they are. At 31 the real V1_01 span (the realism table's 73 frames)
  /// has 181.1 stereo matches per frame instead of 139.2, and the simulated easy frames, whose cameras differ by no
  /// such ratio, about as many as without it (docs/frontend.md, step 7).
  int stereo_highpass_px = 31;
  // RANSAC.
  RansacModel ransac = RansacModel::kAuto;  ///< auto: 2-point with a gyro rotation, else 5-point
  double ransac_threshold_px = 1.0;
  double ransac_confidence = 0.999;
  int ransac_max_iterations = 200;
  std::uint64_t ransac_seed = 7;

  bool is_valid(std::string* why) const;
};

/// Set the number of threads OpenCV may use (1 for the single-threaded figures).
void set_frontend_threads(int threads);

class StereoFrontend {
 public:
  /// cam0 and cam1 of the rig (T_b_c of each gives the stereo extrinsic). Throws
  /// std::invalid_argument if !options.is_valid().
  StereoFrontend(const CameraCalibration& cam0, const CameraCalibration& cam1, const FrontendOptions& options = {});
  ~StereoFrontend();
  StereoFrontend(StereoFrontend&&) noexcept;
  StereoFrontend& operator=(StereoFrontend&&) noexcept;

  /// Process one stereo pair. R_c0prev_c0cur, if given, is the rotation of cam0 from the previous
  /// frame to this one (from the gyro; maps cur-frame directions into the prev frame): it predicts
  /// feature positions and drives 2-point RANSAC. The images must have the calibration's size.
  FrameRecord process(int64_t t_ns, const GrayImage& cam0, const GrayImage& cam1, const std::optional<Mat3>& R_c0prev_c0cur = std::nullopt);

  /// Forget the previous frame (after a gap): the next frame detects afresh; ids keep increasing.
  void reset();

  /// Write a colour image of the last frame: tracks (previous -> current position, colour by age),
  /// stereo matches (cam1 beside cam0), detections, and in red the matches the epipolar or depth
  /// check refused. Throws IoError if it cannot be written.
  void write_debug_image(const std::filesystem::path& png) const;

  const FrontendOptions& options() const { return opt_; }

 private:
  struct State;
  FrontendOptions opt_;
  std::unique_ptr<State> state_;
};

}  // namespace sulvio
