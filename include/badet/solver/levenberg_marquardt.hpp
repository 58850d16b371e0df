// Levenberg-Marquardt with a trust-region radius update (as Ceres's LEVENBERG_MARQUARDT
// strategy does: Moré 1978 / Nielsen 1999), Jacobi scaling, and the linear solvers of
// linear_solver.hpp. Minimises F(x) = 1/2 sum rho(|r_b(x)|^2) over the problem's free blocks.
//
// Each iteration solves (J^T J + diag(D) / mu) d = -J^T r on the scaled Jacobian, with
// D = clamp(diag(J^T J), min_lm_diagonal, max_lm_diagonal), takes x' = P(x (+) d) (P projects
// onto the bounds) and accepts it when rho = (F(x) - F(x')) / (L(0) - L(d)) > min_relative_decrease.
// Then mu <- mu / max(1/3, 1 - (2 rho - 1)^3), nu <- 2; else mu <- mu / nu, nu <- 2 nu.
//
// All buffers are allocated by the constructor; with num_threads = 1 an iteration allocates
// nothing (tests/test_solver_no_alloc.cpp proves it).
#pragma once

#include <algorithm>
#include <chrono>
#include <cmath>
#include <string>
#include <thread>
#include <vector>

#include <Eigen/Core>

#include "badet/solver/linear_solver.hpp"
#include "badet/solver/options.hpp"
#include "badet/solver/problem.hpp"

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
    s.num_parameters = layout_.num_cols;
    s.num_eliminated_blocks = num_e_;
    s.num_residuals = layout_.num_rows;
    auto finish = [&](Status status, std::string message) {
      s.status = status;
      s.message = std::move(message);
      s.total_time_s = std::chrono::duration<double>(Clock::now() - t_start).count();
      return s;
    };
    if (!setup_error_.empty()) return finish(Status::invalid_problem, setup_error_);

    const auto& blocks = problem_.parameter_blocks();
    for (const auto& b : blocks) {
      std::copy(b.user, b.user + b.size, x_.data() + b.state_offset);
    }
    if (!x_.allFinite()) return finish(Status::invalid_problem, "a parameter block holds a NaN or infinite value");
    project(x_);

    double cost = 0;
    bool user_ok = true;
    if (!evaluate(x_, true, cost, user_ok, s)) {
      s.initial_cost = cost;
      return finish(user_ok ? Status::numerical_failure : Status::user_failure,
                    user_ok ? "residuals or Jacobians are not finite at the starting point"
                            : "a cost functor failed at the starting point");
    }
    s.initial_cost = cost;
    s.final_cost = cost;
    prepare_jacobian();
    double gradient_norm = projected_gradient_max_norm();

    double mu = options_.initial_trust_region_radius;
    double nu = 2.0;
    int invalid_steps = 0;
    Status status = Status::max_iterations;
    std::string message = "maximum number of iterations reached";
    if (gradient_norm <= options_.gradient_tolerance) {
      status = Status::converged_gradient;
      message = "gradient tolerance reached at the starting point";
    }

    while (status == Status::max_iterations && s.iterations < options_.max_iterations) {
      ++s.iterations;
      IterationSummary it;
      it.iteration = s.iterations;
      const auto t_lin = Clock::now();
      const bool solved = linear_.solve(D_, mu, step_scaled_, it.linear_iterations);
      s.linear_solver_time_s += std::chrono::duration<double>(Clock::now() - t_lin).count();
      s.linear_iterations += it.linear_iterations;

      bool valid = solved;
      double model_change = 0;
      double new_cost = 0;
      if (valid) {
        step_ = step_scaled_.cwiseProduct(scale_);
        it.step_norm = step_.norm();
        if (it.step_norm <= options_.parameter_tolerance * (x_.norm() + options_.parameter_tolerance)) {
          status = Status::converged_parameter;
          message = "parameter tolerance reached";
          break;
        }
        plus(x_, step_, x_trial_);
        if (has_bounds_) {
          project(x_trial_);
          minus(x_trial_, x_, step_);
          step_scaled_ = step_.cwiseQuotient(scale_);
        }
        model_change = model_cost_change();
        valid = model_change > 0 && std::isfinite(model_change);
      }
      if (valid) {
        bool ok = true;
        valid = evaluate(x_trial_, false, new_cost, ok, s);
      }
      if (!valid) {
        ++invalid_steps;
        ++s.unsuccessful_steps;
        mu /= nu;
        nu *= 2.0;
        if (invalid_steps >= options_.max_consecutive_invalid_steps) {
          status = Status::numerical_failure;
          message = "too many consecutive invalid steps (failed linear solves or evaluations)";
        }
      } else {
        invalid_steps = 0;
        it.cost_change = cost - new_cost;
        it.model_cost_change = model_change;
        it.relative_decrease = it.cost_change / model_change;
        if (it.relative_decrease > options_.min_relative_decrease) {
          it.step_accepted = true;
          ++s.successful_steps;
          const double old_cost = cost;
          x_.swap(x_trial_);
          bool ok = true;
          if (!evaluate(x_, true, cost, ok, s)) {
            status = ok ? Status::numerical_failure : Status::user_failure;
            message = "Jacobian evaluation failed at an accepted point";
            x_.swap(x_trial_);
            cost = old_cost;
            break;
          }
          prepare_jacobian();
          gradient_norm = projected_gradient_max_norm();
          const double factor = 1.0 - std::pow(2.0 * it.relative_decrease - 1.0, 3);
          mu = std::min(options_.max_trust_region_radius, mu / std::max(1.0 / 3.0, factor));
          nu = 2.0;
          if (std::abs(old_cost - cost) <= options_.function_tolerance * old_cost) {
            status = Status::converged_function;
            message = "function tolerance reached";
          } else if (gradient_norm <= options_.gradient_tolerance) {
            status = Status::converged_gradient;
            message = "gradient tolerance reached";
          }
        } else {
          ++s.unsuccessful_steps;
          mu /= nu;
          nu *= 2.0;
        }
      }
      if (status == Status::max_iterations && mu < options_.min_trust_region_radius) {
        status = Status::trust_region_too_small;
        message = "trust region radius below min_trust_region_radius";
      }
      it.cost = cost;
      it.gradient_max_norm = gradient_norm;
      it.trust_region_radius = mu;
      if (options_.callback && !options_.callback(it)) {
        status = Status::user_abort;
        message = "stopped by the iteration callback";
      }
    }

    for (const auto& b : blocks) {
      if (!b.constant) std::copy(x_.data() + b.state_offset, x_.data() + b.state_offset + b.size, b.user);
    }
    s.final_cost = cost;
    return finish(status, message);
  }

  const JacobianLayout& layout() const { return layout_; }

 private:
  // Lays out the step (c-blocks, then e-blocks), the Jacobian values and the linear solver.
  std::string setup() {
    auto& blocks = problem_.parameter_blocks();
    auto& groups = problem_.groups();
    if (problem_.num_residual_blocks() == 0) return "the problem has no residual blocks";
    const bool schur = options_.linear_solver == LinearSolverType::schur_dense ||
                       options_.linear_solver == LinearSolverType::schur_sparse ||
                       options_.linear_solver == LinearSolverType::schur_pcg;
    // Which blocks are eliminated: the caller's marks, else every free 3-vector no residual
    // block has two of.
    std::vector<char> is_e(blocks.size(), 0);
    if (schur) {
      bool any_marked = false;
      for (std::size_t i = 0; i < blocks.size(); ++i) {
        if (blocks[i].eliminate && !blocks[i].constant) {
          if (blocks[i].tangent != 3) return "eliminated blocks must have tangent size 3";
          is_e[i] = 1;
          any_marked = true;
        }
      }
      if (!any_marked) {
        for (std::size_t i = 0; i < blocks.size(); ++i) {
          is_e[i] = !blocks[i].constant && blocks[i].tangent == 3 && blocks[i].manifold.kind == ManifoldKind::euclidean;
        }
        // A residual block touching two candidates keeps the first and frees the rest.
        for (const auto& g : groups) {
          const int P = g->num_parameters();
          for (std::size_t k = 0; k < g->size(); ++k) {
            int seen = 0;
            for (int i = 0; i < P; ++i) {
              const auto b = static_cast<std::size_t>(g->parameter_index[k * static_cast<std::size_t>(P) + static_cast<std::size_t>(i)]);
              if (is_e[b] && ++seen > 1) is_e[b] = 0;
            }
          }
        }
      }
      for (const auto& g : groups) {
        const int P = g->num_parameters();
        for (std::size_t k = 0; k < g->size(); ++k) {
          int seen = 0;
          for (int i = 0; i < P; ++i) {
            seen += is_e[static_cast<std::size_t>(g->parameter_index[k * static_cast<std::size_t>(P) + static_cast<std::size_t>(i)])];
          }
          if (seen > 1) return "a residual block touches two eliminated blocks; the Schur solvers need at most one";
        }
      }
    }
    // Step layout: c-blocks first, then e-blocks (3 columns each, in e order).
    int col = 0;
    e_index_.assign(blocks.size(), -1);
    for (std::size_t i = 0; i < blocks.size(); ++i) {
      blocks[i].tangent_offset = -1;
      if (!blocks[i].constant && !is_e[i]) {
        blocks[i].tangent_offset = col;
        col += blocks[i].tangent;
      }
    }
    layout_.num_cols_c = col;
    num_e_ = 0;
    for (std::size_t i = 0; i < blocks.size(); ++i) {
      if (!blocks[i].constant && is_e[i]) {
        blocks[i].tangent_offset = col;
        col += 3;
        e_index_[i] = num_e_++;
      }
    }
    layout_.num_cols = col;
    if (col == 0) return "every parameter block is constant";
    if (schur && num_e_ == 0) return "the Schur solvers found no block to eliminate (mark points with set_eliminate)";

    // Jacobian values per (residual block, free parameter), in group order.
    int row = 0;
    int value = 0;
    layout_.row.clear();
    layout_.rows.clear();
    layout_.entry_begin.assign(1, 0);
    layout_.entries.clear();
    group_rows_.clear();
    for (auto& g : groups) {
      const int P = g->num_parameters();
      const int m = g->num_residuals();
      group_rows_.push_back(row);
      g->jacobian_offset.assign(g->size() * static_cast<std::size_t>(P), -1);
      for (std::size_t k = 0; k < g->size(); ++k) {
        layout_.row.push_back(row);
        layout_.rows.push_back(m);
        for (int i = 0; i < P; ++i) {
          const auto pi = static_cast<std::size_t>(g->parameter_index[k * static_cast<std::size_t>(P) + static_cast<std::size_t>(i)]);
          const auto& b = blocks[pi];
          if (b.tangent_offset < 0) continue;
          g->jacobian_offset[k * static_cast<std::size_t>(P) + static_cast<std::size_t>(i)] = value;
          layout_.entries.push_back({static_cast<int>(pi), b.tangent_offset, b.tangent, value});
          value += m * b.tangent;
        }
        layout_.entry_begin.push_back(static_cast<int>(layout_.entries.size()));
        row += m;
      }
    }
    layout_.num_rows = row;
    layout_.num_values = value;

    // Plus Jacobians of the non-identity manifolds.
    plus_offset_.assign(blocks.size(), -1);
    int pj = 0;
    has_bounds_ = false;
    for (std::size_t i = 0; i < blocks.size(); ++i) {
      has_bounds_ = has_bounds_ || blocks[i].has_bounds();
      if (!blocks[i].manifold.is_identity_jacobian() && !blocks[i].constant) {
        plus_offset_[i] = pj;
        pj += blocks[i].size * blocks[i].tangent;
      }
    }
    plus_values_.setZero(pj);

    x_.setZero(problem_.state_size());
    x_trial_.setZero(problem_.state_size());
    residuals_.setZero(layout_.num_rows);
    trial_residuals_.setZero(layout_.num_rows);
    jacobians_.setZero(layout_.num_values);
    g_.setZero(layout_.num_cols);
    scale_.setOnes(layout_.num_cols);
    D_.setOnes(layout_.num_cols);
    step_.setZero(layout_.num_cols);
    step_scaled_.setZero(layout_.num_cols);
    Jd_.setZero(layout_.num_rows);
    linear_.setup(options_.linear_solver, layout_, e_index_, options_);
    return {};
  }

  // Residuals (and Jacobians) at x; false when a functor fails (user_ok = false) or a value is
  // not finite.
  bool evaluate(const Eigen::VectorXd& x, bool with_jacobians, double& cost, bool& user_ok, Summary& s) {
    const auto t0 = std::chrono::steady_clock::now();
    const auto& blocks = problem_.parameter_blocks();
    if (with_jacobians) {
      for (std::size_t i = 0; i < blocks.size(); ++i) {
        if (plus_offset_[i] >= 0) {
          blocks[i].manifold.plus_jacobian(x.data() + blocks[i].state_offset, plus_values_.data() + plus_offset_[i],
                                           blocks[i].size);
        }
      }
      ++s.jacobian_evaluations;
    } else {
      ++s.residual_evaluations;
    }
    Eigen::VectorXd& r = with_jacobians ? residuals_ : trial_residuals_;
    cost = 0;
    EvalResult result = EvalResult::ok;
    const auto& groups = problem_.groups();
    for (std::size_t gi = 0; gi < groups.size() && result == EvalResult::ok; ++gi) {
      const auto& g = *groups[gi];
      const EvaluationContext ctx{x.data(), &blocks, plus_values_.data(), plus_offset_.data(),
                                  r.data() + group_rows_[gi], with_jacobians ? jacobians_.data() : nullptr};
      result = options_.num_threads > 1 ? evaluate_parallel(g, ctx, cost) : g.evaluate(0, g.size(), ctx, cost);
    }
    if (result == EvalResult::ok && !std::isfinite(cost)) result = EvalResult::not_finite;
    user_ok = result != EvalResult::functor_failed;
    s.evaluation_time_s += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    return result == EvalResult::ok;
  }

  // Splits a group into num_threads contiguous chunks; costs are summed in chunk order, so the
  // result does not depend on thread timing.
  EvalResult evaluate_parallel(const ResidualGroupBase& g, const EvaluationContext& ctx, double& cost) const {
    const std::size_t n = g.size();
    const auto T = static_cast<std::size_t>(options_.num_threads);
    std::vector<double> costs(T, 0.0);
    std::vector<EvalResult> results(T, EvalResult::ok);
    std::vector<std::thread> threads;
    for (std::size_t t = 0; t < T; ++t) {
      const std::size_t begin = n * t / T;
      const std::size_t end = n * (t + 1) / T;
      threads.emplace_back([&, t, begin, end] { results[t] = g.evaluate(begin, end, ctx, costs[t]); });
    }
    for (auto& th : threads) th.join();
    for (std::size_t t = 0; t < T; ++t) {
      cost += costs[t];
      if (results[t] != EvalResult::ok) return results[t];
    }
    return EvalResult::ok;
  }

  // Jacobi scaling, the LM diagonal, the gradient, and the linear solver's mu-independent part.
  void prepare_jacobian() {
    const auto& L = layout_;
    D_.setZero();
    for (int b = 0; b < L.num_residual_blocks(); ++b) {
      const int rows = L.rows[static_cast<std::size_t>(b)];
      for (int i = L.entry_begin[static_cast<std::size_t>(b)]; i < L.entry_begin[static_cast<std::size_t>(b) + 1]; ++i) {
        const auto& e = L.entries[static_cast<std::size_t>(i)];
        const LinearSolver::ConstBlock J(jacobians_.data() + e.value, rows, e.cols);
        D_.segment(e.col, e.cols) += J.colwise().squaredNorm().transpose();
      }
    }
    if (options_.jacobi_scaling) {
      scale_ = (D_.cwiseSqrt().array() + 1.0).inverse().matrix();
      for (int b = 0; b < L.num_residual_blocks(); ++b) {
        const int rows = L.rows[static_cast<std::size_t>(b)];
        for (int i = L.entry_begin[static_cast<std::size_t>(b)]; i < L.entry_begin[static_cast<std::size_t>(b) + 1]; ++i) {
          const auto& e = L.entries[static_cast<std::size_t>(i)];
          Eigen::Map<LinearSolver::RowMat> J(jacobians_.data() + e.value, rows, e.cols);
          J = J * scale_.segment(e.col, e.cols).asDiagonal();
        }
      }
      D_ = D_.cwiseProduct(scale_).cwiseProduct(scale_);
    }
    D_ = D_.cwiseMax(options_.min_lm_diagonal).cwiseMin(options_.max_lm_diagonal);
    g_.setZero();
    for (int b = 0; b < L.num_residual_blocks(); ++b) {
      const int rows = L.rows[static_cast<std::size_t>(b)];
      const Eigen::Map<const Eigen::VectorXd> rb(residuals_.data() + L.row[static_cast<std::size_t>(b)], rows);
      for (int i = L.entry_begin[static_cast<std::size_t>(b)]; i < L.entry_begin[static_cast<std::size_t>(b) + 1]; ++i) {
        const auto& e = L.entries[static_cast<std::size_t>(i)];
        g_.segment(e.col, e.cols).noalias() += LinearSolver::ConstBlock(jacobians_.data() + e.value, rows, e.cols).transpose() * rb;
      }
    }
    linear_.build(jacobians_.data(), residuals_.data(), g_);
  }

  // L(0) - L(d) = -r^T J d - 1/2 |J d|^2 on the scaled Jacobian and step.
  double model_cost_change() {
    const auto& L = layout_;
    Jd_.setZero();
    for (int b = 0; b < L.num_residual_blocks(); ++b) {
      const int rows = L.rows[static_cast<std::size_t>(b)];
      auto seg = Jd_.segment(L.row[static_cast<std::size_t>(b)], rows);
      for (int i = L.entry_begin[static_cast<std::size_t>(b)]; i < L.entry_begin[static_cast<std::size_t>(b) + 1]; ++i) {
        const auto& e = L.entries[static_cast<std::size_t>(i)];
        seg.noalias() += LinearSolver::ConstBlock(jacobians_.data() + e.value, rows, e.cols) * step_scaled_.segment(e.col, e.cols);
      }
    }
    return -residuals_.dot(Jd_) - 0.5 * Jd_.squaredNorm();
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

  void plus(const Eigen::VectorXd& x, const Eigen::VectorXd& d, Eigen::VectorXd& out) const {
    out = x;
    for (const auto& b : problem_.parameter_blocks()) {
      if (b.tangent_offset < 0) continue;
      b.manifold.plus(x.data() + b.state_offset, d.data() + b.tangent_offset, out.data() + b.state_offset, b.size);
    }
  }
  void minus(const Eigen::VectorXd& y, const Eigen::VectorXd& x, Eigen::VectorXd& d) const {
    for (const auto& b : problem_.parameter_blocks()) {
      if (b.tangent_offset < 0) continue;
      b.manifold.minus(y.data() + b.state_offset, x.data() + b.state_offset, d.data() + b.tangent_offset, b.size);
    }
  }
  void project(Eigen::VectorXd& x) const {
    for (const auto& b : problem_.parameter_blocks()) {
      if (!b.has_bounds()) continue;
      for (int i = 0; i < b.size; ++i) {
        double& v = x[b.state_offset + i];
        v = std::clamp(v, b.lower[static_cast<std::size_t>(i)], b.upper[static_cast<std::size_t>(i)]);
      }
    }
  }

  Problem& problem_;
  Options options_;
  std::string setup_error_;
  JacobianLayout layout_;
  std::vector<int> e_index_;
  int num_e_{0};
  std::vector<int> group_rows_;
  std::vector<int> plus_offset_;
  bool has_bounds_{false};
  Eigen::VectorXd plus_values_;
  Eigen::VectorXd x_, x_trial_, residuals_, trial_residuals_, jacobians_, g_, scale_, D_, step_, step_scaled_, Jd_;
  LinearSolver linear_;
};

/// Solves `problem` from its current parameter values and writes the result back.
inline Summary solve(const Options& options, Problem& problem) {
  LevenbergMarquardt lm(problem, options);
  return lm.solve();
}

}  // namespace badet::solver
