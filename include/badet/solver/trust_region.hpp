// The trust-region Levenberg-Marquardt loop, written once for the generic solver
// (levenberg_marquardt.hpp) and OBA's specialised one (oba/solver.hpp), and its rules: the radius
// mu (the damping is D / mu) and its update after each step, the count of invalid steps, step
// acceptance, the stopping tests, the iteration callback and the Summary's counts. What a step is
// (the linear algebra that gives it, the evaluation of the trial point, the linearisation at an
// accepted one) is the model's: a type that satisfies TrustRegionModel.
//
// Radius update (Nielsen 1999, as Ceres's LEVENBERG_MARQUARDT strategy): an accepted step with
// gain ratio rho = (F(x) - F(x')) / (L(0) - L(d)) > min_relative_decrease sets
// mu <- min(max_radius, mu / max(1/3, 1 - (2 rho - 1)^3)) and nu <- 2; a rejected one, a trial
// point that cannot be evaluated or an invalid step (failed linear solve, model that does not
// decrease) sets mu <- mu / nu and nu <- 2 nu.
#pragma once

#include <algorithm>
#include <chrono>
#include <cmath>
#include <concepts>

#include "badet/solver/options.hpp"

namespace badet::solver {

/// The settings of a trust region, as the solvers' options give them.
struct TrustRegionSettings {
  double initial_radius{1e4};
  double max_radius{1e16};
  double min_radius{1e-32};
  double min_relative_decrease{1e-3};  ///< a step is accepted when rho exceeds this
  int max_consecutive_invalid_steps{5};
};

/// The trust-region settings of solver options.
inline TrustRegionSettings trust_region_settings(const Options& o) {
  return {o.initial_trust_region_radius, o.max_trust_region_radius, o.min_trust_region_radius, o.min_relative_decrease,
          o.max_consecutive_invalid_steps};
}

/// The radius and the run of invalid steps of one solve.
class TrustRegion {
 public:
  explicit TrustRegion(const TrustRegionSettings& settings) : settings_(settings), mu_(settings.initial_radius) {}

  /// mu: the damped system is (J^T J + D / mu) d = -g.
  double radius() const { return mu_; }

  /// Whether a step of gain ratio rho is accepted.
  bool accepts(double rho) const { return rho > settings_.min_relative_decrease; }

  /// After an accepted step of gain ratio rho: Nielsen's update.
  void accepted(double rho) {
    const double factor = 1.0 - std::pow(2.0 * rho - 1.0, 3);
    mu_ = std::min(settings_.max_radius, mu_ / std::max(1.0 / 3.0, factor));
    nu_ = 2.0;
  }

  /// After a rejected step: the radius shrinks, faster each time in a row.
  void rejected() {
    mu_ /= nu_;
    nu_ *= 2.0;
  }

  /// A step that was evaluated (accepted or not, or whose trial point could not be evaluated)
  /// ends a run of invalid steps.
  void evaluated() { invalid_steps_ = 0; }

  /// A failed linear solve or a model that does not decrease: the radius shrinks. True when
  /// max_consecutive_invalid_steps such steps came in a row (the solve has failed).
  bool invalid() {
    ++invalid_steps_;
    rejected();
    return invalid_steps_ >= settings_.max_consecutive_invalid_steps;
  }

  /// The radius fell below min_radius: no step will change the point any more.
  bool too_small() const { return mu_ < settings_.min_radius; }

 private:
  TrustRegionSettings settings_;
  double mu_;
  double nu_{2.0};
  int invalid_steps_{0};
};

/// The step is negligible against the point: |d| <= tol (|x| + tol).
inline bool parameter_converged(double step_norm, double x_norm, double tolerance) {
  return step_norm <= tolerance * (x_norm + tolerance);
}

/// An accepted step lowered the cost by a negligible part of it: |dF| <= tol F.
inline bool function_converged(double cost_change, double old_cost, double tolerance) {
  return std::abs(cost_change) <= tolerance * old_cost;
}


/// What a model's step came to (TrustRegionModel::compute_step).
enum class StepResult {
  ok,          ///< a step to try
  failed,      ///< the linear solve failed: an invalid step
  too_curved,  ///< rejected before its trial point is evaluated (geodesic acceleration's test)
};

/// The decrease L(0) - L(d) of the model for a step, and its part d^T (D / mu) d bought by the
/// damping.
struct ModelDecrease {
  double total{0};
  double damping{0};
};

/// What evaluating a trial point gave.
struct TrialEvaluation {
  bool evaluated{false};       ///< the cost is finite and every functor succeeded
  bool with_jacobians{false};  ///< its Jacobians were evaluated too, into a spare buffer
};

/// What the trust-region loop asks of a problem. The model holds the current point x, the trial
/// point x', the (scaled) step d and the linearisation at x; each call below does one thing the
/// loop decides on:
///   compute_step(mu, it, s)     solve (J^T J + D / mu) d = -g at x; it.linear_iterations counts
///                               the iterative solver's steps; residual evaluations go to s
///   step_norm(), state_norm()   |d| (unscaled) and |x|, for the parameter test
///   model_decrease(mu)          L(0) - L(d) and its damping part (may form x' = x (+) d)
///   evaluate_trial(jac, F', s)  the cost F' at x' (with its Jacobians when jac and the model
///                               keeps a spare buffer for them)
///   accept_trial()              x <- x'
///   restore_point()             undoes accept_trial (x' <- x, x <- old x)
///   linearize_accepted(jac, F, ok, s, |g|)
///                               the linearisation at the accepted x (from the trial point's
///                               Jacobians when jac); may re-evaluate F; false (ok = false when a
///                               functor failed) when the Jacobians are not finite
template <class Model>
concept TrustRegionModel = requires(Model& m, double radius, IterationSummary& it, Summary& s, double& cost, bool& user_ok,
                                    double& gradient_norm, bool flag) {
  { m.compute_step(radius, it, s) } -> std::same_as<StepResult>;
  { m.step_norm() } -> std::convertible_to<double>;
  { m.state_norm() } -> std::convertible_to<double>;
  { m.model_decrease(radius) } -> std::same_as<ModelDecrease>;
  { m.evaluate_trial(flag, cost, s) } -> std::same_as<TrialEvaluation>;
  m.accept_trial();
  m.restore_point();
  { m.linearize_accepted(flag, cost, user_ok, s, gradient_norm) } -> std::same_as<bool>;
};

/// How a run of the loop ended.
struct LoopResult {
  Status status{Status::max_iterations};
  const char* message{""};
  double cost{0};
};

/// At most max_iterations Levenberg-Marquardt iterations of `model` from a point of cost `cost`
/// and projected gradient max norm `gradient_norm`, linearised there; counts go to s
/// (s.iterations, steps, evaluations, linear iterations and time). Options used: the trust-region
/// fields, the three tolerances, min_gauss_newton_share, jacobians_at_trial_points and callback.
template <TrustRegionModel Model>
LoopResult run_trust_region(Model& model, const Options& options, Summary& s, int max_iterations, double cost,
                            double gradient_norm) {
  using Clock = std::chrono::steady_clock;
  TrustRegion region(trust_region_settings(options));
  // Options::jacobians_at_trial_points: true while the last step was accepted.
  bool speculate = options.jacobians_at_trial_points;
  LoopResult out;
  out.message = "maximum number of iterations reached";
  if (gradient_norm <= options.gradient_tolerance) {
    out.status = Status::converged_gradient;
    out.message = "gradient tolerance reached at the starting point";
  }
  for (int iteration = 0; out.status == Status::max_iterations && iteration < max_iterations; ++iteration) {
    ++s.iterations;
    IterationSummary it;
    it.iteration = s.iterations;
    const auto t_lin = Clock::now();
    const StepResult step = model.compute_step(region.radius(), it, s);
    s.linear_solver_time_s += std::chrono::duration<double>(Clock::now() - t_lin).count();
    s.linear_iterations += it.linear_iterations;
    bool valid = step == StepResult::ok;
    ModelDecrease decrease;
    if (valid) {
      it.step_norm = model.step_norm();
      if (parameter_converged(it.step_norm, model.state_norm(), options.parameter_tolerance)) {
        out.status = Status::converged_parameter;
        out.message = "parameter tolerance reached";
        break;
      }
      decrease = model.model_decrease(region.radius());
      valid = decrease.total > 0 && std::isfinite(decrease.total);
    }
    double new_cost = 0;
    TrialEvaluation trial;
    if (valid) {
      // A step whose predicted decrease is already below the function tolerance will most likely
      // end the solve, which then does not need the trial point's Jacobians.
      const bool likely_last = decrease.total <= options.function_tolerance * cost;
      trial = model.evaluate_trial(speculate && !likely_last, new_cost, s);
    }
    if (step == StepResult::too_curved) {
      ++s.unsuccessful_steps;
      region.rejected();
    } else if (valid && !trial.evaluated) {
      // A trial point where a functor fails or the cost overflows is an ordinary rejected step
      // (as in Ceres): the radius shrinks and the solve goes on.
      region.evaluated();
      ++s.unsuccessful_steps;
      region.rejected();
    } else if (!valid) {
      ++s.unsuccessful_steps;
      if (region.invalid()) {
        out.status = Status::numerical_failure;
        out.message = "too many consecutive invalid steps (failed linear solves or non-decreasing models)";
      }
    } else {
      region.evaluated();
      it.cost_change = cost - new_cost;
      it.model_cost_change = decrease.total;
      it.relative_decrease = it.cost_change / decrease.total;
      it.damping_share = decrease.damping / decrease.total;
      if (region.accepts(it.relative_decrease)) {
        it.step_accepted = true;
        speculate = options.jacobians_at_trial_points;
        ++s.successful_steps;
        const double old_cost = cost;
        model.accept_trial();
        cost = new_cost;
        // A small decrease proves convergence only when the damping did not make the step small
        // (Options::min_gauss_newton_share).
        const bool gauss_newton_like = decrease.total - decrease.damping >= options.min_gauss_newton_share * decrease.total;
        if (function_converged(it.cost_change, old_cost, options.function_tolerance) && gauss_newton_like) {
          // Converged: keep the better point without paying for its Jacobian.
          out.status = Status::converged_function;
          out.message = "function tolerance reached";
        } else {
          bool user_ok = true;
          if (!model.linearize_accepted(trial.with_jacobians, cost, user_ok, s, gradient_norm)) {
            out.status = user_ok ? Status::numerical_failure : Status::user_failure;
            out.message = "Jacobian evaluation failed at an accepted point";
            model.restore_point();
            cost = old_cost;
            break;
          }
          region.accepted(it.relative_decrease);
          if (gradient_norm <= options.gradient_tolerance) {
            out.status = Status::converged_gradient;
            out.message = "gradient tolerance reached";
          }
        }
      } else {
        ++s.unsuccessful_steps;
        region.rejected();
      }
    }
    if (!it.step_accepted) speculate = false;
    if (out.status == Status::max_iterations && region.too_small()) {
      out.status = Status::trust_region_too_small;
      out.message = "trust region radius below min_trust_region_radius";
    }
    it.cost = cost;
    it.gradient_max_norm = gradient_norm;
    it.trust_region_radius = region.radius();
    if (options.callback && !options.callback(it)) {
      out.status = Status::user_abort;
      out.message = "stopped by the iteration callback";
    }
  }
  out.cost = cost;
  return out;
}

}  // namespace badet::solver
