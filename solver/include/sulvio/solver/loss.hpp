// Robust losses rho(s) of the squared whitened residual norm s = |L r|^2, applied by the solver.
//
// The solver uses Triggs' correction (Triggs, McLauchlan, Hartley, Fitzgibbon, "Bundle Adjustment - A
// Modern Synthesis", 2000, sec. 4.3), exactly as Ceres' Corrector applies it: with rho', rho'' at s,
//   alpha = 1 - sqrt(1 + 2 s rho''/rho')   where rho'' > 0 and s > 0, alpha = 0 otherwise,
//   r_c = sqrt(rho') / (1 - alpha) r,   J_c = sqrt(rho') (I - alpha r r^T / |r|^2) J.
// For the robust losses here rho'' <= 0, so the step is the IRLS one (weights rho') with the exact
// gradient J' rho' r; the curvature term would make the model indefinite. Chosen to give the same
// iterates as Ceres, which the benchmark compares against.
#pragma once

#include <cmath>
#include <memory>

namespace sulvio::solver {

class Loss {
 public:
  virtual ~Loss() = default;
  /// rho[0] = rho(s), rho[1] = rho'(s), rho[2] = rho''(s).
  virtual void evaluate(double s, double rho[3]) const = 0;
};

/// rho(s) = s for s <= a^2, 2 a sqrt(s) - a^2 beyond.
class HuberLoss final : public Loss {
 public:
  explicit HuberLoss(double a) : a_(a), b_(a * a) {}
  double scale() const { return a_; }
  void evaluate(double s, double rho[3]) const override {
    if (s > b_) {
      const double r = std::sqrt(s);
      rho[0] = 2.0 * a_ * r - b_;
      rho[1] = std::max(1e-300, a_ / r);
      rho[2] = -rho[1] / (2.0 * s);
    } else {
      rho[0] = s, rho[1] = 1.0, rho[2] = 0.0;
    }
  }

 private:
  double a_, b_;
};

/// rho(s) = a^2 log(1 + s / a^2).
class CauchyLoss final : public Loss {
 public:
  explicit CauchyLoss(double a) : a_(a), b_(a * a), c_(1.0 / (a * a)) {}
  double scale() const { return a_; }
  void evaluate(double s, double rho[3]) const override {
    const double sum = 1.0 + s * c_;
    const double inv = 1.0 / sum;
    rho[0] = b_ * std::log1p(s * c_);
    rho[1] = std::max(1e-300, inv);
    rho[2] = -c_ * inv * inv;
  }

 private:
  double a_, b_, c_;
};

/// Tukey's biweight: rho(s) = a^2/3 (1 - (1 - s/a^2)^3) for s <= a^2, a^2/3 beyond.
class TukeyLoss final : public Loss {
 public:
  explicit TukeyLoss(double a) : a_(a), b_(a * a) {}
  double scale() const { return a_; }
  void evaluate(double s, double rho[3]) const override {
    if (s <= b_) {
      const double v = 1.0 - s / b_;
      rho[0] = b_ / 3.0 * (1.0 - v * v * v);
      rho[1] = v * v;
      rho[2] = -2.0 * v / b_;
    } else {
      rho[0] = b_ / 3.0, rho[1] = 0.0, rho[2] = 0.0;
    }
  }

 private:
  double a_, b_;
};

}  // namespace sulvio::solver
