// Consistency of the IMU factor with reference states (ground truth) on real data: the whitened
// residual r' S^-1 r over intervals between known states, chi2 with 9 dof when S is right.
//
// At ground-truth states, S is more than the preintegrated covariance C from the white-noise densities
// of imu0/sensor.yaml. The reference states carry errors of their own, and a real IMU errs beyond its
// white noise. Both enter, to first order, through the IMU factor's own Jacobians (an errors-in-variables
// chi2, as in a NEES test with uncertain truth):
//
//   S = C                                                white noise, the factor's covariance
//     + s_att^2 (Ja_i Ja_i' + Ja_j Ja_j')                reference attitude, position and velocity
//     + s_pos^2 (Jp_i Jp_i' + Jp_j Jp_j')                errors, independent per state (Ja, Jp: the
//     + s_vel^2 (Jv_i Jv_i' + Jv_j Jv_j')                theta and rho columns of d_r_d_T_w_b;
//                                                        Jv = d_r_d_v_w)
//     + Jb diag(s_gr^2 I, s_ar^2 I) Jb'                  a rate error, constant over one interval and
//                                                        independent between intervals (Jb = d_r_d_bias)
//     + q_g^2 W_g + q_a^2 W_a                            a bias random walk inside the interval
//
// The rate error is whatever moves the residual like a bias error: the IMU's own errors beyond white
// noise, or errors of the reference's biases (both references in the tests estimate their biases
// from the same IMU). The data alone cannot tell those apart.
//
// W, to first order: a bias step w at time t_k inside [t_i, t_j] moves the deltas by
//   d theta = J^R_kj w_g,   d v = dR_ik (dv/dbg_kj w_g + dv/dba_kj w_a),   d p = dR_ik (dp/db_kj w),
// the bias Jacobians of the sub-interval [t_k, t_j] (Forster et al. 2017, appendix B), so W is the
// integral of G(t) G(t)' over the interval, here by the trapezoid rule on ~10 ms steps (error ~2% in
// the rotation and velocity blocks, ~7% in the position block on 0.05 s intervals). The factor itself
// leaves the walk to the bias factor; here the biases are the reference's and fixed, so the walk
// inside the interval belongs in S.
//
// fit_imu_error_model() estimates the free terms by maximum likelihood, taking intervals as
// independent (a composite likelihood: neighbours share a state, and several interval lengths reuse
// the same data; the point estimates stay consistent, the likelihood's curvature does not). What
// tests the model's shape is evaluating it where it was not fitted: other times (imu_check_fold) and
// other interval lengths.
#pragma once

#include <Eigen/Core>
#include <vector>

#include "sulvio/core/sensors.hpp"
#include "sulvio/factors/imu_factor.hpp"
#include "sulvio/factors/imu_preintegration.hpp"

namespace sulvio {

/// One interval [t0_ns, t1_ns] between two reference states, with everything the chi2 needs.
struct ImuCheckInterval {
  int64_t t0_ns = 0, t1_ns = 0;
  Vec9 residual = Vec9::Zero();  ///< [r_R; r_v; r_p] of ImuFactor at the reference states and biases
  Mat9 covariance = Mat9::Zero();  ///< preintegrated, from the white-noise densities
  Eigen::Matrix<double, 9, 6> d_r_d_T_i, d_r_d_T_j;  ///< tangents [rho; theta]
  Eigen::Matrix<double, 9, 3> d_r_d_v_i, d_r_d_v_j;
  Eigen::Matrix<double, 9, 6> d_r_d_bias;  ///< [b_g; b_a]
  Mat9 walk_gyro = Mat9::Zero();   ///< in-interval covariance per unit (rad/s^2/sqrt(Hz))^2 of gyro bias walk
  Mat9 walk_accel = Mat9::Zero();  ///< the same per unit (m/s^3/sqrt(Hz))^2 of accel bias walk
  double dt_s() const { return static_cast<double>(t1_ns - t0_ns) * 1e-9; }
};

/// The terms added to the white-noise covariance (see the header comment); 0 switches a term off.
struct ImuErrorModel {
  double ref_attitude_rad = 0.0;   ///< reference attitude error per state, rad (each axis)
  double ref_velocity_m_s = 0.0;   ///< reference velocity error per state, m/s (each axis)
  double gyro_rate_rad_s = 0.0;    ///< rate error constant over an interval, rad/s
  double accel_rate_m_s2 = 0.0;    ///< the same for the accelerometer, m/s^2
  double gyro_walk = 0.0;          ///< gyro bias walk inside an interval, rad/s^2/sqrt(Hz)
  double accel_walk = 0.0;         ///< accel bias walk inside an interval, m/s^3/sqrt(Hz)
  double ref_position_m = 0.0;     ///< reference position error per state, m (each axis)

  static constexpr int kNumTerms = 7;
  /// One bit per term (bit k for term(k)), for fit_imu_error_model's free_terms.
  enum TermBit : unsigned {
    kRefAttitude = 1u << 0,
    kRefVelocity = 1u << 1,
    kGyroRate = 1u << 2,
    kAccelRate = 1u << 3,
    kGyroWalk = 1u << 4,
    kAccelWalk = 1u << 5,
    kRefPosition = 1u << 6,
  };
  double& term(int k);
  double term(int k) const;
  static const char* term_name(int k);
};

/// Consecutive, non-overlapping intervals of about interval_s between the reference states (each next
/// state is the one nearest to interval_s later), kept where the IMU covers them without a gap of
/// more than 4 sample periods and where no reference state is missing (interval_s - 0.75 reference
/// periods <= dt <= interval_s + 1.5 periods); skipped_gaps, if given, counts those dropped for a
/// gap in either. Contract:
/// imu and states sorted by time, interval_s > 0.
std::vector<ImuCheckInterval> make_imu_check_intervals(const std::vector<ImuSample>& imu, const std::vector<GroundTruthState>& states,
                                                       double interval_s, const ImuNoise& noise, const Vec3& gravity_w = default_gravity(),
                                                       std::size_t* skipped_gaps = nullptr);

/// For two-fold checks: the intervals starting in even (parity 0) or odd (1) blocks of block_s
/// seconds counted from t0_ns (floor division, so intervals before t0_ns fall in blocks too).
std::vector<ImuCheckInterval> imu_check_fold(const std::vector<ImuCheckInterval>& intervals, int64_t t0_ns, int parity, double block_s = 2.0);

/// S of the header comment.
Mat9 total_covariance(const ImuCheckInterval& iv, const ImuErrorModel& m);

/// r' S^-1 r, and optionally the three 3-dof blocks r_b' S_bb^-1 r_b (R, v, p).
double imu_check_chi2(const ImuCheckInterval& iv, const ImuErrorModel& m, Vec3* block_chi2 = nullptr);

/// Over no interval: count 0 and NaN figures.
struct ImuChi2Summary {
  int count = 0;
  double mean = 0.0, median = 0.0, p95 = 0.0;
  double sem = 0.0;                ///< empirical standard error of the mean (sample std / sqrt(count))
  double above_p95 = 0.0;          ///< fraction above chi2(9)'s 95% quantile, 16.919 (0.05 if chi2(9))
  Vec3 block_mean = Vec3::Zero();  ///< mean over intervals of the R, v and p block chi2 (3 dof each)
};
ImuChi2Summary summarize_imu_chi2(const std::vector<ImuCheckInterval>& intervals, const ImuErrorModel& m);

struct ImuErrorFit {
  ImuErrorModel model;
  double nll = 0.0;         ///< negative log-likelihood at the model (up to a constant)
  int iterations = 0;
  bool converged = false;   ///< the step fell below 1e-3 in log scale before the iteration cap
  unsigned at_zero = 0;     ///< free terms that went to zero (bit k): the data want none of them
};

/// Maximum likelihood (Gaussian, intervals taken as independent) over the terms whose bit k is set
/// in free_terms (k as in ImuErrorModel::term); the others keep their value in start. Coordinate
/// descent in log scale, from start (a free term at 0 starts from a small default). A free term
/// whose contribution vanishes (below 1e-6 of its default) is set to exactly 0 and flagged in
/// at_zero. Contract: intervals non-empty, with finite residuals.
ImuErrorFit fit_imu_error_model(const std::vector<ImuCheckInterval>& intervals, const ImuErrorModel& start, unsigned free_terms);

}  // namespace sulvio
