// Options, per-iteration and final summaries, and termination status of the
// Levenberg-Marquardt solver, in the spirit of Ceres's Solver::Options / Summary.
#pragma once

#include <functional>
#include <limits>
#include <optional>
#include <string>
#include <string_view>

namespace badet::solver {

/// How the damped normal equations (J^T J + D / mu) d = -J^T r are solved each iteration.
enum class LinearSolverType {
  dense_normal,  ///< dense J^T J, Cholesky (LLT)
  dense_qr,      ///< dense J augmented with sqrt(D / mu), column-pivoting QR (ill-conditioned, small)
  schur_dense,   ///< eliminate point blocks (Schur complement), dense Cholesky on the reduced system
  schur_sparse,  ///< eliminate point blocks, sparse LDLT (AMD ordering) on the reduced system
  schur_pcg,     ///< eliminate point blocks, conjugate gradients with a block-Jacobi preconditioner
};

/// True for the solvers that eliminate point blocks (the Schur complement).
constexpr bool is_schur(LinearSolverType type) {
  return type == LinearSolverType::schur_dense || type == LinearSolverType::schur_sparse ||
         type == LinearSolverType::schur_pcg;
}

inline std::optional<LinearSolverType> parse_linear_solver(std::string_view name) {
  if (name == "dense_normal") return LinearSolverType::dense_normal;
  if (name == "dense_qr") return LinearSolverType::dense_qr;
  if (name == "schur_dense") return LinearSolverType::schur_dense;
  if (name == "schur_sparse") return LinearSolverType::schur_sparse;
  if (name == "schur_pcg") return LinearSolverType::schur_pcg;
  return std::nullopt;
}

inline const char* to_string(LinearSolverType t) {
  switch (t) {
    case LinearSolverType::dense_normal: return "dense_normal";
    case LinearSolverType::dense_qr: return "dense_qr";
    case LinearSolverType::schur_dense: return "schur_dense";
    case LinearSolverType::schur_sparse: return "schur_sparse";
    case LinearSolverType::schur_pcg: return "schur_pcg";
  }
  return "unknown";
}

/// Why the solver stopped.
enum class Status {
  not_run,                 ///< solve() has not run
  converged_function,      ///< |F_old - F_new| <= function_tolerance * F_old on an accepted step
  converged_gradient,      ///< max_i |x (-) P(x (+) -g)|_i <= gradient_tolerance
  converged_parameter,     ///< |d| <= parameter_tolerance * (|x| + parameter_tolerance)
  trust_region_too_small,  ///< the radius mu fell below min_trust_region_radius (no progress possible)
  max_iterations,          ///< max_iterations reached
  user_failure,            ///< a functor failed at the starting point
  numerical_failure,       ///< non-finite cost at the start, or too many invalid steps in a row
  user_abort,              ///< the iteration callback returned false
  invalid_problem,         ///< the problem or options cannot be solved as given (see message)
};

inline const char* to_string(Status s) {
  switch (s) {
    case Status::not_run: return "not_run";
    case Status::converged_function: return "converged_function";
    case Status::converged_gradient: return "converged_gradient";
    case Status::converged_parameter: return "converged_parameter";
    case Status::trust_region_too_small: return "trust_region_too_small";
    case Status::max_iterations: return "max_iterations";
    case Status::user_failure: return "user_failure";
    case Status::numerical_failure: return "numerical_failure";
    case Status::user_abort: return "user_abort";
    case Status::invalid_problem: return "invalid_problem";
  }
  return "unknown";
}

/// State after one iteration, handed to the callback.
struct IterationSummary {
  int iteration{0};
  double cost{0};                 ///< cost after the iteration (the old one when the step was rejected)
  double cost_change{0};          ///< actual decrease of the trial step
  double model_cost_change{0};    ///< decrease predicted by the linear model
  double relative_decrease{0};    ///< cost_change / model_cost_change
  double damping_share{0};        ///< part of model_cost_change due to the damping, d^T (D / mu) d / (L(0) - L(d))
  double gradient_max_norm{0};
  double step_norm{0};
  double trust_region_radius{0};  ///< mu after the update
  bool step_accepted{false};
  int linear_iterations{0};       ///< conjugate-gradient iterations (schur_pcg), else 0
};

/// Solver options. Tolerances follow Ceres's definitions (see Status). The defaults suit bundle
/// adjustment (a few digits of cost); certified-accuracy fits such as the NIST StRD problems want
/// function, gradient and parameter tolerances of 1e-13 to 1e-15 and about 1000 iterations.
struct Options {
  int max_iterations{200};                      ///< the paper's limit for OBA
  double function_tolerance{1e-6};              ///< |dF| / F
  double gradient_tolerance{1e-10};             ///< max norm of the projected gradient step
  double parameter_tolerance{1e-8};             ///< |d| / (|x| + parameter_tolerance)
  double initial_trust_region_radius{1e4};      ///< mu_0: the damping is D / mu
  double max_trust_region_radius{1e16};
  double min_trust_region_radius{1e-32};
  double min_relative_decrease{1e-3};           ///< a step is accepted when rho exceeds this
  double min_lm_diagonal{1e-6};                 ///< D = clamp(diag(J^T J), min, max)
  double max_lm_diagonal{1e32};
  /// Geodesic acceleration (Transtrum & Sethna 2012): each step v gets the second-order correction
  /// a / 2 along the geodesic, a = -(J^T J + D / mu)^-1 J^T r_vv with r_vv the second directional
  /// derivative by finite differences (one more residual evaluation and one more back-substitution
  /// per iteration); a step with 2 |a|_D / |v|_D > max_acceleration_ratio is rejected as too curved.
  bool geodesic_acceleration{false};
  double geodesic_step{0.1};                    ///< h of r_vv = 2/h ((r(x (+) h v) - r(x)) / h - J v)
  double max_acceleration_ratio{0.75};          ///< alpha of the curvature test
  /// When a solve without geodesic acceleration ends with a coordinate whose Jacobian column has
  /// vanished (its norm below 1e-8 of its first value: a parameter that ran off to where the model
  /// no longer depends on it), solve again from the start with geodesic acceleration, with the
  /// iterations left, and keep the result of lower cost (Summary::restarted).
  bool restart_on_vanished_column{true};
  int max_consecutive_invalid_steps{5};         ///< failed linear solves / evaluations in a row
  /// The function tolerance ends a solve only on a step whose own (Gauss-Newton) model decrease
  /// 1/2 |J d|^2 is at least this share of the predicted decrease: a short, damping-dominated
  /// step across a plateau is no evidence of a minimum (docs/solver.md). 0: Ceres's plain test.
  double min_gauss_newton_share{1e-3};
  /// After an accepted step, evaluate the next trial point with its Jacobians into a second
  /// buffer: when it is accepted too (the common case) the residual-only evaluation at the trial
  /// point and the Jacobian evaluation at the accepted one become one evaluation. After a rejected
  /// step trial points are evaluated without Jacobians until a step is accepted again. The steps
  /// are the same either way; the cost is a second Jacobian buffer.
  bool jacobians_at_trial_points{true};
  bool jacobi_scaling{true};                    ///< scale columns by 1 / (1 + |J_col|)
  LinearSolverType linear_solver{LinearSolverType::dense_normal};
  int max_linear_iterations{500};               ///< conjugate gradients (schur_pcg)
  /// schur_pcg's CG stops at |r| <= linear_residual_tolerance |rhs| (0: test off).
  double linear_residual_tolerance{1e-9};
  /// schur_pcg's CG stops when i (Q_i - Q_{i-1}) / Q_i < linear_model_tolerance, Q_i its quadratic
  /// model after iteration i (Nash and Sofer's test, Ceres's eta; 0: test off). The step is then
  /// inexact; its model decrease is computed from J d.
  double linear_model_tolerance{0};
  int num_threads{1};                           ///< > 1: residuals and Jacobians evaluated in parallel
  /// Called after every iteration; returning false stops the solve with Status::user_abort.
  std::function<bool(const IterationSummary&)> callback;

  /// True when every option is in range; otherwise `why` says which is not.
  bool is_valid(std::string* why = nullptr) const {
    auto fail = [&](const char* msg) {
      if (why != nullptr) *why = msg;
      return false;
    };
    if (max_iterations < 0) return fail("max_iterations must be >= 0");
    if (!(function_tolerance >= 0) || !(gradient_tolerance >= 0) || !(parameter_tolerance >= 0)) {
      return fail("tolerances must be >= 0");
    }
    if (!(initial_trust_region_radius > 0) || !(max_trust_region_radius >= initial_trust_region_radius) ||
        !(min_trust_region_radius > 0) || !(min_trust_region_radius <= initial_trust_region_radius)) {
      return fail("need 0 < min_trust_region_radius <= initial_trust_region_radius <= max_trust_region_radius");
    }
    if (!(min_relative_decrease > 0) || !(min_relative_decrease < 1)) return fail("min_relative_decrease must be in (0, 1)");
    if (!(min_lm_diagonal > 0) || !(max_lm_diagonal >= min_lm_diagonal)) {
      return fail("need 0 < min_lm_diagonal <= max_lm_diagonal");
    }
    if (max_consecutive_invalid_steps < 1) return fail("max_consecutive_invalid_steps must be >= 1");
    if (!(min_gauss_newton_share >= 0) || !(min_gauss_newton_share < 1)) return fail("min_gauss_newton_share must be in [0, 1)");
    if (max_linear_iterations < 1) return fail("max_linear_iterations must be >= 1");
    if (!(linear_residual_tolerance >= 0) || !(linear_residual_tolerance < 1)) {
      return fail("linear_residual_tolerance must be in [0, 1)");
    }
    if (!(linear_model_tolerance >= 0) || !(linear_model_tolerance < 1)) return fail("linear_model_tolerance must be in [0, 1)");
    if (num_threads < 1) return fail("num_threads must be >= 1");
    if (!(geodesic_step > 0) || !(max_acceleration_ratio > 0)) return fail("need geodesic_step > 0, max_acceleration_ratio > 0");
    return true;
  }
};

/// What solve() did. Every field has a defined value, also when the solve could not start.
struct Summary {
  Status status{Status::not_run};
  std::string message;
  LinearSolverType linear_solver{LinearSolverType::dense_normal};
  double initial_cost{std::numeric_limits<double>::quiet_NaN()};
  double final_cost{std::numeric_limits<double>::quiet_NaN()};
  int iterations{0};               ///< of both solves when restarted
  bool restarted{false};           ///< solved again with geodesic acceleration (Options::restart_on_vanished_column)
  int successful_steps{0};
  int unsuccessful_steps{0};
  int residual_evaluations{0};
  int jacobian_evaluations{0};
  int linear_iterations{0};
  int num_parameter_blocks{0};
  int num_parameters{0};          ///< free tangent dimensions
  int num_eliminated_blocks{0};   ///< Schur e-blocks
  int num_residuals{0};
  double total_time_s{0};
  double evaluation_time_s{0};
  double linear_solver_time_s{0};

  /// True when the parameters hold a usable result: a convergence test or the iteration limit.
  bool is_usable() const {
    return status == Status::converged_function || status == Status::converged_gradient ||
           status == Status::converged_parameter || status == Status::trust_region_too_small ||
           status == Status::max_iterations || status == Status::user_abort;
  }
  bool converged() const {
    return status == Status::converged_function || status == Status::converged_gradient ||
           status == Status::converged_parameter;
  }
};

}  // namespace badet::solver
