// Upright essential matrix estimation: the relative pose of two calibrated views whose relative
// rotation is about the camera's y axis, p_2 = R_y(theta) p_1 + t, |t| = 1, E = [t]x R_y(theta).
// This is BA-Det's case under its yaw-only object model (docs/conventions.md): an object that
// turns about its vertical axis, seen by a level camera whose ego motion also turns about the
// vertical only (flat ground). 3 degrees of freedom instead of 5: a 3-point minimal solver
// (Fraundorfer, Tanskanen and Pollefeys, ECCV 2010, "A minimal case solution to the calibrated
// relative pose problem for the case of two known orientation angles"; derived here in the
// half-angle tangent, below), so RANSAC needs far fewer samples (at a 50% inlier ratio and 99.9%
// confidence, 52 instead of 218) and a model with fewer degrees of freedom explains fewer chance
// matches. Written by hand because the headers depend on Eigen alone (PoseLib's
// relpose_upright_3pt solves the same problem).
// Residual: the Sampson distance in normalised coordinates, as for EssentialEstimator.
#pragma once

#include <array>
#include <cmath>
#include <complex>
#include <span>
#include <type_traits>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Eigenvalues>

#include "badet/geometry/camera.hpp"
#include "badet/geometry/so3.hpp"
#include "badet/ransac/essential.hpp"
#include "badet/ransac/fundamental.hpp"
#include "badet/ransac/ransac.hpp"
#include "badet/ransac/two_view.hpp"

namespace badet::ransac {

namespace detail {

/// The real roots of g4 q^4 + g3 q^3 + g2 q^2 + g1 q + g0 (up to 4), from the eigenvalues of its
/// companion matrix (a cubic when g4 is negligible: a root at infinity), each refined by two
/// Newton steps.
inline int real_quartic_roots(const std::array<double, 5>& g, std::array<double, 4>& roots) {
  double scale = 0;
  for (double c : g) scale = std::max(scale, std::abs(c));
  if (!(scale > 0) || !std::isfinite(scale)) return 0;
  int n = 0;
  if (std::abs(g[4]) <= 1e-12 * scale) {
    std::array<double, 3> r3{};
    n = real_cubic_roots(g[3], g[2], g[1], g[0], r3);
    for (int k = 0; k < n; ++k) roots[static_cast<std::size_t>(k)] = r3[static_cast<std::size_t>(k)];
  } else {
    Eigen::Matrix4d C = Eigen::Matrix4d::Zero();
    for (int k = 0; k < 4; ++k) C(0, k) = -g[static_cast<std::size_t>(3 - k)] / g[4];
    C(1, 0) = C(2, 1) = C(3, 2) = 1;
    const Eigen::EigenSolver<Eigen::Matrix4d> eig(C, false);
    if (eig.info() != Eigen::Success) return 0;
    for (int k = 0; k < 4; ++k) {
      const auto z = eig.eigenvalues()[k];
      if (std::abs(z.imag()) > 1e-8 * (1 + std::abs(z.real()))) continue;
      roots[static_cast<std::size_t>(n++)] = z.real();
    }
  }
  for (int k = 0; k < n; ++k) {
    double& q = roots[static_cast<std::size_t>(k)];
    for (int it = 0; it < 2; ++it) {
      const double f = (((g[4] * q + g[3]) * q + g[2]) * q + g[1]) * q + g[0];
      const double df = ((4 * g[4] * q + 3 * g[3]) * q + 2 * g[2]) * q + g[1];
      if (df != 0 && std::isfinite(f / df)) q -= f / df;
    }
  }
  return n;
}

}  // namespace detail

/// Estimator of an upright relative pose (rotation about the camera y axis) from normalised image
/// coordinates x = K^-1 (u, v, 1) (first two entries). Residuals and the threshold are in the same
/// units. Models are RelativePose with R = R_y(theta).
class UprightEssentialEstimator : public detail::CalibratedCorrespondences {
 public:
  using Model = RelativePose;
  static constexpr int sample_size = 3;
  static constexpr int max_models = 4;

  /// Throws std::invalid_argument when sizes differ or a coordinate is not finite.
  UprightEssentialEstimator(std::span<const Eigen::Vector2d> x1, std::span<const Eigen::Vector2d> x2)
      : CalibratedCorrespondences(x1, x2, "UprightEssentialEstimator",
                                  std::integral_constant<int, sample_size>{}) {}

  /// The 3-point solver. x2^T [t]x R x1 = t . (R x1 x x2) = 0, so t is orthogonal to the three
  /// vectors v_i = R f1_i x f2_i, which therefore have det[v_1 v_2 v_3] = 0. With q = tan(theta /
  /// 2), (1 + q^2) R_y(theta) f = (1 - q^2) (x, 0, z) + 2 q (z, 0, -x) + (1 + q^2) (0, y, 0), so
  /// (1 + q^2) v_i = P0_i + P1_i q + P2_i q^2 and the determinant is a sextic in q. It always has
  /// the factor 1 + q^2 (at q = +-i every row is orthogonal to (1, 0, -+i)), which leaves a
  /// quartic: up to 4 real q, each with t = the null vector of [v_i], its sign chosen so that
  /// the three points lie in front of both cameras. theta = pi (q at infinity) is not found.
  int minimal_solve(std::span<const int> s, Model* out) const {
    using V3 = Eigen::Vector3d;
    std::array<std::array<V3, 3>, 3> P;  // P[i][k]: coefficient of q^k of row i
    for (std::size_t i = 0; i < 3; ++i) {
      const V3& f1 = f1_[static_cast<std::size_t>(s[i])];
      const V3& f2 = f2_[static_cast<std::size_t>(s[i])];
      P[i][0] = f1.cross(f2);
      P[i][1] = 2 * V3(f1.z(), 0, -f1.x()).cross(f2);
      P[i][2] = V3(-f1.x(), f1.y(), -f1.z()).cross(f2);
    }
    // det = row0 . (row1 x row2), coefficients of q^0 .. q^6.
    std::array<V3, 5> cross;
    cross.fill(V3::Zero());
    for (std::size_t j = 0; j < 3; ++j) {
      for (std::size_t k = 0; k < 3; ++k) cross[j + k] += P[1][j].cross(P[2][k]);
    }
    std::array<double, 7> d{};
    for (std::size_t j = 0; j < 3; ++j) {
      for (std::size_t k = 0; k < 5; ++k) d[j + k] += P[0][j].dot(cross[k]);
    }
    // d = (1 + q^2) g: d0 = g0, d1 = g1, d2 = g0 + g2, d3 = g1 + g3, d4 = g2 + g4, d5 = g3, d6 = g4.
    const std::array<double, 5> g = {d[0], d[1], 0.5 * ((d[2] - d[0]) + (d[4] - d[6])), d[5], d[6]};
    std::array<double, 4> q{};
    const int nq = detail::real_quartic_roots(g, q);
    int count = 0;
    for (int r = 0; r < nq; ++r) {
      const double qq = q[static_cast<std::size_t>(r)];
      const double c = (1 - qq * qq) / (1 + qq * qq), sn = 2 * qq / (1 + qq * qq);
      Model m;
      m.R << c, 0, sn, 0, 1, 0, -sn, 0, c;
      std::array<V3, 3> v;
      for (std::size_t i = 0; i < 3; ++i) {
        v[i] = (m.R * f1_[static_cast<std::size_t>(s[i])]).cross(f2_[static_cast<std::size_t>(s[i])]);
      }
      V3 t = v[0].cross(v[1]);
      for (const V3& cand : {V3(v[0].cross(v[2])), V3(v[1].cross(v[2]))}) {
        if (cand.squaredNorm() > t.squaredNorm()) t = cand;
      }
      const double tn = t.norm();
      if (!(tn > 0) || !std::isfinite(tn)) continue;
      m.t = t / tn;
      if (!orient(s, true, m)) continue;
      out[count++] = m;
    }
    return count;
  }

  /// Weighted linear fit on at least 5 correspondences (LO-RANSAC's refit). An upright E has
  /// the form [[-a, -d, b], [f, 0, g], [-b, e, -a]] with a = t_y sin(theta), b = t_y cos(theta),
  /// d = t_z, e = t_x, f + i g = e^(i theta) (d - i e): each correspondence gives one linear
  /// equation in h = (a, b, d, e, f, g), weighted by the inverse Sampson denominator of `model`
  /// as in the 8-point refit. theta is the argument of the two estimates of e^(i theta) from h
  /// combined, then t the least-squares unit vector orthogonal to every R f1 x f2, its sign
  /// putting most of them in front. False with fewer points or a degenerate set.
  bool refit(std::span<const int> idx, std::span<const double> w, Model& model) const {
    if (idx.size() < 5) return false;
    using Matrix6 = Eigen::Matrix<double, 6, 6>;
    using Vector6 = Eigen::Matrix<double, 6, 1>;
    Matrix6 A = Matrix6::Zero();
    for (std::size_t k = 0; k < idx.size(); ++k) {
      const auto i = static_cast<std::size_t>(idx[k]);
      const auto& p = f1_[i];
      const auto& q = f2_[i];
      Vector6 r;
      r << -(q.x() * p.x() + q.z() * p.z()), q.x() * p.z() - q.z() * p.x(), -q.x() * p.y(), q.z() * p.y(), q.y() * p.x(),
          q.y() * p.z();
      A.noalias() += (w[k] / detail::sampson_denominator(model.E, p, q)) * r * r.transpose();
    }
    const Eigen::Matrix3d& E = model.E;
    Vector6 h;
    h << -E(0, 0), E(0, 2), -E(0, 1), E(2, 1), E(1, 0), E(1, 2);
    if (!detail::smallest_eigenvector<6>(A, h)) return false;
    // t_y e^(i theta) = b + i a and |t_xz|^2 e^(i theta) = (f + i g)(d + i e); t_y's sign
    // (unknown) is the one that makes the two agree.
    const std::complex<double> z1(h[1], h[0]);
    const std::complex<double> z2 = std::complex<double>(h[4], h[5]) * std::complex<double>(h[2], h[3]);
    const double sign = (z1 * std::conj(z2)).real() >= 0 ? 1.0 : -1.0;
    const std::complex<double> z = sign * std::abs(z1) * z1 + z2;
    if (!(std::abs(z) > 0) || !std::isfinite(std::abs(z))) return false;
    const double theta = std::arg(z);
    Model m;
    m.R = SO3<double>::rot_y(theta).matrix();
    Eigen::Matrix3d B = Eigen::Matrix3d::Zero();
    for (std::size_t k = 0; k < idx.size(); ++k) {
      const auto i = static_cast<std::size_t>(idx[k]);
      const Eigen::Vector3d v = (m.R * f1_[i]).cross(f2_[i]);
      B.noalias() += (w[k] / detail::sampson_denominator(model.E, f1_[i], f2_[i])) * v * v.transpose();
    }
    Eigen::Vector3d t = model.t;
    if (!detail::smallest_eigenvector<3>(B, t)) return false;
    m.t = t;
    if (!orient(idx, false, m)) return false;
    model = m;
    return true;
  }

  /// Levenberg-Marquardt on the Sampson distances over (theta, unit t) from `model` (at most 10
  /// steps, or until a step lowers the cost by less than a relative 1e-6), then the sign of t
  /// that puts most of them in front: the final refinement. False with fewer than 3 points or
  /// when no step is finite.
  bool polish(std::span<const int> idx, std::span<const double> w, Model& model) const {
    if (idx.size() < static_cast<std::size_t>(sample_size)) return false;
    Model m = model;
    if (!detail::polish_relative_pose<1>(f1_, f2_, idx, w, Eigen::Vector3d::UnitY(), max_lm_iterations,
                                         lm_relative_decrease, m)) {
      return false;
    }
    if (!orient(idx, false, m)) return false;
    model = m;
    return true;
  }

 private:
  static constexpr int max_lm_iterations = 10;
  static constexpr double lm_relative_decrease = 1e-6;

  // The sign of t with more of `idx` in front (all of them when `all`); sets E.
  bool orient(std::span<const int> idx, bool all, Model& m) const {
    const auto [plus, minus] = count_in_front_both_signs(m.R, m.t, idx);
    if (minus > plus) m.t = -m.t;
    const int best = std::max(plus, minus);
    if (best == 0 || (all && best < static_cast<int>(idx.size()))) return false;
    m.E = SO3<double>::hat(m.t) * m.R;
    return m.E.allFinite();
  }
};

static_assert(Estimator<UprightEssentialEstimator> && RefittingEstimator<UprightEssentialEstimator> &&
              PolishingEstimator<UprightEssentialEstimator>);

/// RANSAC upright relative pose from pixel correspondences of two calibrated cameras (x2 in
/// camera 2), as find_essential: `options.threshold` in pixels, `quality` switches on PROSAC.
inline TwoViewResult<RelativePose> find_upright_essential(std::span<const Eigen::Vector2d> x1,
                                                          std::span<const Eigen::Vector2d> x2,
                                                          const PinholeCamera<double>& camera1,
                                                          const PinholeCamera<double>& camera2,
                                                          const RansacOptions& options = {},
                                                          std::span<const double> quality = {}) {
  return detail::run_calibrated<UprightEssentialEstimator>(x1, x2, camera1, camera2, options, quality,
                                                          "find_upright_essential");
}

}  // namespace badet::ransac
