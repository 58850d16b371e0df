// The damped OBA step from the normal equations of oba/normal_equations.hpp:
//   (A + D_a / mu) da + B dc = -g_a,   B^T da + (C + D_c / mu) dc = -g_c   (scaled unknowns)
// solved one of three ways (ObaOptions::elimination and solver.linear_solver choose; docs/oba.md):
//   keypoints first  eliminate the keypoints (3 x 3 blocks inverted in closed form) and factorise
//                    the dense reduced system S = A + D_a / mu - B (C + D_c / mu)^-1 B^T of the
//                    D T + 3 frame unknowns with Eigen's LLT, in place;
//   poses first      factorise A + D_a / mu as a band and solve the dense 3 m x 3 m keypoint
//                    system that remains (cheaper when few keypoints are seen over many frames);
//   schur_pcg        never form S: conjugate gradients on its products, preconditioned by its
//                    band of frames at most kBand apart (factorised as a band matrix), stopped by
//                    the solver options' tests (solver/conjugate_gradients.hpp).
// All three give the same step up to rounding (schur_pcg: up to its tolerance). Buffers are sized
// once per tracklet size.
#pragma once

#include <algorithm>
#include <cmath>
#include <vector>

#include <Eigen/Cholesky>
#include <Eigen/Core>

#include "badet/oba/normal_equations.hpp"
#include "badet/oba/options.hpp"
#include "badet/oba/problem.hpp"
#include "badet/solver/conjugate_gradients.hpp"
#include "badet/solver/options.hpp"

namespace badet::oba::detail {

/// Multiply-adds of one LM step, estimated from the problem's sizes (docs/oba.md, "Eliminating
/// the poses first"). keypoints: the exact step with the keypoints eliminated (a D x 3 by 3 x D
/// product per pair of a keypoint's observations, the dense Cholesky of the D T + 3 reduced
/// unknowns); poses: the exact step with the poses eliminated (band Cholesky, the forward
/// substitution of the 3 m keypoint columns, their 3 m x 3 m product and its Cholesky); pcg:
/// schur_pcg's step, 8 reduced products (6 D per observation, and the band) plus the band
/// preconditioner's pairs and Cholesky, times 4: its inexact steps need more LM iterations than
/// the exact ones, several CG steps each, and its scattered products run slower per multiply-add
/// than the dense kernels.
struct StepCosts {
  double keypoints{0}, poses{0}, pcg{0};
};

template <int D>
StepCosts step_costs(const ObaProblem& pb) {
  const double na = D * pb.num_frames + 3;
  const double nc = 3.0 * pb.num_points();
  const double w = band_width<D>();
  StepCosts c;
  double pairs = 0, near_pairs = 0;
  for (int i = 0; i < pb.num_points(); ++i) {
    const int jb = pb.point_begin[static_cast<std::size_t>(i)], je = pb.point_begin[static_cast<std::size_t>(i) + 1];
    pairs += 0.5 * (je - jb) * (je - jb + 1);
    for (int j = jb; j < je; ++j) {
      const int tj = pb.obs[static_cast<std::size_t>(j)].frame;
      for (int k = j; k >= jb && tj - pb.obs[static_cast<std::size_t>(k)].frame <= kBand; --k) near_pairs += 1;
    }
  }
  c.keypoints = pairs * 3 * D * D + na * na * na / 6;
  c.poses = na * w * (0.5 * w + nc) + 0.5 * nc * nc * na + nc * nc * nc / 6;
  const double product = 6.0 * D * pb.num_observations() + na * (2 * w + 1);
  c.pcg = 4 * (8 * product + near_pairs * 3 * D * D + 0.5 * na * w * w);
  return c;
}

/// The step of one tracklet's LM iterations; see the file comment.
class ReducedSystem {
 public:
  /// Chooses this tracklet's kind of step and sizes the buffers. Exact steps eliminate the poses
  /// first when that is cheaper (or asked for); with automatic elimination that exact step also
  /// replaces schur_pcg's when it costs less.
  template <int D>
  void prepare(const ObaProblem& pb, const ObaOptions& options) {
    const int na = D * pb.num_frames + 3;
    const int M = pb.num_points();
    iterative_ = options.solver.linear_solver == solver::LinearSolverType::schur_pcg && na >= options.iterative_min_size;
    poses_first_ = options.elimination == Elimination::poses;
    if (options.elimination == Elimination::automatic) {
      const StepCosts c = step_costs<D>(pb);
      poses_first_ = c.poses < c.keypoints;
      if (poses_first_ && c.poses < c.pcg) iterative_ = false;
    }
    poses_first_ = poses_first_ && !iterative_;  // CG steps never take the exact order
    preconditioner_fallbacks_ = 0;
    const auto una = static_cast<std::size_t>(na);
    const auto nc = static_cast<std::size_t>(3 * M);
    reduced_.resize(una * una);
    reduced_rhs_.resize(una);
    frame_step_.resize(una);
    keypoint_inverses_.resize(9 * static_cast<std::size_t>(M));
    keypoint_step_.resize(nc);
    if (options.solver.linear_solver == solver::LinearSolverType::schur_pcg) {
      size_preconditioner_.resize(9);
      pose_diagonal_blocks_.resize(static_cast<std::size_t>(D * D * pb.num_frames));
      cg_residual_.resize(una);
      cg_preconditioned_.resize(una);
      cg_direction_.resize(una);
      cg_product_.resize(una);
    }
    if (poses_first_) {
      whitened_coupling_.resize(una * nc);
      keypoint_system_.resize(nc * nc);
    }
  }

  /// Solves the damped system for the scaled step (frame_step(), keypoint_step()); damping
  /// 1 / mu (0: none). With `exact` (or keypoints first) it leaves the Cholesky factor of the
  /// reduced system in factor(). False when the system is not positive definite.
  template <int D>
  bool solve(const ObaProblem& pb, const NormalEquations& ne, double inv_mu, const solver::Options& options,
             bool exact = false) {
    if (!exact && poses_first_) return solve_poses_first<D>(pb, ne, inv_mu);
    return solve_keypoints_first<D>(pb, ne, inv_mu, options, !exact && iterative_);
  }

  /// The scaled step of the frame unknowns and of the keypoints after solve().
  const std::vector<double>& frame_step() const { return frame_step_; }
  const std::vector<double>& keypoint_step() const { return keypoint_step_; }
  /// da . (rhs - S da) of the last schur_pcg step (its inexactness), 0 after an exact one.
  double cg_residual_dot() const { return cg_residual_dot_; }
  /// CG iterations of the last step (0 after an exact one).
  int cg_iterations() const { return cg_iterations_; }
  /// Steps of this tracklet whose band preconditioner was not positive definite.
  int preconditioner_fallbacks() const { return preconditioner_fallbacks_; }
  bool poses_first() const { return poses_first_; }
  bool iterative() const { return iterative_; }
  /// The lower Cholesky factor of the (na x na) reduced system after an exact keypoints-first solve.
  Eigen::Map<const Eigen::MatrixXd> factor(int na) const { return {reduced_.data(), na, na}; }

 private:
  template <int D>
  bool solve_keypoints_first(const ObaProblem& pb, const NormalEquations& ne, double inv_mu, const solver::Options& options,
                             bool pcg) {
    using MatD3 = Eigen::Matrix<double, D, 3>;
    const int na = D * pb.num_frames + 3;
    const int sz = D * pb.num_frames;
    const int M = pb.num_points();
    const bool hinge = pb.inside_box;
    Eigen::Map<Eigen::MatrixXd> S(reduced_.data(), na, na);
    const Eigen::Map<const Eigen::MatrixXd> A(ne.frame_hessian.data(), na, na);
    Eigen::Map<Eigen::VectorXd> rhs(reduced_rhs_.data(), na), da(frame_step_.data(), na);
    const Eigen::Map<const Eigen::VectorXd> ga(ne.frame_gradient.data(), na), Da(ne.frame_diagonal.data(), na);
    if (pcg) {
      // The preconditioner: the pose blocks of the reduced system within kBand frames of the
      // diagonal (in S's lower triangle, all of A's pose part), and its size block.
      const int T = pb.num_frames;
      for (int c = 0; c < sz; ++c) S.col(c).segment(c, std::min(band_width<D>() + 1, sz - c)).setZero();
      for (int t = 0; t < T; ++t) {
        for (int r = t; r <= std::min(T - 1, t + kBand); ++r) {
          S.template block<D, D>(D * r, D * t) = A.template block<D, D>(D * r, D * t);
        }
      }
      S.diagonal().head(sz) += inv_mu * Da.head(sz);
      Eigen::Map<Eigen::Matrix3d> Ps(size_preconditioner_.data());
      Ps = A.template block<3, 3>(sz, sz).template selfadjointView<Eigen::Lower>();
      Ps.diagonal() += inv_mu * Da.template tail<3>();
    } else {
      for (int c = 0; c < na; ++c) S.col(c).tail(na - c) = A.col(c).tail(na - c);  // the lower triangle
      S.diagonal() += inv_mu * Da;
    }
    rhs = -ga;
    for (int i = 0; i < M; ++i) {
      const int jb = pb.point_begin[static_cast<std::size_t>(i)];
      const int je = pb.point_begin[static_cast<std::size_t>(i) + 1];
      Eigen::Matrix3d C = Eigen::Map<const Eigen::Matrix3d>(ne.keypoint_hessians.data() + 9 * i);
      C.diagonal() += inv_mu * Eigen::Map<const Eigen::Vector3d>(ne.keypoint_diagonal.data() + 3 * i);
      const double det = C.determinant();
      if (!(det > 0) || !std::isfinite(det)) return false;
      const Eigen::Matrix3d Ci = C.inverse();
      Eigen::Map<Eigen::Matrix3d>(keypoint_inverses_.data() + 9 * i) = Ci;
      const Eigen::Vector3d v = Ci * Eigen::Map<const Eigen::Vector3d>(ne.keypoint_gradients.data() + 3 * i);
      // S -= B C^-1 B^T over the pairs of this keypoint's observations (lower triangle; the
      // observations are sorted by frame); for the preconditioner only the pairs at most kBand
      // frames apart. Each pair updates its own block, so the order of k does not change S. W_j
      // is a local (in registers, not reloaded after every store to S).
      const int max_gap = pcg ? kBand : pb.num_frames;
      for (int j = jb; j < je; ++j) {
        const int tj = pb.obs[static_cast<std::size_t>(j)].frame;
        const Eigen::Map<const MatD3> Bj(ne.pose_keypoint_blocks.data() + static_cast<std::size_t>(D * 3 * j));
        const MatD3 Wj = Bj * Ci;
        rhs.template segment<D>(D * tj).noalias() += Bj * v;
        for (int k = j; k >= jb && tj - pb.obs[static_cast<std::size_t>(k)].frame <= max_gap; --k) {
          const int tk = pb.obs[static_cast<std::size_t>(k)].frame;
          const Eigen::Map<const MatD3> Bk(ne.pose_keypoint_blocks.data() + static_cast<std::size_t>(D * 3 * k));
          S.template block<D, D>(D * tj, D * tk).noalias() -= Wj * Bk.transpose();
        }
      }
      if (hinge) {
        const Eigen::Map<const Eigen::Matrix3d> Bs(ne.size_keypoint_blocks.data() + 9 * i);
        const Eigen::Matrix3d Ws = Bs * Ci;
        rhs.template segment<3>(sz).noalias() += Bs * v;
        if (pcg) {
          Eigen::Map<Eigen::Matrix3d>(size_preconditioner_.data()).noalias() -= Ws * Bs.transpose();
        } else {
          for (int j = jb; j < je; ++j) {
            const int tj = pb.obs[static_cast<std::size_t>(j)].frame;
            const Eigen::Map<const MatD3> Bj(ne.pose_keypoint_blocks.data() + static_cast<std::size_t>(D * 3 * j));
            S.template block<3, D>(sz, D * tj).noalias() -= Ws * Bj.transpose();
          }
          S.template block<3, 3>(sz, sz).noalias() -= Ws * Bs.transpose();
        }
      }
    }
    cg_residual_dot_ = 0;
    cg_iterations_ = 0;
    if (pcg) {
      if (!conjugate_gradients<D>(pb, ne, inv_mu, options)) return false;
    } else {
      Eigen::LLT<Eigen::Ref<Eigen::MatrixXd>, Eigen::Lower> llt(S);
      if (llt.info() != Eigen::Success) return false;
      da = rhs;
      llt.solveInPlace(da);
    }
    if (!da.allFinite()) return false;
    // Back substitution: dc_i = C_i^-1 (-g_i - sum_j B_j^T da_t(j) - Bs_i^T da_size).
    for (int i = 0; i < M; ++i) {
      Eigen::Vector3d b = -Eigen::Map<const Eigen::Vector3d>(ne.keypoint_gradients.data() + 3 * i);
      for (int j = pb.point_begin[static_cast<std::size_t>(i)]; j < pb.point_begin[static_cast<std::size_t>(i) + 1]; ++j) {
        const int tj = pb.obs[static_cast<std::size_t>(j)].frame;
        const Eigen::Map<const MatD3> Bj(ne.pose_keypoint_blocks.data() + static_cast<std::size_t>(D * 3 * j));
        b.noalias() -= Bj.transpose() * da.template segment<D>(D * tj);
      }
      if (hinge) {
        b.noalias() -= Eigen::Map<const Eigen::Matrix3d>(ne.size_keypoint_blocks.data() + 9 * i).transpose() * da.template tail<3>();
      }
      Eigen::Map<Eigen::Vector3d>(keypoint_step_.data() + 3 * i) = Eigen::Map<const Eigen::Matrix3d>(keypoint_inverses_.data() + 9 * i) * b;
    }
    return true;
  }

  // An exact step with the poses eliminated first. K = A + D_a / mu is block-banded (a prior
  // ties frames at most two apart, the size only itself), so with K = L L^T (band Cholesky),
  // X = L^-1 B (B: the pose-keypoint blocks, and the size-keypoint ones of the hinge) and
  // y = -L^-1 g_a, the keypoints solve (C + D_c / mu - X^T X) dc = -g_c - X^T y, and then
  // da = L^-T (y - X dc).
  template <int D>
  bool solve_poses_first(const ObaProblem& pb, const NormalEquations& ne, double inv_mu) {
    using MatD3 = Eigen::Matrix<double, D, 3>;
    using RowMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
    const int na = D * pb.num_frames + 3;
    const int sz = D * pb.num_frames;
    const int M = pb.num_points();
    const int nc = 3 * M;
    const int w = band_width<D>();
    Eigen::Map<Eigen::MatrixXd> L(reduced_.data(), na, na);
    const Eigen::Map<const Eigen::MatrixXd> A(ne.frame_hessian.data(), na, na);
    const Eigen::Map<const Eigen::VectorXd> ga(ne.frame_gradient.data(), na), Da(ne.frame_diagonal.data(), na),
        gc(ne.keypoint_gradients.data(), nc), Dc(ne.keypoint_diagonal.data(), nc);
    Eigen::Map<Eigen::VectorXd> y(reduced_rhs_.data(), na), da(frame_step_.data(), na), dc(keypoint_step_.data(), nc);
    for (int c = 0; c < na; ++c) {
      const int e = std::min(na, c + w + 1);
      L.col(c).segment(c, e - c) = A.col(c).segment(c, e - c);
    }
    L.diagonal() += inv_mu * Da;
    if (!band_cholesky(L, na, w)) return false;
    Eigen::Map<RowMat> X(whitened_coupling_.data(), na, nc);
    X.setZero();
    for (int i = 0; i < M; ++i) {
      for (int j = pb.point_begin[static_cast<std::size_t>(i)]; j < pb.point_begin[static_cast<std::size_t>(i) + 1]; ++j) {
        const int t = pb.obs[static_cast<std::size_t>(j)].frame;
        X.template block<D, 3>(D * t, 3 * i) = Eigen::Map<const MatD3>(ne.pose_keypoint_blocks.data() + static_cast<std::size_t>(D * 3 * j));
      }
      if (pb.inside_box) X.template block<3, 3>(sz, 3 * i) = Eigen::Map<const Eigen::Matrix3d>(ne.size_keypoint_blocks.data() + 9 * i);
    }
    // L X = B by forward substitution, row by row (X is row-major, so each row update is one
    // contiguous pass), and L y = -g_a.
    for (int j = 0; j < na; ++j) {
      X.row(j) /= L(j, j);
      for (int r = j + 1; r <= std::min(na - 1, j + w); ++r) {
        const double l = L(r, j);
        if (l != 0) X.row(r) -= l * X.row(j);
      }
    }
    y = -ga;
    band_forward_substitute(L, na, w, y);
    Eigen::Map<Eigen::MatrixXd> SP(keypoint_system_.data(), nc, nc);
    for (int i = 0; i < M; ++i) {
      SP.block(3 * i, 3 * i, nc - 3 * i, 3).setZero();
      auto Ci = SP.template block<3, 3>(3 * i, 3 * i);
      Ci = Eigen::Map<const Eigen::Matrix3d>(ne.keypoint_hessians.data() + 9 * i);
      Ci.diagonal() += inv_mu * Dc.template segment<3>(3 * i);
    }
    SP.template selfadjointView<Eigen::Lower>().rankUpdate(X.transpose(), -1.0);
    dc = -gc;
    dc.noalias() -= X.transpose() * y;
    Eigen::LLT<Eigen::Ref<Eigen::MatrixXd>, Eigen::Lower> llt(SP);
    if (llt.info() != Eigen::Success) return false;
    llt.solveInPlace(dc);
    da = y;
    da.noalias() -= X * dc;
    band_back_substitute(L, na, w, da);
    cg_residual_dot_ = 0;
    cg_iterations_ = 0;
    return da.allFinite() && dc.allFinite();
  }

  // q = S p for the damped reduced system S = A + D_a / mu - sum_i B_i C_i^-1 B_i^T, never formed
  // (C_i^-1 damped, in keypoint_inverses_). A is block-banded: a residual ties frames at most two
  // apart (the velocity and yaw-rate priors over t - 1, t, t + 1), and the size only to itself.
  template <int D>
  void reduced_product(const ObaProblem& pb, const NormalEquations& ne, double inv_mu, const double* p_data,
                       double* q_data) const {
    using MatD3 = Eigen::Matrix<double, D, 3>;
    const int T = pb.num_frames;
    const int na = D * T + 3;
    const int sz = D * T;
    const int M = pb.num_points();
    const Eigen::Map<const Eigen::MatrixXd> A(ne.frame_hessian.data(), na, na);
    const Eigen::Map<const Eigen::VectorXd> Da(ne.frame_diagonal.data(), na), p(p_data, na);
    Eigen::Map<Eigen::VectorXd> q(q_data, na);
    q = inv_mu * Da.cwiseProduct(p);
    for (int t = 0; t < T; ++t) {
      q.template segment<D>(D * t).noalias() +=
          A.template block<D, D>(D * t, D * t).template selfadjointView<Eigen::Lower>() * p.template segment<D>(D * t);
      for (int r = t + 1; r <= std::min(T - 1, t + 2); ++r) {
        const auto Art = A.template block<D, D>(D * r, D * t);
        q.template segment<D>(D * r).noalias() += Art * p.template segment<D>(D * t);
        q.template segment<D>(D * t).noalias() += Art.transpose() * p.template segment<D>(D * r);
      }
    }
    q.template tail<3>().noalias() += A.template block<3, 3>(sz, sz).template selfadjointView<Eigen::Lower>() * p.template tail<3>();
    for (int i = 0; i < M; ++i) {
      const int jb = pb.point_begin[static_cast<std::size_t>(i)];
      const int je = pb.point_begin[static_cast<std::size_t>(i) + 1];
      Eigen::Vector3d u = Eigen::Vector3d::Zero();
      for (int j = jb; j < je; ++j) {
        const Eigen::Map<const MatD3> Bj(ne.pose_keypoint_blocks.data() + static_cast<std::size_t>(D * 3 * j));
        u.noalias() += Bj.transpose() * p.template segment<D>(D * pb.obs[static_cast<std::size_t>(j)].frame);
      }
      const Eigen::Map<const Eigen::Matrix3d> Bs(ne.size_keypoint_blocks.data() + 9 * i);
      if (pb.inside_box) u.noalias() += Bs.transpose() * p.template tail<3>();
      const Eigen::Vector3d w = Eigen::Map<const Eigen::Matrix3d>(keypoint_inverses_.data() + 9 * i) * u;
      for (int j = jb; j < je; ++j) {
        const Eigen::Map<const MatD3> Bj(ne.pose_keypoint_blocks.data() + static_cast<std::size_t>(D * 3 * j));
        q.template segment<D>(D * pb.obs[static_cast<std::size_t>(j)].frame).noalias() -= Bj * w;
      }
      if (pb.inside_box) q.template tail<3>().noalias() -= Bs * w;
    }
  }

  // schur_pcg's solve of S da = rhs: the band preconditioner's factor (block Jacobi where the band
  // is not positive definite), then conjugate gradients. Leaves da . (rhs - S da) in
  // cg_residual_dot_ for the model decrease of the inexact step.
  template <int D>
  bool conjugate_gradients(const ObaProblem& pb, const NormalEquations& ne, double inv_mu, const solver::Options& options) {
    const int T = pb.num_frames;
    const int na = D * T + 3;
    const int n = D * T;
    using MatDD = Eigen::Matrix<double, D, D>;
    Eigen::Map<Eigen::MatrixXd> L(reduced_.data(), na, na);
    // The band of a positive definite S need not be positive definite (a keypoint seen in frames
    // t, t + 2 and t + 4 loses its (t, t + 4) block). Then its diagonal blocks alone (block
    // Jacobi), principal submatrices of S and so positive definite, precondition this solve.
    for (int t = 0; t < T; ++t) Eigen::Map<MatDD>(pose_diagonal_blocks_.data() + D * D * t) = L.template block<D, D>(D * t, D * t);
    int w = band_width<D>();
    if (!band_cholesky(L, n, w)) {
      for (int t = 0; t < T; ++t) {
        L.template block<D, D>(D * t, D * t) = Eigen::Map<const MatDD>(pose_diagonal_blocks_.data() + D * D * t);
        const int b = D * t + D;  // the first row below block t
        for (int c = D * t; c < b; ++c) {
          const int e = std::min(n, c + w + 1);
          if (e > b) L.col(c).segment(b, e - b).setZero();
        }
      }
      w = D - 1;
      ++preconditioner_fallbacks_;
      if (!band_cholesky(L, n, w)) return false;
    }
    Eigen::Map<Eigen::Matrix3d> Ps(size_preconditioner_.data());
    Eigen::LLT<Eigen::Matrix3d> llt_s(Ps);
    if (llt_s.info() != Eigen::Success) return false;
    Ps = llt_s.solve(Eigen::Matrix3d::Identity());
    using Vector = Eigen::Map<Eigen::VectorXd>;
    Vector x(frame_step_.data(), na), r(cg_residual_.data(), na), z(cg_preconditioned_.data(), na),
        p(cg_direction_.data(), na), q(cg_product_.data(), na);
    const Eigen::Map<const Eigen::VectorXd> b(reduced_rhs_.data(), na);
    auto product = [&](const Vector& in, Vector& out) { reduced_product<D>(pb, ne, inv_mu, in.data(), out.data()); };
    auto precondition = [&](const Vector& in, Vector& out) {
      out = in;
      band_forward_substitute(L, n, w, out);
      band_back_substitute(L, n, w, out);
      out.template tail<3>() = Ps * in.template tail<3>();
    };
    const solver::CgSettings settings{options.max_linear_iterations, options.linear_residual_tolerance,
                                      options.linear_model_tolerance};
    const bool ok = solver::conjugate_gradients(product, precondition, b, x, r, z, p, q, settings, cg_iterations_);
    cg_residual_dot_ = x.dot(r);
    return ok;
  }

  // In-place Cholesky of the leading n x n part of L's lower triangle with half bandwidth w
  // (right-looking). False when a pivot is not positive.
  static bool band_cholesky(Eigen::Map<Eigen::MatrixXd>& L, int n, int w) {
    for (int j = 0; j < n; ++j) {
      if (!(L(j, j) > 0) || !std::isfinite(L(j, j))) return false;
      const double d = std::sqrt(L(j, j));
      L(j, j) = d;
      const int e = std::min(n - 1, j + w);
      L.col(j).segment(j + 1, e - j) /= d;
      for (int c = j + 1; c <= e; ++c) L.col(c).segment(c, e - c + 1) -= L(c, j) * L.col(j).segment(c, e - c + 1);
    }
    return true;
  }

  // v <- L^-1 v on the leading n entries, L the band Cholesky factor of band_cholesky.
  template <class Vector>
  static void band_forward_substitute(const Eigen::Map<Eigen::MatrixXd>& L, int n, int w, Vector& v) {
    for (int j = 0; j < n; ++j) {
      v[j] /= L(j, j);
      const int e = std::min(n - 1, j + w);
      v.segment(j + 1, e - j) -= v[j] * L.col(j).segment(j + 1, e - j);
    }
  }

  // v <- L^-T v on the leading n entries.
  template <class Vector>
  static void band_back_substitute(const Eigen::Map<Eigen::MatrixXd>& L, int n, int w, Vector& v) {
    for (int j = n - 1; j >= 0; --j) {
      const int e = std::min(n - 1, j + w);
      v[j] = (v[j] - L.col(j).segment(j + 1, e - j).dot(v.segment(j + 1, e - j))) / L(j, j);
    }
  }

  std::vector<double> reduced_;               ///< S (lower), or the band factor of A + D_a / mu (poses first, schur_pcg)
  std::vector<double> reduced_rhs_;           ///< the reduced right-hand side
  std::vector<double> frame_step_;            ///< da (scaled)
  std::vector<double> keypoint_step_;         ///< dc (scaled)
  std::vector<double> keypoint_inverses_;     ///< (C_i + D_c,i / mu)^-1, 3 x 3 per keypoint
  std::vector<double> whitened_coupling_;     ///< poses first: L^-1 B, row-major na x 3 m
  std::vector<double> keypoint_system_;       ///< poses first: C + D_c / mu - X^T X, 3 m x 3 m
  std::vector<double> size_preconditioner_;   ///< schur_pcg: the inverse of the reduced size block
  std::vector<double> pose_diagonal_blocks_;  ///< schur_pcg: S's D x D diagonal blocks (block Jacobi)
  std::vector<double> cg_residual_, cg_preconditioned_, cg_direction_, cg_product_;  ///< CG's r, z, p, q
  bool poses_first_{false};  ///< this tracklet's exact steps eliminate the poses first
  bool iterative_{false};    ///< this tracklet's steps are schur_pcg's
  int preconditioner_fallbacks_{0};
  double cg_residual_dot_{0};
  int cg_iterations_{0};
};

}  // namespace badet::oba::detail
