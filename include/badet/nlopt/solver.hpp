// The NLopt backend (target badet::nlopt; NLopt 2.7): minimises the same F(x) = 1/2 sum rho(|r|^2)
// of a badet::solver::Problem with a general-purpose optimiser, for comparison with the
// least-squares solvers: L-BFGS with the exact gradient J^T r, or a derivative-free method.
//
// The variables are tangent vectors d of the free blocks at the start point x0, x = x0 (+) d, so
// manifolds need no special handling; the gradient in d is Jr(d)^T (J^T r), with Jr the right
// Jacobian of the block's group (identity for Euclidean and yaw_pose blocks).
#pragma once

#include <chrono>
#include <cmath>
#include <limits>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <nlopt.hpp>

#include "badet/geometry/se3.hpp"
#include "badet/geometry/so3.hpp"
#include "badet/solver/evaluator.hpp"
#include "badet/solver/options.hpp"
#include "badet/solver/problem.hpp"

namespace badet::nlopt_backend {

enum class Algorithm {
  lbfgs,       ///< NLOPT_LD_LBFGS: limited-memory BFGS with the exact gradient
  bobyqa,      ///< NLOPT_LN_BOBYQA: derivative-free, quadratic models
  sbplx,       ///< NLOPT_LN_SBPLX: derivative-free, subplex (Nelder-Mead on subspaces)
  neldermead,  ///< NLOPT_LN_NELDERMEAD
};

inline std::optional<Algorithm> parse_algorithm(std::string_view name) {
  if (name == "lbfgs") return Algorithm::lbfgs;
  if (name == "bobyqa") return Algorithm::bobyqa;
  if (name == "sbplx") return Algorithm::sbplx;
  if (name == "neldermead") return Algorithm::neldermead;
  return std::nullopt;
}

struct Options {
  Algorithm algorithm{Algorithm::lbfgs};
  int max_evaluations{100000};
  double function_tolerance{1e-12};   ///< NLopt ftol_rel: |dF| / |F|
  double parameter_tolerance{1e-10};  ///< NLopt xtol_rel: |dx_i| / |x_i|
  double initial_step{0.1};           ///< derivative-free methods: first step per tangent coordinate
};

namespace detail {

struct Objective {
  solver::Evaluator* eval;
  const Eigen::VectorXd* x0;
  Eigen::VectorXd x, d, r, g;
  int evaluations{0};
  bool failed{false};
  double failure_cost{std::numeric_limits<double>::max()};

  double operator()(const double* delta, double* grad) {
    ++evaluations;
    const int n = static_cast<int>(d.size());
    d = Eigen::Map<const Eigen::VectorXd>(delta, n);
    eval->plus(*x0, d, x);
    double cost = 0;
    if (eval->evaluate(x, grad != nullptr, cost, r) != solver::EvalResult::ok) {
      // NLopt's line searches break on infinite values; a failed point gets a large finite cost
      // (well above the start's) so that the search backs off from it.
      failed = true;
      if (grad != nullptr) Eigen::Map<Eigen::VectorXd>(grad, n).setZero();
      return failure_cost;
    }
    if (grad != nullptr) {
      eval->gradient(r, g);
      // Chain rule through x0 (+) d: the tangent at x moves by Jr(d) dd.
      for (const auto& b : eval->problem().parameter_blocks()) {
        if (b.tangent_offset < 0) continue;
        auto gb = g.segment(b.tangent_offset, b.tangent);
        const auto db = d.segment(b.tangent_offset, b.tangent);
        if (b.manifold.kind == solver::ManifoldKind::so3) {
          gb = SO3<double>::right_jacobian(db).transpose() * gb;
        } else if (b.manifold.kind == solver::ManifoldKind::se3) {
          gb = SE3<double>::right_jacobian(db).transpose() * gb;
        }
      }
      Eigen::Map<Eigen::VectorXd>(grad, n) = g;
    }
    return cost;
  }
};

inline double trampoline(unsigned, const double* x, double* grad, void* data) {
  return (*static_cast<Objective*>(data))(x, grad);
}

}  // namespace detail

/// Minimises the problem's cost with NLopt from the parameters' current values and writes the
/// result back. Summary::iterations counts objective evaluations.
inline solver::Summary solve_with_nlopt(const Options& options, solver::Problem& problem) {
  using Clock = std::chrono::steady_clock;
  const auto t0 = Clock::now();
  solver::Summary s;
  auto finish = [&](solver::Status st, std::string msg) {
    s.status = st;
    s.message = std::move(msg);
    s.total_time_s = std::chrono::duration<double>(Clock::now() - t0).count();
    return s;
  };
  if (options.max_evaluations < 1 || !(options.function_tolerance >= 0) || !(options.parameter_tolerance >= 0) ||
      !(options.initial_step > 0)) {
    return finish(solver::Status::invalid_problem, "invalid NLopt options");
  }
  solver::Evaluator eval;
  if (std::string err = eval.setup(problem, false, 1); !err.empty()) return finish(solver::Status::invalid_problem, err);
  const int n = eval.layout().num_cols;
  Eigen::VectorXd x0;
  eval.read_state(x0);
  if (!x0.allFinite()) return finish(solver::Status::invalid_problem, "a parameter block holds a NaN or infinite value");
  eval.project(x0);

  detail::Objective obj{&eval, &x0, x0, Eigen::VectorXd::Zero(n), Eigen::VectorXd::Zero(eval.layout().num_rows),
                        Eigen::VectorXd::Zero(n)};
  std::vector<double> d(static_cast<std::size_t>(n), 0.0);
  s.initial_cost = obj(d.data(), nullptr);
  s.num_parameters = n;
  s.num_residuals = eval.layout().num_rows;
  if (obj.failed) return finish(solver::Status::user_failure, "the cost cannot be evaluated at the starting point");
  obj.failure_cost = 1e3 * (1.0 + s.initial_cost);

  const nlopt::algorithm algo = options.algorithm == Algorithm::lbfgs    ? nlopt::LD_LBFGS
                                : options.algorithm == Algorithm::bobyqa ? nlopt::LN_BOBYQA
                                : options.algorithm == Algorithm::sbplx  ? nlopt::LN_SBPLX
                                                                         : nlopt::LN_NELDERMEAD;
  nlopt::opt opt(algo, static_cast<unsigned>(n));
  opt.set_min_objective(&detail::trampoline, &obj);
  opt.set_maxeval(options.max_evaluations);
  opt.set_ftol_rel(options.function_tolerance);
  opt.set_xtol_rel(options.parameter_tolerance);
  if (algo != nlopt::LD_LBFGS) opt.set_initial_step(options.initial_step);
  // Bounds on Euclidean coordinates become bounds on d.
  if (eval.has_bounds()) {
    std::vector<double> lo(static_cast<std::size_t>(n), -HUGE_VAL), hi(static_cast<std::size_t>(n), HUGE_VAL);
    for (const auto& b : problem.parameter_blocks()) {
      if (b.tangent_offset < 0 || !b.has_bounds()) continue;
      for (int i = 0; i < b.size; ++i) {
        const auto ui = static_cast<std::size_t>(b.tangent_offset + i);
        lo[ui] = b.lower[static_cast<std::size_t>(i)] - x0[b.state_offset + i];
        hi[ui] = b.upper[static_cast<std::size_t>(i)] - x0[b.state_offset + i];
      }
    }
    opt.set_lower_bounds(lo);
    opt.set_upper_bounds(hi);
  }
  double minf = s.initial_cost;
  solver::Status status = solver::Status::numerical_failure;
  std::string message;
  try {
    const nlopt::result res = opt.optimize(d, minf);
    switch (res) {
      case nlopt::FTOL_REACHED: status = solver::Status::converged_function; message = "nlopt: ftol_rel reached"; break;
      case nlopt::XTOL_REACHED: status = solver::Status::converged_parameter; message = "nlopt: xtol_rel reached"; break;
      case nlopt::MAXEVAL_REACHED: status = solver::Status::max_iterations; message = "nlopt: maxeval reached"; break;
      case nlopt::SUCCESS:
      case nlopt::STOPVAL_REACHED: status = solver::Status::converged_function; message = "nlopt: success"; break;
      default: status = solver::Status::numerical_failure; message = "nlopt: stopped with code " + std::to_string(res);
    }
  } catch (const nlopt::roundoff_limited&) {
    status = solver::Status::converged_function;
    message = "nlopt: roundoff limited (no further progress possible)";
  } catch (const std::exception& e) {
    status = solver::Status::numerical_failure;
    message = std::string("nlopt: ") + e.what();
  }
  // Write back the best point NLopt reports (it keeps the best d).
  Eigen::VectorXd x;
  eval.plus(x0, Eigen::Map<const Eigen::VectorXd>(d.data(), n), x);
  eval.write_state(x);
  s.final_cost = minf;
  s.iterations = obj.evaluations;
  s.residual_evaluations = obj.evaluations;
  return finish(status, message);
}

}  // namespace badet::nlopt_backend
