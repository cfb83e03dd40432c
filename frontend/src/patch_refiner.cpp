#include "patch_refiner.hpp"

#include <cmath>

namespace sulvio::detail {

bool PatchTemplate::build(const ImageView& image, float x, float y, int radius) {
  r_ = radius;
  const int n = 2 * r_ + 1;
  if (!image.inside(x - static_cast<float>(r_ + 1), y - static_cast<float>(r_ + 1), 0.0f) ||
      !image.inside(x + static_cast<float>(r_ + 1), y + static_cast<float>(r_ + 1), 0.0f))
    return false;
  // Samples on a grid one pixel wider than the patch, for central-difference gradients.
  const int m = n + 2;
  std::vector<float> g(static_cast<std::size_t>(m * m));
  for (int v = 0; v < m; ++v)
    for (int u = 0; u < m; ++u)
      g[static_cast<std::size_t>(v * m + u)] = image.sample(x + static_cast<float>(u - r_ - 1), y + static_cast<float>(v - r_ - 1));
  T_.resize(static_cast<std::size_t>(n * n));
  J_.resize(static_cast<std::size_t>(n * n));
  Mat8 H = Mat8::Zero();
  for (int v = 0; v < n; ++v)
    for (int u = 0; u < n; ++u) {
      const int gu = u + 1, gv = v + 1;
      const float t = g[static_cast<std::size_t>(gv * m + gu)];
      const float gx = 0.5f * (g[static_cast<std::size_t>(gv * m + gu + 1)] - g[static_cast<std::size_t>(gv * m + gu - 1)]);
      const float gy = 0.5f * (g[static_cast<std::size_t>((gv + 1) * m + gu)] - g[static_cast<std::size_t>((gv - 1) * m + gu)]);
      const float dx = static_cast<float>(u - r_), dy = static_cast<float>(v - r_);
      Eigen::Matrix<float, kParams, 1> j;
      j << gx * dx, gx * dy, gy * dx, gy * dy, gx, gy, t, 1.0f;
      const std::size_t i = static_cast<std::size_t>(v * n + u);
      T_[i] = t;
      J_[i] = j;
      H.selfadjointView<Eigen::Lower>().rankUpdate(j.cast<double>());
    }
  H = H.selfadjointView<Eigen::Lower>();
  H_.compute(H);
  // A flat patch (or an edge) leaves the translation unobservable.
  const Eigen::Matrix2d Ht = H.block<2, 2>(4, 4) / static_cast<double>(n * n);
  const double lmin = 0.5 * (Ht.trace() - std::sqrt(std::pow(Ht(0, 0) - Ht(1, 1), 2) + 4.0 * Ht(0, 1) * Ht(0, 1)));
  return H_.info() == Eigen::Success && lmin > 1.0;
}

PatchTemplate::Result PatchTemplate::align(const ImageView& image, const Eigen::Matrix2d& A0, const Eigen::Vector2d& t0, double alpha0,
                                           double beta0, int max_iterations, double min_step_px) const {
  Result res;
  res.A = A0;
  res.t = t0;
  res.alpha = alpha0;
  res.beta = beta0;
  const int n = 2 * r_ + 1;
  for (int it = 0; it < max_iterations; ++it) {
    Vec8 b = Vec8::Zero();
    double sse = 0.0;
    const float a00 = static_cast<float>(res.A(0, 0)), a01 = static_cast<float>(res.A(0, 1)), a10 = static_cast<float>(res.A(1, 0)),
                a11 = static_cast<float>(res.A(1, 1));
    const float tx = static_cast<float>(res.t.x()), ty = static_cast<float>(res.t.y());
    const float gain = static_cast<float>(1.0 + res.alpha), bias = static_cast<float>(res.beta);
    // The warped patch must stay inside the image: check its corners (the warp is affine).
    const float R = static_cast<float>(r_);
    for (const float cu : {-R, R})
      for (const float cv : {-R, R})
        if (!image.inside(a00 * cu + a01 * cv + tx, a10 * cu + a11 * cv + ty, 0.0f)) return res;
    Eigen::Matrix<float, kParams, 1> bf = Eigen::Matrix<float, kParams, 1>::Zero();
    for (int v = 0; v < n; ++v) {
      const float dy = static_cast<float>(v - r_);
      for (int u = 0; u < n; ++u) {
        const float dx = static_cast<float>(u - r_);
        const std::size_t i = static_cast<std::size_t>(v * n + u);
        const float e = image.sample(a00 * dx + a01 * dy + tx, a10 * dx + a11 * dy + ty) - gain * T_[i] - bias;
        bf += J_[i] * e;
        sse += static_cast<double>(e) * e;
      }
    }
    b = bf.cast<double>();
    const Vec8 d = H_.solve(b);
    res.alpha += d[6];
    res.beta += d[7];
    Eigen::Matrix2d D;
    D << 1.0 + d[0], d[1], d[2], 1.0 + d[3];
    const Eigen::Matrix2d Di = D.inverse();
    const Eigen::Vector2d step = res.A * Di * Eigen::Vector2d(d[4], d[5]);
    res.A = res.A * Di;
    res.t -= step;
    res.rms = std::sqrt(sse / static_cast<double>(n * n));
    res.iterations = it + 1;
    if (!res.A.allFinite() || !res.t.allFinite()) return res;
    if (step.norm() < min_step_px) {
      res.converged = true;
      break;
    }
  }
  res.ok = true;  // the caller judges a warp that ran out of iterations by its shift and residual
  return res;
}

}  // namespace sulvio::detail
