// Reader for "Bundle Adjustment in the Large" problems (Agarwal, Snavely, Seitz, Szeliski, ECCV 2010).
//
// Text format: "<num_cameras> <num_points> <num_observations>", then one line "cam point x y" per
// observation (exactly 4 fields), then 9 parameters per camera (Rodrigues r[3], t[3], f, k1, k2) and
// 3 per point, one number per line in the official files (any whitespace layout is accepted there). Camera model (Snavely):
//   P = R(r) X + t,  p = -P.xy / P.z,  uv = f (1 + k1 |p|^2 + k2 |p|^4) p.
#pragma once

#include <filesystem>
#include <vector>

#include <Eigen/Core>

namespace sulvio {

struct BalObservation {
  int camera = 0;
  int point = 0;
  Eigen::Vector2d uv = Eigen::Vector2d::Zero();  ///< pixels, origin at the image centre
};

struct BalProblem {
  int num_cameras = 0;
  int num_points = 0;
  std::vector<BalObservation> observations;
  std::vector<double> cameras;  ///< 9 per camera
  std::vector<double> points;   ///< 3 per point

  double* camera(int i) { return cameras.data() + 9 * i; }
  double* point(int i) { return points.data() + 3 * i; }
};

/// Read a BAL file. A truncated file, a malformed number, NaN/inf or an out-of-range index throws
/// IoError naming the line.
BalProblem read_bal(const std::filesystem::path& path);

}  // namespace sulvio
