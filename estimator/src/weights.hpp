// Internal: a learner's information turned into a reprojection factor's whitening.
#pragma once

#include <Eigen/Cholesky>

#include "sulvio/core/assert.hpp"

namespace sulvio::estimator::detail {

/// L with L'L = Omega (the transpose of Omega's Cholesky factor). A learner must return a symmetric
/// positive definite, finite Omega (learning/learner.hpp); anything else is a contract violation.
inline Eigen::Matrix2d sqrt_of_information(const Eigen::Matrix2d& omega) {
  const Eigen::LLT<Eigen::Matrix2d> llt(0.5 * (omega + omega.transpose()));
  SULVIO_ASSERT(llt.info() == Eigen::Success && omega.allFinite(), "a learner returned an information that is not positive definite");
  return llt.matrixU();
}

}  // namespace sulvio::estimator::detail
