// LinearAssignment against brute force on small random matrices (optimal: most admissible pairs,
// then least total cost; greedy: a naive reimplementation), hand-worked cases, bad input, and no
// allocation once the buffers have grown.
#include <algorithm>
#include <limits>
#include <random>
#include <vector>

#include <doctest/doctest.h>

#include "badet/tracking/assignment.hpp"
#include "alloc_counter.hpp"
#include "test_util.hpp"

namespace {

using Mat = Eigen::MatrixXd;
using badet::tracking::AssignmentMethod;
using badet::tracking::AssignmentPair;

struct Best {
  int count = 0;
  double cost = 0;
};

// Every partial injective map of rows to admissible columns, by recursion over rows.
void brute(const Mat& C, double max_cost, int row, std::vector<char>& used, int count, double cost, Best& best) {
  if (row == C.rows()) {
    if (count > best.count || (count == best.count && cost < best.cost)) best = {count, cost};
    return;
  }
  brute(C, max_cost, row + 1, used, count, cost, best);
  for (int j = 0; j < C.cols(); ++j) {
    if (used[static_cast<std::size_t>(j)] || !(C(row, j) <= max_cost)) continue;
    used[static_cast<std::size_t>(j)] = 1;
    brute(C, max_cost, row + 1, used, count + 1, cost + C(row, j), best);
    used[static_cast<std::size_t>(j)] = 0;
  }
}

std::vector<AssignmentPair> naive_greedy(const Mat& C, double max_cost) {
  std::vector<char> ru(static_cast<std::size_t>(C.rows()), 0), cu(static_cast<std::size_t>(C.cols()), 0);
  std::vector<AssignmentPair> out;
  while (true) {
    int bi = -1, bj = -1;
    double bc = std::numeric_limits<double>::infinity();
    for (int i = 0; i < C.rows(); ++i) {
      for (int j = 0; j < C.cols(); ++j) {
        if (ru[static_cast<std::size_t>(i)] || cu[static_cast<std::size_t>(j)] || !(C(i, j) <= max_cost)) continue;
        if (C(i, j) < bc) {
          bc = C(i, j);
          bi = i;
          bj = j;
        }
      }
    }
    if (bi < 0) break;
    ru[static_cast<std::size_t>(bi)] = cu[static_cast<std::size_t>(bj)] = 1;
    out.push_back({bi, bj});
  }
  std::sort(out.begin(), out.end(), [](auto& a, auto& b) { return a.row < b.row; });
  return out;
}

double total(const Mat& C, const std::vector<AssignmentPair>& p) {
  double s = 0;
  for (const auto& q : p) s += C(q.row, q.col);
  return s;
}

bool is_matching(const Mat& C, double max_cost, const std::vector<AssignmentPair>& p) {
  std::vector<char> ru(static_cast<std::size_t>(C.rows()), 0), cu(static_cast<std::size_t>(C.cols()), 0);
  for (const auto& q : p) {
    if (ru[static_cast<std::size_t>(q.row)]++ || cu[static_cast<std::size_t>(q.col)]++) return false;
    if (!(C(q.row, q.col) <= max_cost)) return false;
  }
  return true;
}

}  // namespace

TEST_CASE("optimal and greedy assignment match brute force on random rectangular matrices") {
  std::mt19937_64 rng(11);
  std::uniform_int_distribution<int> size(1, 6);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  badet::tracking::LinearAssignment<double> solver;
  std::vector<AssignmentPair> pairs;
  int cases_with_gated = 0;
  for (int c = 0; c < badet::test::num_cases(400); ++c) {
    const int n = size(rng);
    const int m = size(rng);
    Mat C = Mat::NullaryExpr(n, m, [&] { return u(rng); });
    const double max_cost = c % 3 == 0 ? 10.0 : u(rng) * 0.5 + 0.2;  // a third without gating
    if (c % 5 == 0) C(0, 0) = std::numeric_limits<double>::infinity();
    std::vector<char> used(static_cast<std::size_t>(m), 0);
    Best best;
    brute(C, max_cost, 0, used, 0, 0.0, best);
    solver.solve(C, max_cost, AssignmentMethod::optimal, pairs);
    REQUIRE(is_matching(C, max_cost, pairs));
    CHECK(static_cast<int>(pairs.size()) == best.count);
    CHECK(total(C, pairs) == doctest::Approx(best.cost).epsilon(1e-12));
    cases_with_gated += best.count < std::min(n, m) ? 1 : 0;

    solver.solve(C, max_cost, AssignmentMethod::greedy, pairs);
    CHECK(pairs == naive_greedy(C, max_cost));
  }
  CHECK(cases_with_gated > 25);  // the threshold was exercised
}

TEST_CASE("hand-worked 3 x 3: optimal 1 + 2 + 2 = 5, greedy 0 + 2 + 4 = 6") {
  Mat C(3, 3);
  C << 4, 1, 3,  //
      2, 0, 5,   //
      3, 2, 2;
  const auto opt = badet::tracking::linear_assignment(C, 100.0);
  REQUIRE(opt.size() == 3);
  CHECK(opt[0] == AssignmentPair{0, 1});
  CHECK(opt[1] == AssignmentPair{1, 0});
  CHECK(opt[2] == AssignmentPair{2, 2});
  CHECK(total(C, opt) == 5.0);
  const auto greedy = badet::tracking::linear_assignment(C, 100.0, AssignmentMethod::greedy);
  CHECK(total(C, greedy) == 6.0);
  // Gate at 2.5: (0,1), (1,0), (2,2) all admissible -> same; at 1.5 only (0,1), (1,1) are:
  // at most one of them, the cheaper (1,1).
  const auto gated = badet::tracking::linear_assignment(C, 1.5);
  REQUIRE(gated.size() == 1);
  CHECK(gated[0] == AssignmentPair{1, 1});
}

TEST_CASE("more admissible pairs beat a cheaper smaller matching, as with the devkit's max_cost") {
  // (0,0) alone costs -10; (0,1) + (1,0) cost -2 in total but match two pairs.
  Mat C(2, 2);
  C << -10, -1, -1, std::numeric_limits<double>::infinity();
  const auto p = badet::tracking::linear_assignment(C, 0.0);
  REQUIRE(p.size() == 2);
  CHECK(p[0] == AssignmentPair{0, 1});
  CHECK(p[1] == AssignmentPair{1, 0});
}

TEST_CASE("tall matrices, empty matrices, ties and bad input") {
  Mat tall(4, 2);
  tall << 5, 9, 1, 9, 9, 9, 9, 2;
  const auto p = badet::tracking::linear_assignment(tall, 100.0);
  REQUIRE(p.size() == 2);
  CHECK(p[0] == AssignmentPair{1, 0});
  CHECK(p[1] == AssignmentPair{3, 1});
  CHECK(badet::tracking::linear_assignment(Mat(0, 3), 1.0).empty());
  CHECK(badet::tracking::linear_assignment(Mat(3, 0), 1.0).empty());
  const Mat ties = Mat::Ones(3, 3);
  const auto g = badet::tracking::linear_assignment(ties, 1.0, AssignmentMethod::greedy);
  REQUIRE(g.size() == 3);
  CHECK(g[0] == AssignmentPair{0, 0});
  CHECK(g[2] == AssignmentPair{2, 2});
  CHECK(badet::tracking::linear_assignment(ties, 1.0) == badet::tracking::linear_assignment(ties, 1.0));
  Mat bad = Mat::Zero(2, 2);
  bad(1, 0) = std::numeric_limits<double>::quiet_NaN();
  CHECK_THROWS_WITH_AS(badet::tracking::linear_assignment(bad, 1.0), doctest::Contains("cost(1, 0) is NaN"),
                       std::invalid_argument);
  CHECK_THROWS_WITH_AS(badet::tracking::linear_assignment(Mat::Zero(2, 2), std::numeric_limits<double>::quiet_NaN()),
                       doctest::Contains("max_cost"), std::invalid_argument);
}

TEST_CASE("a reused solver allocates nothing once its buffers have grown") {
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  Mat C = Mat::NullaryExpr(12, 9, [&] { return u(rng); });
  Mat Ct = C.transpose();
  badet::tracking::LinearAssignment<double> solver;
  std::vector<AssignmentPair> pairs;
  pairs.reserve(16);
  for (auto method : {AssignmentMethod::optimal, AssignmentMethod::greedy}) {
    solver.solve(C, 0.5, method, pairs);
    solver.solve(Ct, 0.5, method, pairs);
  }
  const badet::test::AllocationScope allocs;
  double sink = 0;
  for (int k = 0; k < 50; ++k) {
    for (auto method : {AssignmentMethod::optimal, AssignmentMethod::greedy}) {
      solver.solve(C, 0.5, method, pairs);
      sink += total(C, pairs);
      solver.solve(Ct.topLeftCorner(5, 7), 0.7, method, pairs);
      sink += static_cast<double>(pairs.size());
    }
  }
  CHECK(allocs.count() == 0);
  CHECK(sink > 0);
}
