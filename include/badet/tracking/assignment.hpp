// Rectangular linear assignment with a cost threshold: optimal (shortest augmenting paths,
// Jonker-Volgenant as in Crouse 2016 / scipy's linear_sum_assignment) and greedy.
//
// Problem: rows i and columns j of an n x m cost matrix C; a pair (i, j) is admissible when
// C(i, j) <= max_cost (and finite). Optimal solves: among the matchings of admissible pairs with
// the most pairs, the one of least total cost. It does so by giving inadmissible pairs a cost
// larger than any difference of admissible totals and dropping them from the result, the
// treatment of the KITTI devkit (its "max_cost"). Greedy takes admissible pairs in ascending cost
// (ties by row, then column) while both ends are free.
//
// A LinearAssignment object keeps its work buffers: once it has seen the largest problem, solving
// allocates nothing.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <limits>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "badet/common/error.hpp"

namespace badet::tracking {

/// A matched (row, column) pair.
struct AssignmentPair {
  int row{-1};
  int col{-1};
  friend bool operator==(const AssignmentPair&, const AssignmentPair&) = default;
};

enum class AssignmentMethod { optimal, greedy };

/// Reusable solver for rectangular assignment problems.
template <class Scalar = double>
class LinearAssignment {
 public:
  using CostMatrix = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>;

  /// Solves for `cost` (rows x cols) and writes the admissible matched pairs into `pairs`
  /// (cleared first), sorted by row. NaN costs are rejected; +inf marks an inadmissible pair.
  template <class Derived>
  void solve(const Eigen::MatrixBase<Derived>& cost, Scalar max_cost, AssignmentMethod method,
             std::vector<AssignmentPair>& pairs) {
    pairs.clear();
    const auto n = static_cast<int>(cost.rows());
    const auto m = static_cast<int>(cost.cols());
    for (int i = 0; i < n; ++i) {
      for (int j = 0; j < m; ++j) {
        if (std::isnan(static_cast<double>(cost(i, j)))) {
          detail::require(false, "LinearAssignment::solve",
                          "cost(" + std::to_string(i) + ", " + std::to_string(j) + ") is NaN");
        }
      }
    }
    detail::require(!std::isnan(static_cast<double>(max_cost)), "LinearAssignment::solve", "max_cost is NaN");
    if (n == 0 || m == 0) return;
    if (method == AssignmentMethod::greedy) {
      solve_greedy(cost, max_cost, pairs);
    } else {
      solve_optimal(cost, max_cost, pairs);
    }
  }

  /// Convenience form returning the pairs (allocates the result).
  template <class Derived>
  std::vector<AssignmentPair> solve(const Eigen::MatrixBase<Derived>& cost, Scalar max_cost,
                                    AssignmentMethod method = AssignmentMethod::optimal) {
    std::vector<AssignmentPair> pairs;
    solve(cost, max_cost, method, pairs);
    return pairs;
  }

 private:
  static bool admissible(Scalar c, Scalar max_cost) { return std::isfinite(static_cast<double>(c)) && c <= max_cost; }

  template <class Derived>
  void solve_greedy(const Eigen::MatrixBase<Derived>& cost, Scalar max_cost, std::vector<AssignmentPair>& pairs) {
    const auto n = static_cast<int>(cost.rows());
    const auto m = static_cast<int>(cost.cols());
    candidates_.clear();
    for (int i = 0; i < n; ++i) {
      for (int j = 0; j < m; ++j) {
        if (admissible(cost(i, j), max_cost)) candidates_.push_back({cost(i, j), i, j});
      }
    }
    std::sort(candidates_.begin(), candidates_.end(), [](const Candidate& a, const Candidate& b) {
      if (a.cost != b.cost) return a.cost < b.cost;
      if (a.row != b.row) return a.row < b.row;
      return a.col < b.col;
    });
    row_used_.assign(static_cast<std::size_t>(n), 0);
    col_used_.assign(static_cast<std::size_t>(m), 0);
    for (const auto& c : candidates_) {
      auto& ru = row_used_[static_cast<std::size_t>(c.row)];
      auto& cu = col_used_[static_cast<std::size_t>(c.col)];
      if (ru || cu) continue;
      ru = cu = 1;
      pairs.push_back({c.row, c.col});
    }
    std::sort(pairs.begin(), pairs.end(), [](const AssignmentPair& a, const AssignmentPair& b) { return a.row < b.row; });
  }

  template <class Derived>
  void solve_optimal(const Eigen::MatrixBase<Derived>& cost, Scalar max_cost, std::vector<AssignmentPair>& pairs) {
    const auto n = static_cast<int>(cost.rows());
    const auto m = static_cast<int>(cost.cols());
    const bool transpose = n > m;
    nr_ = transpose ? m : n;
    nc_ = transpose ? n : m;
    // Penalty for inadmissible pairs: above every admissible total difference.
    Scalar lo = std::numeric_limits<Scalar>::max();
    Scalar hi = std::numeric_limits<Scalar>::lowest();
    bool any = false;
    for (int i = 0; i < n; ++i) {
      for (int j = 0; j < m; ++j) {
        const Scalar c = cost(i, j);
        if (!admissible(c, max_cost)) continue;
        any = true;
        lo = std::min(lo, c);
        hi = std::max(hi, c);
      }
    }
    if (!any) return;
    const Scalar big = hi + (hi - lo + Scalar(1)) * Scalar(nr_ + 1);
    c_.resize(static_cast<std::size_t>(nr_) * static_cast<std::size_t>(nc_));
    for (int i = 0; i < n; ++i) {
      for (int j = 0; j < m; ++j) {
        const Scalar c = admissible(cost(i, j), max_cost) ? cost(i, j) : big;
        if (transpose) {
          c_[static_cast<std::size_t>(j) * static_cast<std::size_t>(nc_) + static_cast<std::size_t>(i)] = c;
        } else {
          c_[static_cast<std::size_t>(i) * static_cast<std::size_t>(nc_) + static_cast<std::size_t>(j)] = c;
        }
      }
    }
    shortest_path_augmenting();
    for (int r = 0; r < nr_; ++r) {
      const int col = col4row_[static_cast<std::size_t>(r)];
      const int i = transpose ? col : r;
      const int j = transpose ? r : col;
      if (admissible(cost(i, j), max_cost)) pairs.push_back({i, j});
    }
    std::sort(pairs.begin(), pairs.end(), [](const AssignmentPair& a, const AssignmentPair& b) { return a.row < b.row; });
  }

  Scalar at(int i, int j) const {
    return c_[static_cast<std::size_t>(i) * static_cast<std::size_t>(nc_) + static_cast<std::size_t>(j)];
  }

  // Full assignment of the nr_ <= nc_ rows of c_ (all entries finite).
  void shortest_path_augmenting() {
    const auto nr = static_cast<std::size_t>(nr_);
    const auto nc = static_cast<std::size_t>(nc_);
    u_.assign(nr, Scalar(0));
    v_.assign(nc, Scalar(0));
    spc_.resize(nc);
    path_.resize(nc);
    col4row_.assign(nr, -1);
    row4col_.assign(nc, -1);
    sr_.resize(nr);
    sc_.resize(nc);
    remaining_.resize(nc);
    for (int cur = 0; cur < nr_; ++cur) {
      Scalar min_val(0);
      const int sink = augmenting_path(cur, min_val);
      u_[static_cast<std::size_t>(cur)] += min_val;
      for (std::size_t i = 0; i < nr; ++i) {
        if (sr_[i] && static_cast<int>(i) != cur) {
          u_[i] += min_val - spc_[static_cast<std::size_t>(col4row_[i])];
        }
      }
      for (std::size_t j = 0; j < nc; ++j) {
        if (sc_[j]) v_[j] -= min_val - spc_[j];
      }
      int j = sink;
      while (true) {
        const int i = path_[static_cast<std::size_t>(j)];
        row4col_[static_cast<std::size_t>(j)] = i;
        std::swap(col4row_[static_cast<std::size_t>(i)], j);
        if (i == cur) break;
      }
    }
  }

  int augmenting_path(int cur, Scalar& min_val) {
    const auto nc = static_cast<std::size_t>(nc_);
    constexpr Scalar inf = std::numeric_limits<Scalar>::infinity();
    std::size_t num_remaining = nc;
    for (std::size_t it = 0; it < nc; ++it) remaining_[it] = static_cast<int>(nc - it - 1);
    std::fill(sr_.begin(), sr_.end(), 0);
    std::fill(sc_.begin(), sc_.end(), 0);
    std::fill(spc_.begin(), spc_.end(), inf);
    min_val = Scalar(0);
    int sink = -1;
    int i = cur;
    while (sink == -1) {
      std::size_t index = 0;
      Scalar lowest = inf;
      sr_[static_cast<std::size_t>(i)] = 1;
      for (std::size_t it = 0; it < num_remaining; ++it) {
        const auto j = static_cast<std::size_t>(remaining_[it]);
        const Scalar r = min_val + at(i, static_cast<int>(j)) - u_[static_cast<std::size_t>(i)] - v_[j];
        if (r < spc_[j]) {
          path_[j] = i;
          spc_[j] = r;
        }
        if (spc_[j] < lowest || (spc_[j] == lowest && row4col_[j] == -1)) {
          lowest = spc_[j];
          index = it;
        }
      }
      min_val = lowest;
      const auto j = static_cast<std::size_t>(remaining_[index]);
      if (row4col_[j] == -1) {
        sink = static_cast<int>(j);
      } else {
        i = row4col_[j];
      }
      sc_[j] = 1;
      remaining_[index] = remaining_[--num_remaining];
    }
    return sink;
  }

  struct Candidate {
    Scalar cost;
    int row;
    int col;
  };

  int nr_{0};
  int nc_{0};
  std::vector<Scalar> c_, u_, v_, spc_;
  std::vector<int> path_, col4row_, row4col_, remaining_;
  std::vector<char> sr_, sc_, row_used_, col_used_;
  std::vector<Candidate> candidates_;
};

/// One-shot optimal or greedy assignment of `cost` with admissible pairs cost <= max_cost.
template <class Derived>
std::vector<AssignmentPair> linear_assignment(const Eigen::MatrixBase<Derived>& cost, typename Derived::Scalar max_cost,
                                              AssignmentMethod method = AssignmentMethod::optimal) {
  LinearAssignment<typename Derived::Scalar> solver;
  return solver.solve(cost, max_cost, method);
}

}  // namespace badet::tracking
