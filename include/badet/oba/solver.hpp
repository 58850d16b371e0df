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
//                 (a, b, c) = (1, -2, 1) at equal frame spacing (ObaProblem::velocity_coefficients);
//                 a static object (MotionModel::static_object): first differences, (-1, 1, 0)
//   yaw rate      w_w (a d[t-1] + c d[t+1]), d[u] = wrap(psi_u - psi_t), psi = yaw + world yaw      (yaw_only)
//   keypoint      w_P (P_i - P_i0), P_i0 the start or 0 (a weak prior against drift)  (default on)
//   inside box    w_in max(0, |P_ik| - s_k / 2) per axis                            (optional)
//
// The iterations are the generic solver's trust-region loop (solver/trust_region.hpp: Jacobi
// scaling fixed by the first Jacobian, damping D = clamp(diag(J^T J)) / mu, Nielsen's radius
// update, Ceres's stopping tests). What OBA gives it is its own linear algebra: the normal
// equations assembled from analytic fixed-size Jacobians (oba/normal_equations.hpp) and the
// step from the reduced system (oba/reduced_system.hpp: keypoints or poses eliminated first, or
// schur_pcg).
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
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "badet/geometry/box3d.hpp"
#include "badet/geometry/camera.hpp"
#include "badet/geometry/se3.hpp"
#include "badet/geometry/so3.hpp"
#include "badet/geometry/yaw_pose.hpp"
#include "badet/oba/normal_equations.hpp"
#include "badet/oba/options.hpp"
#include "badet/oba/problem.hpp"
#include "badet/oba/reduced_system.hpp"
#include "badet/solver/options.hpp"
#include "badet/solver/trust_region.hpp"

namespace badet::oba {

/// A point of the OBA state: per-frame poses, shared size, per-point keypoints (object frame).
struct ObaState {
  std::vector<SE3<double>> T_cam_obj;
  Eigen::Vector3d size{Eigen::Vector3d::Ones()};
  std::vector<Eigen::Vector3d> points;
};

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
      result.summary = options_.pose_model == PoseModel::yaw_only ? run<4>() : run<6>();
      result.preconditioner_fallbacks = reduced_.preconditioner_fallbacks();
      result.elimination = reduced_.poses_first() ? Elimination::poses : Elimination::keypoints;
      const bool ok = result.summary.is_usable();
      if (ok && options_.featuremetric.enabled) featuremetric_stage(result);
      finish_solve(ok, result);
    }
    fill_result(frames, result);
    return result;
  }

  /// The featuremetric refinement alone (ObaOptions::featuremetric's residuals, calibrated at
  /// `start`) from `start`, a state of the problem of these inputs (ObaSolver::start() after
  /// prepare() has its shape). Needs every frame's features (featuremetric.enabled or not).
  /// Throws std::invalid_argument on bad input or a start of the wrong shape; the result is not
  /// refined when the residuals cannot be calibrated at `start` (see featuremetric_summary).
  ObaResult refine_featuremetric(std::span<const FrameInput> frames, std::span<const Observation> observations,
                                 const PinholeCamera<double>& camera, const ObaState& start) {
    constexpr std::string_view where = "ObaSolver::refine_featuremetric";
    problem_.assign(frames, observations, camera, options_, where);
    badet::detail::require(!problem_.feature_grids.empty(), where, "frames must have their RoI features");
    check_state(start, where);
    load_state(start);
    ObaResult result;
    featuremetric_stage(result);
    result.summary = result.featuremetric_summary;
    finish_solve(result.featuremetric, result);
    fill_result(frames, result);
    return result;
  }

  /// After prepare(): switches the prepared problem to its featuremetric residuals calibrated at
  /// `at`, so that evaluate() and linearize() give the featuremetric problem. Throws
  /// std::invalid_argument when the frames have no features or the residuals cannot be calibrated.
  const ObaProblem& prepare_featuremetric(const ObaState& at) {
    constexpr std::string_view where = "ObaSolver::prepare_featuremetric";
    check_state(at, where);
    load_state(at);
    badet::detail::require(calibrate_featuremetric(), where,
                    "the featuremetric residuals cannot be calibrated (no features, a point behind the camera, or "
                    "flat features)");
    return problem_;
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
    const bool ok = options_.pose_model == PoseModel::yaw_only ? equations_.evaluate<4, false>(problem_, x_, cost, &r)
                                                               : equations_.evaluate<6, false>(problem_, x_, cost, &r);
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
  using Parameters = detail::Parameters;

  void check_state(const ObaState& s, std::string_view where) const {
    badet::detail::require(s.T_cam_obj.size() == static_cast<std::size_t>(problem_.num_frames) &&
                        s.points.size() == static_cast<std::size_t>(problem_.num_points()),
                    where, "the state must have one pose per frame and one point per problem point (" +
                               std::to_string(problem_.num_frames) + ", " + std::to_string(problem_.num_points()) + ")");
  }

  // Status, refined flag and covariance of a finished solve.
  void finish_solve(bool ok, ObaResult& result) {
    result.status = ok ? ObaStatus::refined : ObaStatus::solver_failed;
    result.refined = ok;
    if (ok && options_.compute_covariance) {
      if (options_.pose_model == PoseModel::yaw_only) {
        covariance<4>(result);
      } else {
        covariance<6>(result);
      }
    }
  }

  // The featuremetric residuals calibrated at x_ (NormalEquations::calibrate_featuremetric).
  bool calibrate_featuremetric() {
    return options_.pose_model == PoseModel::yaw_only
               ? equations_.calibrate_featuremetric<4>(problem_, x_, options_.featuremetric)
               : equations_.calibrate_featuremetric<6>(problem_, x_, options_.featuremetric);
  }

  // The featuremetric refinement from x_: calibrated there, kept when the solver's result is
  // usable, otherwise x_ and the problem go back to the reprojection solution.
  void featuremetric_stage(ObaResult& result) {
    if (!calibrate_featuremetric()) {
      result.featuremetric_summary.status = solver::Status::invalid_problem;
      result.featuremetric_summary.message = "featuremetric residuals not calibrated (a point behind the camera, or flat features)";
      return;
    }
    x_saved_ = x_;
    result.featuremetric_summary = options_.pose_model == PoseModel::yaw_only ? run<4>() : run<6>();
    result.featuremetric = result.featuremetric_summary.is_usable();
    if (!result.featuremetric) {
      x_ = x_saved_;
      problem_.featuremetric = false;
    }
  }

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
    equations_.resize<D>(problem_);
    double c = 0;
    if (!equations_.evaluate<D, true>(problem_, x_, c)) return false;
    equations_.dense<D>(problem_, g, H);
    return true;
  }

  // x_out = x (+) d for the unscaled step d (frame_update_, keypoint_update_).
  template <int D>
  void plus(const Parameters& x, Parameters& out) const {
    const int T = problem_.num_frames;
    const int M = problem_.num_points();
    out.size = x.size + Eigen::Map<const Eigen::Vector3d>(frame_update_.data() + D * T);
    for (int t = 0; t < T; ++t) {
      const auto ut = static_cast<std::size_t>(t);
      if constexpr (D == 4) {
        out.yaw[ut] = x.yaw[ut] + Eigen::Map<const Eigen::Vector4d>(frame_update_.data() + 4 * t);
      } else {
        out.se3[ut] = x.se3[ut] * SE3<double>::exp(Eigen::Map<const Eigen::Matrix<double, 6, 1>>(frame_update_.data() + 6 * t));
      }
    }
    for (int i = 0; i < M; ++i) {
      out.P[static_cast<std::size_t>(i)] =
          x.P[static_cast<std::size_t>(i)] + Eigen::Map<const Eigen::Vector3d>(keypoint_update_.data() + 3 * i);
    }
  }

  double state_norm(const Parameters& x, int D) const {
    double s = x.size.squaredNorm();
    for (int t = 0; t < problem_.num_frames; ++t) {
      const auto ut = static_cast<std::size_t>(t);
      s += D == 4 ? x.yaw[ut].squaredNorm()
                  : x.se3[ut].translation().squaredNorm() + 1.0;  // a unit quaternion as Ceres stores it
    }
    for (const auto& P : x.P) s += P.squaredNorm();
    return std::sqrt(s);
  }

  // The tracklet as a solver::TrustRegionModel: steps from the reduced system, trial points
  // evaluated cost-only into the projection cache, which the Jacobian evaluation at an accepted
  // trial point reads (so the loop's request for the trial point's Jacobians changes nothing).
  template <int D>
  struct Steps {
    ObaSolver& oba;

    solver::StepResult compute_step(double radius, solver::IterationSummary& it, solver::Summary&) {
      const bool ok = oba.reduced_.template solve<D>(oba.problem_, oba.equations_, 1.0 / radius, oba.options_.solver);
      it.linear_iterations = oba.reduced_.cg_iterations();
      return ok ? solver::StepResult::ok : solver::StepResult::failed;
    }

    double step_norm() {
      const int na = D * oba.problem_.num_frames + 3;
      const int nc = 3 * oba.problem_.num_points();
      Eigen::Map<Eigen::VectorXd> frame_update(oba.frame_update_.data(), na), keypoint_update(oba.keypoint_update_.data(), nc);
      frame_update = frame_step(na).cwiseProduct(map(oba.equations_.frame_scale, na));
      keypoint_update = keypoint_step(nc).cwiseProduct(map(oba.equations_.keypoint_scale, nc));
      return std::sqrt(frame_update.squaredNorm() + keypoint_update.squaredNorm());
    }

    double state_norm() const { return oba.state_norm(oba.x_, D); }

    // L(0) - L(d) = -g.d - 1/2 d^T H d, with (H + D / mu) d = -g: 1/2 (-g.d + d^T D d / mu). An
    // inexact reduced solve (schur_pcg, residual r = rhs - S da; dc exact given da) adds 1/2 da.r.
    solver::ModelDecrease model_decrease(double radius) const {
      const int na = D * oba.problem_.num_frames + 3;
      const int nc = 3 * oba.problem_.num_points();
      const auto& ne = oba.equations_;
      const double gd = map(ne.frame_gradient, na).dot(frame_step(na)) + map(ne.keypoint_gradients, nc).dot(keypoint_step(nc));
      solver::ModelDecrease out;
      out.damping = (frame_step(na).cwiseAbs2().dot(map(ne.frame_diagonal, na)) +
                     keypoint_step(nc).cwiseAbs2().dot(map(ne.keypoint_diagonal, nc))) /
                    radius;
      out.total = 0.5 * (-gd + out.damping + oba.reduced_.cg_residual_dot());
      return out;
    }

    solver::TrialEvaluation evaluate_trial(bool, double& new_cost, solver::Summary& s) {
      oba.plus<D>(oba.x_, oba.x_trial_);
      ++s.residual_evaluations;
      solver::TrialEvaluation out;
      out.evaluated = oba.equations_.template evaluate<D, false>(oba.problem_, oba.x_trial_, new_cost, nullptr,
                                                                 detail::ProjectionCache::use);
      return out;
    }

    void accept_trial() { std::swap(oba.x_, oba.x_trial_); }
    void restore_point() { std::swap(oba.x_, oba.x_trial_); }

    bool linearize_accepted(bool, double&, bool&, solver::Summary& s, double& gradient_norm) {
      using Clock = std::chrono::steady_clock;
      ++s.jacobian_evaluations;
      const auto t_eval = Clock::now();
      double cost = 0;  // the trial point's, already known
      const bool ok =
          oba.equations_.template evaluate<D, true>(oba.problem_, oba.x_, cost, nullptr, detail::ProjectionCache::use);
      s.evaluation_time_s += std::chrono::duration<double>(Clock::now() - t_eval).count();
      gradient_norm = oba.equations_.template scale<D>(oba.problem_, false, oba.options_.solver);
      return ok;
    }

    static Eigen::Map<const Eigen::VectorXd> map(const std::vector<double>& v, int n) { return {v.data(), n}; }
    Eigen::Map<const Eigen::VectorXd> frame_step(int na) const { return map(oba.reduced_.frame_step(), na); }
    Eigen::Map<const Eigen::VectorXd> keypoint_step(int nc) const { return map(oba.reduced_.keypoint_step(), nc); }
  };

  template <int D>
  solver::Summary run() {
    using Clock = std::chrono::steady_clock;
    const auto t_start = Clock::now();
    solver::Summary s;
    const ObaProblem& pb = problem_;
    const int T = pb.num_frames;
    const int M = pb.num_points();
    const int na = D * T + 3;
    reduced_.prepare<D>(pb, options_);
    equations_.resize<D>(pb);
    x_trial_.yaw.reserve(static_cast<std::size_t>(T));
    x_trial_.se3.reserve(static_cast<std::size_t>(T));
    x_trial_.P.reserve(static_cast<std::size_t>(M));
    x_trial_ = x_;
    frame_update_.resize(static_cast<std::size_t>(na));
    keypoint_update_.resize(static_cast<std::size_t>(3 * M));
    s.linear_solver = reduced_.iterative() ? solver::LinearSolverType::schur_pcg : solver::LinearSolverType::schur_dense;
    s.num_parameter_blocks = T + 1 + M;
    s.num_parameters = na + 3 * M;
    s.num_eliminated_blocks = M;
    auto finish = [&](solver::Status status, const char* message) {
      s.status = status;
      s.message = message;
      s.total_time_s = std::chrono::duration<double>(Clock::now() - t_start).count();
      return s;
    };
    double cost = 0;
    ++s.jacobian_evaluations;
    if (!equations_.evaluate<D, true>(pb, x_, cost)) {
      s.initial_cost = cost;
      return finish(solver::Status::numerical_failure, "a point is behind the camera or the cost is not finite at the start");
    }
    s.initial_cost = cost;
    s.final_cost = cost;
    const int V = static_cast<int>(pb.velocity_coeffs.size());
    s.num_residuals = (pb.featuremetric ? pb.channels : 2) * pb.num_observations() + (D == 4 ? 7 : 9) * T + (pb.velocity_prior ? 3 * V : 0) +
                      (pb.yaw_rate_prior ? V : 0) + (pb.inside_box ? 3 * M : 0) + (pb.w_point > 0 ? 3 * M : 0);
    const double gradient_norm = equations_.scale<D>(pb, true, options_.solver);
    Steps<D> steps{*this};
    const solver::LoopResult loop =
        solver::run_trust_region(steps, options_.solver, s, options_.solver.max_iterations, cost, gradient_norm);
    s.final_cost = loop.cost;
    return finish(loop.status, loop.message);
  }

  // Marginal pose covariances from the inverse of the undamped, unscaled reduced system.
  template <int D>
  void covariance(ObaResult& result) {
    const int T = problem_.num_frames;
    const int na = D * T + 3;
    double c = 0;
    if (!equations_.evaluate<D, true>(problem_, x_, c)) return;
    equations_.unscaled();
    equations_.scale<D>(problem_, false, options_.solver);
    if (!reduced_.solve<D>(problem_, equations_, 0.0, options_.solver, true)) {
      result.summary.message += "; covariance not available (singular reduced system)";
      return;
    }
    const Eigen::Map<const Eigen::MatrixXd> L = reduced_.factor(na);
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
  Parameters x_, x_trial_, x_saved_;
  detail::NormalEquations equations_;
  detail::ReducedSystem reduced_;
  std::vector<double> frame_update_, keypoint_update_;  ///< the unscaled step x' = x (+) d
};

}  // namespace badet::oba
