// Levenberg-Marquardt with a trust-region radius update (as Ceres's LEVENBERG_MARQUARDT
// strategy does: Moré 1978 / Nielsen 1999), Jacobi scaling, and the linear solvers of
// linear_solver.hpp. Minimises F(x) = 1/2 sum rho(|r_b(x)|^2) over the problem's free blocks.
//
// Each iteration solves (J^T J + diag(D) / mu) d = -J^T r on the scaled Jacobian, with
// D = clamp(diag(J^T J), min_lm_diagonal, max_lm_diagonal), takes x' = P(x (+) d) (P projects
// onto the bounds) and accepts it when rho = (F(x) - F(x')) / (L(0) - L(d)) > min_relative_decrease.
// Then mu <- mu / max(1/3, 1 - (2 rho - 1)^3), nu <- 2; else mu <- mu / nu, nu <- 2 nu: the loop
// of trust_region.hpp, which OBA's solver shares; this file gives it the generic problem's steps.
// The function tolerance only ends the solve on a step that is not almost all damping; optional
// geodesic acceleration (Transtrum & Sethna 2012); a solve that ends with a vanished Jacobian
// column is repeated from the start with geodesic acceleration (docs/solver.md).
//
// After an accepted step the next trial point is evaluated with its Jacobians, so that an
// accepted trial point needs no second evaluation (Options::jacobians_at_trial_points).
// All buffers are allocated by the constructor; with num_threads = 1 an iteration allocates
// nothing (tests/test_solver_no_alloc.cpp proves it).
#pragma once

#include <algorithm>
#include <chrono>
#include <cmath>
#include <string>
#include <thread>
#include <type_traits>
#include <vector>

#include <Eigen/Core>

#include "badet/solver/evaluator.hpp"
#include "badet/solver/linear_solver.hpp"
#include "badet/solver/options.hpp"
#include "badet/solver/problem.hpp"
#include "badet/solver/trust_region.hpp"

namespace badet::solver {

class LevenbergMarquardt {
 public:
  /// Prepares the solver for `problem` (which must outlive it). Problems or options that cannot
  /// be solved are reported by solve() with Status::invalid_problem, never thrown.
  LevenbergMarquardt(Problem& problem, const Options& options) : problem_(problem), options_(options) {
    std::string why;
    if (!options_.is_valid(&why)) {
      setup_error_ = "invalid options: " + why;
      return;
    }
    setup_error_ = setup();
  }

  /// Runs the solver from the parameters' current values and writes the result back into them.
  Summary solve() {
    using Clock = std::chrono::steady_clock;
    const auto t_start = Clock::now();
    Summary s;
    s.linear_solver = options_.linear_solver;
    s.num_parameter_blocks = static_cast<int>(problem_.parameter_blocks().size());
    s.num_parameters = eval_.layout().num_cols;
    s.num_eliminated_blocks = eval_.num_eliminated();
    s.num_residuals = eval_.layout().num_rows;
    auto finish = [&](Status status, std::string message) {
      s.status = status;
      s.message = std::move(message);
      s.total_time_s = std::chrono::duration<double>(Clock::now() - t_start).count();
      return s;
    };
    if (!setup_error_.empty()) return finish(Status::invalid_problem, setup_error_);

    eval_.read_state(x_start_);
    if (!x_start_.allFinite()) return finish(Status::invalid_problem, "a parameter block holds a NaN or infinite value");
    eval_.project(x_start_);

    Run run = iterate(s, options_.geodesic_acceleration, options_.max_iterations);
    if (run.started && !options_.geodesic_acceleration && options_.restart_on_vanished_column && vanished_column_ &&
        run.status != Status::user_abort && s.iterations < options_.max_iterations) {
      // A coordinate whose Jacobian column vanished (a parameter that ran off to where the model no
      // longer depends on it, such as a decay rate to infinity) usually marks a step that left the
      // basin of the minimum. Solve again from the start with geodesic acceleration, whose
      // curvature test rejects such steps, and keep the better of the two results.
      x_best_ = x_;
      const Run first = run;
      s.restarted = true;
      run = iterate(s, true, options_.max_iterations - s.iterations);
      if (!run.started || !(run.cost < first.cost)) {
        x_.swap(x_best_);
        run = first;
      }
    }
    if (run.started) eval_.write_state(x_);
    s.final_cost = run.cost;
    return finish(run.status, run.message);
  }

  const JacobianLayout& layout() const { return eval_.layout(); }

 private:
  struct Run {
    bool started{false};  ///< the start point could be evaluated
    Status status{Status::max_iterations};
    const char* message{""};
    double cost{0};
  };

  // The LM iterations from x_start_ into x_ (at most max_iterations of them, counted in s), with or
  // without geodesic acceleration.
  Run iterate(Summary& s, bool geodesic, int max_iterations) {
    Run run;
    x_ = x_start_;
    double cost = 0;
    bool user_ok = true;
    const bool first_run = s.iterations == 0 && !s.restarted;
    if (!evaluate(x_, true, cost, user_ok, s)) {
      if (first_run) s.initial_cost = cost;
      run.status = user_ok ? Status::numerical_failure : Status::user_failure;
      run.message = user_ok ? "residuals or Jacobians are not finite at the starting point"
                            : "a cost functor failed at the starting point";
      run.cost = cost;
      return run;
    }
    run.started = true;
    if (first_run) s.initial_cost = cost;
    vanished_column_ = false;
    prepare_jacobian(true);
    Steps steps(*this, geodesic);
    const LoopResult loop = run_trust_region(steps, options_, s, max_iterations, cost, projected_gradient_max_norm());
    run.status = loop.status;
    run.message = loop.message;
    run.cost = loop.cost;
    return run;
  }

  // The generic least-squares problem as a TrustRegionModel (trust_region.hpp): Jacobi-scaled
  // steps from linear_, optional geodesic acceleration, bounds by projection, and trial points
  // evaluated with their Jacobians when the loop asks (Options::jacobians_at_trial_points).
  struct Steps {
    LevenbergMarquardt& lm;
    bool geodesic;
    // The Schur solvers factor the damped normal equations (J^T J + D / mu) d = -g exactly (up to
    // rounding), so the model decrease follows from g and d without the product J d.
    bool model_from_normal_equations;
    const Eigen::VectorXd* D;  ///< the LM diagonal: with bounds, the one holding the active set

    Steps(LevenbergMarquardt& solver, bool with_geodesic)
        : lm(solver),
          geodesic(with_geodesic),
          model_from_normal_equations(is_schur(solver.options_.linear_solver) &&
                                      solver.options_.linear_solver != LinearSolverType::schur_pcg && !with_geodesic &&
                                      !solver.eval_.has_bounds()),
          D(solver.eval_.has_bounds() ? &solver.D_active_ : &solver.D_) {}

    StepResult compute_step(double radius, IterationSummary& it, Summary& s) {
      if (!lm.linear_.solve(*D, radius, lm.step_scaled_, it.linear_iterations)) return StepResult::failed;
      if (!model_from_normal_equations) lm.jacobian_times(lm.step_scaled_, lm.Jd_);
      if (!geodesic) return StepResult::ok;
      // Geodesic acceleration (Transtrum & Sethna 2012): the second directional derivative
      // r_vv = (2 / h) ((r(x (+) h v) - r(x)) / h - J v) by one residual evaluation, the
      // acceleration a = -(J^T J + D / mu)^-1 J^T r_vv with the same factorisation, and the step
      // v + a / 2, rejected as too curved when 2 |a|_D / |v|_D > max_acceleration_ratio.
      const double h = lm.options_.geodesic_step;
      lm.step_ = (h * lm.step_scaled_).cwiseProduct(lm.scale_);
      lm.eval_.plus(lm.x_, lm.step_, lm.x_trial_);
      if (!lm.evaluate_residuals(lm.x_trial_, lm.accel_residuals_, s)) {
        return StepResult::too_curved;  // the probe point itself is not evaluable: the step is far too long
      }
      lm.accel_residuals_ = (2.0 / h) * ((lm.accel_residuals_ - lm.residuals_) / h - lm.Jd_);
      lm.eval_.gradient(lm.accel_residuals_, lm.accel_gradient_);
      int accel_iterations = 0;
      const bool solved = lm.linear_.resolve(lm.accel_residuals_, lm.accel_gradient_, lm.accel_, accel_iterations);
      it.linear_iterations += accel_iterations;
      if (!solved) return StepResult::failed;
      const double vn = lm.step_scaled_.cwiseProduct(D->cwiseSqrt()).norm();
      const double an = lm.accel_.cwiseProduct(D->cwiseSqrt()).norm();
      const bool too_curved = !(2.0 * an <= lm.options_.max_acceleration_ratio * vn);
      lm.step_scaled_ += 0.5 * lm.accel_;
      return too_curved ? StepResult::too_curved : StepResult::ok;
    }

    double step_norm() {
      lm.step_ = lm.step_scaled_.cwiseProduct(lm.scale_);
      return lm.step_.norm();
    }

    double state_norm() const { return lm.x_.norm(); }

    ModelDecrease model_decrease(double radius) {
      lm.eval_.plus(lm.x_, lm.step_, lm.x_trial_);
      if (lm.eval_.has_bounds()) {
        lm.eval_.project(lm.x_trial_);
        lm.eval_.minus(lm.x_trial_, lm.x_, lm.step_);
        lm.step_scaled_ = lm.step_.cwiseQuotient(lm.scale_);
        lm.jacobian_times(lm.step_scaled_, lm.Jd_);
      }
      // For an LM step that decrease is 1/2 |J d|^2 + d^T (D / mu) d: the second term is the part
      // the damping bought. (With geodesic acceleration this uses v + a / 2, an estimate.)
      ModelDecrease out;
      out.damping = lm.step_scaled_.cwiseProduct(lm.step_scaled_).dot(*D) / radius;
      // L(0) - L(d) = -r^T J d - 1/2 |J d|^2, of the velocity v alone under geodesic acceleration
      // (as GSL does: the acceleration is not part of the linear model). With J^T r = g and
      // |J d|^2 = -g^T d - d^T (D / mu) d from the normal equations it is
      // 1/2 (d^T (D / mu) d - g^T d), a sum of two positive terms.
      out.total = model_from_normal_equations ? 0.5 * (out.damping - lm.g_.dot(lm.step_scaled_))
                                              : -lm.residuals_.dot(lm.Jd_) - 0.5 * lm.Jd_.squaredNorm();
      return out;
    }

    // A trial point whose Jacobians cannot be evaluated may still have finite residuals; that is
    // decided by a residual-only evaluation, as without speculation.
    TrialEvaluation evaluate_trial(bool with_jacobians, double& new_cost, Summary& s) {
      TrialEvaluation out;
      bool user_ok = true;
      if (with_jacobians) out.with_jacobians = lm.evaluate(lm.x_trial_, true, new_cost, user_ok, s, true);
      out.evaluated = out.with_jacobians || lm.evaluate(lm.x_trial_, false, new_cost, user_ok, s);
      return out;
    }

    void accept_trial() { lm.x_.swap(lm.x_trial_); }
    void restore_point() { lm.x_.swap(lm.x_trial_); }

    bool linearize_accepted(bool trial_jacobians, double& cost, bool& user_ok, Summary& s, double& gradient_norm) {
      if (trial_jacobians) {
        lm.residuals_.swap(lm.trial_residuals_);
        lm.eval_.swap_jacobians();
      } else if (!lm.evaluate(lm.x_, true, cost, user_ok, s)) {
        return false;
      }
      lm.prepare_jacobian(false);
      gradient_norm = lm.projected_gradient_max_norm();
      return true;
    }
  };

  std::string setup() {
    if (std::string err = eval_.setup(problem_, is_schur(options_.linear_solver), options_.num_threads); !err.empty()) {
      return err;
    }
    const auto& L = eval_.layout();
    const bool dense = options_.linear_solver == LinearSolverType::dense_normal ||
                       options_.linear_solver == LinearSolverType::dense_qr;
    if (dense && L.num_cols > kMaxDenseColumns) {
      return "the problem has " + std::to_string(L.num_cols) + " free parameters, too many for a dense solver (at most " +
             std::to_string(kMaxDenseColumns) + "); use a Schur solver";
    }
    x_.setZero(problem_.state_size());
    x_trial_.setZero(problem_.state_size());
    residuals_.setZero(L.num_rows);
    trial_residuals_.setZero(L.num_rows);
    g_.setZero(L.num_cols);
    scale_.setOnes(L.num_cols);
    D_.setOnes(L.num_cols);
    D_active_.setOnes(L.num_cols);
    D_first_.setOnes(L.num_cols);
    x_start_.setZero(problem_.state_size());
    x_best_.setZero(problem_.state_size());
    step_.setZero(L.num_cols);
    step_scaled_.setZero(L.num_cols);
    Jd_.setZero(L.num_rows);
    if (options_.geodesic_acceleration || options_.restart_on_vanished_column) {
      accel_residuals_.setZero(L.num_rows);
      accel_gradient_.setZero(L.num_cols);
      accel_.setZero(L.num_cols);
    }
    if (options_.jacobians_at_trial_points) eval_.reserve_spare_jacobians();
    linear_.setup(options_.linear_solver, L, eval_.e_index(), options_);
    return {};
  }

  // Residuals (and Jacobians) at x; false when a functor fails (user_ok = false) or a value is
  // not finite. With `trial` the residuals go to trial_residuals_ and the Jacobians to the spare
  // buffer (Options::jacobians_at_trial_points).
  bool evaluate(const Eigen::VectorXd& x, bool with_jacobians, double& cost, bool& user_ok, Summary& s,
                bool trial = false) {
    const auto t0 = std::chrono::steady_clock::now();
    ++(with_jacobians ? s.jacobian_evaluations : s.residual_evaluations);
    Eigen::VectorXd& r = with_jacobians && !trial ? residuals_ : trial_residuals_;
    const EvalResult result = eval_.evaluate(x, with_jacobians, cost, r, trial);
    user_ok = result != EvalResult::functor_failed;
    s.evaluation_time_s += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    return result == EvalResult::ok;
  }

  // Jacobi scaling, the LM diagonal, the gradient, and the linear solver's mu-independent part.
  // Once the scaling is known (every Jacobian after the first) the column norms, the scaling and
  // the gradient take one pass over the Jacobian blocks.
  void prepare_jacobian(bool first_jacobian) {
    const bool scale = options_.jacobi_scaling;
    const bool scale_known = scale && !first_jacobian;
    D_.setZero();
    g_.setZero();
    auto pass = [&]<bool kNorms, bool kScale, bool kGradient>() {
      eval_.for_each_block([&](auto& J, int row, const JacobianLayout::Entry& e) {
        detail::column_pass<kNorms, kScale, kGradient>(J, residuals_.data(), row, e.col, scale_, D_, g_);
      });
    };
    // The Schur solvers take this pass and their own build in one (LinearSolver::build_scaled).
    const bool fused = scale_known && is_schur(options_.linear_solver);
    if (fused) {
      linear_.build_scaled(eval_.jacobians().data(), residuals_.data(), scale_, D_, g_);
    } else if (scale_known) {
      pass.template operator()<true, true, true>();
    } else if (scale) {
      pass.template operator()<true, false, false>();  // the scaling needs every column norm first
    } else {
      pass.template operator()<true, false, true>();
    }
    // A column whose norm fell below kVanishedColumn times its first one: the model no longer
    // depends on that coordinate (see restart_on_vanished_column).
    if (first_jacobian) {
      D_first_ = D_;
      vanished_column_ = false;
    } else {
      vanished_column_ = ((D_.array() < kVanishedColumn * kVanishedColumn * D_first_.array()) && (D_first_.array() > 0)).any();
    }
    if (scale) {
      // The scaling is fixed by the first Jacobian (as Ceres does), so that the trust region keeps
      // one metric for the whole solve.
      if (first_jacobian) {
        scale_ = (D_.cwiseSqrt().array() + 1.0).inverse().matrix();
        pass.template operator()<false, true, true>();
      }
      D_ = D_.cwiseProduct(scale_).cwiseProduct(scale_);
    }
    D_ = D_.cwiseMax(options_.min_lm_diagonal).cwiseMin(options_.max_lm_diagonal);
    if (!fused) linear_.build(eval_.jacobians().data(), residuals_.data(), g_);
    if (eval_.has_bounds()) {
      // Coordinates on a bound that the gradient pushes outward are held (an active set): their
      // damping is made so large that the step leaves them where they are.
      D_active_ = D_;
      for (const auto& b : problem_.parameter_blocks()) {
        if (b.tangent_offset < 0 || !b.has_bounds()) continue;
        for (int i = 0; i < b.size; ++i) {
          const double xi = x_[b.state_offset + i];
          const double gi = g_[b.tangent_offset + i];
          const bool at_lower = xi <= b.lower[static_cast<std::size_t>(i)] && gi > 0;
          const bool at_upper = xi >= b.upper[static_cast<std::size_t>(i)] && gi < 0;
          if (at_lower || at_upper) D_active_[b.tangent_offset + i] = options_.max_lm_diagonal;
        }
      }
    }
  }

  // out = J v on the scaled Jacobian.
  void jacobian_times(const Eigen::VectorXd& v, Eigen::VectorXd& out) {
    out.setZero();
    eval_.for_each_block([&](const auto& J, int row, const JacobianLayout::Entry& e) {
      constexpr int R = std::decay_t<decltype(J)>::RowsAtCompileTime;
      constexpr int C = std::decay_t<decltype(J)>::ColsAtCompileTime;
      out.template segment<R>(row, J.rows()).noalias() += J.lazyProduct(v.template segment<C>(e.col, e.cols));
    });
  }

  // Residuals only at x into r (the geodesic-acceleration probe); false when not evaluable.
  bool evaluate_residuals(const Eigen::VectorXd& x, Eigen::VectorXd& r, Summary& s) {
    const auto t0 = std::chrono::steady_clock::now();
    ++s.residual_evaluations;
    double cost = 0;
    const EvalResult result = eval_.evaluate(x, false, cost, r);
    s.evaluation_time_s += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    return result == EvalResult::ok;
  }

  // max_i |x (-) P(x (+) -g)|_i; for unbounded blocks that is |g|_inf (unscaled gradient).
  double projected_gradient_max_norm() {
    double out = 0;
    for (const auto& b : problem_.parameter_blocks()) {
      if (b.tangent_offset < 0) continue;
      for (int i = 0; i < b.tangent; ++i) {
        const double gi = g_[b.tangent_offset + i] / scale_[b.tangent_offset + i];
        double move = gi;
        if (b.has_bounds()) {
          const double xi = x_[b.state_offset + i];
          const double to = std::clamp(xi - gi, b.lower[static_cast<std::size_t>(i)], b.upper[static_cast<std::size_t>(i)]);
          move = xi - to;
        }
        out = std::max(out, std::abs(move));
      }
    }
    return out;
  }

  static constexpr int kMaxDenseColumns = 5000;
  static constexpr double kVanishedColumn = 1e-8;

  Problem& problem_;
  Options options_;
  std::string setup_error_;
  Evaluator eval_;
  Eigen::VectorXd x_, x_trial_, residuals_, trial_residuals_, g_, scale_, D_, D_active_, D_first_, step_, step_scaled_, Jd_;
  Eigen::VectorXd accel_residuals_, accel_gradient_, accel_, x_start_, x_best_;
  bool vanished_column_{false};
  LinearSolver linear_;
};

/// Solves `problem` from its current parameter values and writes the result back.
inline Summary solve(const Options& options, Problem& problem) {
  LevenbergMarquardt lm(problem, options);
  return lm.solve();
}

}  // namespace badet::solver
