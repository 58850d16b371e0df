// Evaluation of a Problem at a state vector: the step layout (c-blocks, then eliminated
// e-blocks), residuals, tangent-space Jacobians in the block layout the linear solvers use, and
// the manifold operations on whole states. Shared by the native LM and the NLopt backend.
#pragma once

#include <algorithm>
#include <cmath>
#include <string>
#include <thread>
#include <type_traits>
#include <vector>

#include <Eigen/Core>

#include "badet/solver/linear_solver.hpp"
#include "badet/solver/problem.hpp"

namespace badet::solver {

class Evaluator {
 public:
  /// Lays out the problem. With `schur`, blocks marked set_eliminate (else every free Euclidean
  /// 3-vector that no residual block shares with another) are ordered last as e-blocks. Returns an
  /// error message, empty on success.
  std::string setup(Problem& problem, bool schur, int num_threads) {
    problem_ = &problem;
    num_threads_ = num_threads;
    auto& blocks = problem.parameter_blocks();
    auto& groups = problem.groups();
    if (problem.num_residual_blocks() == 0) return "the problem has no residual blocks";
    auto block_of = [&](const ResidualGroupBase& g, std::size_t k, int i) {
      return static_cast<std::size_t>(g.parameter_index[k * static_cast<std::size_t>(g.num_parameters()) + static_cast<std::size_t>(i)]);
    };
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
          for (std::size_t k = 0; k < g->size(); ++k) {
            int seen = 0;
            for (int i = 0; i < g->num_parameters(); ++i) {
              const auto b = block_of(*g, k, i);
              if (is_e[b] && ++seen > 1) is_e[b] = 0;
            }
          }
        }
      }
      for (const auto& g : groups) {
        for (std::size_t k = 0; k < g->size(); ++k) {
          int seen = 0;
          for (int i = 0; i < g->num_parameters(); ++i) seen += is_e[block_of(*g, k, i)];
          if (seen > 1) return "a residual block touches two eliminated blocks; the Schur solvers need at most one";
        }
      }
    }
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

    int row = 0;
    int value = 0;
    layout_.row.clear();
    layout_.rows.clear();
    layout_.entry_begin.assign(1, 0);
    layout_.entries.clear();
    group_rows_.clear();
    for (auto& g : groups) {
      const auto P = static_cast<std::size_t>(g->num_parameters());
      const int m = g->num_residuals();
      group_rows_.push_back(row);
      g->jacobian_offset.assign(g->size() * P, -1);
      for (std::size_t k = 0; k < g->size(); ++k) {
        layout_.row.push_back(row);
        layout_.rows.push_back(m);
        for (std::size_t i = 0; i < P; ++i) {
          const auto pi = block_of(*g, k, static_cast<int>(i));
          const auto& b = blocks[pi];
          if (b.tangent_offset < 0) continue;
          g->jacobian_offset[k * P + i] = value;
          layout_.entries.push_back({static_cast<int>(pi), b.tangent_offset, b.tangent, value});
          value += m * b.tangent;
        }
        layout_.entry_begin.push_back(static_cast<int>(layout_.entries.size()));
        row += m;
      }
    }
    layout_.num_rows = row;
    layout_.num_values = value;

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
    jacobians_.setZero(layout_.num_values);
    spare_jacobians_.resize(0);
    return {};
  }

  /// Allocates the second Jacobian buffer of evaluate(..., into_spare = true); every value is
  /// written by the evaluation before it is read.
  void reserve_spare_jacobians() { spare_jacobians_.resize(layout_.num_values); }
  /// Makes the second buffer's Jacobians the current ones (and the current ones the spare).
  void swap_jacobians() { jacobians_.swap(spare_jacobians_); }

  /// Residuals into `r` (and, when asked, Jacobians into jacobians(), or into the spare buffer
  /// when `into_spare`) at state x; adds nothing to `cost` beyond 1/2 sum rho.
  EvalResult evaluate(const Eigen::VectorXd& x, bool with_jacobians, double& cost, Eigen::VectorXd& r,
                      bool into_spare = false) {
    const auto& blocks = problem_->parameter_blocks();
    if (with_jacobians) {
      for (std::size_t i = 0; i < blocks.size(); ++i) {
        if (plus_offset_[i] >= 0) {
          blocks[i].manifold.plus_jacobian(x.data() + blocks[i].state_offset, plus_values_.data() + plus_offset_[i],
                                           blocks[i].size);
        }
      }
    }
    cost = 0;
    EvalResult result = EvalResult::ok;
    const auto& groups = problem_->groups();
    for (std::size_t gi = 0; gi < groups.size() && result == EvalResult::ok; ++gi) {
      const auto& g = *groups[gi];
      const EvaluationContext ctx{x.data(), &blocks, plus_values_.data(), plus_offset_.data(),
                                  r.data() + group_rows_[gi], !with_jacobians ? nullptr
                                                              : into_spare ? spare_jacobians_.data()
                                                                           : jacobians_.data()};
      result = num_threads_ > 1 ? evaluate_parallel(g, ctx, cost) : g.evaluate(0, g.size(), ctx, cost);
    }
    if (result == EvalResult::ok && !std::isfinite(cost)) result = EvalResult::not_finite;
    return result;
  }

  /// Calls f(J, row, entry) for every Jacobian block: J maps the row-major rows x cols block of
  /// the value buffer, at compile-time sizes for 2-row blocks of the common widths
  /// (detail::with_block_shape); row is the block's first residual row.
  template <class F>
  void for_each_block(F&& f) {
    const auto& L = layout_;
    for (int b = 0; b < L.num_residual_blocks(); ++b) {
      const auto ub = static_cast<std::size_t>(b);
      const int rows = L.rows[ub];
      for (int i = L.entry_begin[ub]; i < L.entry_begin[ub + 1]; ++i) {
        const auto& e = L.entries[static_cast<std::size_t>(i)];
        detail::with_block_shape(rows, e.cols, [&](auto R, auto C) {
          Eigen::Map<Eigen::Matrix<double, decltype(R)::value, decltype(C)::value, Eigen::RowMajor>> J(
              jacobians_.data() + e.value, rows, e.cols);
          f(J, L.row[ub], e);
        });
      }
    }
  }

  /// g = J^T r over the current Jacobian values.
  void gradient(const Eigen::VectorXd& r, Eigen::VectorXd& g) {
    g.setZero();
    for_each_block([&](const auto& J, int row, const JacobianLayout::Entry& e) { detail::add_block_gradient(J, r.data(), row, e.col, g); });
  }

  /// The state vector from the caller's parameter memory, and back (free blocks only).
  void read_state(Eigen::VectorXd& x) const {
    x.resize(problem_->state_size());
    for (const auto& b : problem_->parameter_blocks()) std::copy(b.user, b.user + b.size, x.data() + b.state_offset);
  }
  void write_state(const Eigen::VectorXd& x) const {
    for (const auto& b : problem_->parameter_blocks()) {
      if (!b.constant) std::copy(x.data() + b.state_offset, x.data() + b.state_offset + b.size, b.user);
    }
  }

  /// out = x (+) d over every free block.
  void plus(const Eigen::VectorXd& x, const Eigen::VectorXd& d, Eigen::VectorXd& out) const {
    out = x;
    for (const auto& b : problem_->parameter_blocks()) {
      if (b.tangent_offset < 0) continue;
      b.manifold.plus(x.data() + b.state_offset, d.data() + b.tangent_offset, out.data() + b.state_offset, b.size);
    }
  }
  /// d = y (-) x over every free block.
  void minus(const Eigen::VectorXd& y, const Eigen::VectorXd& x, Eigen::VectorXd& d) const {
    for (const auto& b : problem_->parameter_blocks()) {
      if (b.tangent_offset < 0) continue;
      b.manifold.minus(y.data() + b.state_offset, x.data() + b.state_offset, d.data() + b.tangent_offset, b.size);
    }
  }
  /// Clamps bounded coordinates into their bounds.
  void project(Eigen::VectorXd& x) const {
    if (!has_bounds_) return;
    for (const auto& b : problem_->parameter_blocks()) {
      if (!b.has_bounds()) continue;
      for (int i = 0; i < b.size; ++i) {
        double& v = x[b.state_offset + i];
        v = std::clamp(v, b.lower[static_cast<std::size_t>(i)], b.upper[static_cast<std::size_t>(i)]);
      }
    }
  }

  const JacobianLayout& layout() const { return layout_; }
  const std::vector<int>& e_index() const { return e_index_; }
  int num_eliminated() const { return num_e_; }
  bool has_bounds() const { return has_bounds_; }
  Eigen::VectorXd& jacobians() { return jacobians_; }
  const Problem& problem() const { return *problem_; }

 private:
  // Splits a group into num_threads contiguous chunks; costs are summed in chunk order, so the
  // result does not depend on thread timing. (Starting the threads allocates.)
  EvalResult evaluate_parallel(const ResidualGroupBase& g, const EvaluationContext& ctx, double& cost) const {
    const std::size_t n = g.size();
    const auto T = static_cast<std::size_t>(num_threads_);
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

  Problem* problem_{nullptr};
  int num_threads_{1};
  JacobianLayout layout_;
  std::vector<int> e_index_;
  int num_e_{0};
  std::vector<int> group_rows_;
  std::vector<int> plus_offset_;
  bool has_bounds_{false};
  Eigen::VectorXd plus_values_, jacobians_, spare_jacobians_;
};

}  // namespace badet::solver
