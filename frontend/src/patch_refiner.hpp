// Affine patch alignment against a track's reference patch, by the inverse compositional algorithm
// (Baker, Matthews, "Lucas-Kanade 20 years on: a unifying framework", IJCV 2004, sections 3.1-3.2),
// with a gain and bias in the brightness model (Bartoli, "Groupwise geometric and photometric direct
// image registration", PAMI 2008, in its simplest additive form).
//
// Frame-to-frame translational KLT lets errors of ~0.07 px per frame accumulate along a track; this
// aligns the current image with the patch of the frame where the track was anchored, so errors no
// longer accumulate between re-anchorings. The warp W(x) = A x + t maps template offsets x (pixels,
// about the anchor) into the current image; t is the feature's position.
//   residual    e(x) = I(W(x)) - (1 + alpha) T(x) - beta
//   Jacobian    J(x) = [gx x, gx y, gy x, gy y, gx, gy, T(x), 1]   (template gradients: fixed, so H = J'J
//               is computed once at anchoring)
//   update      d = H^-1 sum J' e; alpha += d6, beta += d7; W <- W o W(d)^-1:
//               A <- A (I + D)^-1, t <- t - A (I + D)^-1 d45.
#pragma once

#include <Eigen/Cholesky>
#include <Eigen/LU>
#include <Eigen/Core>
#include <cstdint>
#include <vector>

namespace sulvio::detail {

/// An 8-bit image view (row stride in bytes).
struct ImageView {
  const std::uint8_t* data = nullptr;
  int width = 0, height = 0;
  std::size_t stride = 0;
  /// Bilinear sample at (x, y), pixel centres at integers. Contract: 0 <= x < width-1, 0 <= y < height-1.
  float sample(float x, float y) const {
    const int xi = static_cast<int>(x), yi = static_cast<int>(y);
    const float ax = x - static_cast<float>(xi), ay = y - static_cast<float>(yi);
    const std::uint8_t* p = data + static_cast<std::size_t>(yi) * stride + static_cast<std::size_t>(xi);
    const float top = p[0] + ax * (p[1] - p[0]), bot = p[stride] + ax * (p[stride + 1] - p[stride]);
    return top + ay * (bot - top);
  }
  bool inside(float x, float y, float margin) const { return x >= margin && y >= margin && x < width - 1 - margin && y < height - 1 - margin; }
};

/// A template patch with its precomputed Jacobian and factored Hessian.
class PatchTemplate {
 public:
  static constexpr int kParams = 8;
  using Vec8 = Eigen::Matrix<double, kParams, 1>;
  using Mat8 = Eigen::Matrix<double, kParams, kParams>;

  /// Sample a (2r+1)^2 patch about (x, y). False if too close to the border or without texture.
  bool build(const ImageView& image, float x, float y, int radius);

  struct Result {
    Eigen::Matrix2d A = Eigen::Matrix2d::Identity();
    Eigen::Vector2d t = Eigen::Vector2d::Zero();
    double alpha = 0.0, beta = 0.0;
    double rms = 0.0;  ///< residual at the warp of the last iteration (before its update), DN
    int iterations = 0;
    bool ok = false;         ///< stayed inside the image and finite
    bool converged = false;  ///< the last step was below min_step_px (else max_iterations ran out)
  };
  /// Align to `image`, starting from the warp (A, t) and the photometric (alpha, beta).
  Result align(const ImageView& image, const Eigen::Matrix2d& A, const Eigen::Vector2d& t, double alpha, double beta, int max_iterations,
               double min_step_px) const;

 private:
  int r_ = 0;
  std::vector<float> T_;                       ///< template values, row-major
  std::vector<Eigen::Matrix<float, kParams, 1>> J_;  ///< per pixel
  Eigen::LDLT<Mat8> H_;
};

}  // namespace sulvio::detail
