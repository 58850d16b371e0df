// The LM iteration loop allocates nothing: every global allocation is counted, and the count
// must not change between the first and the last iteration callback.

#include <doctest/doctest.h>

#include "badet/solver/levenberg_marquardt.hpp"
#include "alloc_counter.hpp"
#include "solver_test_problems.hpp"

TEST_CASE("no allocation inside the LM iterations, for every linear solver, with and without geodesic acceleration") {
  namespace bs = badet::solver;
  for (const bool geodesic : {false, true})
  for (const auto type : {bs::LinearSolverType::dense_normal, bs::LinearSolverType::dense_qr,
                          bs::LinearSolverType::schur_dense, bs::LinearSolverType::schur_sparse,
                          bs::LinearSolverType::schur_pcg}) {
    CAPTURE(bs::to_string(type));
    CAPTURE(geodesic);
    badet::test::SyntheticBA ba(6, 40, 11);
    bs::Problem problem;
    ba.add_to(problem, bs::Loss::huber(2.0));
    bs::Options options;
    options.linear_solver = type;
    options.function_tolerance = 1e-14;
    options.parameter_tolerance = 1e-14;
    options.max_iterations = 15;
    options.geodesic_acceleration = geodesic;
    badet::test::IterationAllocations allocs;
    options.callback = allocs.callback();
    bs::LevenbergMarquardt lm(problem, options);
    const auto summary = lm.solve();
    CHECK(summary.is_usable());
    CHECK(allocs.calls() >= 3);
    CHECK(allocs.between_first_and_last() == 0);
  }
}
