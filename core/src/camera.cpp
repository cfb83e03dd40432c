#include "sulvio/core/camera.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include "sulvio/core/assert.hpp"

namespace sulvio {

std::string to_string(DistortionModel m) {
  switch (m) {
    case DistortionModel::kNone: return "none";
    case DistortionModel::kRadTan: return "radtan";
    case DistortionModel::kEquidistant: return "equidistant";
  }
  return "?";
}

namespace {

constexpr double kMinDepth = 1e-6;  // m; closer points are "behind" the camera
/// rad (14 degrees): how far past the image's farthest corner an equidistant camera still projects,
/// so that an estimate a little outside the image keeps its residual and its gradient.
constexpr double kFovMargin = 0.25;

/// First root of a radial-map derivative on a fine grid, or +inf if it stays positive.
template <typename Deriv>
double first_nonpositive(Deriv&& d, double upper, double step) {
  for (double r = step; r <= upper; r += step) {
    if (d(r) <= 0.0) return r - step;
  }
  return std::numeric_limits<double>::infinity();
}

}  // namespace

PinholeCamera::PinholeCamera(int width, int height, const Vec4& intrinsics, DistortionModel model, const Vec4& coeffs)
    : width_(width), height_(height), intrinsics_(intrinsics), model_(model), coeffs_(coeffs) {
  SULVIO_ASSERT(width > 0 && height > 0, "image size must be positive");
  SULVIO_ASSERT(intrinsics[0] > 0.0 && intrinsics[1] > 0.0, "focal lengths must be positive");
  SULVIO_ASSERT(intrinsics.allFinite() && coeffs.allFinite(), "camera parameters must be finite");
  const double k1 = coeffs[0], k2 = coeffs[1], k3 = coeffs[2], k4 = coeffs[3];
  switch (model_) {
    case DistortionModel::kNone:
      coeffs_.setZero();
      max_radius_ = std::numeric_limits<double>::infinity();
      break;
    case DistortionModel::kRadTan:
      // Radial map r (1 + k1 r^2 + k2 r^4) must be increasing for the model to be one-to-one.
      max_radius_ = first_nonpositive([&](double r) { const double r2 = r * r; return 1.0 + 3.0 * k1 * r2 + 5.0 * k2 * r2 * r2; },
                                      20.0, 1e-4);
      break;
    case DistortionModel::kEquidistant: {
      // th_d(th) increasing; angles past 90 degrees are valid (fisheye lenses see behind the image plane).
      const double th_mono = std::min(
          first_nonpositive([&](double t) {
            const double t2 = t * t;
            return 1.0 + t2 * (3.0 * k1 + t2 * (5.0 * k2 + t2 * (7.0 * k3 + t2 * 9.0 * k4)));
          }, M_PI, 1e-5),
          M_PI - 1e-3);
      // Cheirality: the lens sees no farther from its axis than its image does. The angle of the
      // farthest image corner (th_d(th) = its normalized radius, by bisection on the increasing part)
      // plus kFovMargin bounds what projects, so a camera with a field of view below 180 degrees sees
      // nothing behind its image plane, and one beyond 180 degrees (TUM-VI) keeps what it sees.
      auto th_d = [&](double t) {
        const double t2 = t * t;
        return t * (1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))));
      };
      double th_corner = th_mono;
      double rd_corner = 0.0;
      for (const double u : {-0.5, width - 0.5})
        for (const double v : {-0.5, height - 0.5})
          rd_corner = std::max(rd_corner, std::hypot((u - intrinsics[2]) / intrinsics[0], (v - intrinsics[3]) / intrinsics[1]));
      if (th_d(th_mono) > rd_corner) {
        double lo = 0.0, hi = th_mono;
        for (int it = 0; it < 60; ++it) (th_d(0.5 * (lo + hi)) < rd_corner ? lo : hi) = 0.5 * (lo + hi);
        th_corner = hi;
      }
      const double th_max = std::min(th_mono, th_corner + kFovMargin);
      max_theta_ = th_max;
      max_radius_ = th_max < M_PI / 2.0 ? std::tan(th_max) : std::numeric_limits<double>::infinity();
      break;
    }
  }
}

bool PinholeCamera::distort(const Vec2& x, Vec2* xd, Eigen::Matrix2d* d_xd_d_x) const {
  const double r2 = x.squaredNorm();
  if (!(r2 < max_radius_ * max_radius_)) return false;
  switch (model_) {
    case DistortionModel::kNone:
      *xd = x;
      if (d_xd_d_x) d_xd_d_x->setIdentity();
      return true;
    case DistortionModel::kRadTan: {
      const double k1 = coeffs_[0], k2 = coeffs_[1], p1 = coeffs_[2], p2 = coeffs_[3];
      const double a = x.x(), b = x.y();
      const double radial = 1.0 + r2 * (k1 + k2 * r2);
      *xd = Vec2(a * radial + 2.0 * p1 * a * b + p2 * (r2 + 2.0 * a * a),
                 b * radial + p1 * (r2 + 2.0 * b * b) + 2.0 * p2 * a * b);
      if (d_xd_d_x) {
        const double dr = 2.0 * (k1 + 2.0 * k2 * r2);  // d radial / d(a or b), divided by a or b
        (*d_xd_d_x)(0, 0) = radial + a * a * dr + 2.0 * p1 * b + 6.0 * p2 * a;
        (*d_xd_d_x)(0, 1) = a * b * dr + 2.0 * p1 * a + 2.0 * p2 * b;
        (*d_xd_d_x)(1, 0) = a * b * dr + 2.0 * p1 * a + 2.0 * p2 * b;
        (*d_xd_d_x)(1, 1) = radial + b * b * dr + 6.0 * p1 * b + 2.0 * p2 * a;
      }
      return true;
    }
    case DistortionModel::kEquidistant: {
      const double k1 = coeffs_[0], k2 = coeffs_[1], k3 = coeffs_[2], k4 = coeffs_[3];
      const double r = std::sqrt(r2);
      if (r < 1e-8) {
        // th_d / r = 1 + (k1 - 1/3) r^2 + O(r^4).
        *xd = x;
        if (d_xd_d_x) *d_xd_d_x = Eigen::Matrix2d::Identity() + 2.0 * (k1 - 1.0 / 3.0) * x * x.transpose();
        return true;
      }
      const double th = std::atan(r);
      const double t2 = th * th;
      const double poly = 1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)));
      const double th_d = th * poly;
      const double s = th_d / r;
      *xd = s * x;
      if (d_xd_d_x) {
        const double dthd_dth = 1.0 + t2 * (3.0 * k1 + t2 * (5.0 * k2 + t2 * (7.0 * k3 + t2 * 9.0 * k4)));
        const double ds_dr = (dthd_dth / (1.0 + r2) * r - th_d) / r2;
        *d_xd_d_x = s * Eigen::Matrix2d::Identity() + (ds_dr / r) * x * x.transpose();
      }
      return true;
    }
  }
  return false;
}

bool PinholeCamera::project_equidistant(const Vec3& p, Vec2* uv, Eigen::Matrix<double, 2, 3>* d_uv_d_p) const {
  // Kannala-Brandt on the angle th = atan2(r, z) from the optical axis, so that fields of view
  // beyond 180 degrees (TUM-VI) project: x_d = (th_d / r) p.xy.
  const double k1 = coeffs_[0], k2 = coeffs_[1], k3 = coeffs_[2], k4 = coeffs_[3];
  const double r2 = p.x() * p.x() + p.y() * p.y();
  const double r = std::sqrt(r2);
  const double th = std::atan2(r, p.z());
  if (!(th < max_theta_)) return false;
  const double fx = intrinsics_[0], fy = intrinsics_[1];
  double a;  // th_d / r
  Eigen::Matrix<double, 2, 3> dxd_dp;
  if (r < 1e-9 * p.z()) {
    // On the axis: th ~ r/z, th_d ~ th, so a -> 1/z and the map is the pinhole one to first order.
    a = 1.0 / p.z();
    dxd_dp << a, 0.0, -p.x() * a * a, 0.0, a, -p.y() * a * a;
  } else {
    const double t2 = th * th;
    const double th_d = th * (1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))));
    const double dthd_dth = 1.0 + t2 * (3.0 * k1 + t2 * (5.0 * k2 + t2 * (7.0 * k3 + t2 * 9.0 * k4)));
    const double n2 = r2 + p.z() * p.z();
    a = th_d / r;
    const double da_dr = (dthd_dth * (p.z() / n2) * r - th_d) / r2;
    const double da_dz = dthd_dth * (-r / n2) / r;
    const Vec2 xy(p.x(), p.y());
    dxd_dp.leftCols<2>() = a * Eigen::Matrix2d::Identity() + (da_dr / r) * xy * xy.transpose();
    dxd_dp.col(2) = da_dz * xy;
  }
  *uv = Vec2(fx * a * p.x() + intrinsics_[2], fy * a * p.y() + intrinsics_[3]);
  if (d_uv_d_p) *d_uv_d_p = Eigen::DiagonalMatrix<double, 2>(fx, fy) * dxd_dp;
  return true;
}

bool PinholeCamera::project(const Vec3& p_c, Vec2* uv, Eigen::Matrix<double, 2, 3>* d_uv_d_p) const {
  if (model_ == DistortionModel::kEquidistant) return p_c.allFinite() && p_c.norm() > kMinDepth && project_equidistant(p_c, uv, d_uv_d_p);
  // Non-finite input fails without an allFinite() test: a NaN or infinite z fails here, a NaN or
  // infinite x or y makes r2 below NaN or infinite, which fails the radius test.
  if (!(p_c.z() > kMinDepth && p_c.z() < std::numeric_limits<double>::infinity())) return false;
  // distort() written out for radtan and none (this is the solver's innermost call through the
  // reprojection factor): the same formulas, the Jacobian composed entry by entry,
  //   d uv / d p = diag(fx, fy) Jd [iz 0 -a iz; 0 iz -b iz].
  const double iz = 1.0 / p_c.z();
  const double a = p_c.x() * iz, b = p_c.y() * iz;
  const double r2 = a * a + b * b;
  if (!(r2 < max_radius_ * max_radius_)) return false;
  double xa = a, xb = b, j00 = 1.0, j01 = 0.0, j10 = 0.0, j11 = 1.0;
  if (model_ == DistortionModel::kRadTan) {
    const double k1 = coeffs_[0], k2 = coeffs_[1], p1 = coeffs_[2], p2 = coeffs_[3];
    const double radial = 1.0 + r2 * (k1 + k2 * r2);
    xa = a * radial + 2.0 * p1 * a * b + p2 * (r2 + 2.0 * a * a);
    xb = b * radial + p1 * (r2 + 2.0 * b * b) + 2.0 * p2 * a * b;
    const double dr = 2.0 * (k1 + 2.0 * k2 * r2);
    j00 = radial + a * a * dr + 2.0 * p1 * b + 6.0 * p2 * a;
    j01 = j10 = a * b * dr + 2.0 * p1 * a + 2.0 * p2 * b;
    j11 = radial + b * b * dr + 6.0 * p1 * b + 2.0 * p2 * a;
  }
  const double fx = intrinsics_[0], fy = intrinsics_[1];
  *uv = Vec2(fx * xa + intrinsics_[2], fy * xb + intrinsics_[3]);
  if (d_uv_d_p) {
    const double fxz = fx * iz, fyz = fy * iz;
    Eigen::Matrix<double, 2, 3>& J = *d_uv_d_p;
    J(0, 0) = fxz * j00, J(0, 1) = fxz * j01, J(0, 2) = -fxz * (j00 * a + j01 * b);
    J(1, 0) = fyz * j10, J(1, 1) = fyz * j11, J(1, 2) = -fyz * (j10 * a + j11 * b);
  }
  return true;
}

bool PinholeCamera::unproject(const Vec2& uv, Vec3* bearing) const {
  if (!uv.allFinite()) return false;
  const double fx = intrinsics_[0], fy = intrinsics_[1];
  const Vec2 target((uv.x() - intrinsics_[2]) / fx, (uv.y() - intrinsics_[3]) / fy);
  Vec3 b;
  if (model_ == DistortionModel::kEquidistant) {
    // Radially symmetric: solve th_d(th) = |target| by Newton in one dimension.
    const double rd = target.norm();
    double th = 0.0;
    if (rd > 0.0) {
      const double k1 = coeffs_[0], k2 = coeffs_[1], k3 = coeffs_[2], k4 = coeffs_[3];
      th = std::min(rd, max_theta_);
      for (int it = 0; it < 50; ++it) {
        const double t2 = th * th;
        const double f = th * (1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)))) - rd;
        const double df = 1.0 + t2 * (3.0 * k1 + t2 * (5.0 * k2 + t2 * (7.0 * k3 + t2 * 9.0 * k4)));
        if (!(df > 0.0)) return false;
        const double step = f / df;
        th = std::clamp(th - step, 0.0, max_theta_);
        if (std::abs(step) < 1e-15) break;
      }
    }
    const double s = rd > 0.0 ? std::sin(th) / rd : 0.0;
    b = Vec3(s * target.x(), s * target.y(), std::cos(th));
  } else {
    Vec2 x;
    if (!undistort_planar(target, &x)) return false;
    b = Vec3(x.x(), x.y(), 1.0).normalized();
  }
  // Verify in pixels through the forward model.
  Vec2 back;
  if (!project(b, &back) || !((back - uv).norm() <= kUnprojectTolerancePx)) return false;
  *bearing = b;
  return true;
}

bool PinholeCamera::undistort_normalized(const Vec2& uv, Vec2* xy) const {
  Vec3 b;
  if (!unproject(uv, &b) || !(b.z() > 1e-9)) return false;  // no normalized point at or past 90 degrees
  *xy = Vec2(b.x() / b.z(), b.y() / b.z());
  return true;
}

bool PinholeCamera::undistort_planar(const Vec2& target, Vec2* out) const {
  const double fx = intrinsics_[0], fy = intrinsics_[1];
  auto px_error = [&](const Vec2& xd) { return Vec2((xd.x() - target.x()) * fx, (xd.y() - target.y()) * fy).norm(); };
  // Damped Newton on distort(x) = target, starting at the distorted point.
  Vec2 x = target, xd;
  Eigen::Matrix2d J;
  if (!distort(x, &xd, &J)) return false;
  double err = px_error(xd);
  for (int it = 0; it < 100 && err > 1e-3 * kUnprojectTolerancePx; ++it) {
    const Vec2 step = J.partialPivLu().solve(xd - target);
    if (!step.allFinite()) return false;
    double alpha = 1.0;
    bool improved = false;
    for (int ls = 0; ls < 30; ++ls, alpha *= 0.5) {
      Vec2 xd_new;
      Eigen::Matrix2d J_new;
      const Vec2 x_new = x - alpha * step;
      if (!distort(x_new, &xd_new, &J_new)) continue;
      const double e_new = px_error(xd_new);
      if (e_new < err) {
        x = x_new, xd = xd_new, J = J_new, err = e_new;
        improved = true;
        break;
      }
    }
    if (!improved) break;  // converged to round-off
  }
  *out = x;
  return true;
}

double pixels_per_radian(const CameraModel& camera) {
  Vec2 a, b;
  const double h = 1e-4;
  SULVIO_ASSERT(camera.project(Vec3(0, 0, 1), &a) && camera.project(Vec3(h, 0, 1), &b), "the optical axis does not project");
  return (b - a).norm() / std::atan(h);
}

}  // namespace sulvio
