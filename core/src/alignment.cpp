#include "sulvio/core/alignment.hpp"

#include <Eigen/SVD>
#include <cmath>

#include "sulvio/core/assert.hpp"

namespace sulvio {

std::string to_string(AlignmentMode m) {
  switch (m) {
    case AlignmentMode::kNone: return "none";
    case AlignmentMode::kSE3: return "se3";
    case AlignmentMode::kSim3: return "sim3";
    case AlignmentMode::kPosYaw: return "posyaw";
  }
  return "?";
}

bool parse_alignment_mode(const std::string& s, AlignmentMode* m) {
  for (AlignmentMode c : {AlignmentMode::kNone, AlignmentMode::kSE3, AlignmentMode::kSim3, AlignmentMode::kPosYaw}) {
    if (s == to_string(c)) {
      *m = c;
      return true;
    }
  }
  return false;
}

Alignment align_trajectories(AlignmentMode mode, const std::vector<Vec3>& est, const std::vector<Vec3>& gt) {
  SULVIO_ASSERT(est.size() == gt.size(), "alignment needs index-associated point lists");
  Alignment a;
  if (mode == AlignmentMode::kNone || est.empty()) return a;
  const double n = static_cast<double>(est.size());
  Vec3 mu_e = Vec3::Zero(), mu_g = Vec3::Zero();
  for (std::size_t i = 0; i < est.size(); ++i) mu_e += est[i], mu_g += gt[i];
  mu_e /= n;
  mu_g /= n;
  // Cross-covariance Sigma = 1/n sum (g - mu_g)(e - mu_e)^T and variance of the estimate.
  Mat3 sigma = Mat3::Zero();
  double var_e = 0.0;
  for (std::size_t i = 0; i < est.size(); ++i) {
    const Vec3 de = est[i] - mu_e, dg = gt[i] - mu_g;
    sigma += dg * de.transpose();
    var_e += de.squaredNorm();
  }
  sigma /= n;
  var_e /= n;

  if (mode == AlignmentMode::kPosYaw) {
    // trace(Rz(a) C) with C = sum d m^T = n Sigma^T.
    const Mat3 C = sigma.transpose();
    const double yaw = std::atan2(C(0, 1) - C(1, 0), C(0, 0) + C(1, 1));
    a.R = SO3::exp(Vec3(0.0, 0.0, yaw));
  } else {
    const Eigen::JacobiSVD<Mat3> svd(sigma, Eigen::ComputeFullU | Eigen::ComputeFullV);
    // Fewer than 3 points, or collinear ones: the rotation is not determined; keep the identity.
    const auto& sv = svd.singularValues();
    if (est.size() < 3 || !(sv[1] > 1e-12 * std::max(sv[0], 1e-300))) {
      a.t = mu_g - mu_e;
      return a;
    }
    Mat3 S = Mat3::Identity();
    if (svd.matrixU().determinant() * svd.matrixV().determinant() < 0.0) S(2, 2) = -1.0;
    a.R = SO3::from_matrix(svd.matrixU() * S * svd.matrixV().transpose());
    if (mode == AlignmentMode::kSim3 && var_e > 0.0) {
      a.scale = (svd.singularValues().asDiagonal() * S).trace() / var_e;
    }
  }
  a.t = mu_g - a.scale * (a.R * mu_e);
  return a;
}

}  // namespace sulvio
