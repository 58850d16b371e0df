// Fundamental matrix estimation: x2^T F x1 = 0 from point correspondences. Minimal 7-point
// solver, Sampson-weighted normalised 8-point refit, rank 2 enforced on every model, a final
// Levenberg-Marquardt polish of the Sampson error over rank-2 matrices, and the
// oriented epipolar constraint (Chum, Werner and Matas 2004) to reject impossible models.
// Residual: the Sampson distance in pixels.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <numbers>
#include <span>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Eigenvalues>
#include <Eigen/SVD>

#include "badet/geometry/so3.hpp"
#include "badet/ransac/ransac.hpp"
#include "badet/ransac/two_view.hpp"

namespace badet::ransac {

namespace detail {

/// The real roots of c3 a^3 + c2 a^2 + c1 a + c0 (up to 3), each refined by two Newton steps;
/// falls back to the quadratic or linear case when the leading coefficients vanish.
inline int real_cubic_roots(double c3, double c2, double c1, double c0, std::array<double, 3>& roots) {
  const double scale = std::max({std::abs(c3), std::abs(c2), std::abs(c1), std::abs(c0)});
  if (!(scale > 0) || !std::isfinite(scale)) return 0;
  int n = 0;
  if (std::abs(c3) < 1e-12 * scale) {
    if (std::abs(c2) < 1e-12 * scale) {
      if (std::abs(c1) < 1e-12 * scale) return 0;
      roots[0] = -c0 / c1;
      return 1;
    }
    const double disc = c1 * c1 - 4 * c2 * c0;
    if (disc < 0) return 0;
    const double q = -0.5 * (c1 + std::copysign(std::sqrt(disc), c1));
    roots[n++] = q / c2;
    if (q != 0) roots[n++] = c0 / q;
    return n;
  }
  // Depressed cubic t^3 + p t + q = 0 with a = t - b / 3.
  const double b = c2 / c3, c = c1 / c3, d = c0 / c3;
  const double p = c - b * b / 3;
  const double q = 2 * b * b * b / 27 - b * c / 3 + d;
  const double disc = q * q / 4 + p * p * p / 27;
  if (disc > 0) {
    const double s = std::sqrt(disc);
    roots[n++] = std::cbrt(-q / 2 + s) + std::cbrt(-q / 2 - s) - b / 3;
  } else if (p < 0) {
    const double r = 2 * std::sqrt(-p / 3);
    const double phi = std::acos(std::clamp(3 * q / (p * r), -1.0, 1.0)) / 3;
    for (int k = 0; k < 3; ++k) roots[n++] = r * std::cos(phi - 2 * std::numbers::pi * k / 3) - b / 3;
  } else {
    roots[n++] = -b / 3;
  }
  for (int k = 0; k < n; ++k) {
    double& a = roots[static_cast<std::size_t>(k)];
    for (int it = 0; it < 2; ++it) {
      const double f = ((c3 * a + c2) * a + c1) * a + c0;
      const double df = (3 * c3 * a + 2 * c2) * a + c1;
      if (df != 0) a -= f / df;
    }
  }
  return n;
}

/// The closest rank-2 matrix in the Frobenius norm (smallest singular value set to zero).
inline Eigen::Matrix3d enforce_rank2(const Eigen::Matrix3d& F) {
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(F, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Vector3d s = svd.singularValues();
  s[2] = 0;
  return svd.matrixU() * s.asDiagonal() * svd.matrixV().transpose();
}

/// The epipole in image 2 of F (F^T e2 = 0): the largest cross product of two columns of F.
inline Eigen::Vector3d left_epipole(const Eigen::Matrix3d& F) {
  const std::array<Eigen::Vector3d, 3> c = {F.col(0).cross(F.col(1)), F.col(0).cross(F.col(2)),
                                            F.col(1).cross(F.col(2))};
  std::size_t best = 0;
  for (std::size_t k = 1; k < 3; ++k) {
    if (c[k].squaredNorm() > c[best].squaredNorm()) best = k;
  }
  return c[best];
}

}  // namespace detail

/// Estimator of a fundamental matrix F (3x3, rank 2, unit Frobenius norm) with x2^T F x1 = 0.
class FundamentalEstimator {
 public:
  using Model = Eigen::Matrix3d;
  static constexpr int sample_size = 7;
  static constexpr int max_models = 3;
  /// What Scoring::automatic picks. A fundamental matrix's inlier band (3 px of Sampson distance)
  /// holds many wrong models with a support close to the right one's; MAGSAC++'s marginalised
  /// loss and weighted polish tell them apart more often than the truncated quadratic (the real
  /// pairs of docs/ransac.md, averaged over seeds).
  static constexpr Scoring default_scoring = Scoring::magsac;

  /// Throws std::invalid_argument when sizes differ or a coordinate is not finite.
  FundamentalEstimator(std::span<const Eigen::Vector2d> x1, std::span<const Eigen::Vector2d> x2)
      : x1_(x1.begin(), x1.end()), x2_(x2.begin(), x2.end()) {
    detail::check_correspondences(x1, x2, "FundamentalEstimator");
    T1_ = detail::normalising_transform(x1);
    T2_ = detail::normalising_transform(x2);
    n1_ = detail::apply(T1_, x1);
    n2_ = detail::apply(T2_, x2);
    degenerate_ = detail::correspondences_degenerate<sample_size>(
        x1.size(), true, [&](std::size_t i) { return x1[i]; }, [&](std::size_t i) { return x2[i]; });
  }

  int num_data() const { return static_cast<int>(x1_.size()); }

  /// See DataCheckingEstimator: fewer than 7 distinct correspondences, or an image's points on a
  /// line (decided in the constructor: a run allocates nothing).
  bool data_is_degenerate() const { return degenerate_; }

  /// The 7-point algorithm (Hartley and Zisserman, Sec. 11.1.2) in normalised coordinates: the
  /// 2-dimensional null space F1, F2 of the epipolar constraints and the real roots a of
  /// det(a F1 + (1 - a) F2) = 0. Models that violate the oriented epipolar constraint on the
  /// sample are dropped.
  int minimal_solve(std::span<const int> s, Model* out) const {
    Eigen::Matrix<double, 7, 9> A;
    for (int k = 0; k < 7; ++k) A.row(k) = constraint_row(s[static_cast<std::size_t>(k)]);
    Eigen::Matrix<double, 9, 2> N;
    if (!detail::null_space<7>(A, N)) return 0;
    const Eigen::Matrix3d F1 = from_vector(N.col(0));
    const Eigen::Matrix3d F2 = from_vector(N.col(1));
    auto det_at = [&](double a) { return (a * F1 + (1 - a) * F2).determinant(); };
    // det is a cubic in a: interpolate it at a = 0, 1, -1, 2.
    const double d0 = det_at(0), d1 = det_at(1), dm = det_at(-1), d2 = det_at(2);
    const double c2 = (d1 + dm) / 2 - d0;
    const double c3 = (d2 - d0 - 4 * c2 - d1 + dm) / 6;
    const double c1 = (d1 - dm) / 2 - c3;
    std::array<double, 3> roots{};
    const int nr = detail::real_cubic_roots(c3, c2, c1, d0, roots);
    int count = 0;
    for (int k = 0; k < nr; ++k) {
      const double a = roots[static_cast<std::size_t>(k)];
      const Eigen::Matrix3d Fn = a * F1 + (1 - a) * F2;
      if (!Fn.allFinite() || !oriented_ok(Fn, s)) continue;
      if (denormalise(Fn, out[count])) ++count;
    }
    return count;
  }

  /// Sampson distance squared, (x2^T F x1)^2 / (|(F x1)_12|^2 + |(F^T x2)_12|^2), in pixels^2.
  double squared_residual(const Model& F, int i) const {
    return sampson_sq(F, x1_[static_cast<std::size_t>(i)], x2_[static_cast<std::size_t>(i)]);
  }

  /// One step of the Sampson-weighted normalised 8-point algorithm on at least 8 correspondences:
  /// minimises sum_i w_i (x2^T F x1)^2 / d_i with d_i the Sampson denominator of the given F
  /// (in normalised coordinates), then enforces rank 2. False with fewer points or a degenerate set.
  bool refit(std::span<const int> idx, std::span<const double> w, Model& F) const {
    if (idx.size() < 8) return false;
    const Eigen::Matrix3d Fn_prev = T2_.transpose().inverse() * F * T1_.inverse();
    detail::NormalMatrix9 acc;
    for (std::size_t k = 0; k < idx.size(); ++k) {
      const auto i = static_cast<std::size_t>(idx[k]);
      const double d = sampson_denominator(Fn_prev, n1_[i], n2_[i]);
      const double wk = w[k] / (d > 1e-12 ? d : 1e-12);
      acc.add(constraint_row(idx[k]), wk);
    }
    Eigen::Matrix<double, 9, 1> f;
    f << Fn_prev(0, 0), Fn_prev(0, 1), Fn_prev(0, 2), Fn_prev(1, 0), Fn_prev(1, 1), Fn_prev(1, 2), Fn_prev(2, 0),
        Fn_prev(2, 1), Fn_prev(2, 2);
    if (!detail::smallest_eigenvector(acc.matrix(), f)) return false;
    const Eigen::Matrix3d Fn = detail::enforce_rank2(from_vector(f));
    return denormalise(Fn, F);
  }

  /// The weighted Sampson error sum_i w_i r_i^2 (pixels) minimised over rank-2 matrices: up to 10
  /// Sampson-reweighted 8-point refits for a start (while the cost falls by more than a relative
  /// 1e-8), then Levenberg-Marquardt in normalised coordinates on the orthonormal representation
  /// Fn = U diag(cos phi, sin phi, 0) V^T (Bartoli and Sturm 2004: U, V rotations perturbed on the
  /// right and phi, 7 unknowns for the 7 degrees of freedom, rank 2 by construction), up to 10
  /// iterations or a relative decrease below 1e-6. The reweighted refits alone stop at a fixed
  /// point of the reweighting, which is not a minimum of the Sampson error (the denominators
  /// depend on F). False when no fit succeeds.
  bool polish(std::span<const int> idx, std::span<const double> w, Model& F) const {
    if (idx.size() < 8) return false;
    double cost = weighted_sampson(F, idx, w);
    bool any = false;
    for (int it = 0; it < 10; ++it) {
      Model G = F;
      if (!refit(idx, w, G)) break;
      const double c = weighted_sampson(G, idx, w);
      if (!(c < cost)) break;
      const double decrease = (cost - c) / cost;
      F = G;
      cost = c;
      any = true;
      if (decrease < 1e-8) break;
    }
    if (!std::isfinite(cost)) return any;
    Factorised start;
    if (!factorise(T2_.transpose().inverse() * F * T1_.inverse(), start)) return any;
    using Matrix7 = Eigen::Matrix<double, 7, 7>;
    using Vector7 = Eigen::Matrix<double, 7, 1>;
    struct Problem {
      const FundamentalEstimator& est;
      std::span<const int> idx;
      std::span<const double> w;
      double s1_sq, s2_sq;
      // The Sampson residual of correspondence idx[k] and its gradient in Fn; false when undefined.
      bool residual(const Factorised& m, std::size_t k, double& r, Eigen::Matrix3d& dr_dF) const {
        const auto i = static_cast<std::size_t>(idx[k]);
        return detail::sampson_residual_gradient(m.Fn, est.n1_[i].homogeneous(), est.n2_[i].homogeneous(), s1_sq,
                                                 s2_sq, r, dr_dF);
      }
      double cost(const Factorised& m) const {
        double c = 0;
        double r = 0;
        Eigen::Matrix3d dr_dF;
        for (std::size_t k = 0; k < idx.size(); ++k) {
          if (!residual(m, k, r, dr_dF)) return std::numeric_limits<double>::infinity();
          c += w[k] * r * r;
        }
        return c;
      }
      void linearize(const Factorised& m, Matrix7& JtJ, Vector7& Jtr) const {
        // dFn/dparam: U hat(e_k) S V^T for U's perturbation, -U S hat(e_k) V^T for V's, and
        // U diag(-sin phi, cos phi, 0) V^T for phi.
        const Eigen::Matrix3d S = Factorised::singular_values(m.phi).asDiagonal();
        std::array<Eigen::Matrix3d, 7> dF;
        for (int k = 0; k < 3; ++k) {
          const Eigen::Matrix3d hk = SO3<double>::hat(Eigen::Vector3d::Unit(k));
          dF[static_cast<std::size_t>(k)] = m.U * hk * S * m.V.transpose();
          dF[static_cast<std::size_t>(3 + k)] = -m.U * S * hk * m.V.transpose();
        }
        dF[6] = m.U * Eigen::Vector3d(-std::sin(m.phi), std::cos(m.phi), 0).asDiagonal() * m.V.transpose();
        double r = 0;
        Eigen::Matrix3d dr_dF;
        for (std::size_t k = 0; k < idx.size(); ++k) {
          if (!residual(m, k, r, dr_dF)) continue;
          Vector7 J;
          for (int p = 0; p < 7; ++p) J[p] = dr_dF.cwiseProduct(dF[static_cast<std::size_t>(p)]).sum();
          JtJ.noalias() += w[k] * J * J.transpose();
          Jtr.noalias() += w[k] * J * r;
        }
      }
      Factorised retract(const Factorised& m, const Vector7& step) const {
        Factorised c;
        c.U = m.U * SO3<double>::exp(step.head<3>()).matrix();
        c.V = m.V * SO3<double>::exp(step.segment<3>(3)).matrix();
        c.phi = m.phi + step[6];
        c.compose();
        return c;
      }
    };
    const double s1 = T1_(0, 0), s2 = T2_(0, 0);
    Problem problem{*this, idx, w, s1 * s1, s2 * s2};
    const double start_cost = problem.cost(start);
    if (!std::isfinite(start_cost)) return any;
    detail::polish_damped<7>(problem, start, start_cost, max_lm_iterations, lm_relative_decrease);
    return denormalise(start.Fn, F) || any;
  }

  /// True when every correspondence in `idx` lies on the same side of the epipole in image 2,
  /// as points in front of both cameras must (the oriented epipolar constraint).
  bool oriented_ok(const Eigen::Matrix3d& Fn, std::span<const int> idx) const {
    const Eigen::Vector3d e2 = detail::left_epipole(Fn);
    double first = 0;
    for (int i : idx) {
      const auto u = static_cast<std::size_t>(i);
      const double s = e2.cross(n2_[u].homogeneous()).dot(Fn * n1_[u].homogeneous());
      if (first == 0) first = s;
      else if (s * first < 0) return false;
    }
    return true;
  }

 private:
  static constexpr int max_lm_iterations = 10;
  static constexpr double lm_relative_decrease = 1e-6;

  /// A rank-2 matrix as U diag(cos phi, sin phi, 0) V^T with U, V rotations (the polish's state).
  struct Factorised {
    Eigen::Matrix3d U, V, Fn;
    double phi = 0;
    static Eigen::Vector3d singular_values(double phi) { return {std::cos(phi), std::sin(phi), 0}; }
    /// Fn from U, V and phi.
    void compose() { Fn = U * singular_values(phi).asDiagonal() * V.transpose(); }
  };

  // The orthonormal representation of Fn (its rank-2 part), false when not finite.
  static bool factorise(const Eigen::Matrix3d& Fn, Factorised& out) {
    if (!Fn.allFinite()) return false;
    const Eigen::JacobiSVD<Eigen::Matrix3d> svd(Fn, Eigen::ComputeFullU | Eigen::ComputeFullV);
    out.U = svd.matrixU();
    out.V = svd.matrixV();
    // The third columns multiply the zero singular value: flipping them makes U and V rotations
    // without changing the matrix.
    if (out.U.determinant() < 0) out.U.col(2) *= -1;
    if (out.V.determinant() < 0) out.V.col(2) *= -1;
    const Eigen::Vector3d sv = svd.singularValues();
    if (!(sv[0] > 0)) return false;
    out.phi = std::atan2(sv[1], sv[0]);
    out.compose();
    return true;
  }

  static double sampson_denominator(const Eigen::Matrix3d& F, const Eigen::Vector2d& p, const Eigen::Vector2d& q) {
    const Eigen::Vector3d Fp = F * p.homogeneous();
    const Eigen::Vector3d Ftq = F.transpose() * q.homogeneous();
    return Fp.x() * Fp.x() + Fp.y() * Fp.y() + Ftq.x() * Ftq.x() + Ftq.y() * Ftq.y();
  }

  static double sampson_sq(const Eigen::Matrix3d& F, const Eigen::Vector2d& p, const Eigen::Vector2d& q) {
    const Eigen::Vector3d Fp = F * p.homogeneous();
    const double e = q.homogeneous().dot(Fp);
    const double d = Fp.x() * Fp.x() + Fp.y() * Fp.y() + (F(0, 0) * q.x() + F(1, 0) * q.y() + F(2, 0)) *
                                                             (F(0, 0) * q.x() + F(1, 0) * q.y() + F(2, 0)) +
                     (F(0, 1) * q.x() + F(1, 1) * q.y() + F(2, 1)) * (F(0, 1) * q.x() + F(1, 1) * q.y() + F(2, 1));
    if (!(d > 0)) return std::numeric_limits<double>::max();
    return e * e / d;
  }

  double weighted_sampson(const Model& F, std::span<const int> idx, std::span<const double> w) const {
    double c = 0;
    for (std::size_t k = 0; k < idx.size(); ++k) c += w[k] * squared_residual(F, idx[k]);
    return c;
  }

  Eigen::Matrix<double, 1, 9> constraint_row(int i) const {
    const auto& p = n1_[static_cast<std::size_t>(i)];
    const auto& q = n2_[static_cast<std::size_t>(i)];
    Eigen::Matrix<double, 1, 9> r;
    r << q.x() * p.x(), q.x() * p.y(), q.x(), q.y() * p.x(), q.y() * p.y(), q.y(), p.x(), p.y(), 1;
    return r;
  }

  static Eigen::Matrix3d from_vector(const Eigen::Matrix<double, 9, 1>& h) {
    Eigen::Matrix3d F;
    F << h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8];
    return F;
  }

  // Fn (normalised) -> F (pixels) = T2^T Fn T1, unit norm; false when not finite.
  bool denormalise(const Eigen::Matrix3d& Fn, Model& F) const {
    Eigen::Matrix3d P = T2_.transpose() * Fn * T1_;
    const double norm = P.norm();
    if (!(norm > 0) || !P.allFinite()) return false;
    F = P / norm;
    return true;
  }

  std::vector<Eigen::Vector2d> x1_, x2_, n1_, n2_;
  bool degenerate_{false};  // data_is_degenerate
  Eigen::Matrix3d T1_, T2_;
};

static_assert(Estimator<FundamentalEstimator> && RefittingEstimator<FundamentalEstimator> &&
              PolishingEstimator<FundamentalEstimator>);

/// RANSAC fundamental matrix with x2^T F x1 = 0, threshold on the Sampson distance in pixels.
/// `quality` as for find_homography. Throws std::invalid_argument on mismatched sizes,
/// non-finite coordinates or invalid options; degenerate data give a status.
inline TwoViewResult<Eigen::Matrix3d> find_fundamental(std::span<const Eigen::Vector2d> x1,
                                                       std::span<const Eigen::Vector2d> x2,
                                                       const RansacOptions& options = {},
                                                       std::span<const double> quality = {}) {
  const FundamentalEstimator est(x1, x2);
  return detail::run_two_view(est, options, quality, "find_fundamental");
}

}  // namespace badet::ransac
