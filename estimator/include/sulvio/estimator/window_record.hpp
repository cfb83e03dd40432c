// A recorded window: one bundle-adjustment problem of the sliding window, saved as it was handed to
// the solver (variables at the linearization point, factors with their measurements, square-root
// informations and losses, the marginal prior), so that solvers can be compared on the VIO's real
// problems outside the VIO (`sulvio run --record-windows`, `sulvio bench-solver --window`).
//
// The format is text, one record per line, every number in shortest round-trip form, so that a file
// read back rebuilds the same problem: the values bit for bit, every factor's residual and Jacobians
// to rounding (1e-12 relative; the IMU factors are re-integrated from their recorded samples, a
// camera pose is inverted twice). docs/estimator.md, "Recorded windows",
// describes every line; the first is "sulvio-window <version>".
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <string_view>

#include "sulvio/solver/problem.hpp"
#include "sulvio/solver/values.hpp"

namespace sulvio::estimator {

inline constexpr int kWindowRecordVersion = 1;

/// Where a recorded window came from (informative; solvers do not need it).
struct WindowRecordInfo {
  std::uint64_t keyframe_seq = 0;  ///< the newest keyframe's sequence number
  int64_t t_ns = 0;                ///< its stamp
  int keyframes = 0;               ///< keyframes in the window
  int max_iterations = 0;          ///< the estimator's LM iteration limit for this solve
  double function_tolerance = 0.0;
  std::string source;              ///< e.g. the dataset folder
};

struct RecordedWindow {
  WindowRecordInfo info;
  solver::Values values;
  solver::Problem problem;
  int landmarks = 0;      ///< eliminated variables
  int observations = 0;   ///< reprojection factors
};

/// The text of a window. Live variables are renumbered 0..n-1 in id order (removed ids are skipped);
/// only active factors are written. Throws std::invalid_argument for a factor, loss or camera type
/// this format has no record for (it names the type).
std::string window_record_text(const WindowRecordInfo& info, const solver::Problem& problem, const solver::Values& values);

/// Parse a window; every error is an IoError naming `name` and the line. Everything that would be a
/// contract violation of the factors or the solver (a zero quaternion, a variable of the wrong kind
/// for its factor, a non-finite number, a sqrt-information of the wrong size) is refused here.
RecordedWindow parse_window_record(std::string_view text, const std::filesystem::path& name);
RecordedWindow read_window_record(const std::filesystem::path& file);

}  // namespace sulvio::estimator
