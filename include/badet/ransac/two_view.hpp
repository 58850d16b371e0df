// Pieces shared by the two-view estimators: input checks, Hartley normalisation, the null space
// of a small linear system, and the result of the find_* convenience functions.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <span>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <Eigen/LU>

#include "badet/common/error.hpp"
#include "badet/ransac/ransac.hpp"

namespace badet::ransac {

/// A two-view model with the inlier mask and statistics of the run that found it.
template <class Model>
struct TwoViewResult {
  Model model{};
  std::vector<std::uint8_t> inlier_mask;  ///< one entry per correspondence, 1 for an inlier
  RansacStats stats{};
  bool ok() const { return stats.status == RansacStatus::success; }
};

namespace detail {

/// Checks a set of correspondences: equal sizes and finite coordinates.
inline void check_correspondences(std::span<const Eigen::Vector2d> x1, std::span<const Eigen::Vector2d> x2,
                                  std::string_view where) {
  if (x1.size() != x2.size()) {
    badet::detail::require(false, where,
                           "x1 and x2 must have the same size, got " + std::to_string(x1.size()) + " and " +
                               std::to_string(x2.size()));
  }
  for (std::size_t i = 0; i < x1.size(); ++i) {
    if (!x1[i].allFinite()) badet::detail::require(false, where, "x1[" + std::to_string(i) + "] must be finite");
    if (!x2[i].allFinite()) badet::detail::require(false, where, "x2[" + std::to_string(i) + "] must be finite");
  }
}

/// Hartley's normalisation (1997): the similarity T that moves the centroid to the origin and
/// scales the mean distance from it to sqrt(2). Identity when the points coincide.
inline Eigen::Matrix3d normalising_transform(std::span<const Eigen::Vector2d> x) {
  Eigen::Vector2d c = Eigen::Vector2d::Zero();
  for (const auto& p : x) c += p;
  if (!x.empty()) c /= static_cast<double>(x.size());
  double d = 0;
  for (const auto& p : x) d += (p - c).norm();
  if (!x.empty()) d /= static_cast<double>(x.size());
  const double s = d > 0 ? std::sqrt(2.0) / d : 1.0;
  Eigen::Matrix3d T;
  T << s, 0, -s * c.x(), 0, s, -s * c.y(), 0, 0, 1;
  return T;
}

inline std::vector<Eigen::Vector2d> apply(const Eigen::Matrix3d& T, std::span<const Eigen::Vector2d> x) {
  std::vector<Eigen::Vector2d> out(x.size());
  for (std::size_t i = 0; i < x.size(); ++i) out[i] = T(0, 0) * x[i] + T.block<2, 1>(0, 2);
  return out;
}

/// A basis of the null space of a full-rank R x 9 matrix A (R < 9) as the columns of a 9 x (9 - R)
/// matrix, by Gaussian elimination with full pivoting. False when A is rank deficient: a pivot
/// below `rel_tol` times the largest entry of A (a degenerate sample).
template <int R>
bool null_space(Eigen::Matrix<double, R, 9> A, Eigen::Matrix<double, 9, 9 - R>& N, double rel_tol = 1e-10) {
  std::array<int, 9> col{};
  for (int j = 0; j < 9; ++j) col[static_cast<std::size_t>(j)] = j;
  const double scale = A.cwiseAbs().maxCoeff();
  if (!(scale > 0) || !std::isfinite(scale)) return false;
  for (int k = 0; k < R; ++k) {
    Eigen::Index pr = 0, pc = 0;
    const double piv = A.bottomRightCorner(R - k, 9 - k).cwiseAbs().maxCoeff(&pr, &pc);
    if (!(piv > rel_tol * scale)) return false;
    A.row(k).swap(A.row(k + static_cast<int>(pr)));
    A.col(k).swap(A.col(k + static_cast<int>(pc)));
    std::swap(col[static_cast<std::size_t>(k)], col[static_cast<std::size_t>(k + pc)]);
    A.row(k) /= A(k, k);
    for (int i = 0; i < R; ++i) {
      if (i != k) A.row(i) -= A(i, k) * A.row(k);
    }
  }
  // A = [I | B] in permuted columns: the null vectors are [-B e_j; e_j].
  N.setZero();
  for (int j = 0; j < 9 - R; ++j) {
    N(col[static_cast<std::size_t>(R + j)], j) = 1;
    for (int i = 0; i < R; ++i) N(col[static_cast<std::size_t>(i)], j) = -A(i, R + j);
  }
  return true;
}

/// Accumulates the normal matrix M = sum_i w_i a_i a_i^T of 9-vector rows a_i.
class NormalMatrix9 {
 public:
  /// A whole 9 x 9 rank-one update, column by column: 81 products that vectorise. The 45 of the
  /// upper triangle alone would run along the rows of the column-major matrix, which is slower.
  void add(const Eigen::Matrix<double, 1, 9>& a, double w) { M_.noalias() += (w * a.transpose()).lazyProduct(a); }
  /// M, made exactly symmetric (its lower triangle mirrored).
  const Eigen::Matrix<double, 9, 9>& matrix() {
    M_.triangularView<Eigen::StrictlyUpper>() = M_.transpose();
    return M_;
  }

 private:
  Eigen::Matrix<double, 9, 9> M_ = Eigen::Matrix<double, 9, 9>::Zero();
};

/// The unit eigenvector of the smallest eigenvalue of a symmetric positive semi-definite N x N
/// matrix M (the normal matrix of a linear fit), by three steps of inverse iteration from `v`
/// (the current model, normally close): each step shrinks the other components by the ratio of
/// the smallest eigenvalue to the next, (lambda_1 + d) / (lambda_2 + d), d = 1e-12 trace(M) a
/// shift that keeps the factorisation defined for exact data. False when the result is not finite.
template <int N>
bool smallest_eigenvector(const Eigen::Matrix<double, N, N>& M, Eigen::Matrix<double, N, 1>& v) {
  const double shift = 1e-12 * M.trace();
  if (!(shift > 0) || !std::isfinite(shift)) return false;
  Eigen::Matrix<double, N, N> A = M;
  A.diagonal().array() += shift;
  const Eigen::LDLT<Eigen::Matrix<double, N, N>> ldlt(A);
  if (ldlt.info() != Eigen::Success) return false;
  if (!(v.squaredNorm() > 0) || !v.allFinite()) v.setOnes();
  for (int k = 0; k < 3; ++k) {
    v = ldlt.solve(v);
    const double n = v.norm();
    if (!(n > 0) || !std::isfinite(n)) return false;
    v /= n;
  }
  return true;
}

/// True when the points p(0) .. p(n - 1) all lie on one line, to rounding: the smaller principal
/// spread (square root of the centred scatter's smaller eigenvalue) is at most 1e-7 of the larger
/// plus 16 eps of the largest coordinate magnitude (the rounding of exactly collinear
/// coordinates). The smaller eigenvalue is itself known to about 4 eps of the larger, so the
/// spread ratio of exactly collinear points can read up to 2 sqrt(eps) = 3e-8.
template <class Point>
bool points_collinear(std::size_t n, Point&& p) {
  if (n == 0) return true;
  Eigen::Vector2d mean = Eigen::Vector2d::Zero();
  double magnitude = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const Eigen::Vector2d q = p(i);
    mean += q;
    magnitude = std::max(magnitude, q.cwiseAbs().maxCoeff());
  }
  mean /= static_cast<double>(n);
  Eigen::Matrix2d scatter = Eigen::Matrix2d::Zero();
  for (std::size_t i = 0; i < n; ++i) {
    const Eigen::Vector2d d = p(i) - mean;
    scatter += d * d.transpose();
  }
  scatter /= static_cast<double>(n);
  // Eigenvalues of the symmetric 2 x 2 scatter: centre +- radius of its Mohr circle.
  const double centre = (scatter(0, 0) + scatter(1, 1)) / 2;
  const double radius = std::hypot((scatter(0, 0) - scatter(1, 1)) / 2, scatter(0, 1));
  const double larger = std::sqrt(centre + radius);
  const double smaller = std::sqrt(std::max(0.0, centre - radius));
  return smaller <= 1e-7 * larger + 16 * std::numeric_limits<double>::epsilon() * magnitude;
}

/// True when n correspondences (p1(i), p2(i)) determine no two-view model from samples of M:
/// fewer than M distinct correspondences, or, with `lines`, every point of one image on a line
/// (the scene points then lie on a plane through that camera's centre, and neither a homography
/// nor a fundamental matrix is determined).
template <int M, class Point1, class Point2>
bool correspondences_degenerate(std::size_t n, bool lines, Point1&& p1, Point2&& p2) {
  if (lines && (points_collinear(n, p1) || points_collinear(n, p2))) return true;
  // Counts distinct correspondences until M are found (usually among the first M), on the stack:
  // the estimators run this in their constructors, once per RANSAC call of the matcher.
  std::array<std::array<double, 4>, M> seen{};
  const auto end = [&](int k) { return seen.begin() + k; };
  int distinct = 0;
  for (std::size_t i = 0; i < n && distinct < M; ++i) {
    const Eigen::Vector2d a = p1(i), b = p2(i);
    const std::array<double, 4> row{a.x(), a.y(), b.x(), b.y()};
    if (std::find(seen.begin(), end(distinct), row) == end(distinct)) seen[static_cast<std::size_t>(distinct++)] = row;
  }
  return distinct < M;
}

/// The inlier mask of a run.
inline std::vector<std::uint8_t> mask_of(std::span<const int> inliers, std::size_t n) {
  std::vector<std::uint8_t> mask(n, 0);
  for (int i : inliers) mask[static_cast<std::size_t>(i)] = 1;
  return mask;
}

/// Runs RANSAC on an estimator and packs the result; `quality` (higher is better, one per datum)
/// switches on PROSAC when not empty.
template <class E>
TwoViewResult<typename E::Model> run_two_view(const E& est, const RansacOptions& options,
                                              std::span<const double> quality, std::string_view where) {
  if (!quality.empty() && quality.size() != static_cast<std::size_t>(est.num_data())) {
    badet::detail::require(false, where, "quality must have one entry per correspondence");
  }
  std::vector<int> order;
  if (!quality.empty()) order = order_by_quality(quality);
  Ransac<E> r(options);
  const auto res = r.run(est, order);
  TwoViewResult<typename E::Model> out;
  out.model = res.model;
  out.stats = res.stats;
  out.inlier_mask = mask_of(res.ok() ? r.inliers() : std::span<const int>{}, static_cast<std::size_t>(est.num_data()));
  return out;
}

/// The Sampson residual r = e / sqrt(d) of the epipolar constraint x2^T M x1 = 0 and its gradient
/// dr/dM, with e = x2^T M x1 and d = s2^2 |(M x1)_xy|^2 + s1^2 |(M^T x2)_xy|^2 (homogeneous x1,
/// x2). The scales s1^2, s2^2 let points normalised by x_n = s (x - c) give the Sampson distance of
/// the original pixels (1 for no scaling). False when d is not positive.
inline bool sampson_residual_gradient(const Eigen::Matrix3d& M, const Eigen::Vector3d& x1, const Eigen::Vector3d& x2,
                                      double s1_sq, double s2_sq, double& r, Eigen::Matrix3d& dr_dM) {
  const Eigen::Vector3d Mx1 = M * x1;
  const Eigen::Vector3d Mtx2 = M.transpose() * x2;
  const double e = x2.dot(Mx1);
  const double d = s2_sq * Mx1.head<2>().squaredNorm() + s1_sq * Mtx2.head<2>().squaredNorm();
  if (!(d > 0)) return false;
  const double sd = std::sqrt(d);
  // dr/dM = x2 x1^T / sqrt(d) - e / (2 d^1.5) dd/dM.
  Eigen::Matrix3d dd = Eigen::Matrix3d::Zero();
  for (int a = 0; a < 2; ++a) dd.row(a) += 2 * s2_sq * Mx1[a] * x1.transpose();
  for (int b = 0; b < 2; ++b) dd.col(b) += 2 * s1_sq * Mtx2[b] * x2;
  dr_dM = x2 * x1.transpose() / sd - e / (2 * d * sd) * dd;
  r = e / sd;
  return true;
}

/// The Levenberg-Marquardt loop of the estimators' final polish, on P unknowns held on the stack.
/// The problem gives `linearize(state, JtJ, Jtr)` (the Gauss-Newton normal equations at `state`),
/// `retract(state, step)` (the state moved by a tangent step) and `cost(state)`. Each iteration
/// solves (JtJ + lambda (diag(JtJ) + 1e-12)) step = -Jtr, trying up to 10 dampings (lambda x 10
/// after a rejected step, / 10 after an accepted one, from 1e-4, floor 1e-12); it stops when an
/// accepted step lowers the cost by less than `relative_decrease` of it, when no damping lowers
/// it, or after `max_iterations`. Not solver::solve: that driver sizes its buffers at run time
/// and this polish runs once per RANSAC model inside loops that allocate nothing
/// (test_ransac_no_alloc). Returns the final cost; `state` holds the best state found.
template <int P, class Problem, class State>
double polish_damped(Problem& problem, State& state, double cost, int max_iterations, double relative_decrease) {
  using MatrixP = Eigen::Matrix<double, P, P>;
  using VectorP = Eigen::Matrix<double, P, 1>;
  double lambda = 1e-4;
  for (int iter = 0; iter < max_iterations; ++iter) {
    MatrixP JtJ = MatrixP::Zero();
    VectorP Jtr = VectorP::Zero();
    problem.linearize(state, JtJ, Jtr);
    bool improved = false;
    for (int attempt = 0; attempt < 10 && !improved; ++attempt) {
      MatrixP A = JtJ;
      A.diagonal() += lambda * (JtJ.diagonal().array() + 1e-12).matrix();
      const VectorP step = A.ldlt().solve(-Jtr);
      State candidate = problem.retract(state, step);
      const double c = problem.cost(candidate);
      if (c < cost) {
        const double decrease = (cost - c) / cost;
        state = candidate;
        cost = c;
        lambda = std::max(lambda * 0.1, 1e-12);
        improved = true;
        if (decrease < relative_decrease) iter = max_iterations;
      } else {
        lambda *= 10;
      }
    }
    if (!improved) break;
  }
  return cost;
}

}  // namespace detail
}  // namespace badet::ransac
