// cam1's brightness over cam0's at the same scene point, across the image: what `sulvio track`
// reports as stereo_brightness_ratio and the realism table compares (docs/simulator.md, the cameras'
// vignetting centres).
#pragma once

#include <Eigen/Cholesky>
#include <cmath>
#include <cstddef>

#include "sulvio/core/image.hpp"
#include "sulvio/core/so3.hpp"

namespace sulvio::tools {

/// At each stereo match, the log ratio of the 7 x 7 patch means (cam1 around its match, cam0 around
/// the feature; none with a pixel at 245 DN or more, or a mean below 30 DN), fitted as
/// a + b_x u + b_y v with u, v the feature's offset from the image centre over the image's width.
/// Two cameras whose vignetting is centred alike give b_x, b_y near 0; a lens or sensor off-centre
/// in one camera tilts the ratio.
struct StereoBrightnessRatio {
  static constexpr int kHalf = 3;
  static constexpr std::size_t kMinCount = 30;
  std::size_t count = 0;  ///< matches used (a feature seen in many frames counts in each)

  static bool patch_mean(const GrayImage& im, double x, double y, double* m) {
    const long xi = std::lround(x), yi = std::lround(y);
    if (xi < kHalf || yi < kHalf || xi + kHalf >= im.width || yi + kHalf >= im.height) return false;
    double s = 0;
    for (long dy = -kHalf; dy <= kHalf; ++dy)
      for (long dx = -kHalf; dx <= kHalf; ++dx) {
        const int p = im.at(static_cast<int>(xi + dx), static_cast<int>(yi + dy));
        if (p >= 245) return false;
        s += p;
      }
    *m = s / ((2 * kHalf + 1) * (2 * kHalf + 1));
    return *m >= 30.0;
  }
  void add(const GrayImage& im0, const GrayImage& im1, const Vec2& px0, const Vec2& px1) {
    double m0, m1;
    if (im0.width <= 0 || !patch_mean(im0, px0.x(), px0.y(), &m0) || !patch_mean(im1, px1.x(), px1.y(), &m1)) return;
    const double u = (px0.x() - 0.5 * im0.width) / im0.width, v = (px0.y() - 0.5 * im0.height) / im0.width;
    Eigen::Vector3d row(1.0, u, v);
    A_ += row * row.transpose();
    b_ += row * std::log(m1 / m0);
    ++count;
  }
  /// The slopes (b_x, b_y); false with fewer than kMinCount matches.
  bool fit(double* slope_x, double* slope_y) const {
    if (count < kMinCount) return false;
    const Eigen::Vector3d c = A_.ldlt().solve(b_);
    *slope_x = c(1), *slope_y = c(2);
    return std::isfinite(c(1)) && std::isfinite(c(2));
  }

 private:
  Eigen::Matrix3d A_ = Eigen::Matrix3d::Zero();
  Eigen::Vector3d b_ = Eigen::Vector3d::Zero();
};

}  // namespace sulvio::tools
