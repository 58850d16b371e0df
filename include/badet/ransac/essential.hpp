// Essential matrix estimation with known intrinsics: the relative pose (R, t) of two calibrated
// views, p_2 = R p_1 + t, |t| = 1, E = [t]x R, x2^T E x1 = 0 on normalised image coordinates.
// This is BA-Det's case of a rigid object seen in two frames by a calibrated camera.
// Minimal 5-point solver (Stewenius, Engels and Nister 2006: Groebner basis with an action
// matrix), decomposition into the four (R, t) candidates with cheirality selection, linear
// 8-point refit, and a final Levenberg-Marquardt refinement of the Sampson error over (R, t).
// Residual: the Sampson distance in normalised coordinates.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <span>
#include <string>
#include <string_view>
#include <type_traits>
#include <vector>

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <Eigen/Eigenvalues>
#include <Eigen/LU>
#include <Eigen/QR>
#include <Eigen/SVD>

#include "badet/geometry/camera.hpp"
#include "badet/geometry/so3.hpp"
#include "badet/ransac/ransac.hpp"
#include "badet/ransac/two_view.hpp"

namespace badet::ransac {

/// A relative pose: p_2 = R p_1 + t with |t| = 1, and its essential matrix E = [t]x R.
struct RelativePose {
  Eigen::Matrix3d E = Eigen::Matrix3d::Zero();
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  Eigen::Vector3d t = Eigen::Vector3d::UnitX();
};

namespace detail {

/// The monomials x^a y^b z^c of degree <= 3 in the order of the 5-point solver: the ten cubics
/// x^3 x^2y x^2z xy^2 xyz xz^2 y^3 y^2z yz^2 z^3, then x^2 xy xz y^2 yz z^2 x y z 1.
inline constexpr std::array<std::array<int, 3>, 20> monomial_exponents = {
    {{3, 0, 0}, {2, 1, 0}, {2, 0, 1}, {1, 2, 0}, {1, 1, 1}, {1, 0, 2}, {0, 3, 0}, {0, 2, 1}, {0, 1, 2}, {0, 0, 3},
     {2, 0, 0}, {1, 1, 0}, {1, 0, 1}, {0, 2, 0}, {0, 1, 1}, {0, 0, 2}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1}, {0, 0, 0}}};

constexpr int monomial_index(int a, int b, int c) {
  for (int k = 0; k < 20; ++k) {
    const auto& e = monomial_exponents[static_cast<std::size_t>(k)];
    if (e[0] == a && e[1] == b && e[2] == c) return k;
  }
  return -1;
}

// monomial_products[i][j]: the index of (monomial i) * (monomial j), -1 above degree 3.
constexpr std::array<std::array<int, 20>, 20> make_monomial_products() {
  std::array<std::array<int, 20>, 20> t{};
  for (std::size_t i = 0; i < 20; ++i) {
    for (std::size_t j = 0; j < 20; ++j) {
      const auto& a = monomial_exponents[i];
      const auto& b = monomial_exponents[j];
      t[i][j] = monomial_index(a[0] + b[0], a[1] + b[1], a[2] + b[2]);
    }
  }
  return t;
}
inline constexpr auto monomial_products = make_monomial_products();

/// A polynomial of degree <= 3 in (x, y, z), coefficients in `monomial_exponents` order.
struct Poly3 {
  std::array<double, 20> c{};

  static Poly3 linear(double x, double y, double z, double one) {
    Poly3 p;
    p.c[16] = x;
    p.c[17] = y;
    p.c[18] = z;
    p.c[19] = one;
    return p;
  }
  Poly3& operator+=(const Poly3& o) {
    for (std::size_t k = 0; k < 20; ++k) c[k] += o.c[k];
    return *this;
  }
  Poly3& operator-=(const Poly3& o) {
    for (std::size_t k = 0; k < 20; ++k) c[k] -= o.c[k];
    return *this;
  }
  friend Poly3 operator+(Poly3 a, const Poly3& b) { return a += b; }
  friend Poly3 operator-(Poly3 a, const Poly3& b) { return a -= b; }
  friend Poly3 operator*(double s, Poly3 a) {
    for (auto& v : a.c) v *= s;
    return a;
  }
  /// The product; the caller guarantees a degree of at most 3. The monomials are ordered by
  /// decreasing degree, so each factor's terms start at its first nonzero coefficient: a linear
  /// times a quadratic factor takes 4 x 10 products instead of 20 x 20 (the same sums in the same
  /// order: only zero terms are skipped).
  friend Poly3 operator*(const Poly3& a, const Poly3& b) {
    Poly3 r;
    const std::size_t jb = b.first_nonzero();
    for (std::size_t i = a.first_nonzero(); i < 20; ++i) {
      if (a.c[i] == 0) continue;
      for (std::size_t j = jb; j < 20; ++j) {
        const int k = monomial_products[i][j];
        if (k >= 0) r.c[static_cast<std::size_t>(k)] += a.c[i] * b.c[j];
      }
    }
    return r;
  }
  std::size_t first_nonzero() const {
    std::size_t i = 0;
    while (i < 20 && c[i] == 0) ++i;
    return i;
  }
};

/// Depths (d1, d2) of the two rays f1, f2 of a correspondence under (R, t): d2 f2 = d1 R f1 + t,
/// in the least-squares sense. False for parallel rays.
inline bool triangulate_depths(const Eigen::Matrix3d& R, const Eigen::Vector3d& t, const Eigen::Vector3d& f1,
                               const Eigen::Vector3d& f2, double& d1, double& d2) {
  const Eigen::Vector3d a = R * f1;
  const double aa = a.squaredNorm(), bb = f2.squaredNorm(), ab = a.dot(f2);
  const double at = a.dot(t), bt = f2.dot(t);
  const double det = aa * bb - ab * ab;
  if (!(det > 1e-14 * aa * bb)) return false;
  d1 = (-at * bb + ab * bt) / det;
  d2 = (aa * bt - ab * at) / det;
  return true;
}

/// Sampson distance squared of f2^T E f1 = 0 (homogeneous normalised coordinates), the largest
/// double when it is undefined.
inline double sampson_squared(const Eigen::Matrix3d& E, const Eigen::Vector3d& f1, const Eigen::Vector3d& f2) {
  // Written out in scalars: it runs once per datum per scored model, and the generic 3 x 3
  // products were not inlined.
  const double a0 = E(0, 0) * f1[0] + E(0, 1) * f1[1] + E(0, 2) * f1[2];
  const double a1 = E(1, 0) * f1[0] + E(1, 1) * f1[1] + E(1, 2) * f1[2];
  const double a2 = E(2, 0) * f1[0] + E(2, 1) * f1[1] + E(2, 2) * f1[2];
  const double b0 = E(0, 0) * f2[0] + E(1, 0) * f2[1] + E(2, 0) * f2[2];
  const double b1 = E(0, 1) * f2[0] + E(1, 1) * f2[1] + E(2, 1) * f2[2];
  const double e = f2[0] * a0 + f2[1] * a1 + f2[2] * a2;
  const double d = a0 * a0 + a1 * a1 + b0 * b0 + b1 * b1;
  if (!(d > 0)) return std::numeric_limits<double>::max();
  return e * e / d;
}

/// |E f1|_xy^2 + |E^T f2|_xy^2, the Sampson normalisation of the linear residual f2^T E f1,
/// bounded below by 1e-12: the inverse weight that turns a linear fit into a Sampson-weighted one.
inline double sampson_denominator(const Eigen::Matrix3d& E, const Eigen::Vector3d& f1, const Eigen::Vector3d& f2) {
  const Eigen::Vector3d Ef1 = E * f1;
  const Eigen::Vector3d Etf2 = E.transpose() * f2;
  const double d = Ef1.head<2>().squaredNorm() + Etf2.head<2>().squaredNorm();
  return d > 1e-12 ? d : 1e-12;
}

/// Levenberg-Marquardt on sum_k w_k r_k^2, r_k the Sampson distance of correspondence idx[k],
/// over the rotation R Exp(axes * a) (NR right-perturbation axes: the identity for a general
/// rotation, e_y for the upright model) and the unit t (two tangent directions). Stops when a
/// step lowers the cost by less than a relative `relative_decrease`, or after `max_iterations`.
template <int NR>
bool polish_relative_pose(std::span<const Eigen::Vector3d> f1s, std::span<const Eigen::Vector3d> f2s,
                          std::span<const int> idx, std::span<const double> w, const Eigen::Matrix<double, 3, NR>& axes,
                          int max_iterations, double relative_decrease, RelativePose& model) {
  constexpr int P = NR + 2;
  using MatrixP = Eigen::Matrix<double, P, P>;
  using VectorP = Eigen::Matrix<double, P, 1>;
  struct Problem {
    std::span<const Eigen::Vector3d> f1s, f2s;
    std::span<const int> idx;
    std::span<const double> w;
    const Eigen::Matrix<double, 3, NR>& axes;
    Eigen::Matrix3d B;  ///< (two tangent directions of t, t) at the last linearisation

    double cost(const RelativePose& m) const {
      double c = 0;
      for (std::size_t k = 0; k < idx.size(); ++k) {
        const auto i = static_cast<std::size_t>(idx[k]);
        c += w[k] * sampson_squared(m.E, f1s[i], f2s[i]);
      }
      return c;
    }
    void linearize(const RelativePose& cur, MatrixP& JtJ, VectorP& Jtr) {
      // Tangent basis of t and dE/dparam.
      B.col(2) = cur.t;
      B.col(0) = cur.t.unitOrthogonal();
      B.col(1) = cur.t.cross(B.col(0));
      std::array<Eigen::Matrix3d, P> dE;
      const Eigen::Matrix3d tx = SO3<double>::hat(cur.t);
      for (int k = 0; k < NR; ++k) dE[static_cast<std::size_t>(k)] = tx * cur.R * SO3<double>::hat(axes.col(k));
      for (int k = 0; k < 2; ++k) dE[static_cast<std::size_t>(NR + k)] = SO3<double>::hat(B.col(k)) * cur.R;
      for (std::size_t k = 0; k < idx.size(); ++k) {
        const auto i = static_cast<std::size_t>(idx[k]);
        double r = 0;
        Eigen::Matrix3d dr_dE;
        if (!sampson_residual_gradient(cur.E, f1s[i], f2s[i], 1.0, 1.0, r, dr_dE)) continue;
        VectorP J;
        for (int p = 0; p < P; ++p) J[p] = dr_dE.cwiseProduct(dE[static_cast<std::size_t>(p)]).sum();
        JtJ.noalias() += w[k] * J * J.transpose();
        Jtr.noalias() += w[k] * J * r;
      }
    }
    RelativePose retract(const RelativePose& cur, const VectorP& step) const {
      RelativePose cand;
      cand.R = cur.R * SO3<double>::exp(axes * step.template head<NR>()).matrix();
      cand.t = (cur.t + B.col(0) * step[NR] + B.col(1) * step[NR + 1]).normalized();
      cand.E = SO3<double>::hat(cand.t) * cand.R;
      return cand;
    }
  };
  Problem problem{f1s, f2s, idx, w, axes, Eigen::Matrix3d::Zero()};
  const double cost = problem.cost(model);
  if (!std::isfinite(cost)) return false;
  polish_damped<P>(problem, model, cost, max_iterations, relative_decrease);
  return true;
}

/// Calibrated correspondences as homogeneous normalised coordinates f = (x, y, 1), and what every
/// relative-pose estimator computes from them: the Sampson residual and the cheirality count.
class CalibratedCorrespondences {
 public:
  /// Throws std::invalid_argument (naming `where`) when sizes differ or a coordinate is not finite.
  /// `sample_size` is the derived estimator's, for data_is_degenerate.
  template <int SampleSize>
  CalibratedCorrespondences(std::span<const Eigen::Vector2d> x1, std::span<const Eigen::Vector2d> x2,
                            std::string_view where, std::integral_constant<int, SampleSize> /*sample_size*/) {
    check_correspondences(x1, x2, where);
    f1_.reserve(x1.size());
    f2_.reserve(x2.size());
    for (std::size_t i = 0; i < x1.size(); ++i) {
      f1_.push_back(x1[i].homogeneous());
      f2_.push_back(x2[i].homogeneous());
    }
    // Only too few distinct correspondences count here: points on one image line are left to the
    // samples, which keep or reject each minimal fit on its own (the pipeline's matcher meets such
    // RoI pairs, a row of grid cells, and its results stay those of the samples).
    degenerate_ = correspondences_degenerate<SampleSize>(
        x1.size(), false, [&](std::size_t i) { return x1[i]; }, [&](std::size_t i) { return x2[i]; });
  }

  /// See DataCheckingEstimator: fewer distinct correspondences than a sample (decided in the
  /// constructor: a run allocates nothing).
  bool data_is_degenerate() const { return degenerate_; }

  int num_data() const { return static_cast<int>(f1_.size()); }

  /// Sampson distance squared of x2^T E x1 = 0, in squared normalised units.
  double squared_residual(const RelativePose& model, int i) const {
    return sampson_squared(model.E, f1_[static_cast<std::size_t>(i)], f2_[static_cast<std::size_t>(i)]);
  }

  /// How many of the correspondences in `idx` triangulate in front of both cameras under pose.
  int count_in_front(const RelativePose& pose, std::span<const int> idx) const {
    return count_in_front_both_signs(pose.R, pose.t, idx)[0];
  }

  /// The counts of count_in_front under (R, t) and under (R, -t), in one pass: the depths are
  /// linear in t, so flipping t flips both signs.
  std::array<int, 2> count_in_front_both_signs(const Eigen::Matrix3d& R, const Eigen::Vector3d& t,
                                               std::span<const int> idx) const {
    std::array<int, 2> n{0, 0};
    for (int i : idx) {
      double d1 = 0, d2 = 0;
      const auto u = static_cast<std::size_t>(i);
      if (!triangulate_depths(R, t, f1_[u], f2_[u], d1, d2)) continue;
      if (d1 > 0 && d2 > 0) ++n[0];
      if (d1 < 0 && d2 < 0) ++n[1];
    }
    return n;
  }

 protected:
  std::vector<Eigen::Vector3d> f1_, f2_;
  bool degenerate_{false};
};

}  // namespace detail

/// Estimator of the relative pose of two calibrated views from normalised image coordinates
/// x = K^-1 (u, v, 1) (first two entries). Residuals and the threshold are in the same units.
class EssentialEstimator : public detail::CalibratedCorrespondences {
 public:
  using Model = RelativePose;
  static constexpr int sample_size = 5;
  static constexpr int max_models = 10;

  /// Throws std::invalid_argument when sizes differ or a coordinate is not finite.
  EssentialEstimator(std::span<const Eigen::Vector2d> x1, std::span<const Eigen::Vector2d> x2)
      : CalibratedCorrespondences(x1, x2, "EssentialEstimator", std::integral_constant<int, sample_size>{}) {}

  /// The 5-point solver: up to 10 essential matrices from the 4-dimensional null space of the
  /// epipolar constraints, the cubic constraints det(E) = 0 and 2 E E^T E - tr(E E^T) E = 0, and
  /// the action matrix of x on C[x, y, z] / I, whose real eigenvalues are the solutions' x (y
  /// and z then follow linearly); each E is decomposed and kept with the (R, t) that puts all
  /// five points in front of both cameras.
  int minimal_solve(std::span<const int> s, Model* out) const {
    Eigen::Matrix<double, 5, 9> A;
    for (int k = 0; k < 5; ++k) A.row(k) = constraint_row(s[static_cast<std::size_t>(k)]);
    Eigen::Matrix<double, 9, 4> N;
    if (!detail::null_space<5>(A, N)) return 0;
    using detail::Poly3;
    std::array<std::array<Poly3, 3>, 3> E;
    for (int i = 0; i < 3; ++i) {
      for (int j = 0; j < 3; ++j) {
        const int r = 3 * i + j;
        E[static_cast<std::size_t>(i)][static_cast<std::size_t>(j)] = Poly3::linear(N(r, 0), N(r, 1), N(r, 2), N(r, 3));
      }
    }
    auto e = [&](int i, int j) -> const Poly3& { return E[static_cast<std::size_t>(i)][static_cast<std::size_t>(j)]; };
    Eigen::Matrix<double, 10, 20> M;
    const Poly3 det = e(0, 0) * (e(1, 1) * e(2, 2) - e(1, 2) * e(2, 1)) -
                      e(0, 1) * (e(1, 0) * e(2, 2) - e(1, 2) * e(2, 0)) +
                      e(0, 2) * (e(1, 0) * e(2, 1) - e(1, 1) * e(2, 0));
    for (int k = 0; k < 20; ++k) M(0, k) = det.c[static_cast<std::size_t>(k)];
    std::array<std::array<Poly3, 3>, 3> EEt;
    for (int i = 0; i < 3; ++i) {
      for (int j = i; j < 3; ++j) {
        Poly3 p = e(i, 0) * e(j, 0) + e(i, 1) * e(j, 1) + e(i, 2) * e(j, 2);
        EEt[static_cast<std::size_t>(i)][static_cast<std::size_t>(j)] = p;
        EEt[static_cast<std::size_t>(j)][static_cast<std::size_t>(i)] = p;
      }
    }
    const Poly3 half_trace = 0.5 * (EEt[0][0] + EEt[1][1] + EEt[2][2]);
    for (int i = 0; i < 3; ++i) {
      for (int j = 0; j < 3; ++j) {
        const auto& Ei = EEt[static_cast<std::size_t>(i)];
        const Poly3 p = Ei[0] * e(0, j) + Ei[1] * e(1, j) + Ei[2] * e(2, j) - half_trace * e(i, j);
        for (int k = 0; k < 20; ++k) M(1 + 3 * i + j, k) = p.c[static_cast<std::size_t>(k)];
      }
    }
    // Eliminate the cubic monomials: cubics = -G * [x^2 xy xz y^2 yz z^2 x y z 1].
    const Eigen::FullPivLU<Eigen::Matrix<double, 10, 10>> lu(M.leftCols<10>());
    if (!lu.isInvertible()) return 0;
    const Eigen::Matrix<double, 10, 10> G = lu.solve(M.rightCols<10>());
    if (!G.allFinite()) return 0;
    // Action of multiplication by x on the basis b: x * b = Act * b.
    Eigen::Matrix<double, 10, 10> Act = Eigen::Matrix<double, 10, 10>::Zero();
    for (int r = 0; r < 6; ++r) Act.row(r) = -G.row(r);  // x*x^2 = x^3, x*xy = x^2y, ..., x*z^2 = xz^2
    Act(6, 0) = 1;                                      // x*x = x^2
    Act(7, 1) = 1;                                      // x*y = xy
    Act(8, 2) = 1;                                      // x*z = xz
    Act(9, 6) = 1;                                      // x*1 = x
    // Eigenvalues only: the eigenvectors' accumulation of the Schur vectors cost about a fifth
    // of the solver. At an eigenvalue x, the eigenvector is the basis evaluated at the solution,
    // v = [x^2, xy, xz, y^2, yz, z^2, x, y, z, 1], and rows 0-5 of Act v = x v, that is
    // G.row(r) v + x v_r = 0, are 6 linear equations in u = (y^2, yz, z^2, y, z).
    const Eigen::EigenSolver<Eigen::Matrix<double, 10, 10>> eig(Act, false);
    if (eig.info() != Eigen::Success) return 0;
    int count = 0;
    for (int k = 0; k < 10; ++k) {
      const auto lambda = eig.eigenvalues()[k];
      if (std::abs(lambda.imag()) > 1e-8 * (1 + std::abs(lambda.real()))) continue;
      const double x = lambda.real();
      Eigen::Matrix<double, 6, 5> B;
      Eigen::Matrix<double, 6, 1> rhs;
      for (int r = 0; r < 6; ++r) {
        const auto g = G.row(r);
        B.row(r) << g(3), g(4), g(5), g(1) * x + g(7), g(2) * x + g(8);
        rhs(r) = -(g(0) * x * x + g(6) * x + g(9));
      }
      // The x v_r terms: x * x^2 is known, x * (xy, xz, y^2, yz, z^2) fall on u.
      rhs(0) -= x * x * x;
      B(1, 3) += x * x;
      B(2, 4) += x * x;
      B(3, 0) += x;
      B(4, 1) += x;
      B(5, 2) += x;
      const Eigen::Matrix<double, 5, 1> u = B.colPivHouseholderQr().solve(rhs);
      if (!u.allFinite()) continue;
      const double y = u(3), z = u(4);
      const Eigen::Matrix<double, 9, 1> ev = x * N.col(0) + y * N.col(1) + z * N.col(2) + N.col(3);
      Eigen::Matrix3d Em;
      Em << ev[0], ev[1], ev[2], ev[3], ev[4], ev[5], ev[6], ev[7], ev[8];
      if (!Em.allFinite() || !(Em.norm() > 0)) continue;
      Model pose;
      if (select_pose(Em / Em.norm(), s, true, pose)) out[count++] = pose;
    }
    return count;
  }

  /// Weighted linear 8-point fit on at least 8 correspondences (Sampson-weighted with the given
  /// model), projected onto the essential matrices (singular values 1, 1, 0) and decomposed
  /// with the (R, t) that puts most of them in front. False with fewer points or a degenerate set.
  bool refit(std::span<const int> idx, std::span<const double> w, Model& model) const {
    if (idx.size() < 8) return false;
    detail::NormalMatrix9 acc;
    for (std::size_t k = 0; k < idx.size(); ++k) {
      const auto i = static_cast<std::size_t>(idx[k]);
      const double wk = w[k] / detail::sampson_denominator(model.E, f1_[i], f2_[i]);
      acc.add(constraint_row(idx[k]), wk);
    }
    Eigen::Matrix<double, 9, 1> h;
    h << model.E(0, 0), model.E(0, 1), model.E(0, 2), model.E(1, 0), model.E(1, 1), model.E(1, 2), model.E(2, 0),
        model.E(2, 1), model.E(2, 2);
    if (!detail::smallest_eigenvector(acc.matrix(), h)) return false;
    Eigen::Matrix3d Em;
    Em << h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8];
    return select_pose(Em, idx, false, model);
  }

  /// Levenberg-Marquardt on sum_i w_i r_i^2, r_i the Sampson distance, over R (right
  /// perturbation R Exp(w)) and the unit t (two tangent directions). Stops when a step lowers the
  /// cost by less than a relative 1e-6, or after 10 iterations.
  bool polish(std::span<const int> idx, std::span<const double> w, Model& model) const {
    if (idx.size() < 5) return false;
    return detail::polish_relative_pose<3>(f1_, f2_, idx, w, Eigen::Matrix3d::Identity(), max_lm_iterations,
                                           lm_relative_decrease, model);
  }

  /// The four (R, t) of an essential matrix (Hartley and Zisserman, Result 9.19), in the order
  /// (R1, t), (R1, -t), (R2, t), (R2, -t).
  static std::array<RelativePose, 4> decompose(const Eigen::Matrix3d& E) {
    Eigen::JacobiSVD<Eigen::Matrix3d> svd(E, Eigen::ComputeFullU | Eigen::ComputeFullV);
    Eigen::Matrix3d U = svd.matrixU(), V = svd.matrixV();
    if (U.determinant() < 0) U.col(2) = -U.col(2);
    if (V.determinant() < 0) V.col(2) = -V.col(2);
    Eigen::Matrix3d W;
    W << 0, -1, 0, 1, 0, 0, 0, 0, 1;
    const Eigen::Matrix3d R1 = U * W * V.transpose();
    const Eigen::Matrix3d R2 = U * W.transpose() * V.transpose();
    const Eigen::Vector3d t = U.col(2);
    std::array<RelativePose, 4> out;
    const std::array<Eigen::Matrix3d, 2> Rs = {R1, R2};
    for (std::size_t k = 0; k < 4; ++k) {
      out[k].R = Rs[k / 2];
      out[k].t = (k % 2 == 0) ? t : Eigen::Vector3d(-t);
      out[k].E = SO3<double>::hat(out[k].t) * out[k].R;
    }
    return out;
  }

 private:
  static constexpr int max_lm_iterations = 10;
  static constexpr double lm_relative_decrease = 1e-6;
  // The decomposition of E with most of `idx` in front (all of them when `all` is set).
  bool select_pose(const Eigen::Matrix3d& E, std::span<const int> idx, bool all, Model& out) const {
    const auto poses = decompose(E);
    int best = -1, best_count = 0;
    for (int k = 0; k < 4; ++k) {
      const int c = count_in_front(poses[static_cast<std::size_t>(k)], idx);
      if (c > best_count) {
        best = k;
        best_count = c;
      }
    }
    if (best < 0 || (all && best_count < static_cast<int>(idx.size()))) return false;
    out = poses[static_cast<std::size_t>(best)];
    return out.E.allFinite();
  }

  Eigen::Matrix<double, 1, 9> constraint_row(int i) const {
    const auto& p = f1_[static_cast<std::size_t>(i)];
    const auto& q = f2_[static_cast<std::size_t>(i)];
    Eigen::Matrix<double, 1, 9> r;
    r << q.x() * p.x(), q.x() * p.y(), q.x(), q.y() * p.x(), q.y() * p.y(), q.y(), p.x(), p.y(), 1;
    return r;
  }
};

static_assert(Estimator<EssentialEstimator> && RefittingEstimator<EssentialEstimator> &&
              PolishingEstimator<EssentialEstimator>);

namespace detail {

/// Runs RANSAC with a calibrated two-view estimator E on pixel correspondences: checks the
/// input, maps pixels to normalised coordinates K^-1 (u, v, 1) and the pixel threshold to
/// normalised units by the mean focal length of the two cameras.
template <class E>
TwoViewResult<RelativePose> run_calibrated(std::span<const Eigen::Vector2d> x1, std::span<const Eigen::Vector2d> x2,
                                           const PinholeCamera<double>& camera1, const PinholeCamera<double>& camera2,
                                           const RansacOptions& options, std::span<const double> quality,
                                           const std::string& where) {
  check_correspondences(x1, x2, where);
  camera1.validate(where + ": camera1");
  camera2.validate(where + ": camera2");
  std::vector<Eigen::Vector2d> n1(x1.size()), n2(x2.size());
  for (std::size_t i = 0; i < x1.size(); ++i) {
    n1[i] = Eigen::Vector2d((x1[i].x() - camera1.cx) / camera1.fx, (x1[i].y() - camera1.cy) / camera1.fy);
    n2[i] = Eigen::Vector2d((x2[i].x() - camera2.cx) / camera2.fx, (x2[i].y() - camera2.cy) / camera2.fy);
  }
  RansacOptions normalised = options;
  normalised.threshold = options.threshold * 4 / (camera1.fx + camera1.fy + camera2.fx + camera2.fy);
  const E est(n1, n2);
  return run_two_view(est, normalised, quality, where);
}

}  // namespace detail

/// RANSAC relative pose from pixel correspondences of two calibrated cameras (x2 in camera 2).
/// `options.threshold` is in pixels: it is divided by the mean focal length of the two cameras
/// to give the threshold on the Sampson distance in normalised coordinates (the stats' cost is
/// in those units). `quality` as for find_homography.
inline TwoViewResult<RelativePose> find_essential(std::span<const Eigen::Vector2d> x1,
                                                  std::span<const Eigen::Vector2d> x2,
                                                  const PinholeCamera<double>& camera1,
                                                  const PinholeCamera<double>& camera2,
                                                  const RansacOptions& options = {},
                                                  std::span<const double> quality = {}) {
  return detail::run_calibrated<EssentialEstimator>(x1, x2, camera1, camera2, options, quality, "find_essential");
}

}  // namespace badet::ransac
