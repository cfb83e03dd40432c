#include "sulvio/solver/problem.hpp"

#include "sulvio/core/assert.hpp"

namespace sulvio::solver {

int Problem::add_factor(std::shared_ptr<const Factor> factor, std::vector<VarId> vars, Eigen::MatrixXd sqrt_info,
                        std::shared_ptr<const Loss> loss) {
  SULVIO_ASSERT(factor != nullptr, "null factor");
  SULVIO_ASSERT(static_cast<int>(vars.size()) == factor->num_variables(), "factor variable count mismatch");
  SULVIO_ASSERT(sqrt_info.size() == 0 || (sqrt_info.rows() == factor->residual_dim() && sqrt_info.cols() == factor->residual_dim()),
                "sqrt_info must be residual_dim x residual_dim");
  SULVIO_ASSERT(sqrt_info.allFinite(), "sqrt_info must be finite");
  factors_.push_back({std::move(factor), std::move(vars), std::move(sqrt_info), std::move(loss)});
  return static_cast<int>(factors_.size() - 1);
}

void Problem::set_eliminate(VarId v, bool eliminate) {
  SULVIO_ASSERT(v >= 0, "unknown variable id");
  if (static_cast<std::size_t>(v) >= eliminate_.size()) eliminate_.resize(static_cast<std::size_t>(v) + 1, false);
  eliminate_[static_cast<std::size_t>(v)] = eliminate;
}

}  // namespace sulvio::solver
