// Object-centric bundle adjustment (paper Eq. 7): a Levenberg-Marquardt solver specialised for
// one tracklet. Unknowns: the object pose in every frame's camera (yaw-only (x, y, z, yaw) by
// default, SE3 as an option), one shared size (l, w, h), and the keypoints in the object frame.
// Residuals (all whitened, cost F = 1/2 sum rho(|r|^2), rho the identity except for the
// reprojection when a robust loss is chosen):
//   reprojection  sqrt(weight) / sigma_px (p_it - project(K, T_cam_obj[t] P_i))       (paper Eq. 7)
//   pose prior    w_c .* (t_t - c_det,t), w_yaw wrap(yaw_t - yaw_det,t)
//                 (se3: diag(w_tilt, w_yaw, w_tilt) Log(R_y(yaw_det,t)^T R_t))
//   size prior    w_s,t .* (s - s_det,t) per frame
//   velocity      w_v (a c_w[t-1] + b c_w[t] + c c_w[t+1]), c_w[t] = T_world_cam[t] t_t,      (optional)
//                 (a, b, c) = (1, -2, 1) at equal frame spacing (ObaProblem::velocity_coefficients)
//   yaw rate      w_w (a d[t-1] + c d[t+1]), d[u] = wrap(psi_u - psi_t), psi = yaw + world yaw      (yaw_only)
//   keypoint      w_P (P_i - P_i0), P_i0 the start or 0 (a weak prior against drift)  (default on)
//   inside box    w_in max(0, |P_ik| - s_k / 2) per axis                            (optional)
//
// The solver mirrors Ceres's LEVENBERG_MARQUARDT trust-region strategy (as solver/
// levenberg_marquardt.hpp does): Jacobi scaling fixed by the first Jacobian, damping
// D = clamp(diag(J^T J)) / mu, step accepted when the gain ratio exceeds min_relative_decrease,
// mu <- mu / max(1/3, 1 - (2 rho - 1)^3) or mu <- mu / nu, nu <- 2 nu. Each iteration builds the
// normal equations directly from analytic fixed-size Jacobians (2x4 or 2x6 pose blocks, 2x3 point
// blocks), eliminates the points with the Schur complement (3x3 blocks inverted in closed form)
// and factorises the dense reduced system of size D T + 3 with Eigen's LLT, in place; or, with
// schur_pcg, runs conjugate gradients on products with the reduced system, never formed,
// preconditioned by its band of frames at most two apart (factorised as a band matrix).
//
// Buffers live in the solver object and are reused across tracklets: once a solver has seen a
// tracklet at least as large, solve() allocates only for its inputs' validation and its result,
// and the iteration loop allocates nothing (tests/test_oba.cpp counts).
#pragma once

#include <algorithm>
#include <chrono>
#include <cmath>
#include <span>
#include <string>
#include <vector>

#include <Eigen/Cholesky>
#include <Eigen/Core>

#include "badet/geometry/box3d.hpp"
#include "badet/geometry/camera.hpp"
#include "badet/geometry/se3.hpp"
#include "badet/geometry/so3.hpp"
#include "badet/geometry/yaw_pose.hpp"
#include "badet/oba/options.hpp"
#include "badet/oba/problem.hpp"
#include "badet/solver/loss.hpp"
#include "badet/solver/options.hpp"
#include "badet/solver/trust_region.hpp"

namespace badet::oba {

/// A point of the OBA state: per-frame poses, shared size, per-point keypoints (object frame).
struct ObaState {
  std::vector<SE3<double>> T_cam_obj;
  Eigen::Vector3d size{Eigen::Vector3d::Ones()};
  std::vector<Eigen::Vector3d> points;
};

namespace detail {

/// R_y(yaw) and dR_y / dyaw.
inline void rot_y(double yaw, Eigen::Matrix3d& R, Eigen::Matrix3d* dR = nullptr) {
  const double c = std::cos(yaw), s = std::sin(yaw);
  R << c, 0, s, 0, 1, 0, -s, 0, c;
  if (dR != nullptr) *dR << -s, 0, c, 0, 0, 0, -c, 0, -s;
}

/// The whitened reprojection residual r = w (px - project(R P + t)) and its Jacobians with
/// respect to the camera-frame point (2x3, J_r_pc). False when R P + t is not in front of the
/// camera (z <= min_depth) or not finite.
inline bool reprojection(const PinholeCamera<double>& cam, const Eigen::Vector3d& p_cam, const Eigen::Vector2d& px,
                         double w, double min_depth, Eigen::Vector2d& r, Eigen::Matrix<double, 2, 3>* J_r_pc) {
  // Three scalar tests: Eigen's allFinite (x - x == x - x) is not inlined here, and this runs
  // once per observation and evaluation.
  if (!(p_cam.z() > min_depth) || !std::isfinite(p_cam.x()) || !std::isfinite(p_cam.y()) || !std::isfinite(p_cam.z())) {
    return false;
  }
  const double inv_z = 1.0 / p_cam.z();
  const double xn = p_cam.x() * inv_z, yn = p_cam.y() * inv_z;
  r << w * (px.x() - cam.fx * xn - cam.cx), w * (px.y() - cam.fy * yn - cam.cy);
  if (J_r_pc != nullptr) {
    const double a = -w * cam.fx * inv_z, b = -w * cam.fy * inv_z;
    *J_r_pc << a, 0, -a * xn, 0, b, -b * yn;
  }
  return true;
}

}  // namespace detail

/// The OBA solver; see the file comment. One object per thread; reuse it across tracklets.
class ObaSolver {
 public:
  explicit ObaSolver(ObaOptions options = {}) : options_(std::move(options)) { options_.validate("ObaSolver"); }

  const ObaOptions& options() const { return options_; }

  /// Refines one tracklet. Throws std::invalid_argument on bad input (see ObaProblem::assign);
  /// tracklets below min_frames or min_mean_keypoints_per_frame are passed through unchanged.
  ObaResult solve(std::span<const FrameInput> frames, std::span<const Observation> observations,
                  const PinholeCamera<double>& camera) {
    ObaResult result;
    problem_.assign(frames, observations, camera, options_);
    const int T = problem_.num_frames;
    if (T < options_.min_frames) {
      result.status = ObaStatus::too_few_frames;
      result.summary.message = "fewer than min_frames frames";
    } else if (static_cast<double>(observations.size()) < options_.min_mean_keypoints_per_frame * T) {
      result.status = ObaStatus::too_few_keypoints;
      result.summary.message = "fewer than min_mean_keypoints_per_frame observations per frame";
    } else {
      start_state();
      preconditioner_fallbacks_ = 0;
      result.summary = run();
      result.preconditioner_fallbacks = preconditioner_fallbacks_;
      result.elimination = poses_first_ ? Elimination::poses : Elimination::keypoints;
      const bool ok = result.summary.is_usable();
      result.status = ok ? ObaStatus::refined : ObaStatus::solver_failed;
      result.refined = ok;
      if (ok && options_.compute_covariance) covariance(result);
    }
    fill_result(frames, result);
    return result;
  }

  /// Validates and stores a problem without solving it (then evaluate() and problem() refer to it).
  const ObaProblem& prepare(std::span<const FrameInput> frames, std::span<const Observation> observations,
                            const PinholeCamera<double>& camera) {
    problem_.assign(frames, observations, camera, options_);
    return problem_;
  }

  const ObaProblem& problem() const { return problem_; }

  /// The starting state of the prepared problem.
  ObaState start() const {
    ObaState s;
    s.T_cam_obj = problem_.T_cam_obj0;
    s.size = problem_.size0;
    s.points = problem_.points0;
    return s;
  }

  /// The cost 1/2 sum rho(|r|^2) of the prepared problem at `state` (yaw-only: the poses'
  /// rotations are read as R_y of their yaw); with `residuals`, also the whitened residual
  /// vector in a fixed order (reprojection, pose priors, size priors, velocity, yaw rate,
  /// keypoint prior, inside box) with the robust loss not applied. False when a point is behind
  /// the camera.
  bool evaluate(const ObaState& state, double& cost, Eigen::VectorXd* residuals = nullptr) {
    load_state(state);
    std::vector<double> r;
    const bool ok = options_.pose_model == PoseModel::yaw_only ? eval<4, false>(x_, cost, &r) : eval<6, false>(x_, cost, &r);
    if (residuals != nullptr) *residuals = Eigen::Map<const Eigen::VectorXd>(r.data(), static_cast<Eigen::Index>(r.size()));
    return ok;
  }

  /// The gradient g = J^T rho' r and the Gauss-Newton Hessian H = J^T J (with the Triggs
  /// correction for a robust loss) of the prepared problem at `state`, densely, over the tangent
  /// [poses (4 or 6 per frame), size (3), points (3 each)] (se3: right perturbations). For tests
  /// and diagnostics; false when a point is behind the camera.
  bool linearize(const ObaState& state, Eigen::VectorXd& gradient, Eigen::MatrixXd& hessian) {
    load_state(state);
    return options_.pose_model == PoseModel::yaw_only ? dense_linearization<4>(gradient, hessian)
                                                      : dense_linearization<6>(gradient, hessian);
  }

 private:
  // The solver's parameters: yaw-only poses as (x, y, z, yaw), SE3 poses as group elements.
  struct Params {
    std::vector<Eigen::Vector4d> yaw;
    std::vector<SE3<double>> se3;
    Eigen::Vector3d size{Eigen::Vector3d::Ones()};
    std::vector<Eigen::Vector3d> P;
  };

  void load_state(const ObaState& s) {
    const auto T = static_cast<std::size_t>(problem_.num_frames);
    x_.yaw.resize(T);
    x_.se3.resize(T);
    for (std::size_t t = 0; t < T; ++t) {
      const auto& X = s.T_cam_obj[t];
      x_.se3[t] = X;
      x_.yaw[t] << X.translation(), YawPose<double>::from_se3(X).yaw;
    }
    x_.size = s.size;
    x_.P = s.points;
  }

  void start_state() {
    const auto T = static_cast<std::size_t>(problem_.num_frames);
    x_.yaw.resize(T);
    x_.se3.resize(T);
    for (std::size_t t = 0; t < T; ++t) {
      x_.se3[t] = problem_.T_cam_obj0[t];
      x_.yaw[t] << problem_.priors[t].center, problem_.priors[t].yaw;
    }
    x_.size = problem_.size0;
    x_.P.assign(problem_.points0.begin(), problem_.points0.end());
  }

  template <int D>
  bool dense_linearization(Eigen::VectorXd& g, Eigen::MatrixXd& H) {
    size_buffers<D>();
    const ObaProblem& pb = problem_;
    const int na = D * pb.num_frames + 3;
    const int M = pb.num_points();
    double c = 0;
    if (!eval<D, true>(x_, c)) return false;
    const int n = na + 3 * M;
    H.setZero(n, n);
    g.setZero(n);
    H.topLeftCorner(na, na) = Eigen::Map<const Eigen::MatrixXd>(A_.data(), na, na);
    g.head(na) = Eigen::Map<const Eigen::VectorXd>(ga_.data(), na);
    for (int i = 0; i < M; ++i) {
      H.block<3, 3>(na + 3 * i, na + 3 * i) = Eigen::Map<const Eigen::Matrix3d>(C_.data() + 9 * i);
      g.segment<3>(na + 3 * i) = Eigen::Map<const Eigen::Vector3d>(gc_.data() + 3 * i);
      const Eigen::Map<const Eigen::Matrix3d> Bs(Bs_.data() + 9 * i);
      H.block<3, 3>(na - 3, na + 3 * i) += Bs;
      H.block<3, 3>(na + 3 * i, na - 3) += Bs.transpose();
      for (int j = pb.point_begin[static_cast<std::size_t>(i)]; j < pb.point_begin[static_cast<std::size_t>(i) + 1]; ++j) {
        const int t = pb.obs[static_cast<std::size_t>(j)].frame;
        const Eigen::Map<const Eigen::Matrix<double, D, 3>> B(B_.data() + static_cast<std::size_t>(D * 3 * j));
        H.template block<D, 3>(D * t, na + 3 * i) = B;
        H.template block<3, D>(na + 3 * i, D * t) = B.transpose();
      }
    }
    return true;
  }

  // Per-frame rotation and translation of the current parameters.
  template <int D>
  void cache_poses(const Params& x) {
    const auto T = static_cast<std::size_t>(problem_.num_frames);
    R_.resize(T);
    dR_.resize(T);
    t_.resize(T);
    for (std::size_t t = 0; t < T; ++t) {
      if constexpr (D == 4) {
        detail::rot_y(x.yaw[t][3], R_[t], &dR_[t]);
        t_[t] = x.yaw[t].head<3>();
      } else {
        R_[t] = x.se3[t].rotation_matrix();
        t_[t] = x.se3[t].translation();
      }
    }
  }

  // Cost (and, when Jac, the normal equations A, g_a, B, C, g_c; unscaled) at x. `rout` collects
  // the residuals unweighted by the loss. False when a point is behind the camera. `obs_cache`
  // (6 per observation: the camera-frame point and rho of the loss): a cost-only call writes it,
  // a Jacobian call reads it instead of recomputing them, for the point the last cost-only call
  // evaluated (run_lm: the accepted trial point); the values are the same.
  template <int D, bool Jac>
  bool eval(const Params& x, double& cost, std::vector<double>* rout = nullptr, double* obs_cache = nullptr) {
    using MatD3 = Eigen::Matrix<double, D, 3>;
    using Mat2D = Eigen::Matrix<double, 2, D>;
    using Mat3D = Eigen::Matrix<double, 3, D>;
    const ObaProblem& pb = problem_;
    const int T = pb.num_frames;
    const int M = pb.num_points();
    const int na = D * T + 3;
    const int sz = D * T;  // column of the size block
    cache_poses<D>(x);
    cost = 0;
    Eigen::Map<Eigen::MatrixXd> A(A_.data(), na, na);
    Eigen::Map<Eigen::VectorXd> ga(ga_.data(), na);
    if constexpr (Jac) {
      // A is block-banded: every residual ties frames at most kBand apart, and the size only
      // to itself. size_buffers zeroed all of it, so only the band is cleared here.
      constexpr int w = band_width<D>();
      for (int c = 0; c < na; ++c) {
        const int b = std::max(0, c - w);
        A.col(c).segment(b, std::min(na, c + w + 1) - b).setZero();
      }
      ga.setZero();
      std::fill(C_.begin(), C_.end(), 0.0);
      std::fill(gc_.begin(), gc_.end(), 0.0);
      std::fill(Bs_.begin(), Bs_.end(), 0.0);
    }
    if (x.size.minCoeff() <= 0 || !x.size.allFinite()) return false;
    const bool robust = pb.loss.kind != solver::LossKind::trivial;
    // Reprojection.
    for (int i = 0; i < M; ++i) {
      const Eigen::Vector3d& P = x.P[static_cast<std::size_t>(i)];
      Eigen::Map<Eigen::Matrix3d> C(C_.data() + 9 * i);
      Eigen::Map<Eigen::Vector3d> gc(gc_.data() + 3 * i);
      for (int j = pb.point_begin[static_cast<std::size_t>(i)]; j < pb.point_begin[static_cast<std::size_t>(i) + 1]; ++j) {
        const auto& o = pb.obs[static_cast<std::size_t>(j)];
        const auto t = static_cast<std::size_t>(o.frame);
        double* cache = obs_cache != nullptr ? obs_cache + 6 * static_cast<std::size_t>(j) : nullptr;
        const bool cached = Jac && cache != nullptr;
        const Eigen::Vector3d p_cam = cached ? Eigen::Vector3d(cache[0], cache[1], cache[2]) : Eigen::Vector3d(R_[t] * P + t_[t]);
        Eigen::Vector2d r;
        Eigen::Matrix<double, 2, 3> J_r_pc;
        if (!detail::reprojection(pb.camera, p_cam, o.px, o.w, pb.min_depth, r, Jac ? &J_r_pc : nullptr)) return false;
        if (rout != nullptr) rout->insert(rout->end(), {r[0], r[1]});
        const double s = r.squaredNorm();
        double rho[3] = {s, 1.0, 0.0};
        if (cached) {
          rho[0] = cache[3], rho[1] = cache[4], rho[2] = cache[5];
        } else {
          if (robust) pb.loss.evaluate(s, rho);
          if (cache != nullptr) {
            cache[0] = p_cam[0], cache[1] = p_cam[1], cache[2] = p_cam[2];
            cache[3] = rho[0], cache[4] = rho[1], cache[5] = rho[2];
          }
        }
        cost += 0.5 * rho[0];
        if constexpr (Jac) {
          Mat2D Jp;
          if constexpr (D == 4) {
            Jp.template leftCols<3>() = J_r_pc;
            Jp.col(3) = J_r_pc * (dR_[t] * P);
          } else {
            Jp.template leftCols<3>() = J_r_pc * R_[t];
            Jp.template rightCols<3>() = -(J_r_pc * R_[t]) * SO3<double>::hat(P);
          }
          Eigen::Matrix<double, 2, 3> JP = J_r_pc * R_[t];
          if (robust) {
            const solver::Corrector corr(s, rho);
            const Eigen::Matrix2d Mc =
                corr.sqrt_rho1 * (Eigen::Matrix2d::Identity() - corr.alpha_sq_norm * r * r.transpose());
            Jp = (Mc * Jp).eval();
            JP = (Mc * JP).eval();
            r *= corr.residual_scale;
          }
          A.template block<D, D>(D * o.frame, D * o.frame).noalias() += Jp.transpose() * Jp;
          ga.template segment<D>(D * o.frame).noalias() += Jp.transpose() * r;
          Eigen::Map<MatD3>(B_.data() + static_cast<std::size_t>(D * 3 * j)).noalias() = Jp.transpose() * JP;
          C.noalias() += JP.transpose() * JP;
          gc.noalias() += JP.transpose() * r;
        }
      }
    }
    // First-stage pose and size priors.
    for (int t = 0; t < T; ++t) {
      const auto& p = pb.priors[static_cast<std::size_t>(t)];
      const auto ut = static_cast<std::size_t>(t);
      Eigen::Matrix<double, 6, 1> r;
      r.head<3>() = p.center_residual<double>(t_[ut]);
      Eigen::Matrix<double, 6, D> J = Eigen::Matrix<double, 6, D>::Zero();
      int rows = 4;
      if constexpr (D == 4) {
        r[3] = p.yaw_residual(x.yaw[ut][3]);
        if constexpr (Jac) {
          J.template block<3, 3>(0, 0) = p.w_center.asDiagonal();
          J(3, 3) = p.w_yaw;
        }
      } else {
        rows = 6;
        Eigen::Matrix3d R_det;
        detail::rot_y(p.yaw, R_det);
        const SO3<double> dR = SO3<double>::from_matrix(R_det.transpose() * R_[ut]);
        const Eigen::Vector3d phi = dR.log();
        const Eigen::Vector3d w_rot(pb.w_tilt, p.w_yaw, pb.w_tilt);
        r.tail<3>() = w_rot.cwiseProduct(phi);
        if constexpr (Jac) {
          J.template block<3, 3>(0, 0) = p.w_center.asDiagonal() * R_[ut];
          J.template block<3, 3>(3, 3) = w_rot.asDiagonal() * SO3<double>::right_jacobian_inverse(phi);
        }
      }
      const Eigen::Vector3d rs = p.size_residual<double>(x.size);
      if (rout != nullptr) {
        for (int k = 0; k < rows; ++k) rout->push_back(r[k]);
      }
      cost += 0.5 * (r.head(rows).squaredNorm() + rs.squaredNorm());
      if constexpr (Jac) {
        A.template block<D, D>(D * t, D * t).noalias() += J.topRows(rows).transpose() * J.topRows(rows);
        ga.template segment<D>(D * t).noalias() += J.topRows(rows).transpose() * r.head(rows);
        A.template block<3, 3>(sz, sz).diagonal() += p.w_size.cwiseAbs2();
        ga.template segment<3>(sz) += p.w_size.cwiseProduct(rs);
      }
    }
    if (rout != nullptr) {
      for (int t = 0; t < T; ++t) {
        const auto& p = pb.priors[static_cast<std::size_t>(t)];
        const Eigen::Vector3d rs = p.size_residual<double>(x.size);
        rout->insert(rout->end(), {rs[0], rs[1], rs[2]});
      }
    }
    // Constant velocity of the world-frame centre.
    if (pb.velocity_prior) {
      for (int t = 1; t + 1 < T; ++t) {
        Eigen::Vector3d r = Eigen::Vector3d::Zero();
        Mat3D J[3];
        for (int k = 0; k < 3; ++k) {
          const auto u = static_cast<std::size_t>(t - 1 + k);
          const double c = pb.velocity_coeffs[static_cast<std::size_t>(t - 1)][k];
          const Eigen::Matrix3d R_wc = pb.T_world_cam[u].rotation_matrix();
          r += c * pb.w_velocity * (pb.T_world_cam[u] * t_[u]);
          if constexpr (Jac) {
            J[k].setZero();
            J[k].template leftCols<3>() = c * pb.w_velocity * R_wc;
            if constexpr (D == 6) J[k].template leftCols<3>() = (J[k].template leftCols<3>() * R_[u]).eval();
          }
        }
        if (rout != nullptr) rout->insert(rout->end(), {r[0], r[1], r[2]});
        cost += 0.5 * r.squaredNorm();
        if constexpr (Jac) {
          for (int a = 0; a < 3; ++a) {
            ga.template segment<D>(D * (t - 1 + a)).noalias() += J[a].transpose() * r;
            for (int b = 0; b < 3; ++b) {
              A.template block<D, D>(D * (t - 1 + a), D * (t - 1 + b)).noalias() += J[a].transpose() * J[b];
            }
          }
        }
      }
    }
    // Constant yaw rate: a (psi[t-1] - psi[t]) + c (psi[t+1] - psi[t]) is the second divided
    // difference (a + b + c = 0), wrapped per difference.
    if constexpr (D == 4) {
      if (pb.yaw_rate_prior) {
        for (int t = 1; t + 1 < T; ++t) {
          const auto u = static_cast<std::size_t>(t);
          const Eigen::Vector3d& k = pb.velocity_coeffs[u - 1];
          const double psi[3] = {x.yaw[u - 1][3] + pb.world_yaw[u - 1], x.yaw[u][3] + pb.world_yaw[u],
                                 x.yaw[u + 1][3] + pb.world_yaw[u + 1]};
          const double r =
              pb.w_yaw_rate * (k[0] * heading_difference(psi[0], psi[1]) + k[2] * heading_difference(psi[2], psi[1]));
          if (rout != nullptr) rout->push_back(r);
          cost += 0.5 * r * r;
          if constexpr (Jac) {
            for (int a = 0; a < 3; ++a) {
              const double ja = pb.w_yaw_rate * k[a];
              ga[D * (t - 1 + a) + 3] += ja * r;
              for (int b = 0; b < 3; ++b) A(D * (t - 1 + a) + 3, D * (t - 1 + b) + 3) += ja * pb.w_yaw_rate * k[b];
            }
          }
        }
      }
    }
    // Weak keypoint prior.
    if (pb.w_point > 0) {
      const double w2 = pb.w_point * pb.w_point;
      for (int i = 0; i < M; ++i) {
        const Eigen::Vector3d d = x.P[static_cast<std::size_t>(i)] - pb.point_prior[static_cast<std::size_t>(i)];
        if (rout != nullptr) rout->insert(rout->end(), {pb.w_point * d[0], pb.w_point * d[1], pb.w_point * d[2]});
        cost += 0.5 * w2 * d.squaredNorm();
        if constexpr (Jac) {
          Eigen::Map<Eigen::Matrix3d>(C_.data() + 9 * i).diagonal().array() += w2;
          Eigen::Map<Eigen::Vector3d>(gc_.data() + 3 * i) += w2 * d;
        }
      }
    }
    // Keypoints inside the box: object axes x, y, z against l, h, w.
    if (pb.inside_box) {
      constexpr int axis_size[3] = {0, 2, 1};
      for (int i = 0; i < M; ++i) {
        const Eigen::Vector3d& P = x.P[static_cast<std::size_t>(i)];
        for (int k = 0; k < 3; ++k) {
          const double e = std::abs(P[k]) - 0.5 * x.size[axis_size[k]];
          const double r = e > 0 ? pb.w_inside * e : 0.0;
          if (rout != nullptr) rout->push_back(r);
          cost += 0.5 * r * r;
          if (Jac && e > 0) {
            const double jp = pb.w_inside * (P[k] >= 0 ? 1.0 : -1.0);
            const double js = -0.5 * pb.w_inside;
            C_[static_cast<std::size_t>(9 * i + 4 * k)] += jp * jp;
            gc_[static_cast<std::size_t>(3 * i + k)] += jp * r;
            A(sz + axis_size[k], sz + axis_size[k]) += js * js;
            ga[sz + axis_size[k]] += js * r;
            Bs_[static_cast<std::size_t>(9 * i + 3 * k + axis_size[k])] += js * jp;  // column-major (size row, point col)
          }
        }
      }
    }
    return std::isfinite(cost);
  }

  // Sizes every buffer for the prepared problem (no allocation once capacity suffices).
  template <int D>
  void size_buffers() {
    const auto T = static_cast<std::size_t>(problem_.num_frames);
    const auto M = static_cast<std::size_t>(problem_.num_points());
    const auto N = static_cast<std::size_t>(problem_.num_observations());
    const std::size_t na = D * T + 3;
    A_.assign(na * na, 0.0);  // off its band A stays zero (eval)
    S_.resize(na * na);
    ga_.resize(na);
    rhs_.resize(na);
    sa_.resize(na);
    Da_.resize(na);
    da_.resize(na);
    C_.resize(9 * M);
    Ci_.resize(9 * M);
    gc_.resize(3 * M);
    sc_.resize(3 * M);
    Dc_.resize(3 * M);
    dc_.resize(3 * M);
    Bs_.resize(9 * M);
    B_.resize(D * 3 * N);
    obs_cache_.resize(6 * N);
    if (options_.linear_solver == solver::LinearSolverType::schur_pcg) {
      pre_.resize(9);
      diag_blocks_.resize(D * D * T);
      cg_r_.resize(na);
      cg_z_.resize(na);
      cg_p_.resize(na);
      cg_q_.resize(na);
    }
    xt_.yaw.reserve(T);
    xt_.se3.reserve(T);
    xt_.P.reserve(M);
    xt_ = x_;
  }

  // Jacobi scaling (computed on the first Jacobian), applied in place to the normal equations
  // (A: its lower triangle), and the LM diagonal. Returns the max norm of the unscaled gradient.
  template <int D>
  double scale_system(bool first) {
    const ObaProblem& pb = problem_;
    const int na = D * pb.num_frames + 3;
    const int M = pb.num_points();
    Eigen::Map<Eigen::MatrixXd> A(A_.data(), na, na);
    Eigen::Map<Eigen::VectorXd> ga(ga_.data(), na), sa(sa_.data(), na), Da(Da_.data(), na);
    Eigen::Map<Eigen::VectorXd> gc(gc_.data(), 3 * M), sc(sc_.data(), 3 * M), Dc(Dc_.data(), 3 * M);
    const double gmax = std::max(ga.cwiseAbs().maxCoeff(), M > 0 ? gc.cwiseAbs().maxCoeff() : 0.0);
    if (first) {
      if (options_.jacobi_scaling) {
        sa = (A.diagonal().cwiseSqrt().array() + 1.0).inverse().matrix();
        for (int i = 0; i < M; ++i) {
          const Eigen::Map<const Eigen::Matrix3d> C(C_.data() + 9 * i);
          sc.segment<3>(3 * i) = (C.diagonal().cwiseSqrt().array() + 1.0).inverse().matrix();
        }
      } else {
        sa.setOnes();
        sc.setOnes();
      }
    }
    // A <- diag(sa) A diag(sa) on the band of its lower triangle (all that is read; the rest is
    // zero), in one pass.
    constexpr int w = band_width<D>();
    for (int c = 0; c < na; ++c) {
      const int n = std::min(na, c + w + 1) - c;
      A.col(c).segment(c, n) = (A.col(c).segment(c, n).array() * sa.segment(c, n).array() * sa[c]).matrix();
    }
    ga = ga.cwiseProduct(sa);
    gc = gc.cwiseProduct(sc);
    for (int i = 0; i < M; ++i) {
      Eigen::Map<Eigen::Matrix3d> C(C_.data() + 9 * i);
      const Eigen::Vector3d s = sc.segment<3>(3 * i);
      C = s.asDiagonal() * C * s.asDiagonal();
      Dc.segment<3>(3 * i) = C.diagonal().cwiseMax(options_.min_lm_diagonal).cwiseMin(options_.max_lm_diagonal);
      Eigen::Map<Eigen::Matrix3d> Bs(Bs_.data() + 9 * i);
      Bs = sa.template tail<3>().asDiagonal() * Bs * s.asDiagonal();
      for (int j = pb.point_begin[static_cast<std::size_t>(i)]; j < pb.point_begin[static_cast<std::size_t>(i) + 1]; ++j) {
        const int t = pb.obs[static_cast<std::size_t>(j)].frame;
        Eigen::Map<Eigen::Matrix<double, D, 3>> B(B_.data() + static_cast<std::size_t>(D * 3 * j));
        B = sa.template segment<D>(D * t).asDiagonal() * B * s.asDiagonal();
      }
    }
    Da = A.diagonal().cwiseMax(options_.min_lm_diagonal).cwiseMin(options_.max_lm_diagonal);
    return gmax;
  }

  // Solves the damped system for the scaled step (da_, dc_); damping 1 / mu (0: none). With
  // schur_dense (or `exact`) it leaves the Cholesky factor of the reduced system in S_. False
  // when the system is not positive definite.
  template <int D>
  bool solve_linear(double inv_mu, bool exact = false) {
    using MatD3 = Eigen::Matrix<double, D, 3>;
    const ObaProblem& pb = problem_;
    const int na = D * pb.num_frames + 3;
    const int sz = D * pb.num_frames;
    const int M = pb.num_points();
    const bool hinge = pb.inside_box;
    const bool pcg = !exact && iterative_;
    if (!exact && poses_first_) return solve_poses_first<D>(inv_mu);
    Eigen::Map<Eigen::MatrixXd> S(S_.data(), na, na);
    const Eigen::Map<const Eigen::MatrixXd> A(A_.data(), na, na);
    Eigen::Map<Eigen::VectorXd> rhs(rhs_.data(), na), da(da_.data(), na);
    const Eigen::Map<const Eigen::VectorXd> ga(ga_.data(), na), Da(Da_.data(), na);
    if (pcg) {
      // The preconditioner: the pose blocks of the reduced system within kBand frames of the
      // diagonal (in S_'s lower triangle, all of A's pose part), and its size block.
      const int T = pb.num_frames;
      for (int c = 0; c < sz; ++c) S.col(c).segment(c, std::min(band_width<D>() + 1, sz - c)).setZero();
      for (int t = 0; t < T; ++t) {
        for (int r = t; r <= std::min(T - 1, t + kBand); ++r) {
          S.template block<D, D>(D * r, D * t) = A.template block<D, D>(D * r, D * t);
        }
      }
      S.diagonal().head(sz) += inv_mu * Da.head(sz);
      Eigen::Map<Eigen::Matrix3d> Ps(pre_.data());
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
      Eigen::Matrix3d C = Eigen::Map<const Eigen::Matrix3d>(C_.data() + 9 * i);
      C.diagonal() += inv_mu * Eigen::Map<const Eigen::Vector3d>(Dc_.data() + 3 * i);
      const double det = C.determinant();
      if (!(det > 0) || !std::isfinite(det)) return false;
      const Eigen::Matrix3d Ci = C.inverse();
      Eigen::Map<Eigen::Matrix3d>(Ci_.data() + 9 * i) = Ci;
      const Eigen::Vector3d v = Ci * Eigen::Map<const Eigen::Vector3d>(gc_.data() + 3 * i);
      // S -= B C^-1 B^T over the pairs of this point's observations (lower triangle; the
      // observations are sorted by frame); for the preconditioner only the pairs at most kBand
      // frames apart. Each pair updates its own block, so the order of k does not change S. W_j
      // is a local (in registers, not reloaded after every store to S).
      const int max_gap = pcg ? kBand : pb.num_frames;
      for (int j = jb; j < je; ++j) {
        const int tj = pb.obs[static_cast<std::size_t>(j)].frame;
        const Eigen::Map<const MatD3> Bj(B_.data() + static_cast<std::size_t>(D * 3 * j));
        const MatD3 Wj = Bj * Ci;
        rhs.template segment<D>(D * tj).noalias() += Bj * v;
        for (int k = j; k >= jb && tj - pb.obs[static_cast<std::size_t>(k)].frame <= max_gap; --k) {
          const int tk = pb.obs[static_cast<std::size_t>(k)].frame;
          const Eigen::Map<const MatD3> Bk(B_.data() + static_cast<std::size_t>(D * 3 * k));
          S.template block<D, D>(D * tj, D * tk).noalias() -= Wj * Bk.transpose();
        }
      }
      if (hinge) {
        const Eigen::Map<const Eigen::Matrix3d> Bs(Bs_.data() + 9 * i);
        const Eigen::Matrix3d Ws = Bs * Ci;
        rhs.template segment<3>(sz).noalias() += Bs * v;
        if (pcg) {
          Eigen::Map<Eigen::Matrix3d>(pre_.data()).noalias() -= Ws * Bs.transpose();
        } else {
          for (int j = jb; j < je; ++j) {
            const int tj = pb.obs[static_cast<std::size_t>(j)].frame;
            const Eigen::Map<const MatD3> Bj(B_.data() + static_cast<std::size_t>(D * 3 * j));
            S.template block<3, D>(sz, D * tj).noalias() -= Ws * Bj.transpose();
          }
          S.template block<3, 3>(sz, sz).noalias() -= Ws * Bs.transpose();
        }
      }
    }
    cg_residual_dot_ = 0;
    cg_iterations_ = 0;
    if (pcg) {
      if (!conjugate_gradients<D>(inv_mu)) return false;
    } else {
      Eigen::LLT<Eigen::Ref<Eigen::MatrixXd>, Eigen::Lower> llt(S);
      if (llt.info() != Eigen::Success) return false;
      da = rhs;
      llt.solveInPlace(da);
    }
    if (!da.allFinite()) return false;
    // Back substitution: dc_i = C_i^-1 (-g_i - sum_j B_j^T da_t(j) - Bs_i^T da_size).
    for (int i = 0; i < M; ++i) {
      Eigen::Vector3d b = -Eigen::Map<const Eigen::Vector3d>(gc_.data() + 3 * i);
      for (int j = pb.point_begin[static_cast<std::size_t>(i)]; j < pb.point_begin[static_cast<std::size_t>(i) + 1]; ++j) {
        const int tj = pb.obs[static_cast<std::size_t>(j)].frame;
        const Eigen::Map<const MatD3> Bj(B_.data() + static_cast<std::size_t>(D * 3 * j));
        b.noalias() -= Bj.transpose() * da.template segment<D>(D * tj);
      }
      if (hinge) b.noalias() -= Eigen::Map<const Eigen::Matrix3d>(Bs_.data() + 9 * i).transpose() * da.template tail<3>();
      Eigen::Map<Eigen::Vector3d>(dc_.data() + 3 * i) = Eigen::Map<const Eigen::Matrix3d>(Ci_.data() + 9 * i) * b;
    }
    return true;
  }

  // Multiply-adds of one LM step, estimated from the problem's sizes (docs/oba.md, "Eliminating
  // the poses first"). keypoints: the exact step with the keypoints eliminated (a D x 3 by 3 x D
  // product per pair of a keypoint's observations, the dense Cholesky of the D T + 3 reduced
  // unknowns); poses: the exact step with the poses eliminated (band Cholesky, the forward
  // substitution of the 3 m keypoint columns, their 3 m x 3 m product and its Cholesky); pcg:
  // schur_pcg's step, 8 reduced products (6 D per observation, and the band) plus the band
  // preconditioner's pairs and Cholesky, times 4: its inexact steps need more LM iterations than
  // the exact ones, several CG steps each, and its scattered products run slower per multiply-add
  // than the dense kernels.
  struct StepCosts {
    double keypoints{0}, poses{0}, pcg{0};
  };
  template <int D>
  StepCosts step_costs() const {
    const ObaProblem& pb = problem_;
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

  // An exact step with the poses eliminated first. K = A + D_a / mu is block-banded (a prior
  // ties frames at most two apart, the size only itself), so with K = L L^T (band Cholesky),
  // X = L^-1 B (B: the pose-keypoint blocks, and the size-keypoint ones of the hinge) and
  // y = -L^-1 g_a, the keypoints solve (C + D_c / mu - X^T X) dc = -g_c - X^T y, and then
  // da = L^-T (y - X dc). The same step as solve_linear's keypoints-first one; cheaper when few
  // keypoints are seen in many frames (step_costs).
  template <int D>
  bool solve_poses_first(double inv_mu) {
    using MatD3 = Eigen::Matrix<double, D, 3>;
    using RowMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
    const ObaProblem& pb = problem_;
    const int na = D * pb.num_frames + 3;
    const int sz = D * pb.num_frames;
    const int M = pb.num_points();
    const int nc = 3 * M;
    const int w = band_width<D>();
    Eigen::Map<Eigen::MatrixXd> L(S_.data(), na, na);
    const Eigen::Map<const Eigen::MatrixXd> A(A_.data(), na, na);
    const Eigen::Map<const Eigen::VectorXd> ga(ga_.data(), na), Da(Da_.data(), na), gc(gc_.data(), nc),
        Dc(Dc_.data(), nc);
    Eigen::Map<Eigen::VectorXd> y(rhs_.data(), na), da(da_.data(), na), dc(dc_.data(), nc);
    for (int c = 0; c < na; ++c) {
      const int e = std::min(na, c + w + 1);
      L.col(c).segment(c, e - c) = A.col(c).segment(c, e - c);
    }
    L.diagonal() += inv_mu * Da;
    if (!band_cholesky(L, na, w)) return false;
    Eigen::Map<RowMat> X(X_.data(), na, nc);
    X.setZero();
    for (int i = 0; i < M; ++i) {
      for (int j = pb.point_begin[static_cast<std::size_t>(i)]; j < pb.point_begin[static_cast<std::size_t>(i) + 1]; ++j) {
        const int t = pb.obs[static_cast<std::size_t>(j)].frame;
        X.template block<D, 3>(D * t, 3 * i) = Eigen::Map<const MatD3>(B_.data() + static_cast<std::size_t>(D * 3 * j));
      }
      if (pb.inside_box) X.template block<3, 3>(sz, 3 * i) = Eigen::Map<const Eigen::Matrix3d>(Bs_.data() + 9 * i);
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
    Eigen::Map<Eigen::MatrixXd> SP(SP_.data(), nc, nc);
    for (int i = 0; i < M; ++i) {
      SP.block(3 * i, 3 * i, nc - 3 * i, 3).setZero();
      auto Ci = SP.template block<3, 3>(3 * i, 3 * i);
      Ci = Eigen::Map<const Eigen::Matrix3d>(C_.data() + 9 * i);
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

  // schur_pcg's preconditioner keeps the reduced system's pose blocks up to kBand frames apart:
  // all of A's (its priors tie frames at most two apart) and the points' pairs of near frames.
  static constexpr int kBand = 2;
  template <int D>
  static constexpr int band_width() { return D * (kBand + 1) - 1; }

  // q = S p for the damped reduced system S = A + D_a / mu - sum_i B_i C_i^-1 B_i^T, never formed
  // (C_i^-1 damped, in Ci_). A is block-banded: a residual ties frames at most two apart (the
  // velocity and yaw-rate priors over t - 1, t, t + 1), and the size only to itself.
  template <int D>
  void reduced_product(double inv_mu, const double* p_data, double* q_data) {
    using MatD3 = Eigen::Matrix<double, D, 3>;
    const ObaProblem& pb = problem_;
    const int T = pb.num_frames;
    const int na = D * T + 3;
    const int sz = D * T;
    const int M = pb.num_points();
    const Eigen::Map<const Eigen::MatrixXd> A(A_.data(), na, na);
    const Eigen::Map<const Eigen::VectorXd> Da(Da_.data(), na), p(p_data, na);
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
        const Eigen::Map<const MatD3> Bj(B_.data() + static_cast<std::size_t>(D * 3 * j));
        u.noalias() += Bj.transpose() * p.template segment<D>(D * pb.obs[static_cast<std::size_t>(j)].frame);
      }
      const Eigen::Map<const Eigen::Matrix3d> Bs(Bs_.data() + 9 * i);
      if (pb.inside_box) u.noalias() += Bs.transpose() * p.template tail<3>();
      const Eigen::Vector3d w = Eigen::Map<const Eigen::Matrix3d>(Ci_.data() + 9 * i) * u;
      for (int j = jb; j < je; ++j) {
        const Eigen::Map<const MatD3> Bj(B_.data() + static_cast<std::size_t>(D * 3 * j));
        q.template segment<D>(D * pb.obs[static_cast<std::size_t>(j)].frame).noalias() -= Bj * w;
      }
      if (pb.inside_box) q.template tail<3>().noalias() -= Bs * w;
    }
  }

  // Preconditioned conjugate gradients on S da = rhs from da = 0 (schur_pcg). Stops on Nash and
  // Sofer's test of the quadratic model Q(x) = 1/2 x^T S x - rhs^T x, which CG lowers at every
  // iteration: i (Q_i - Q_{i-1}) / Q_i < linear_tolerance (Ceres's ConjugateGradientsSolver).
  // Leaves da . (rhs - S da) in cg_residual_dot_ for the model decrease of the inexact step.
  template <int D>
  bool conjugate_gradients(double inv_mu) {
    const int T = problem_.num_frames;
    const int na = D * T + 3;
    const int n = D * T;
    using MatDD = Eigen::Matrix<double, D, D>;
    Eigen::Map<Eigen::MatrixXd> L(S_.data(), na, na);
    // The band of a positive definite S need not be positive definite (a point seen in frames t,
    // t + 2 and t + 4 loses its (t, t + 4) block). Then its diagonal blocks alone (block Jacobi),
    // principal submatrices of S and so positive definite, precondition this solve instead.
    for (int t = 0; t < T; ++t) Eigen::Map<MatDD>(diag_blocks_.data() + D * D * t) = L.template block<D, D>(D * t, D * t);
    int w = band_width<D>();
    if (!band_cholesky(L, n, w)) {
      for (int t = 0; t < T; ++t) {
        L.template block<D, D>(D * t, D * t) = Eigen::Map<const MatDD>(diag_blocks_.data() + D * D * t);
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
    Eigen::Map<Eigen::Matrix3d> Ps(pre_.data());
    Eigen::LLT<Eigen::Matrix3d> llt_s(Ps);
    if (llt_s.info() != Eigen::Success) return false;
    Ps = llt_s.solve(Eigen::Matrix3d::Identity());
    Eigen::Map<Eigen::VectorXd> x(da_.data(), na), r(cg_r_.data(), na), z(cg_z_.data(), na), p(cg_p_.data(), na),
        q(cg_q_.data(), na);
    const Eigen::Map<const Eigen::VectorXd> b(rhs_.data(), na);
    auto precondition = [&] {
      z = r;
      band_forward_substitute(L, n, w, z);
      band_back_substitute(L, n, w, z);
      z.template tail<3>() = Ps * r.template tail<3>();
    };
    x.setZero();
    r = b;
    if (b.squaredNorm() == 0) return true;
    precondition();
    p = z;
    double rz = r.dot(z);
    double Q0 = 0;
    for (int i = 1; i <= options_.max_linear_iterations; ++i) {
      reduced_product<D>(inv_mu, cg_p_.data(), cg_q_.data());
      const double pq = p.dot(q);
      if (!(pq > 0) || !std::isfinite(pq)) {
        if (i == 1) return false;
        break;  // S is positive definite in exact arithmetic; keep the iterate reached
      }
      const double alpha = rz / pq;
      x.noalias() += alpha * p;
      r.noalias() -= alpha * q;
      cg_iterations_ = i;
      const double Q1 = -0.5 * x.dot(b + r);
      if (i * (Q1 - Q0) / Q1 < options_.linear_tolerance) break;
      Q0 = Q1;
      precondition();
      const double rz_new = r.dot(z);
      p = z + (rz_new / rz) * p;
      rz = rz_new;
    }
    cg_residual_dot_ = x.dot(r);
    return true;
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

  // x_out = x (+) d for the unscaled step d = (da, dc).
  template <int D>
  void plus(const Params& x, Params& out) {
    const int T = problem_.num_frames;
    const int M = problem_.num_points();
    out.size = x.size + Eigen::Map<const Eigen::Vector3d>(step_a_.data() + D * T);
    for (int t = 0; t < T; ++t) {
      const auto ut = static_cast<std::size_t>(t);
      if constexpr (D == 4) {
        out.yaw[ut] = x.yaw[ut] + Eigen::Map<const Eigen::Vector4d>(step_a_.data() + 4 * t);
      } else {
        out.se3[ut] = x.se3[ut] * SE3<double>::exp(Eigen::Map<const Eigen::Matrix<double, 6, 1>>(step_a_.data() + 6 * t));
      }
    }
    for (int i = 0; i < M; ++i) {
      out.P[static_cast<std::size_t>(i)] = x.P[static_cast<std::size_t>(i)] + Eigen::Map<const Eigen::Vector3d>(step_c_.data() + 3 * i);
    }
  }

  double state_norm(const Params& x, int D) const {
    double s = x.size.squaredNorm();
    for (int t = 0; t < problem_.num_frames; ++t) {
      const auto ut = static_cast<std::size_t>(t);
      s += D == 4 ? x.yaw[ut].squaredNorm()
                  : x.se3[ut].translation().squaredNorm() + 1.0;  // a unit quaternion as Ceres stores it
    }
    for (const auto& P : x.P) s += P.squaredNorm();
    return std::sqrt(s);
  }

  solver::Summary run() { return options_.pose_model == PoseModel::yaw_only ? run_lm<4>() : run_lm<6>(); }

  template <int D>
  solver::Summary run_lm() {
    using Clock = std::chrono::steady_clock;
    const auto t_start = Clock::now();
    solver::Summary s;
    const int T = problem_.num_frames;
    const int M = problem_.num_points();
    const int na = D * T + 3;
    // Exact steps eliminate the poses first when that is cheaper (or asked for); with automatic
    // elimination that exact step also replaces schur_pcg's when it costs less.
    iterative_ = options_.linear_solver == solver::LinearSolverType::schur_pcg && na >= options_.iterative_min_size;
    poses_first_ = options_.elimination == Elimination::poses;
    if (options_.elimination == Elimination::automatic) {
      const StepCosts c = step_costs<D>();
      poses_first_ = c.poses < c.keypoints;
      if (poses_first_ && c.poses < c.pcg) iterative_ = false;
    }
    poses_first_ = poses_first_ && !iterative_;  // CG steps never take the exact order
    s.linear_solver = iterative_ ? solver::LinearSolverType::schur_pcg : solver::LinearSolverType::schur_dense;
    s.num_parameter_blocks = T + 1 + M;
    s.num_parameters = na + 3 * M;
    s.num_eliminated_blocks = M;
    size_buffers<D>();
    if (poses_first_) {
      X_.resize(static_cast<std::size_t>(na) * static_cast<std::size_t>(3 * M));
      SP_.resize(static_cast<std::size_t>(9) * static_cast<std::size_t>(M) * static_cast<std::size_t>(M));
    }
    step_a_.resize(static_cast<std::size_t>(na));
    step_c_.resize(static_cast<std::size_t>(3 * M));
    auto finish = [&](solver::Status status, const char* message) {
      s.status = status;
      s.message = message;
      s.total_time_s = std::chrono::duration<double>(Clock::now() - t_start).count();
      return s;
    };
    double cost = 0;
    ++s.jacobian_evaluations;
    if (!eval<D, true>(x_, cost)) {
      s.initial_cost = cost;
      return finish(solver::Status::numerical_failure, "a point is behind the camera or the cost is not finite at the start");
    }
    s.initial_cost = cost;
    s.final_cost = cost;
    s.num_residuals = 2 * problem_.num_observations() + (D == 4 ? 7 : 9) * T +
                      (problem_.velocity_prior ? 3 * (T - 2) : 0) + (problem_.yaw_rate_prior ? T - 2 : 0) +
                      (problem_.inside_box ? 3 * M : 0) +
                      (problem_.w_point > 0 ? 3 * M : 0);
    double gradient_norm = scale_system<D>(true);
    const Eigen::Map<const Eigen::VectorXd> sa(sa_.data(), na), sc(sc_.data(), 3 * M);
    const Eigen::Map<const Eigen::VectorXd> ga(ga_.data(), na), gc(gc_.data(), 3 * M);
    const Eigen::Map<const Eigen::VectorXd> Da(Da_.data(), na), Dc(Dc_.data(), 3 * M);
    const Eigen::Map<const Eigen::VectorXd> da(da_.data(), na), dc(dc_.data(), 3 * M);
    Eigen::Map<Eigen::VectorXd> step_a(step_a_.data(), na), step_c(step_c_.data(), 3 * M);

    solver::TrustRegion region(solver::trust_region_settings(options_));
    solver::Status status = solver::Status::max_iterations;
    const char* message = "maximum number of iterations reached";
    if (gradient_norm <= options_.gradient_tolerance) {
      status = solver::Status::converged_gradient;
      message = "gradient tolerance reached at the starting point";
    }
    while (status == solver::Status::max_iterations && s.iterations < options_.max_iterations) {
      ++s.iterations;
      solver::IterationSummary it;
      it.iteration = s.iterations;
      const auto t_lin = Clock::now();
      bool valid = solve_linear<D>(1.0 / region.radius());
      s.linear_solver_time_s += std::chrono::duration<double>(Clock::now() - t_lin).count();
      it.linear_iterations = cg_iterations_;
      s.linear_iterations += cg_iterations_;
      double model_change = 0;
      double new_cost = 0;
      if (valid) {
        step_a = da.cwiseProduct(sa);
        step_c = dc.cwiseProduct(sc);
        it.step_norm = std::sqrt(step_a.squaredNorm() + step_c.squaredNorm());
        if (solver::parameter_converged(it.step_norm, state_norm(x_, D), options_.parameter_tolerance)) {
          status = solver::Status::converged_parameter;
          message = "parameter tolerance reached";
          break;
        }
        // L(0) - L(d) = -g.d - 1/2 d^T H d, with (H + D / mu) d = -g: 1/2 (-g.d + d^T D d / mu).
        // An inexact reduced solve (schur_pcg, residual r = rhs - S da; dc exact given da) adds
        // 1/2 da.r.
        const double gd = ga.dot(da) + gc.dot(dc);
        const double dDd = (da.cwiseAbs2().dot(Da) + dc.cwiseAbs2().dot(Dc)) / region.radius();
        model_change = 0.5 * (-gd + dDd + cg_residual_dot_);
        valid = model_change > 0 && std::isfinite(model_change);
      }
      bool evaluated = false;
      if (valid) {
        plus<D>(x_, xt_);
        ++s.residual_evaluations;
        evaluated = eval<D, false>(xt_, new_cost, nullptr, obs_cache_.data());
      }
      if (valid && !evaluated) {
        region.evaluated();
        ++s.unsuccessful_steps;
        region.rejected();
      } else if (!valid) {
        ++s.unsuccessful_steps;
        if (region.invalid()) {
          status = solver::Status::numerical_failure;
          message = "too many consecutive invalid steps";
        }
      } else {
        region.evaluated();
        it.cost_change = cost - new_cost;
        it.model_cost_change = model_change;
        it.relative_decrease = it.cost_change / model_change;
        if (region.accepts(it.relative_decrease)) {
          it.step_accepted = true;
          ++s.successful_steps;
          const double old_cost = cost;
          std::swap(x_, xt_);
          cost = new_cost;
          if (solver::function_converged(it.cost_change, old_cost, options_.function_tolerance)) {
            status = solver::Status::converged_function;
            message = "function tolerance reached";
          } else {
            double c2 = 0;
            ++s.jacobian_evaluations;
            const auto t_eval = Clock::now();
            eval<D, true>(x_, c2, nullptr, obs_cache_.data());  // x_ is the trial point just evaluated
            s.evaluation_time_s += std::chrono::duration<double>(Clock::now() - t_eval).count();
            gradient_norm = scale_system<D>(false);
            region.accepted(it.relative_decrease);
            if (gradient_norm <= options_.gradient_tolerance) {
              status = solver::Status::converged_gradient;
              message = "gradient tolerance reached";
            }
          }
        } else {
          ++s.unsuccessful_steps;
          region.rejected();
        }
      }
      if (status == solver::Status::max_iterations && region.too_small()) {
        status = solver::Status::trust_region_too_small;
        message = "trust region radius below min_trust_region_radius";
      }
      it.cost = cost;
      it.gradient_max_norm = gradient_norm;
      it.trust_region_radius = region.radius();
      if (options_.callback && !options_.callback(it)) {
        status = solver::Status::user_abort;
        message = "stopped by the iteration callback";
      }
    }
    s.final_cost = cost;
    return finish(status, message);
  }

  // Marginal pose covariances from the inverse of the undamped, unscaled reduced system.
  void covariance(ObaResult& result) {
    if (options_.pose_model == PoseModel::yaw_only) {
      covariance_impl<4>(result);
    } else {
      covariance_impl<6>(result);
    }
  }

  template <int D>
  void covariance_impl(ObaResult& result) {
    const int T = problem_.num_frames;
    const int na = D * T + 3;
    double c = 0;
    if (!eval<D, true>(x_, c)) return;
    std::fill(sa_.begin(), sa_.end(), 1.0);
    std::fill(sc_.begin(), sc_.end(), 1.0);
    scale_system<D>(false);
    if (!solve_linear<D>(0.0, true)) {
      result.summary.message += "; covariance not available (singular reduced system)";
      return;
    }
    Eigen::Map<Eigen::MatrixXd> L(S_.data(), na, na);
    Eigen::MatrixXd inv = Eigen::MatrixXd::Identity(na, na);
    L.template triangularView<Eigen::Lower>().solveInPlace(inv);
    L.template triangularView<Eigen::Lower>().transpose().solveInPlace(inv);
    for (int t = 0; t < T; ++t) {
      if constexpr (D == 4) {
        result.pose_covariance.push_back(inv.block<4, 4>(4 * t, 4 * t));
      } else {
        result.pose_covariance_se3.push_back(inv.block<6, 6>(6 * t, 6 * t));
      }
    }
  }

  void fill_result(std::span<const FrameInput> frames, ObaResult& result) const {
    const ObaProblem& pb = problem_;
    const auto T = frames.size();
    result.boxes.clear();
    result.T_cam_obj.clear();
    result.keypoints_obj = pb.keypoints0;
    result.size = pb.size0;
    if (!result.refined) {
      for (std::size_t t = 0; t < T; ++t) {
        result.boxes.push_back(frames[t].detection);
        result.T_cam_obj.push_back(pb.T_cam_obj0[t]);
      }
    } else {
      result.size = x_.size;
      for (std::size_t t = 0; t < T; ++t) {
        SE3<double> X;
        if (options_.pose_model == PoseModel::yaw_only) {
          X = SE3<double>(SO3<double>::rot_y(x_.yaw[t][3]), x_.yaw[t].head<3>());
        } else {
          X = x_.se3[t];
        }
        result.T_cam_obj.push_back(X);
        Box3D<double> b;
        b.center = X.translation();
        b.l = x_.size[0];
        b.w = x_.size[1];
        b.h = x_.size[2];
        b.yaw = wrap_angle(YawPose<double>::from_se3(X).yaw);
        result.boxes.push_back(b);
      }
      for (int i = 0; i < pb.num_points(); ++i) {
        result.keypoints_obj[static_cast<std::size_t>(pb.point_id[static_cast<std::size_t>(i)])] = x_.P[static_cast<std::size_t>(i)];
      }
    }
    result.boxes_world.clear();
    if (!pb.T_world_cam.empty()) {
      for (std::size_t t = 0; t < T; ++t) {
        const SE3<double> X = pb.T_world_cam[t] * SE3<double>(SO3<double>::rot_y(result.boxes[t].yaw), result.boxes[t].center);
        Box3D<double> b = result.boxes[t];
        b.center = X.translation();
        b.yaw = wrap_angle(YawPose<double>::from_se3(X).yaw);
        result.boxes_world.push_back(b);
      }
    }
  }

  ObaOptions options_;
  ObaProblem problem_;
  Params x_, xt_;
  std::vector<Eigen::Matrix3d> R_, dR_;
  std::vector<Eigen::Vector3d> t_;
  std::vector<double> A_, S_, ga_, rhs_, sa_, Da_, da_, C_, Ci_, gc_, sc_, Dc_, dc_, Bs_, B_, obs_cache_, step_a_,
      step_c_, pre_, diag_blocks_, cg_r_, cg_z_, cg_p_, cg_q_, X_, SP_;
  bool poses_first_{false};  ///< this solve's steps are exact ones with the poses eliminated first
  bool iterative_{false};    ///< this solve's steps are schur_pcg's
  int preconditioner_fallbacks_{0};  ///< schur_pcg solves of this tracklet preconditioned by block Jacobi
  double cg_residual_dot_{0};  ///< da . (rhs - S da) after the last schur_pcg solve, 0 after an exact one
  int cg_iterations_{0};
};

}  // namespace badet::oba
