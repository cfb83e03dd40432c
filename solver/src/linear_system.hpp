// Internal: linearization storage, Jacobi scaling, the Schur-complement reduced system and its
// solution, for one Problem structure. See solver.hpp for the equations.
//
// Tangent layout: reduced blocks first, [0, Nr), in VarId order; eliminated blocks after, [Nr, Nr+Ne).
// Constant variables have no columns.
//
// Reduced-system accumulation: block (a, b), a <= b, of the fixed block pattern is stored contiguously
// (column-major, stride da) at value index pos(a, b); the dense matrix or CHOLMOD's CSC upper
// triangle is assembled from these blocks once per solve.
#pragma once

#include <Eigen/Core>
#include <memory>
#include <vector>

#include "sulvio/solver/solver.hpp"
#include "thread_pool.hpp"

namespace sulvio::solver {

class CholmodBackend;

class LinearSystem {
 public:
  enum class SolveStatus { kOk, kNotPositiveDefinite, kRankDeficient };

  /// pool: the threads to use (shared by a Solver across rebuilds), or null to own one.
  LinearSystem(const Problem& problem, const Values& values, const SolverOptions& options, ThreadPool* pool = nullptr);
  ~LinearSystem();
  /// Analyse the structure again after the problem or the values changed (added, removed or
  /// constant variables, added or removed factors). Buffers and, where the reduced pattern is the
  /// same, CHOLMOD's symbolic analysis are reused.
  void rebuild(const Values& values);
  /// Options read at solve time (damping bounds); the backend choice stays as built.
  void set_options(const SolverOptions& options) { options_ = options; }

  int reduced_dim() const { return nr_; }
  int eliminated_dim() const { return ne_; }
  int eliminated_blocks() const { return static_cast<int>(elim_.size()); }
  LinearSolverType backend() const { return backend_; }
  /// CHOLMOD's factorization flops over dense Cholesky's n^3/3, when the pattern was analysed (else 0).
  double sparse_flop_ratio() const { return sparse_flop_ratio_; }
  int num_threads() const { return pool_->size(); }

  /// Cost at values, without Jacobians and without touching the stored linearization.
  bool evaluate_cost(const Values& values, double* cost);
  /// Residuals and Jacobians at values (whitened, robust-corrected), then column statistics. With
  /// compute_scaling the Jacobi scale is (re)computed from these Jacobians (Ceres: iteration 0 only).
  bool linearize(const Values& values, double* cost, bool compute_scaling);
  /// max |J^T r| over unscaled tangent coordinates at the last linearization.
  double gradient_max_norm() const { return gradient_max_norm_; }
  /// A factor at the last successful linearization: its unwhitened residual (rdim entries, owned by
  /// this system) and its whitened squared norm |L r|^2 before the loss. Null if the factor is
  /// inactive, nothing has been linearized since the structure was (re)built, or the problem's
  /// weights changed since.
  const double* linearized_residual(int factor, int* rdim, double* squared_norm) const;

  /// Solve (J'J + D/radius) y = -J'r in scaled coordinates (D = clamped diag(J'J); damping = 0 gives
  /// Gauss-Newton) and return the unscaled tangent step delta = s .* y and the model decrease
  /// -(J y)'(r + J y / 2).
  /// skip_degenerate_landmarks: a landmark whose block is singular is left out of S (and gets no
  /// step) instead of failing the solve; covariances and reduced systems use this.
  SolveStatus solve(double inverse_radius, Eigen::VectorXd* delta, double* model_cost_change, PhaseTimes* times,
                    bool skip_degenerate_landmarks = false);

  /// x <- x (+) delta for every non-constant variable.
  void retract(Values& values, const Eigen::VectorXd& delta) const;

  /// Marginal covariance of v (unscaled tangent) from the undamped normal equations at the last
  /// linearization: the scaled system is solved and the Jacobi scale undone, cov = s Sigma_s s'.
  bool marginal_covariance(VarId v, Eigen::MatrixXd* cov);
  /// Build and factorize the undamped system once; then covariance_from_factorization() per variable.
  /// Degenerate landmarks (singular blocks) are left out and reported by degenerate_landmarks().
  bool factorize_undamped();
  bool covariance_from_factorization(VarId v, Eigen::MatrixXd* cov);
  /// Joint covariance of reduced variables (cross blocks included), in the order given.
  bool joint_covariance_from_factorization(const std::vector<VarId>& vars, Eigen::MatrixXd* cov);
  /// Landmarks left out by the last undamped solve.
  int degenerate_landmarks() const;
  /// The undamped Schur complement H (landmarks eliminated) and b = J'r over the reduced variables at
  /// the last linearization, unscaled; order receives the reduced variables in column order.
  bool reduced_normal_equations(std::vector<VarId>* order, Eigen::MatrixXd* H, Eigen::VectorXd* b);
  /// Reduced block index of a variable, -1 if it is constant, eliminated or unknown.
  int reduced_block_of_var(VarId v) const;

 private:
  /// Storage that Eigen maps: aligned to Eigen's packets, so that where its vectorized loops start
  /// (by address) does not depend on the heap's layout, and --deterministic holds across processes.
  using AlignedBuffer = std::vector<double, Eigen::aligned_allocator<double>>;
  struct Slot {
    VarId var;
    int tdim;
    int col;        ///< global tangent column, -1 if constant
    int reduced_block;         ///< reduced block index, -1 if not reduced
    int position_in_landmark;  ///< index into the landmark's reduced_blocks (landmark factors only)
    int jac;        ///< offset of the R x tdim row-major Jacobian in jac_
  };
  struct FactorInfo {
    int rdim;
    int res;         ///< offset in res_
    int slot_begin;  ///< slots_[slot_begin, slot_begin + nslots)
    int nslots;
    int elim_slot;   ///< slot of the eliminated variable, -1 if none
    int pair_begin;  ///< S positions of its reduced slot pairs (s <= t) in pair_pos_
  };
  struct Landmark {
    VarId var;
    int dim;
    int col;                 ///< global tangent column
    std::vector<int> factors;
    std::vector<int> reduced_blocks;  ///< reduced blocks seen through its factors, sorted
    int pair_begin;          ///< positions of (reduced_blocks[i], reduced_blocks[j]), i <= j, in pair_pos_
    int w_offset;            ///< W_p' blocks (da x dim each, column-major) in landmark_w_
    int w_cols;              ///< sum of da over reduced_blocks
    int kernel;              ///< fixed-size kernel id, or 0 for the generic one
    bool use_rank_path = false;  ///< every factor touches one reduced block and the rank-R form is cheaper
    int fpair_begin = 0;     ///< positions of the blocks of factor pairs (f <= g) in pair_pos_
  };
  struct BlockPos {
    std::int64_t pos;
    int stride;
  };

  template <int R, int DP, int DA>
  bool eliminate_landmark(int p, double* S, double* g, const double* d_elim) ;
  void accumulate_factor(const FactorInfo& f, double* S, double* g) const;
  BlockPos block(int a, int b) const;  // a <= b
  int reduced_block_of(int fi) const;  // the only reduced block of a factor (use_rank_path)
  int reduced_slot_of(int fi) const;
  template <int R, int DP, int DA>
  bool eliminate_landmark_rank(int p, double* S, double* g, const double* d_elim);
  bool factorize_and_solve(Eigen::VectorXd* rhs, PhaseTimes* times, SolveStatus* status);
  void assemble(const double* S);
  bool solve_reduced(Eigen::MatrixXd* B);

  const Problem& problem_;
  SolverOptions options_;
  std::unique_ptr<ThreadPool> own_pool_;
  ThreadPool* pool_ = nullptr;
  int nr_ = 0, ne_ = 0;
  std::vector<int> reduced_var_;   ///< reduced block -> var
  std::vector<int> reduced_offset_;   ///< reduced block -> column offset
  std::vector<int> reduced_dim_;
  std::vector<int> var_col_;   ///< var -> global column or -1
  std::vector<Slot> slots_;
  std::vector<FactorInfo> finfo_;
  std::vector<int> plain_factors_;  ///< factors without an eliminated variable
  std::vector<Landmark> elim_;
  std::vector<int> var_elim_;  ///< var -> landmark index or -1
  std::vector<BlockPos> pair_pos_;

  // Reduced system pattern.
  LinearSolverType backend_ = LinearSolverType::kDense;
  double sparse_flop_ratio_ = 0.0;
  std::int64_t s_size_ = 0;
  std::vector<int> colptr_, rowind_;
  std::vector<std::vector<std::pair<int, std::int64_t>>> col_blocks_;  ///< per block column: (row block, storage offset)
  std::vector<std::vector<int>> col_rowoff_;  ///< per block column: row offset of each block within a CSC column
  AlignedBuffer csc_values_;
  std::vector<int> forder_;                   ///< factor order of the residual/Jacobian storage
  std::unique_ptr<CholmodBackend> cholmod_;
  std::vector<int> cholmod_colptr_, cholmod_rowind_;  ///< the pattern cholmod_ analysed

  // Linearization.
  AlignedBuffer res_, jac_;
  AlignedBuffer raw_res_;    ///< unwhitened residuals at the last linearization (offsets of res_)
  AlignedBuffer factor_sq_;  ///< per factor id: |L r|^2 at the last linearization
  bool linearized_ = false;  ///< raw_res_ and factor_sq_ hold a successful linearization
  std::uint64_t linearized_weights_ = 0;  ///< the problem's weights_version() then
  AlignedBuffer scale_;      ///< Jacobi scale per column (ones if disabled)
  AlignedBuffer diag_;       ///< clamped diag(J'J) of the scaled Jacobian
  std::vector<AlignedBuffer> colsq_thread_, grad_thread_;  ///< per-thread column statistics
  AlignedBuffer colsq_, grad_, d_elim_;
  double gradient_max_norm_ = 0.0;

  // Work buffers of the last solve.
  std::vector<AlignedBuffer> S_thread_, g_thread_;
  /// Per landmark: V^-1, its right-hand side b_p = E'r (for the back-substitution), its W_p' blocks.
  AlignedBuffer vinv_, landmark_rhs_, landmark_w_;
  std::vector<int> vinv_off_;
  Eigen::MatrixXd dense_S_;
  std::vector<char> landmark_ok_;
  bool factorized_ = false;
  bool undamped_ = false;
  bool capture_reduced_ = false;
  Eigen::MatrixXd schur_S_;
  Eigen::VectorXd schur_g_;
};

}  // namespace sulvio::solver
