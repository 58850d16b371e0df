// The trust-region rules of Levenberg-Marquardt, written once for the generic solver
// (levenberg_marquardt.hpp) and OBA's specialised one (oba/solver.hpp): the radius mu (the damping
// is D / mu) and its update after each step, the count of invalid steps, and the stopping tests.
// Each loop keeps its own linear algebra and evaluation; what a step does to the radius and when a
// solve has converged are decided here.
//
// Radius update (Nielsen 1999, as Ceres's LEVENBERG_MARQUARDT strategy): an accepted step with
// gain ratio rho = (F(x) - F(x')) / (L(0) - L(d)) > min_relative_decrease sets
// mu <- min(max_radius, mu / max(1/3, 1 - (2 rho - 1)^3)) and nu <- 2; a rejected one, a trial
// point that cannot be evaluated or an invalid step (failed linear solve, model that does not
// decrease) sets mu <- mu / nu and nu <- 2 nu.
#pragma once

#include <algorithm>
#include <cmath>

namespace badet::solver {

/// The settings of a trust region, as the solvers' options give them.
struct TrustRegionSettings {
  double initial_radius{1e4};
  double max_radius{1e16};
  double min_radius{1e-32};
  double min_relative_decrease{1e-3};  ///< a step is accepted when rho exceeds this
  int max_consecutive_invalid_steps{5};
};

/// The settings of an options struct with the trust-region fields of solver::Options (as
/// oba::ObaOptions has them).
template <class SolverOptions>
TrustRegionSettings trust_region_settings(const SolverOptions& o) {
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

}  // namespace badet::solver
