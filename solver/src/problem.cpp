#include "sulvio/solver/problem.hpp"

#include "sulvio/core/assert.hpp"

namespace sulvio::solver {
namespace {
void check_sqrt_info(const Factor& f, const Eigen::Ref<const Eigen::MatrixXd>& sqrt_info) {
  SULVIO_ASSERT(sqrt_info.size() == 0 || (sqrt_info.rows() == f.residual_dim() && sqrt_info.cols() == f.residual_dim()),
                "sqrt_info must be residual_dim x residual_dim");
  SULVIO_ASSERT(sqrt_info.allFinite(), "sqrt_info must be finite");
}
}  // namespace

FactorId Problem::add_factor(std::shared_ptr<const Factor> factor, std::vector<VarId> vars, Eigen::MatrixXd sqrt_info,
                             std::shared_ptr<const Loss> loss) {
  SULVIO_ASSERT(factor != nullptr, "null factor");
  SULVIO_ASSERT(static_cast<int>(vars.size()) == factor->num_variables(), "factor variable count mismatch");
  check_sqrt_info(*factor, sqrt_info);
  ++version_;
  FactorEntry e{std::move(factor), std::move(vars), std::move(sqrt_info), std::move(loss)};
  if (!free_.empty()) {
    const FactorId id = free_.back();
    free_.pop_back();
    factors_[static_cast<std::size_t>(id)] = std::move(e);
    return id;
  }
  factors_.push_back(std::move(e));
  return static_cast<FactorId>(factors_.size() - 1);
}

FactorEntry& Problem::entry(FactorId id) {
  SULVIO_ASSERT(id >= 0 && id < static_cast<FactorId>(factors_.size()) && factors_[static_cast<std::size_t>(id)].active(),
                "unknown or removed factor id");
  return factors_[static_cast<std::size_t>(id)];
}

const FactorEntry& Problem::factor(FactorId id) const { return const_cast<Problem*>(this)->entry(id); }

void Problem::remove_factor(FactorId id) {
  FactorEntry& e = entry(id);
  e = FactorEntry{};
  free_.push_back(id);
  ++version_;
}

void Problem::set_sqrt_info(FactorId id, const Eigen::Ref<const Eigen::MatrixXd>& sqrt_info) {
  FactorEntry& e = entry(id);
  // The same shape as before was checked against the factor then (no call into the factor needed).
  if (sqrt_info.size() == 0 || sqrt_info.rows() != e.sqrt_info.rows() || sqrt_info.cols() != e.sqrt_info.cols()) check_sqrt_info(*e.factor, sqrt_info);
  SULVIO_ASSERT(sqrt_info.allFinite(), "sqrt_info must be finite");
  e.sqrt_info = sqrt_info;
  ++weights_version_;
}

void Problem::set_sqrt_infos(std::span<const FactorId> ids, int dim, const double* blocks) {
  // Factor ids of one landmark's observations are scattered over the entry table: touch all entries
  // first, so that their cache misses overlap instead of coming one after another, then their
  // matrices, then write.
  for (const FactorId id : ids) {
    SULVIO_ASSERT(id >= 0 && id < static_cast<FactorId>(factors_.size()), "unknown factor id");
    __builtin_prefetch(&factors_[static_cast<std::size_t>(id)]);
  }
  for (const FactorId id : ids) __builtin_prefetch(factors_[static_cast<std::size_t>(id)].sqrt_info.data(), 1);
  const std::size_t block = static_cast<std::size_t>(dim) * static_cast<std::size_t>(dim);
  for (std::size_t k = 0; k < ids.size(); ++k) {
    FactorEntry& e = entry(ids[k]);
    const Eigen::Map<const Eigen::MatrixXd> L(blocks + k * block, dim, dim);
    if (e.sqrt_info.rows() != dim || e.sqrt_info.cols() != dim) check_sqrt_info(*e.factor, L);
    SULVIO_ASSERT(L.allFinite(), "sqrt_info must be finite");
    e.sqrt_info = L;
  }
  ++weights_version_;
}

void Problem::set_loss(FactorId id, std::shared_ptr<const Loss> loss) {
  entry(id).loss = std::move(loss);
  ++weights_version_;
}

void Problem::set_eliminate(VarId v, bool eliminate) {
  SULVIO_ASSERT(v >= 0, "unknown variable id");
  if (static_cast<std::size_t>(v) >= eliminate_.size()) eliminate_.resize(static_cast<std::size_t>(v) + 1, false);
  if (eliminate_[static_cast<std::size_t>(v)] != eliminate) ++version_;
  eliminate_[static_cast<std::size_t>(v)] = eliminate;
}

}  // namespace sulvio::solver
