// Preconditioned conjugate gradients on S x = b for a symmetric positive definite S given only by
// its products, written once for the generic Schur solver (linear_solver.hpp) and OBA's reduced
// system (oba/reduced_system.hpp).
//
// Two stopping tests, as Ceres's ConjugateGradientsSolver has them (either may be off, 0):
//   residual  |r_i| <= residual_tolerance |b|                          (r_i = b - S x_i)
//   model     i (Q_i - Q_{i-1}) / Q_i < model_tolerance, Q_i = 1/2 x_i^T S x_i - b^T x_i
//             (Nash and Sofer's test of the quadratic model, which CG lowers at every iteration;
//             Ceres's eta, used by its LEVENBERG_MARQUARDT strategy for inexact steps)
// and at most max_iterations iterations. The vectors are the caller's (allocated once).
#pragma once

#include <cmath>

namespace badet::solver {

/// When conjugate gradients stop (see the file comment).
struct CgSettings {
  int max_iterations{500};
  double residual_tolerance{0};
  double model_tolerance{0};
};

/// Solves S x = b from x = 0 with `product(p, q)`: q = S p and `precondition(r, z)`: z = M^-1 r.
/// r, z, p and q are work vectors of b's size; on return r = b - S x. `iterations` counts the
/// completed iterations. False when the first direction has no positive curvature (S or M is not
/// positive definite) or x is not finite; a later direction without it ends the solve at the
/// iterate reached (S is positive definite in exact arithmetic).
template <class Product, class Preconditioner, class Rhs, class Vector>
bool conjugate_gradients(Product&& product, Preconditioner&& precondition, const Rhs& b, Vector& x, Vector& r, Vector& z,
                         Vector& p, Vector& q, const CgSettings& settings, int& iterations) {
  iterations = 0;
  x.setZero();
  r = b;
  if (b.squaredNorm() == 0) return true;
  const double b_norm = settings.residual_tolerance > 0 ? b.norm() : 0.0;
  precondition(r, z);
  p = z;
  double rz = r.dot(z);
  double model_before = 0;
  while (iterations < settings.max_iterations) {
    product(p, q);
    const double pq = p.dot(q);
    if (!(pq > 0) || !std::isfinite(pq)) {
      if (iterations == 0) return false;
      break;
    }
    const double alpha = rz / pq;
    x.noalias() += alpha * p;
    r.noalias() -= alpha * q;
    ++iterations;
    if (settings.residual_tolerance > 0 && r.norm() <= settings.residual_tolerance * b_norm) break;
    if (settings.model_tolerance > 0) {
      // Q(x) = 1/2 x^T S x - b^T x = -1/2 x^T (b + r).
      const double model = -0.5 * x.dot(b + r);
      if (iterations * (model - model_before) / model < settings.model_tolerance) break;
      model_before = model;
    }
    precondition(r, z);
    const double rz_new = r.dot(z);
    p = z + (rz_new / rz) * p;
    rz = rz_new;
  }
  return x.allFinite();
}

}  // namespace badet::solver
