// The residuals of OBA (paper Eq. 7 and badet's priors; the list is in oba/solver.hpp) and their
// Gauss-Newton normal equations, assembled directly from analytic fixed-size Jacobians (2 x 4 or
// 2 x 6 pose blocks, 2 x 3 keypoint blocks). The unknowns split into the frame block a (the D
// pose unknowns of each of the T frames, then the 3 of the size: D T + 3) and the keypoints c (3
// each):
//   [ A    B ] [da]     [g_a]      A: block-banded (a residual ties frames at most kBand apart,
//   [ B^T  C ] [dc] = - [g_c]         the size only itself); C: 3 x 3 per keypoint; B: a D x 3
//                                     block per observation, and 3 x 3 size-keypoint blocks for
//                                     the inside-box hinge.
// Everything is unscaled until scale() applies the Jacobi scaling and sets the LM diagonal.
// Buffers are sized once per tracklet size (no allocation once capacity suffices).
#pragma once

#include <algorithm>
#include <cmath>
#include <vector>

#include <Eigen/Core>

#include "badet/common/feature_grid.hpp"
#include "badet/geometry/camera.hpp"
#include "badet/geometry/se3.hpp"
#include "badet/geometry/so3.hpp"
#include "badet/oba/problem.hpp"
#include "badet/solver/loss.hpp"
#include "badet/solver/options.hpp"

namespace badet::oba::detail {

/// The solver's parameters: yaw-only poses as (x, y, z, yaw), SE3 poses as group elements; the
/// shared size; the keypoints in the object frame.
struct Parameters {
  std::vector<Eigen::Vector4d> yaw;
  std::vector<SE3<double>> se3;
  Eigen::Vector3d size{Eigen::Vector3d::Ones()};
  std::vector<Eigen::Vector3d> P;
};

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
  if (!in_front_of_camera(p_cam, min_depth)) return false;
  const double inv_z = 1.0 / p_cam.z();
  const double xn = p_cam.x() * inv_z, yn = p_cam.y() * inv_z;
  r << w * (px.x() - cam.fx * xn - cam.cx), w * (px.y() - cam.fy * yn - cam.cy);
  if (J_r_pc != nullptr) {
    const double a = -w * cam.fx * inv_z, b = -w * cam.fy * inv_z;
    *J_r_pc << a, 0, -a * xn, 0, b, -b * yn;
  }
  return true;
}

/// Frames at most kBand apart share a residual (the velocity and yaw-rate priors over t - 1, t,
/// t + 1); schur_pcg's preconditioner keeps the reduced system's blocks as far apart.
inline constexpr int kBand = 2;

/// The half bandwidth, in unknowns, of A's frame part.
template <int D>
constexpr int band_width() {
  return D * (kBand + 1) - 1;
}

/// Whether a Jacobian evaluation reads the observations' camera-frame points and loss values
/// that the last cost-only evaluation cached (the solver's accepted trial point: the values are
/// the same) or computes them (and whether a cost-only one writes them).
enum class ProjectionCache { unused, use };

/// The normal equations of one tracklet at one point; see the file comment. Matrices are
/// column-major in flat buffers.
struct NormalEquations {
  std::vector<double> frame_hessian;        ///< A, (D T + 3)^2; only its band is ever non-zero
  std::vector<double> frame_gradient;       ///< g_a
  std::vector<double> frame_scale;          ///< Jacobi scaling of the frame unknowns
  std::vector<double> frame_diagonal;       ///< the LM diagonal of the frame unknowns (scaled)
  std::vector<double> keypoint_hessians;    ///< C, 3 x 3 per keypoint
  std::vector<double> keypoint_gradients;   ///< g_c, 3 per keypoint
  std::vector<double> keypoint_scale;       ///< Jacobi scaling of the keypoints
  std::vector<double> keypoint_diagonal;    ///< the LM diagonal of the keypoints (scaled)
  std::vector<double> pose_keypoint_blocks; ///< B, D x 3 per observation (observation order)
  std::vector<double> size_keypoint_blocks; ///< B's size rows, 3 x 3 per keypoint (inside-box hinge)
  std::vector<double> projection_cache;     ///< per observation: camera-frame point, rho(s), rho', rho''
  std::vector<double> feature_residual;     ///< featuremetric: the whitened residual of one observation (C)
  std::vector<QuadProducts> feature_products;  ///< featuremetric: per observation, its current quad's products
  std::vector<double> feature_distances;    ///< featuremetric calibration: |f_i - F_t|^2 per observation
  std::vector<float> feature_differences;   ///< featuremetric: one quad's cells less the reference (4 C)

  /// Sizes every buffer for `pb` (no allocation once capacity suffices); A is zeroed (off its
  /// band it stays zero).
  template <int D>
  void resize(const ObaProblem& pb) {
    const auto T = static_cast<std::size_t>(pb.num_frames);
    const auto M = static_cast<std::size_t>(pb.num_points());
    const auto N = static_cast<std::size_t>(pb.num_observations());
    const std::size_t na = D * T + 3;
    frame_hessian.assign(na * na, 0.0);
    frame_gradient.resize(na);
    frame_scale.resize(na);
    frame_diagonal.resize(na);
    keypoint_hessians.resize(9 * M);
    keypoint_gradients.resize(3 * M);
    keypoint_scale.resize(3 * M);
    keypoint_diagonal.resize(3 * M);
    size_keypoint_blocks.resize(9 * M);
    pose_keypoint_blocks.resize(D * 3 * N);
    projection_cache.resize(6 * N);
    feature_residual.resize(static_cast<std::size_t>(pb.channels));
    feature_differences.resize(4 * static_cast<std::size_t>(pb.channels));
    feature_products.resize(N);
    feature_distances.resize(N);
  }

  /// Sets up the featuremetric residuals of `pb` at x (ObaOptions::featuremetric's formulas:
  /// w_f from the pixel information of the reprojection term, the loss scale from the median
  /// residual) and switches `pb` to them. False, leaving `pb` on reprojection, when the frames
  /// have no features, a point is behind the camera, or the features are flat or already agree
  /// everywhere (nothing to refine).
  template <int D>
  bool calibrate_featuremetric(ObaProblem& pb, const Parameters& x, const FeaturemetricOptions& options) {
    pb.featuremetric = false;
    if (pb.feature_grids.empty() || pb.num_observations() == 0) return false;
    const auto N = static_cast<std::size_t>(pb.num_observations());
    feature_residual.resize(static_cast<std::size_t>(pb.channels));
    feature_differences.resize(4 * static_cast<std::size_t>(pb.channels));
    // Products of an earlier problem's features may sit at the same addresses: none is kept.
    feature_products.assign(N, QuadProducts{});
    feature_distances.resize(N);
    cache_poses<D>(pb, x);
    double information = 0, gradient_norm2 = 0;
    for (int i = 0; i < pb.num_points(); ++i) {
      for (int j = pb.point_begin[static_cast<std::size_t>(i)]; j < pb.point_begin[static_cast<std::size_t>(i) + 1]; ++j) {
        const auto& o = pb.obs[static_cast<std::size_t>(j)];
        Eigen::Vector3d p_cam;
        BilinearWeights bw;
        if (!feature_sample<D>(pb, i, j, x.P[static_cast<std::size_t>(i)], p_cam, bw)) return false;
        const QuadProducts::Distance d = feature_products[static_cast<std::size_t>(j)].distance(bw);
        gradient_norm2 += d.G_uu + d.G_vv;
        information += 2 * o.w * o.w;
        feature_distances[static_cast<std::size_t>(j)] = d.s;
      }
    }
    if (!(gradient_norm2 > 0) || !std::isfinite(gradient_norm2)) return false;
    const auto mid = feature_distances.begin() + static_cast<std::ptrdiff_t>(N / 2);
    std::nth_element(feature_distances.begin(), mid, feature_distances.end());
    pb.w_feature = std::sqrt(information / gradient_norm2);
    const double scale = options.loss_scale * pb.w_feature * std::sqrt(*mid);
    if (!(scale > 0) || !std::isfinite(scale)) return false;
    pb.feature_loss = solver::Loss{options.loss, scale};
    pb.featuremetric = true;
    return true;
  }

  /// The cost 1/2 sum rho(|r|^2) at x and, with Jac, the unscaled normal equations. `residuals`
  /// collects the residuals unweighted by the loss. False when a point is behind the camera or the
  /// cost is not finite.
  template <int D, bool Jac>
  bool evaluate(const ObaProblem& pb, const Parameters& x, double& cost, std::vector<double>* residuals = nullptr,
                ProjectionCache cache_use = ProjectionCache::unused) {
    using MatD3 = Eigen::Matrix<double, D, 3>;
    using Mat2D = Eigen::Matrix<double, 2, D>;
    using Mat3D = Eigen::Matrix<double, 3, D>;
    const int T = pb.num_frames;
    const int M = pb.num_points();
    const int na = D * T + 3;
    const int sz = D * T;  // column of the size block
    cache_poses<D>(pb, x);
    cost = 0;
    Eigen::Map<Eigen::MatrixXd> A(frame_hessian.data(), na, na);
    Eigen::Map<Eigen::VectorXd> ga(frame_gradient.data(), na);
    if constexpr (Jac) {
      // resize() zeroed all of A, so only the band is cleared here.
      constexpr int w = band_width<D>();
      for (int c = 0; c < na; ++c) {
        const int b = std::max(0, c - w);
        A.col(c).segment(b, std::min(na, c + w + 1) - b).setZero();
      }
      ga.setZero();
      std::fill(keypoint_hessians.begin(), keypoint_hessians.end(), 0.0);
      std::fill(keypoint_gradients.begin(), keypoint_gradients.end(), 0.0);
      std::fill(size_keypoint_blocks.begin(), size_keypoint_blocks.end(), 0.0);
    }
    if (x.size.minCoeff() <= 0 || !x.size.allFinite()) return false;
    const bool robust = pb.loss.kind != solver::LossKind::trivial;
    if (pb.featuremetric) feature_residual.resize(static_cast<std::size_t>(pb.channels));
    // Reprojection (paper Eq. 7), or featuremetric (paper Eq. 9).
    for (int i = 0; i < M; ++i) {
      const Eigen::Vector3d& P = x.P[static_cast<std::size_t>(i)];
      Eigen::Map<Eigen::Matrix3d> C(keypoint_hessians.data() + 9 * i);
      Eigen::Map<Eigen::Vector3d> gc(keypoint_gradients.data() + 3 * i);
      for (int j = pb.point_begin[static_cast<std::size_t>(i)]; j < pb.point_begin[static_cast<std::size_t>(i) + 1]; ++j) {
        const auto& o = pb.obs[static_cast<std::size_t>(j)];
        const auto t = static_cast<std::size_t>(o.frame);
        if (pb.featuremetric) {
          if (!featuremetric_term<D, Jac>(pb, i, j, P, cost, residuals, A, ga, C, gc)) return false;
          continue;
        }
        double* cache =
            cache_use == ProjectionCache::use ? projection_cache.data() + 6 * static_cast<std::size_t>(j) : nullptr;
        const bool cached = Jac && cache != nullptr;
        const Eigen::Vector3d p_cam =
            cached ? Eigen::Vector3d(cache[0], cache[1], cache[2]) : Eigen::Vector3d(R_cam_obj_[t] * P + t_cam_obj_[t]);
        Eigen::Vector2d r;
        Eigen::Matrix<double, 2, 3> J_r_pc;
        if (!reprojection(pb.camera, p_cam, o.px, o.w, pb.min_depth, r, Jac ? &J_r_pc : nullptr)) return false;
        if (residuals != nullptr) residuals->insert(residuals->end(), {r[0], r[1]});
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
          Mat2D J_r_pose;
          Eigen::Matrix<double, 2, 3> J_r_P;
          chain_to_pose_and_point<D>(J_r_pc, t, P, J_r_pose, J_r_P);
          if (robust) {
            const solver::Corrector corr(s, rho);
            const Eigen::Matrix2d Mc =
                corr.sqrt_rho1 * (Eigen::Matrix2d::Identity() - corr.alpha_sq_norm * r * r.transpose());
            J_r_pose = (Mc * J_r_pose).eval();
            J_r_P = (Mc * J_r_P).eval();
            r *= corr.residual_scale;
          }
          A.template block<D, D>(D * o.frame, D * o.frame).noalias() += J_r_pose.transpose() * J_r_pose;
          ga.template segment<D>(D * o.frame).noalias() += J_r_pose.transpose() * r;
          Eigen::Map<MatD3>(pose_keypoint_blocks.data() + static_cast<std::size_t>(D * 3 * j)).noalias() =
              J_r_pose.transpose() * J_r_P;
          C.noalias() += J_r_P.transpose() * J_r_P;
          gc.noalias() += J_r_P.transpose() * r;
        }
      }
    }
    // First-stage pose and size priors.
    for (int t = 0; t < T; ++t) {
      const auto& p = pb.priors[static_cast<std::size_t>(t)];
      const auto ut = static_cast<std::size_t>(t);
      Eigen::Matrix<double, 6, 1> r;
      r.head<3>() = p.center_residual<double>(t_cam_obj_[ut]);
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
        rot_y(p.yaw, R_det);
        const SO3<double> dR = SO3<double>::from_matrix(R_det.transpose() * R_cam_obj_[ut]);
        const Eigen::Vector3d phi = dR.log();
        const Eigen::Vector3d w_rot(pb.w_tilt, p.w_yaw, pb.w_tilt);
        r.tail<3>() = w_rot.cwiseProduct(phi);
        if constexpr (Jac) {
          J.template block<3, 3>(0, 0) = p.w_center.asDiagonal() * R_cam_obj_[ut];
          J.template block<3, 3>(3, 3) = w_rot.asDiagonal() * SO3<double>::right_jacobian_inverse(phi);
        }
      }
      const Eigen::Vector3d rs = p.size_residual<double>(x.size);
      if (residuals != nullptr) {
        for (int k = 0; k < rows; ++k) residuals->push_back(r[k]);
      }
      cost += 0.5 * (r.head(rows).squaredNorm() + rs.squaredNorm());
      if constexpr (Jac) {
        A.template block<D, D>(D * t, D * t).noalias() += J.topRows(rows).transpose() * J.topRows(rows);
        ga.template segment<D>(D * t).noalias() += J.topRows(rows).transpose() * r.head(rows);
        A.template block<3, 3>(sz, sz).diagonal() += p.w_size.cwiseAbs2();
        ga.template segment<3>(sz) += p.w_size.cwiseProduct(rs);
      }
    }
    if (residuals != nullptr) {
      for (int t = 0; t < T; ++t) {
        const auto& p = pb.priors[static_cast<std::size_t>(t)];
        const Eigen::Vector3d rs = p.size_residual<double>(x.size);
        residuals->insert(residuals->end(), {rs[0], rs[1], rs[2]});
      }
    }
    // Constant velocity of the world-frame centre.
    if (pb.velocity_prior) {
      for (std::size_t j = 0; j < pb.velocity_coeffs.size(); ++j) {
        const int f = pb.velocity_first[j];
        Eigen::Vector3d r = Eigen::Vector3d::Zero();
        Mat3D J[3];
        for (int k = 0; k < 3; ++k) {
          const auto u = static_cast<std::size_t>(f + k);
          const double c = pb.velocity_coeffs[j][k];
          const Eigen::Matrix3d R_wc = pb.T_world_cam[u].rotation_matrix();
          r += c * pb.w_velocity * (pb.T_world_cam[u] * t_cam_obj_[u]);
          if constexpr (Jac) {
            J[k].setZero();
            J[k].template leftCols<3>() = c * pb.w_velocity * R_wc;
            if constexpr (D == 6) J[k].template leftCols<3>() = (J[k].template leftCols<3>() * R_cam_obj_[u]).eval();
          }
        }
        if (residuals != nullptr) residuals->insert(residuals->end(), {r[0], r[1], r[2]});
        cost += 0.5 * r.squaredNorm();
        if constexpr (Jac) {
          for (int a = 0; a < 3; ++a) {
            ga.template segment<D>(D * (f + a)).noalias() += J[a].transpose() * r;
            for (int b = 0; b < 3; ++b) {
              A.template block<D, D>(D * (f + a), D * (f + b)).noalias() += J[a].transpose() * J[b];
            }
          }
        }
      }
    }
    // Constant yaw rate: a (psi[t-1] - psi[t]) + c (psi[t+1] - psi[t]) is the second divided
    // difference (a + b + c = 0), wrapped per difference.
    if constexpr (D == 4) {
      if (pb.yaw_rate_prior) {
        for (std::size_t j = 0; j < pb.velocity_coeffs.size(); ++j) {
          const int f = pb.velocity_first[j];
          const auto u = static_cast<std::size_t>(f + 1);
          const Eigen::Vector3d& k = pb.velocity_coeffs[j];
          const double psi[3] = {x.yaw[u - 1][3] + pb.world_yaw[u - 1], x.yaw[u][3] + pb.world_yaw[u],
                                 x.yaw[u + 1][3] + pb.world_yaw[u + 1]};
          const double r =
              pb.w_yaw_rate * (k[0] * heading_difference(psi[0], psi[1]) + k[2] * heading_difference(psi[2], psi[1]));
          if (residuals != nullptr) residuals->push_back(r);
          cost += 0.5 * r * r;
          if constexpr (Jac) {
            for (int a = 0; a < 3; ++a) {
              const double ja = pb.w_yaw_rate * k[a];
              ga[D * (f + a) + 3] += ja * r;
              for (int b = 0; b < 3; ++b) A(D * (f + a) + 3, D * (f + b) + 3) += ja * pb.w_yaw_rate * k[b];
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
        if (residuals != nullptr) residuals->insert(residuals->end(), {pb.w_point * d[0], pb.w_point * d[1], pb.w_point * d[2]});
        cost += 0.5 * w2 * d.squaredNorm();
        if constexpr (Jac) {
          Eigen::Map<Eigen::Matrix3d>(keypoint_hessians.data() + 9 * i).diagonal().array() += w2;
          Eigen::Map<Eigen::Vector3d>(keypoint_gradients.data() + 3 * i) += w2 * d;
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
          if (residuals != nullptr) residuals->push_back(r);
          cost += 0.5 * r * r;
          if (Jac && e > 0) {
            const double jp = pb.w_inside * (P[k] >= 0 ? 1.0 : -1.0);
            const double js = -0.5 * pb.w_inside;
            keypoint_hessians[static_cast<std::size_t>(9 * i + 4 * k)] += jp * jp;
            keypoint_gradients[static_cast<std::size_t>(3 * i + k)] += jp * r;
            A(sz + axis_size[k], sz + axis_size[k]) += js * js;
            ga[sz + axis_size[k]] += js * r;
            // column-major (size row, keypoint column)
            size_keypoint_blocks[static_cast<std::size_t>(9 * i + 3 * k + axis_size[k])] += js * jp;
          }
        }
      }
    }
    return std::isfinite(cost);
  }

  /// Jacobi scaling (computed on the first Jacobian when `first`, kept after), applied in place
  /// (A: the band of its lower triangle), and the LM diagonal D = clamp(diag(scaled J^T J)).
  /// Returns the max norm of the unscaled gradient.
  template <int D>
  double scale(const ObaProblem& pb, bool first, const solver::Options& options) {
    const int na = D * pb.num_frames + 3;
    const int M = pb.num_points();
    Eigen::Map<Eigen::MatrixXd> A(frame_hessian.data(), na, na);
    Eigen::Map<Eigen::VectorXd> ga(frame_gradient.data(), na), sa(frame_scale.data(), na), Da(frame_diagonal.data(), na);
    Eigen::Map<Eigen::VectorXd> gc(keypoint_gradients.data(), 3 * M), sc(keypoint_scale.data(), 3 * M),
        Dc(keypoint_diagonal.data(), 3 * M);
    const double gmax = std::max(ga.cwiseAbs().maxCoeff(), M > 0 ? gc.cwiseAbs().maxCoeff() : 0.0);
    if (first) {
      if (options.jacobi_scaling) {
        sa = (A.diagonal().cwiseSqrt().array() + 1.0).inverse().matrix();
        for (int i = 0; i < M; ++i) {
          const Eigen::Map<const Eigen::Matrix3d> C(keypoint_hessians.data() + 9 * i);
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
      Eigen::Map<Eigen::Matrix3d> C(keypoint_hessians.data() + 9 * i);
      const Eigen::Vector3d s = sc.segment<3>(3 * i);
      C = s.asDiagonal() * C * s.asDiagonal();
      Dc.segment<3>(3 * i) = C.diagonal().cwiseMax(options.min_lm_diagonal).cwiseMin(options.max_lm_diagonal);
      Eigen::Map<Eigen::Matrix3d> Bs(size_keypoint_blocks.data() + 9 * i);
      Bs = sa.template tail<3>().asDiagonal() * Bs * s.asDiagonal();
      for (int j = pb.point_begin[static_cast<std::size_t>(i)]; j < pb.point_begin[static_cast<std::size_t>(i) + 1]; ++j) {
        const int t = pb.obs[static_cast<std::size_t>(j)].frame;
        Eigen::Map<Eigen::Matrix<double, D, 3>> B(pose_keypoint_blocks.data() + static_cast<std::size_t>(D * 3 * j));
        B = sa.template segment<D>(D * t).asDiagonal() * B * s.asDiagonal();
      }
    }
    Da = A.diagonal().cwiseMax(options.min_lm_diagonal).cwiseMin(options.max_lm_diagonal);
    return gmax;
  }

  /// No scaling: the next scale() leaves the equations as they are (the covariance's system).
  void unscaled() {
    std::fill(frame_scale.begin(), frame_scale.end(), 1.0);
    std::fill(keypoint_scale.begin(), keypoint_scale.end(), 1.0);
  }

  /// The evaluated (unscaled) system densely over [frame unknowns, keypoints].
  template <int D>
  void dense(const ObaProblem& pb, Eigen::VectorXd& g, Eigen::MatrixXd& H) const {
    const int na = D * pb.num_frames + 3;
    const int M = pb.num_points();
    const int n = na + 3 * M;
    H.setZero(n, n);
    g.setZero(n);
    H.topLeftCorner(na, na) = Eigen::Map<const Eigen::MatrixXd>(frame_hessian.data(), na, na);
    g.head(na) = Eigen::Map<const Eigen::VectorXd>(frame_gradient.data(), na);
    for (int i = 0; i < M; ++i) {
      H.block<3, 3>(na + 3 * i, na + 3 * i) = Eigen::Map<const Eigen::Matrix3d>(keypoint_hessians.data() + 9 * i);
      g.segment<3>(na + 3 * i) = Eigen::Map<const Eigen::Vector3d>(keypoint_gradients.data() + 3 * i);
      const Eigen::Map<const Eigen::Matrix3d> Bs(size_keypoint_blocks.data() + 9 * i);
      H.block<3, 3>(na - 3, na + 3 * i) += Bs;
      H.block<3, 3>(na + 3 * i, na - 3) += Bs.transpose();
      for (int j = pb.point_begin[static_cast<std::size_t>(i)]; j < pb.point_begin[static_cast<std::size_t>(i) + 1]; ++j) {
        const int t = pb.obs[static_cast<std::size_t>(j)].frame;
        const Eigen::Map<const Eigen::Matrix<double, D, 3>> B(pose_keypoint_blocks.data() + static_cast<std::size_t>(D * 3 * j));
        H.template block<D, 3>(D * t, na + 3 * i) = B;
        H.template block<3, D>(na + 3 * i, D * t) = B.transpose();
      }
    }
  }

 private:
  // The chain rule from a 2-row Jacobian with respect to the camera-frame point p = R_t P + t_t
  // to the pose of frame t (yaw-only (x, y, z, yaw); SE3: right perturbation) and the point P.
  template <int D>
  void chain_to_pose_and_point(const Eigen::Matrix<double, 2, 3>& J_pc, std::size_t t, const Eigen::Vector3d& P,
                               Eigen::Matrix<double, 2, D>& J_pose, Eigen::Matrix<double, 2, 3>& J_P) const {
    J_P = J_pc * R_cam_obj_[t];
    if constexpr (D == 4) {
      J_pose.template leftCols<3>() = J_pc;
      J_pose.col(3) = J_pc * (dR_cam_obj_dyaw_[t] * P);
    } else {
      J_pose.template leftCols<3>() = J_P;
      J_pose.template rightCols<3>() = -J_P * SO3<double>::hat(P);
    }
  }

  // The camera-frame point and the bilinear weights of observation j of point i at P (through the
  // cached poses), its quad's products made current in feature_products[j]. False for a point
  // behind the camera or a pixel that overflows (a point just in front of min_depth 0).
  template <int D>
  bool feature_sample(const ObaProblem& pb, int i, int j, const Eigen::Vector3d& P, Eigen::Vector3d& p_cam,
                      BilinearWeights& bw) {
    const auto& o = pb.obs[static_cast<std::size_t>(j)];
    const auto t = static_cast<std::size_t>(o.frame);
    p_cam = R_cam_obj_[t] * P + t_cam_obj_[t];
    if (!in_front_of_camera(p_cam, pb.min_depth)) return false;
    const double u = pb.camera.fx * p_cam.x() / p_cam.z() + pb.camera.cx;
    const double v = pb.camera.fy * p_cam.y() / p_cam.z() + pb.camera.cy;
    if (!bilinear_weights(pb.feature_grids[t], u, v, bw)) return false;
    QuadProducts& products = feature_products[static_cast<std::size_t>(j)];
    if (!products.holds(bw)) {
      products.compute(pb.references.data() + static_cast<std::size_t>(pb.channels) * static_cast<std::size_t>(i), bw,
                       pb.channels, feature_differences);
    }
    return true;
  }

  // The featuremetric residual of observation j of point i (paper Eq. 9),
  //   e = w_f (f_i - F_t(px)),  px = project(R_t P + t_t),
  // its cost 1/2 rho(|e|^2) and, with Jac, its normal equations. They go through the pixel: with
  // J_e_px = -w_f dF/dpx (C x 2), the C x (D + 3) Jacobian never forms; its products are
  //   J^T J = J_px^T G J_px,  J^T e = J_px^T q,  G = J_e_px^T J_e_px, q = J_e_px^T e (2 x 2, 2),
  // and the robust correction (solver::Corrector, k = alpha / s) keeps that form:
  //   G <- rho' (G - (2 k - k^2 s) q q^T),  q <- rho' q.
  // |e|^2, G and q come from the quad's products (QuadProducts), so the channels are read only
  // when the pixel enters another quad, or for `residuals`.
  template <int D, bool Jac>
  bool featuremetric_term(const ObaProblem& pb, int i, int j, const Eigen::Vector3d& P, double& cost,
                          std::vector<double>* residuals, Eigen::Map<Eigen::MatrixXd>& A, Eigen::Map<Eigen::VectorXd>& ga,
                          Eigen::Map<Eigen::Matrix3d>& C, Eigen::Map<Eigen::Vector3d>& gc) {
    const auto& o = pb.obs[static_cast<std::size_t>(j)];
    const auto t = static_cast<std::size_t>(o.frame);
    Eigen::Vector3d p_cam;
    BilinearWeights bw;
    if (!feature_sample<D>(pb, i, j, P, p_cam, bw)) return false;
    const QuadProducts::Distance d = feature_products[static_cast<std::size_t>(j)].distance(bw);
    const double w2 = pb.w_feature * pb.w_feature;
    const double s = w2 * d.s;
    if (residuals != nullptr) {
      const int nc = pb.channels;
      Eigen::Map<Eigen::VectorXd> e(feature_residual.data(), nc);
      sample_features(bw, nc, e.data());
      e = pb.w_feature * (Eigen::Map<const Eigen::VectorXf>(
                              pb.references.data() + static_cast<std::size_t>(nc) * static_cast<std::size_t>(i), nc)
                              .cast<double>() -
                          e);
      residuals->insert(residuals->end(), e.data(), e.data() + nc);
    }
    double rho[3] = {s, 1.0, 0.0};
    const bool robust = pb.feature_loss.kind != solver::LossKind::trivial;
    if (robust) pb.feature_loss.evaluate(s, rho);
    cost += 0.5 * rho[0];
    if constexpr (Jac) {
      Eigen::Matrix2d G;
      G << d.G_uu, d.G_uv, d.G_uv, d.G_vv;
      G *= w2;
      Eigen::Vector2d q(-w2 * d.g_u, -w2 * d.g_v);
      if (robust) {
        const solver::Corrector corr(s, rho);
        const double k = corr.alpha_sq_norm;
        G = rho[1] * (G - (2 * k - k * k * s) * q * q.transpose());
        q *= rho[1];
      }
      const double inv_z = 1.0 / p_cam.z();
      const double xn = p_cam.x() * inv_z, yn = p_cam.y() * inv_z;
      Eigen::Matrix<double, 2, 3> J_px_pc;
      J_px_pc << pb.camera.fx * inv_z, 0, -pb.camera.fx * xn * inv_z, 0, pb.camera.fy * inv_z, -pb.camera.fy * yn * inv_z;
      Eigen::Matrix<double, 2, D> J_px_pose;
      Eigen::Matrix<double, 2, 3> J_px_P;
      chain_to_pose_and_point<D>(J_px_pc, t, P, J_px_pose, J_px_P);
      const Eigen::Matrix<double, 2, D> GJ_pose = G * J_px_pose;
      const Eigen::Matrix<double, 2, 3> GJ_P = G * J_px_P;
      A.template block<D, D>(D * o.frame, D * o.frame).noalias() += J_px_pose.transpose() * GJ_pose;
      ga.template segment<D>(D * o.frame).noalias() += J_px_pose.transpose() * q;
      Eigen::Map<Eigen::Matrix<double, D, 3>>(pose_keypoint_blocks.data() + static_cast<std::size_t>(D * 3 * j)).noalias() =
          J_px_pose.transpose() * GJ_P;
      C.noalias() += J_px_P.transpose() * GJ_P;
      gc.noalias() += J_px_P.transpose() * q;
    }
    return true;
  }

  // Per-frame rotation (and, yaw-only, its yaw derivative) and translation of x.
  template <int D>
  void cache_poses(const ObaProblem& pb, const Parameters& x) {
    const auto T = static_cast<std::size_t>(pb.num_frames);
    R_cam_obj_.resize(T);
    dR_cam_obj_dyaw_.resize(T);
    t_cam_obj_.resize(T);
    for (std::size_t t = 0; t < T; ++t) {
      if constexpr (D == 4) {
        rot_y(x.yaw[t][3], R_cam_obj_[t], &dR_cam_obj_dyaw_[t]);
        t_cam_obj_[t] = x.yaw[t].head<3>();
      } else {
        R_cam_obj_[t] = x.se3[t].rotation_matrix();
        t_cam_obj_[t] = x.se3[t].translation();
      }
    }
  }

  std::vector<Eigen::Matrix3d> R_cam_obj_, dR_cam_obj_dyaw_;
  std::vector<Eigen::Vector3d> t_cam_obj_;
};

}  // namespace badet::oba::detail
