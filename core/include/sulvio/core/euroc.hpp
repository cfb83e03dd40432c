// EuRoC ASL dataset reader. Reads the real layout unchanged:
//   <root>/mav0/cam0|cam1/{data.csv, data/<t_ns>.png, sensor.yaml}
//   <root>/mav0/imu0/{data.csv, sensor.yaml}
//   <root>/mav0/state_groundtruth_estimate0/data.csv   (optional)
// <root> may also be the mav0 folder itself.
//
// Images are not decoded here (core has no image library): the reader checks that each listed image
// exists and hands out stereo frames as paths, in time order; frontend's StereoImageStream decodes
// them one at a time when asked (sulvio/frontend/image_stream.hpp).
// Bad input is an IoError naming the file and line; soft problems (unmatched stereo frames, IMU gaps,
// dropped frames when allowed) are collected as warnings for the caller to print.
#pragma once

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "sulvio/core/calibration.hpp"
#include "sulvio/core/sensors.hpp"

namespace sulvio {

struct EurocOptions {
  /// A row of cam*/data.csv whose image file is absent is an error; with true it is dropped with a
  /// warning instead (Kimera's 95-frame V1_01 excerpt lists 4 cam1 rows without images).
  bool allow_missing_images = false;
  /// A row of cam*/data.csv or imu0/data.csv whose stamp is not after the previous row's (a duplicate,
  /// or out of order) is an error; with true it is dropped with a warning naming both lines.
  bool drop_unsorted_rows = false;
  /// Warn about IMU gaps longer than this many nominal periods.
  double imu_gap_periods = 3.0;
  /// cam0 and cam1 stamps closer than this are one stereo pair (EuRoC's are identical).
  int64_t stereo_tolerance_ns = 1'000'000;
  /// Require state_groundtruth_estimate0/data.csv.
  bool require_groundtruth = false;
};

/// A soft problem in the input, with where it was found.
struct DatasetWarning {
  std::filesystem::path file;
  std::size_t line = 0;  ///< 0: the whole file
  std::string message;
  std::string str() const;
};

struct ImageRecord {
  int64_t t_ns = 0;
  std::filesystem::path path;
  std::size_t csv_line = 0;  ///< line in data.csv, for error messages downstream
};

struct StereoFrame {
  int64_t t_ns = 0;  ///< cam0 stamp
  ImageRecord cam0;
  ImageRecord cam1;
};

class EurocDataset {
 public:
  /// Open and validate a dataset. Throws IoError on any hard error.
  static EurocDataset open(const std::filesystem::path& root, const EurocOptions& options = {});

  const std::filesystem::path& mav0() const { return mav0_; }
  const CameraCalibration& cam0() const { return cams_[0]; }
  const CameraCalibration& cam1() const { return cams_[1]; }
  const ImuCalibration& imu_calibration() const { return imu_calib_; }

  /// Stereo pairs in time order.
  const std::vector<StereoFrame>& stereo_frames() const { return frames_; }
  /// Images of one camera without a partner in the other (also reported as warnings).
  const std::vector<ImageRecord>& unmatched_cam0() const { return unmatched_[0]; }
  const std::vector<ImageRecord>& unmatched_cam1() const { return unmatched_[1]; }

  const std::vector<ImuSample>& imu() const { return imu_; }
  /// The IMU samples that cover [t0_ns, t1_ns]: from the last at or before t0 to the first at or after
  /// t1 (fewer where the stream does not reach that far), what ImuPreintegration::integrate_window
  /// needs to interpolate both ends. Binary search.
  std::vector<ImuSample> imu_between(int64_t t0_ns, int64_t t1_ns) const;
  /// Number of IMU gaps longer than options.imu_gap_periods nominal periods.
  std::size_t imu_gap_count() const { return imu_gaps_; }

  bool has_groundtruth() const { return !groundtruth_.empty(); }
  const std::vector<GroundTruthState>& groundtruth() const { return groundtruth_; }

  const std::vector<DatasetWarning>& warnings() const { return warnings_; }

 private:
  std::filesystem::path mav0_;
  CameraCalibration cams_[2];
  ImuCalibration imu_calib_;
  std::vector<StereoFrame> frames_;
  std::vector<ImageRecord> unmatched_[2];
  std::vector<ImuSample> imu_;
  std::size_t imu_gaps_ = 0;
  std::vector<GroundTruthState> groundtruth_;
  std::vector<DatasetWarning> warnings_;
};

/// Read an EuRoC imu0/data.csv (t_ns, w_xyz, a_xyz). Timestamps must strictly increase; with
/// `dropped` given, a row that does not is left out and reported there instead.
std::vector<ImuSample> read_euroc_imu(const std::filesystem::path& csv, std::vector<DatasetWarning>* dropped = nullptr);

}  // namespace sulvio
