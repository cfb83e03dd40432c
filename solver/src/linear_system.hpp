// Internal: linearization storage, Jacobi scaling, the Schur-complement reduced system and its
// solution, for one Problem structure. See solver.hpp for the equations.
//
// Tangent layout: reduced blocks first, [0, Nr), in VarId order; eliminated blocks after, [Nr, Nr+Ne).
// Constant variables have no columns.
//
// Reduced-system accumulation: block (a, b), a <= b, of the fixed block pattern is stored contiguously
// (column-major, leading dimension padded_rows(da): 8 for 6-row blocks) at value index pos(a, b);
// the dense matrix or CHOLMOD's CSC upper triangle is assembled from these blocks once per solve. A diagonal block (a, a) is valid on and
// above its diagonal only (accumulate_factor adds the upper triangle), which is all the dense lower
// Cholesky (through the transpose) and CHOLMOD's upper-stored matrix read.
#pragma once

#include <Eigen/Core>
#include <memory>
#include <span>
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
  /// Landmarks eliminated by the streamed kernel (every factor a pose-6, point-3 reprojection).
  int streamed_landmarks() const;
  LinearSolverType backend() const { return backend_; }
  /// CHOLMOD's factorization flops over dense Cholesky's n^3/3, when the pattern was analysed (else 0).
  double sparse_flop_ratio() const { return sparse_flop_ratio_; }
  int num_threads() const { return pool_->size(); }

  /// Residuals and Jacobians at values (whitened, robust-corrected), then column statistics. With
  /// compute_scaling the Jacobi scale is (re)computed from these Jacobians (Ceres: iteration 0 only).
  bool linearize(const Values& values, double* cost, bool compute_scaling);
  /// Linearize at a candidate point (the Jacobi scale kept) into a spare set of buffers, leaving the
  /// current linearization as it is; its cost is the candidate's. If the step is accepted,
  /// accept_candidate() makes this linearization the current one (buffers swapped, nothing copied),
  /// so an accepted step costs one evaluation of every factor instead of two (cost, then Jacobians).
  bool linearize_candidate(const Values& values, double* cost);
  void accept_candidate() { swap_linearization(); }
  /// max |J^T r| over unscaled tangent coordinates at the last linearization.
  double gradient_max_norm() const { return gradient_max_norm_; }
  /// A factor at the last successful linearization: its unwhitened residual (rdim entries, owned by
  /// this system) and its whitened squared norm |L r|^2 before the loss. Null if the factor is
  /// inactive, nothing has been linearized since the structure was (re)built, or the problem's
  /// weights changed since.
  const double* linearized_residual(int factor, int* rdim, double* squared_norm) const;

  /// Solve (J'J + D/radius) y = -J'r in scaled coordinates (D = clamped diag(J'J); damping = 0 gives
  /// Gauss-Newton) and return the unscaled tangent step delta = s .* y and the model decrease
  /// -(J y)'(r + J y / 2) = -(g'y + y'J'Jy / 2), g = J'r. Since y solves the damped system,
  /// y'J'Jy = -g'y - y'Dy/radius, so the decrease is (-g'y + y'Dy/radius) / 2: two dot products over
  /// the columns instead of a pass over the Jacobian, and a sum of two positive terms (-g'y > 0 for a
  /// descent step) where the Jacobian form cancels.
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
    int shape = 0;   ///< fixed-size linearization kernel (LinShape), 0 for the generic loop
  };
  /// Factors the linearization handles with fixed sizes: 2 residuals, two free variables of these
  /// tangent dimensions (the VIO's reprojections: pose 6, point 3; BAL: camera 9, point 3).
  enum LinShape { kLinGeneric = 0, kLinR2D6D3 = 1, kLinR2D9D3 = 2 };
  struct Landmark {
    VarId var;
    int dim;
    int col;                 ///< global tangent column
    std::span<int> factors;           ///< its factor ids (in lm_factor_store_)
    std::span<int> reduced_blocks;    ///< reduced blocks seen through its factors, sorted (in lm_block_store_)
    int pair_begin;          ///< positions of (reduced_blocks[i], reduced_blocks[j]), i <= j, in pair_pos_
    int w_offset;            ///< W_p' blocks (da x dim each, column-major) in landmark_w_
    int w_cols;              ///< sum of da over reduced_blocks
    int kernel;              ///< fixed-size kernel id, or 0 for the generic one
    bool use_rank_path = false;  ///< every factor touches one reduced block and the rank-R form is cheaper
    int fpair_begin = 0;     ///< positions of the blocks of factor pairs (f <= g) in pair_pos_
    int first_pos = 0;       ///< storage position of its first factor (its factors are contiguous in forder_)
    bool streamed = false;   ///< every factor is a (pose 6, this point 3) reprojection: eliminate_landmark_streamed()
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
  /// eliminate_landmark<2, 3, 6> for a streamed landmark: its factors read in storage order from
  /// fixed_lin_, each pose block's F'F and F'r summed locally and written into S once with the Schur
  /// term (one read-modify-write of the block per landmark, not one per factor).
  bool eliminate_landmark_streamed(int p, double* S, double* g, const double* d_elim);
  bool factorize_and_solve(Eigen::VectorXd* rhs, PhaseTimes* times, SolveStatus* status);
  void assemble(const double* S);
  bool solve_reduced(Eigen::MatrixXd* B);
  void swap_linearization();
  /// What the linearization of a fixed-shape factor reads, per position of the storage order forder_
  /// (rebuild()): one sequential stream instead of the factor's FactorInfo, Slots and FactorEntry,
  /// which lie in factor-id order.
  struct FixedLin {
    const Factor* factor = nullptr;
    int fi = -1;  ///< factor id
    int shape = 0;  ///< LinShape, kLinGeneric: not a fixed-shape factor
    VarId v0 = -1, v1 = -1;
    int col0 = 0, col1 = 0, jac0 = 0, jac1 = 0, res = 0;
    int local0 = -1;  ///< slot 0's index among its landmark's reduced blocks (landmark factors)
  };
  /// Landmarks with more reduced blocks than this take the general kernels.
  static constexpr int kMaxStreamedBlocks = 32;
  /// One factor of a fixed shape at storage position k: evaluate, whiten, robustify, scale, column
  /// statistics.
  template <int R, int D0, int D1>
  bool linearize_fixed(std::size_t k, const Values& values, bool scale_now, double* colsq, double* grad, double* cost);
  /// The problem's whitening and losses of the fixed-shape factors, copied where the linearization
  /// streams through them (the problem's own are one heap block per factor).
  void refresh_weight_cache();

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
  /// What the landmarks' spans point into: one allocation each per rebuild, not two per landmark.
  std::vector<int> lm_factor_store_, lm_block_store_;
  /// pos(a, b) of block (a, b) at a * nb + b, -1 outside the pattern, when nb <= kMaxBlockTable.
  std::vector<std::int64_t> block_table_;
  static constexpr int kMaxBlockTable = 128;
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
  AlignedBuffer factor_sq_;  ///< per storage position: |L r|^2 at the last linearization
  std::vector<int> position_of_;  ///< per factor id: its storage position (index into forder_), -1 if inactive
  bool linearized_ = false;  ///< raw_res_ and factor_sq_ hold a successful linearization
  std::uint64_t linearized_weights_ = 0;  ///< the problem's weights_version() then
  AlignedBuffer scale_;      ///< Jacobi scale per column (ones if disabled)
  AlignedBuffer diag_;       ///< clamped diag(J'J) of the scaled Jacobian
  std::vector<AlignedBuffer> colsq_thread_, grad_thread_;  ///< per-thread column statistics
  AlignedBuffer colsq_, d_elim_;
  AlignedBuffer grad_;       ///< J'r of the scaled Jacobian
  double gradient_max_norm_ = 0.0;
  std::vector<FixedLin> fixed_lin_;     ///< per storage position
  AlignedBuffer sqrt2_;                 ///< per storage position: the 2x2 sqrt-information, column-major (identity if none)
  std::vector<const Loss*> loss_of_;    ///< per storage position: the loss or null
  bool weight_cache_valid_ = false;
  std::uint64_t weight_cache_version_ = 0;
  /// The spare linearization of linearize_candidate(), the same fields as above.
  struct SpareLinearization {
    AlignedBuffer res, jac, raw_res, factor_sq, diag, grad;
    double gradient_max_norm = 0.0;
    bool linearized = false;
    std::uint64_t weights = 0;
  } spare_;

  // Work buffers of the last solve.
  std::vector<AlignedBuffer> S_thread_, g_thread_;
  /// Per landmark: V^-1, its right-hand side b_p = E'r (for the back-substitution), its W_p' blocks.
  AlignedBuffer vinv_, landmark_rhs_, landmark_w_;
  std::vector<int> vinv_off_;
  Eigen::MatrixXd dense_S_;
  bool dense_pattern_full_ = false;  ///< every block (a, b) is in the pattern: assemble() need not zero dense_S_
  std::vector<char> landmark_ok_;
  bool factorized_ = false;
  bool undamped_ = false;
  bool capture_reduced_ = false;
  Eigen::MatrixXd schur_S_;
  Eigen::VectorXd schur_g_;
};

}  // namespace sulvio::solver
