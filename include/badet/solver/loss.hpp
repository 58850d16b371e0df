// Robust losses rho(s) of the squared residual norm s = |r|^2, with the first two derivatives,
// and the Triggs correction that lets a Gauss-Newton solver use them (Triggs et al., "Bundle
// Adjustment - A Modern Synthesis", 2000; the same corrector Ceres uses). A residual block
// contributes rho(s) / 2 to the cost. The paper uses no robust loss at inference; they are here
// for feature matches with outliers.
#pragma once

#include <cmath>
#include <optional>
#include <string_view>

#include "badet/common/error.hpp"

namespace badet::solver {

enum class LossKind { trivial, huber, cauchy, tukey, soft_l1, arctan };

/// A loss with scale a > 0 (residual norms around a are where it bends), b = a^2.
struct Loss {
  LossKind kind{LossKind::trivial};
  double a{1.0};

  static Loss trivial() { return {}; }
  static Loss huber(double scale) { return make(LossKind::huber, scale); }
  static Loss cauchy(double scale) { return make(LossKind::cauchy, scale); }
  static Loss tukey(double scale) { return make(LossKind::tukey, scale); }
  static Loss soft_l1(double scale) { return make(LossKind::soft_l1, scale); }
  static Loss arctan(double scale) { return make(LossKind::arctan, scale); }

  /// rho(s), rho'(s), rho''(s):
  ///   huber    s <= b: s, 1, 0;            else 2 a sqrt(s) - b, a / sqrt(s), -rho' / (2 s)
  ///   cauchy   b log(1 + s/b), 1 / (1 + s/b), -1 / (b (1 + s/b)^2)
  ///   tukey    s <= b: b/3 (1 - (1 - s/b)^3), (1 - s/b)^2, -2 (1 - s/b) / b;  else b/3, 0, 0
  ///   soft_l1  2 b (sqrt(1 + s/b) - 1), 1 / sqrt(1 + s/b), -1 / (2 b (1 + s/b)^1.5)
  ///   arctan   a atan2(s, a), 1 / (1 + s^2/b), -2 s / (b (1 + s^2/b)^2)
  void evaluate(double s, double rho[3]) const {
    using std::atan2;
    using std::log;
    using std::sqrt;
    const double b = a * a;
    switch (kind) {
      case LossKind::trivial:
        rho[0] = s, rho[1] = 1.0, rho[2] = 0.0;
        return;
      case LossKind::huber:
        if (s > b) {
          const double r = sqrt(s);
          rho[0] = 2.0 * a * r - b;
          rho[1] = a / r;
          rho[2] = -rho[1] / (2.0 * s);
        } else {
          rho[0] = s, rho[1] = 1.0, rho[2] = 0.0;
        }
        return;
      case LossKind::cauchy: {
        const double sum = 1.0 + s / b;
        const double inv = 1.0 / sum;
        rho[0] = b * log(sum);
        rho[1] = inv;
        rho[2] = -inv * inv / b;
        return;
      }
      case LossKind::tukey:
        if (s <= b) {
          const double v = 1.0 - s / b;
          rho[0] = b / 3.0 * (1.0 - v * v * v);
          rho[1] = v * v;
          rho[2] = -2.0 * v / b;
        } else {
          rho[0] = b / 3.0, rho[1] = 0.0, rho[2] = 0.0;
        }
        return;
      case LossKind::soft_l1: {
        const double sum = 1.0 + s / b;
        const double t = sqrt(sum);
        rho[0] = 2.0 * b * (t - 1.0);
        rho[1] = 1.0 / t;
        rho[2] = -rho[1] / (2.0 * b * sum);
        return;
      }
      case LossKind::arctan: {
        const double sum = 1.0 + s * s / b;
        const double inv = 1.0 / sum;
        rho[0] = a * atan2(s, a);
        rho[1] = inv;
        rho[2] = -2.0 * s * inv * inv / b;
        return;
      }
    }
  }

 private:
  static Loss make(LossKind k, double scale) {
    badet::detail::require_positive(scale, "Loss", "scale");
    return {k, scale};
  }
};

/// A loss by name ("trivial", "huber", "cauchy", "tukey", "soft_l1", "arctan"); nullopt otherwise.
inline std::optional<Loss> parse_loss(std::string_view name, double scale) {
  if (name == "trivial" || name == "none") return Loss::trivial();
  if (name == "huber") return Loss::huber(scale);
  if (name == "cauchy") return Loss::cauchy(scale);
  if (name == "tukey") return Loss::tukey(scale);
  if (name == "soft_l1") return Loss::soft_l1(scale);
  if (name == "arctan") return Loss::arctan(scale);
  return std::nullopt;
}

/// The Triggs correction for one residual block with squared norm s: the residual is scaled by
/// `residual_scale` and the Jacobian replaced by sqrt(rho') (J - alpha/s r r^T J), so that the
/// Gauss-Newton model matches the second-order model of rho (Triggs et al., section 4.3).
struct Corrector {
  double sqrt_rho1{1.0};
  double residual_scale{1.0};
  double alpha_sq_norm{0.0};

  Corrector(double s, const double rho[3]) {
    using std::sqrt;
    sqrt_rho1 = sqrt(rho[1]);
    // Where rho'' <= 0 (the outlier side of every loss here) the second-order term would make the
    // model Hessian indefinite: keep the first-order scaling sqrt(rho'), as Ceres does.
    if (s == 0.0 || rho[2] <= 0.0) {
      residual_scale = sqrt_rho1;
      alpha_sq_norm = 0.0;
      return;
    }
    // The smaller root of alpha^2 / 2 - alpha - rho'' s / rho' = 0; D > 1 here.
    const double D = 1.0 + 2.0 * s * rho[2] / rho[1];
    const double alpha = 1.0 - sqrt(D);
    residual_scale = sqrt_rho1 / (1.0 - alpha);
    alpha_sq_norm = alpha / s;
  }
};

}  // namespace badet::solver
