// Trajectory files: TUM ("t x y z qx qy qz qw", t in seconds) and EuRoC csv
// ("t_ns, p_xyz, q_wxyz[, v_xyz, b_w_xyz, b_a_xyz]"). Every read error names the file and the line.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include "sulvio/core/sensors.hpp"

namespace sulvio {

enum class TrajectoryFormat { kTum, kEurocCsv };

/// Detect the format from the first data line: commas mean EuRoC csv (nanosecond stamps), spaces
/// mean TUM (seconds). Throws IoError for an empty or unrecognisable file.
TrajectoryFormat detect_trajectory_format(const std::filesystem::path& path);

/// Read either format (detected). Timestamps must strictly increase; NaN/inf, non-unit quaternions
/// (|q| off by more than 1e-3) and short rows are errors.
/// source_lines, if given, receives the 1-based file line of every pose (for later error messages).
Trajectory read_trajectory(const std::filesystem::path& path, std::vector<std::size_t>* source_lines = nullptr);
Trajectory read_tum(const std::filesystem::path& path, std::vector<std::size_t>* source_lines = nullptr);
/// EuRoC-style csv with at least t_ns, p, q_wxyz (extra columns are ignored).
Trajectory read_euroc_poses(const std::filesystem::path& path, std::vector<std::size_t>* source_lines = nullptr);
/// Full EuRoC ground truth (17 columns: t, p, q_wxyz, v, b_w, b_a).
std::vector<GroundTruthState> read_euroc_groundtruth(const std::filesystem::path& path);

/// Write TUM with nanosecond-exact stamps ("%d.%09d") and 9 decimals; throws IoError on failure.
void write_tum(const std::filesystem::path& path, const Trajectory& traj);
/// The header line and one pose line of that format (for files written pose by pose).
inline constexpr const char* kTumHeader = "# timestamp[s] tx ty tz qx qy qz qw\n";
std::string tum_line(const StampedPose& pose);
/// Write EuRoC ground-truth csv with the official header.
void write_euroc_groundtruth(const std::filesystem::path& path, const std::vector<GroundTruthState>& states);

}  // namespace sulvio
