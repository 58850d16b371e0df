// The NLopt backend minimises the same cost: L-BFGS with the exact gradient (also through SE3
// manifolds) and a derivative-free method reach the native LM's optimum.
#include <cmath>
#include <random>

#include <doctest/doctest.h>

#include "badet/nlopt/solver.hpp"
#include "badet/solver/levenberg_marquardt.hpp"
#include "solver_test_problems.hpp"

namespace bs = badet::solver;
namespace nb = badet::nlopt_backend;

using badet::test::ExpResidual;

TEST_CASE("NLopt L-BFGS and BOBYQA reach the LM optimum of a curve fit") {
  std::mt19937_64 rng(5);
  std::normal_distribution<double> n(0.0, 0.01);
  std::vector<std::pair<double, double>> data;
  for (int i = 0; i < 40; ++i) data.emplace_back(0.05 * i, 2.0 * std::exp(-1.3 * 0.05 * i) + 0.5 + n(rng));
  auto build = [&](std::array<double, 3>& p, bs::Problem& problem) {
    for (const auto& [x, y] : data) problem.add_autodiff_residual<1, 3>(ExpResidual{x, y}, bs::Loss::trivial(), p.data());
  };
  std::array<double, 3> ref{1.0, 0.0, 0.0};
  bs::Problem pr;
  build(ref, pr);
  bs::Options o;
  o.function_tolerance = 1e-14;
  o.linear_solver = bs::LinearSolverType::dense_qr;
  const auto lm = bs::solve(o, pr);
  for (const auto algo : {nb::Algorithm::lbfgs, nb::Algorithm::bobyqa}) {
    std::array<double, 3> p{1.0, 0.0, 0.0};
    bs::Problem problem;
    build(p, problem);
    nb::Options no;
    no.algorithm = algo;
    const auto s = nb::solve_with_nlopt(no, problem);
    CAPTURE(s.message);
    CHECK(s.is_usable());
    CHECK(s.final_cost == doctest::Approx(lm.final_cost).epsilon(1e-5));
    for (std::size_t i = 0; i < 3; ++i) CHECK(p[i] == doctest::Approx(ref[i]).epsilon(1e-3));
  }
  CHECK(nb::parse_algorithm("sbplx").has_value());
  CHECK_FALSE(nb::parse_algorithm("lbfgs2").has_value());
}

TEST_CASE("NLopt L-BFGS through SE3 manifolds reaches the LM optimum of bundle adjustment") {
  badet::test::SyntheticBA a(4, 25, 31), b(4, 25, 31);
  bs::Problem pa, pb;
  a.add_to(pa);
  b.add_to(pb);
  bs::Options o;
  o.function_tolerance = 1e-14;
  const auto lm = bs::solve(o, pa);
  nb::Options no;
  no.function_tolerance = 1e-15;
  const auto s = nb::solve_with_nlopt(no, pb);
  CAPTURE(s.message);
  CHECK(s.is_usable());
  CHECK(s.final_cost == doctest::Approx(lm.final_cost).epsilon(1e-4));
}
