// Homography estimation: x2 ~ H x1 from point correspondences. Minimal 4-point normalised DLT,
// weighted normalised DLT as the non-minimal refit, and a final Levenberg-Marquardt refinement of
// the symmetric transfer error. Residual: the forward transfer error |x2 - pi(H x1)| in pixels.
#pragma once

#include <cmath>
#include <limits>
#include <span>
#include <vector>

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <Eigen/Eigenvalues>
#include <Eigen/LU>

#include "badet/ransac/ransac.hpp"
#include "badet/ransac/two_view.hpp"

namespace badet::ransac {

/// Estimator of a homography H (3x3, scaled to unit Frobenius norm with H(2,2) >= 0) mapping
/// image-1 points to image-2 points. Copies and normalises the points once at construction.
class HomographyEstimator {
 public:
  using Model = Eigen::Matrix3d;
  static constexpr int sample_size = 4;
  static constexpr int max_models = 1;
  /// The refit is a DLT (inverse iteration from the given model only speeds its convergence);
  /// the polish runs LM from the better of that DLT and the given model to a relative 1e-6, so
  /// from a model it already polished on the same data it ends where it started, to that tolerance.
  static constexpr bool fits_depend_only_on_inliers = true;

  /// Throws std::invalid_argument when sizes differ or a coordinate is not finite.
  HomographyEstimator(std::span<const Eigen::Vector2d> x1, std::span<const Eigen::Vector2d> x2)
      : x1_(x1.begin(), x1.end()), x2_(x2.begin(), x2.end()) {
    detail::check_correspondences(x1, x2, "HomographyEstimator");
    T1_ = detail::normalising_transform(x1);
    T2_ = detail::normalising_transform(x2);
    T2_inv_ = T2_.inverse();
    n1_ = detail::apply(T1_, x1);
    n2_ = detail::apply(T2_, x2);
    degenerate_ = detail::correspondences_degenerate<sample_size>(
        x1.size(), true, [&](std::size_t i) { return x1[i]; }, [&](std::size_t i) { return x2[i]; });
    // The refit's sums, per correspondence: the 6 distinct entries of p p^T, p = (x, y, 1) in
    // normalised image-1 coordinates, times 1, u, v and u^2 + v^2 (normalised image 2). A refit
    // is then one weighted sum of these columns (24 multiply-adds per point instead of four 3x3
    // outer products).
    moments_.resize(Moments::RowsAtCompileTime, static_cast<Eigen::Index>(n1_.size()));
    for (std::size_t i = 0; i < n1_.size(); ++i) {
      const double x = n1_[i].x(), y = n1_[i].y(), u = n2_[i].x(), v = n2_[i].y();
      const Eigen::Matrix<double, 6, 1> pp{x * x, x * y, x, y * y, y, 1.0};
      auto col = moments_.col(static_cast<Eigen::Index>(i));
      col.segment<6>(0) = pp;
      col.segment<6>(6) = u * pp;
      col.segment<6>(12) = v * pp;
      col.segment<6>(18) = (u * u + v * v) * pp;
    }
  }

  int num_data() const { return static_cast<int>(x1_.size()); }

  /// See DataCheckingEstimator: fewer than 4 distinct correspondences, or an image's points on a
  /// line (decided in the constructor: a run allocates nothing).
  bool data_is_degenerate() const { return degenerate_; }

  /// A sample is degenerate when three of its points are collinear (or coincide) in either image,
  /// or when the orientations of its point triples disagree between the images, which no
  /// homography of a real plane seen by two cameras produces (the "oriented" check).
  bool sample_is_degenerate(std::span<const int> s) const {
    constexpr int triples[4][3] = {{0, 1, 2}, {0, 1, 3}, {0, 2, 3}, {1, 2, 3}};
    int sign = 0;
    for (const auto& t : triples) {
      const double a = orient(n1_, s[t[0]], s[t[1]], s[t[2]]);
      const double b = orient(n2_, s[t[0]], s[t[1]], s[t[2]]);
      if (std::abs(a) < collinear_tol || std::abs(b) < collinear_tol) return true;
      const int sg = (a > 0) == (b > 0) ? 1 : -1;
      if (sign != 0 && sg != sign) return true;
      sign = sg;
    }
    return false;
  }

  /// The homography of 4 correspondences in normalised coordinates, through projective bases
  /// (Hartley and Zisserman, Sec. 2.3 and Ex. 2.10): with M = [p1 p2 p3] and lambda = M^-1 p4,
  /// B = M diag(lambda) maps e1, e2, e3 and (1, 1, 1) to the four points of an image, so
  /// H = B2 B1^-1 = M2 diag(lambda2 / lambda1) M1^-1. Three 3 x 3 cofactor inverses instead of
  /// eliminating the 8 x 9 DLT system: zero for three collinear points in either image.
  int minimal_solve(std::span<const int> s, Model* out) const {
    Eigen::Matrix3d M1, M2;
    Eigen::Vector3d p4, q4;
    for (int k = 0; k < 4; ++k) {
      const auto i = static_cast<std::size_t>(s[static_cast<std::size_t>(k)]);
      const Eigen::Vector3d p = n1_[i].homogeneous(), q = n2_[i].homogeneous();
      if (k < 3) {
        M1.col(k) = p;
        M2.col(k) = q;
      } else {
        p4 = p;
        q4 = q;
      }
    }
    // Normalised points are O(1): a determinant this small is three collinear points. The
    // inverse and its determinant come from the same cofactors.
    Eigen::Matrix3d M1_inv, M2_inv;
    double d1 = 0, d2 = 0;
    bool ok1 = false, ok2 = false;
    M1.computeInverseAndDetWithCheck(M1_inv, d1, ok1, collinear_tol);
    M2.computeInverseAndDetWithCheck(M2_inv, d2, ok2, collinear_tol);
    if (!ok1 || !ok2) return 0;
    const Eigen::Vector3d l1 = M1_inv * p4, l2 = M2_inv * q4;
    if (!(l1.cwiseAbs().minCoeff() > collinear_tol) || !(l2.cwiseAbs().minCoeff() > collinear_tol)) return 0;
    const Eigen::Matrix3d Hn = M2 * l2.cwiseQuotient(l1).asDiagonal() * M1_inv;
    return denormalise(Hn, out[0]) ? 1 : 0;
  }

  /// |x2 - pi(H x1)|^2 in squared pixels; the largest double when H x1 is at infinity.
  double squared_residual(const Model& H, int i) const {
    const auto& p = x1_[static_cast<std::size_t>(i)];
    const auto& q = x2_[static_cast<std::size_t>(i)];
    const double z = H(2, 0) * p.x() + H(2, 1) * p.y() + H(2, 2);
    if (!(std::abs(z) > std::numeric_limits<double>::min())) return std::numeric_limits<double>::max();
    const double iz = 1.0 / z;  // one division instead of two: most of a residual's cost
    const double u = (H(0, 0) * p.x() + H(0, 1) * p.y() + H(0, 2)) * iz - q.x();
    const double v = (H(1, 0) * p.x() + H(1, 1) * p.y() + H(1, 2)) * iz - q.y();
    return u * u + v * v;
  }

  /// Weighted normalised DLT on at least 4 correspondences: the unit h minimising
  /// sum_i w_i |A_i h|^2, by inverse iteration from the given H. False with fewer points or when
  /// the fit is singular.
  bool refit(std::span<const int> idx, std::span<const double> w, Model& H) const {
    if (idx.size() < 4) return false;
    Moments sum = Moments::Zero();
    for (std::size_t k = 0; k < idx.size(); ++k) sum.noalias() += w[k] * moments_.col(idx[k]);
    // With p = (x, y, 1) and q = (u, v), the DLT rows are (-p, 0, u p) and (0, -p, v p), so
    // M = [S, 0, -Su; 0, S, -Sv; -Su, -Sv, Suv] with S = sum w p p^T, Su = sum w u p p^T,
    // Sv = sum w v p p^T and Suv = sum w (u^2 + v^2) p p^T; each is read from its 6 sums.
    const auto sym = [&](int block) {
      const double* m = sum.data() + 6 * block;
      Eigen::Matrix3d P;
      P << m[0], m[1], m[2], m[1], m[3], m[4], m[2], m[4], m[5];
      return P;
    };
    const Eigen::Matrix3d S = sym(0), Su = sym(1), Sv = sym(2), Suv = sym(3);
    Eigen::Matrix<double, 9, 9> M = Eigen::Matrix<double, 9, 9>::Zero();
    M.block<3, 3>(0, 0) = S;
    M.block<3, 3>(3, 3) = S;
    M.block<3, 3>(0, 6) = -Su;
    M.block<3, 3>(6, 0) = -Su;
    M.block<3, 3>(3, 6) = -Sv;
    M.block<3, 3>(6, 3) = -Sv;
    M.block<3, 3>(6, 6) = Suv;
    const Eigen::Matrix3d Hn = T2_ * H * T1_.inverse();
    Eigen::Matrix<double, 9, 1> h;
    h << Hn(0, 0), Hn(0, 1), Hn(0, 2), Hn(1, 0), Hn(1, 1), Hn(1, 2), Hn(2, 0), Hn(2, 1), Hn(2, 2);
    if (!detail::smallest_eigenvector(M, h)) return false;
    return denormalise(from_vector(h), H);
  }

  /// Weighted DLT followed by Levenberg-Marquardt on the weighted symmetric transfer error
  /// sum_i w_i (|x2 - pi(H x1)|^2 + |x1 - pi(H^-1 x2)|^2) in pixels, from the better of the DLT
  /// fit and the given H. Stops when a step lowers the cost by less than a relative 1e-6, or
  /// after 10 iterations.
  bool polish(std::span<const int> idx, std::span<const double> w, Model& H) const {
    if (idx.size() < 4) return false;
    Model start = H;
    Eigen::Matrix3d Hn = T2_ * H * T1_.inverse();
    double cost = symmetric_cost(Hn, idx, w);
    if (refit(idx, w, start)) {
      const Eigen::Matrix3d Sn = T2_ * start * T1_.inverse();
      const double c = symmetric_cost(Sn, idx, w);
      if (c < cost || !std::isfinite(cost)) {
        Hn = Sn;
        cost = c;
      }
    }
    if (!std::isfinite(cost)) return false;
    Hn /= Hn.norm();
    using Matrix9 = Eigen::Matrix<double, 9, 9>;
    using Vector9 = Eigen::Matrix<double, 9, 1>;
    struct Problem {
      const HomographyEstimator& est;
      std::span<const int> idx;
      std::span<const double> w;
      double cost(const Eigen::Matrix3d& Hs) const { return est.symmetric_cost(Hs, idx, w); }
      void linearize(const Eigen::Matrix3d& Hs, Matrix9& JtJ, Vector9& Jtr) const {
        est.accumulate_normal_equations(Hs, idx, w, JtJ, Jtr);
      }
      Eigen::Matrix3d retract(const Eigen::Matrix3d& Hs, const Vector9& step) const {
        Eigen::Matrix3d Hc = Hs + from_vector(step);
        Hc /= Hc.norm();
        return Hc;
      }
    };
    Problem problem{*this, idx, w};
    detail::polish_damped<9>(problem, Hn, cost, max_lm_iterations, lm_relative_decrease);
    return denormalise(Hn, H);
  }

  /// Normalisation of image 1 and 2 (Hartley), exposed for tests.
  const Eigen::Matrix3d& T1() const { return T1_; }
  const Eigen::Matrix3d& T2() const { return T2_; }

 private:
  static constexpr int max_lm_iterations = 10;
  static constexpr double lm_relative_decrease = 1e-6;
  static constexpr double collinear_tol = 1e-9;

  static double orient(const std::vector<Eigen::Vector2d>& x, int i, int j, int k) {
    const Eigen::Vector2d a = x[static_cast<std::size_t>(j)] - x[static_cast<std::size_t>(i)];
    const Eigen::Vector2d b = x[static_cast<std::size_t>(k)] - x[static_cast<std::size_t>(i)];
    return a.x() * b.y() - a.y() * b.x();
  }

  static Eigen::Matrix3d from_vector(const Eigen::Matrix<double, 9, 1>& h) {
    Eigen::Matrix3d H;
    H << h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8];
    return H;
  }

  // Hn (normalised) -> H (pixels) = T2^-1 Hn T1, unit norm, H(2,2) >= 0; false when not finite
  // or singular.
  bool denormalise(const Eigen::Matrix3d& Hn, Model& H) const {
    Eigen::Matrix3d P = T2_inv_ * Hn * T1_;
    const double norm = P.norm();
    if (!(norm > 0) || !P.allFinite()) return false;
    P /= norm;
    if (!(std::abs(Hn.determinant()) > 1e-12 * std::pow(Hn.norm(), 3))) return false;
    if (P(2, 2) < 0) P = -P;
    H = P;
    return true;
  }

  // Symmetric transfer cost in pixels of a normalised-coordinates homography.
  double symmetric_cost(const Eigen::Matrix3d& Hn, std::span<const int> idx, std::span<const double> w) const {
    const Eigen::Matrix3d G = Hn.inverse();
    const double s1 = T1_(0, 0), s2 = T2_(0, 0);
    // Forward and backward sums apart, each scaled once at the end; one division per projection.
    double cf = 0, cb = 0;
    for (std::size_t k = 0; k < idx.size(); ++k) {
      const auto i = static_cast<std::size_t>(idx[k]);
      const Eigen::Vector3d q = Hn * n1_[i].homogeneous();
      const Eigen::Vector3d z = G * n2_[i].homogeneous();
      if (std::abs(q.z()) < 1e-300 || std::abs(z.z()) < 1e-300) return std::numeric_limits<double>::infinity();
      cf += w[k] * (q.head<2>() * (1.0 / q.z()) - n2_[i]).squaredNorm();
      cb += w[k] * (z.head<2>() * (1.0 / z.z()) - n1_[i]).squaredNorm();
    }
    const double c = cf / (s2 * s2) + cb / (s1 * s1);
    return std::isfinite(c) ? c : std::numeric_limits<double>::infinity();
  }

  // J^T J and J^T r of the symmetric transfer residuals, parameters h = vec(Hn) (row-major).
  // The forward residual's Jacobian is Dq (x) p^T (Kronecker: d u / d H_rc = Dq_(:, r) p_c), so
  // its J^T J is (Dq^T Dq) (x) (p p^T), and likewise the backward one's (Dz G)^T (Dz G) (x) (z z^T):
  // 2 x 45 products per point for the upper triangle, instead of a 9 x 4 by 4 x 9 product.
  void accumulate_normal_equations(const Eigen::Matrix3d& Hn, std::span<const int> idx, std::span<const double> w,
                                   Eigen::Matrix<double, 9, 9>& JtJ, Eigen::Matrix<double, 9, 1>& Jtr) const {
    const Eigen::Matrix3d G = Hn.inverse();
    const double s1 = T1_(0, 0), s2 = T2_(0, 0);
    for (std::size_t k = 0; k < idx.size(); ++k) {
      const auto i = static_cast<std::size_t>(idx[k]);
      const Eigen::Vector3d p = n1_[i].homogeneous();
      const Eigen::Vector3d q = Hn * p;
      const Eigen::Vector3d y = n2_[i].homogeneous();
      const Eigen::Vector3d z = G * y;
      // Forward: u = pi(Hn p), du/dH_rc = du/dq_r p_c.
      const Eigen::Matrix<double, 2, 3> Dq = projection_jacobian(q) / s2;
      // Backward: v = pi(Hn^-1 y), dz = -G dH z, so dv/dH_rc = -dv/dz G_(:, r) z_c.
      const Eigen::Matrix<double, 2, 3> DzG = -(projection_jacobian(z) / s1) * G;
      const Eigen::Vector2d rf = (q.hnormalized() - n2_[i]) / s2;
      const Eigen::Vector2d rb = (z.hnormalized() - n1_[i]) / s1;
      const Eigen::Matrix3d A = w[k] * Dq.transpose() * Dq, B = p * p.transpose();
      const Eigen::Matrix3d C = w[k] * DzG.transpose() * DzG, E = z * z.transpose();
      for (int r = 0; r < 3; ++r) {
        for (int c = r; c < 3; ++c) JtJ.block<3, 3>(3 * r, 3 * c) += A(r, c) * B + C(r, c) * E;
      }
      const Eigen::Vector3d gf = w[k] * Dq.transpose() * rf, gb = w[k] * DzG.transpose() * rb;
      for (int r = 0; r < 3; ++r) Jtr.segment<3>(3 * r) += gf[r] * p + gb[r] * z;
    }
    // The diagonal blocks were summed whole; the blocks below them mirror those above.
    JtJ.triangularView<Eigen::StrictlyLower>() = JtJ.transpose();
  }

  static Eigen::Matrix<double, 2, 3> projection_jacobian(const Eigen::Vector3d& q) {
    const double iz = 1.0 / q.z();
    Eigen::Matrix<double, 2, 3> D;
    D << iz, 0, -q.x() * iz * iz, 0, iz, -q.y() * iz * iz;
    return D;
  }

  using Moments = Eigen::Matrix<double, 24, 1>;

  std::vector<Eigen::Vector2d> x1_, x2_, n1_, n2_;
  bool degenerate_{false};  // data_is_degenerate
  Eigen::Matrix<double, 24, Eigen::Dynamic> moments_;
  Eigen::Matrix3d T1_, T2_, T2_inv_;
};

static_assert(Estimator<HomographyEstimator> && RefittingEstimator<HomographyEstimator> &&
              PolishingEstimator<HomographyEstimator> && SampleCheckingEstimator<HomographyEstimator>);

/// RANSAC homography from x1 to x2 (x2 ~ H x1), threshold on the forward transfer error in
/// pixels. `quality` (one per correspondence, higher is better; for example BA-Det's descriptor
/// similarities) switches on PROSAC. Throws std::invalid_argument on mismatched sizes, non-finite
/// coordinates or invalid options; degenerate data give a status (`result.stats.status`).
inline TwoViewResult<Eigen::Matrix3d> find_homography(std::span<const Eigen::Vector2d> x1,
                                                      std::span<const Eigen::Vector2d> x2,
                                                      const RansacOptions& options = {},
                                                      std::span<const double> quality = {}) {
  const HomographyEstimator est(x1, x2);
  return detail::run_two_view(est, options, quality, "find_homography");
}

}  // namespace badet::ransac
