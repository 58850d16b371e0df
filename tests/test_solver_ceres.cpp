// The Ceres backend solves the same badet problem to the same optimum as the native LM.
#include <doctest/doctest.h>

#include "badet/ceres/solver.hpp"
#include "badet/solver/levenberg_marquardt.hpp"
#include "solver_test_problems.hpp"

namespace bs = badet::solver;

TEST_CASE("Ceres backend and native LM reach the same optimum on bundle adjustment, with and without a loss") {
  for (const auto loss : {bs::Loss::trivial(), bs::Loss::huber(1.0)}) {
    for (const auto type : {bs::LinearSolverType::schur_dense, bs::LinearSolverType::schur_sparse,
                            bs::LinearSolverType::dense_qr}) {
      CAPTURE(bs::to_string(type));
      badet::test::SyntheticBA a(5, 30, 21), b(5, 30, 21);
      bs::Problem pa, pb;
      a.add_to(pa, loss);
      b.add_to(pb, loss);
      for (auto& X : a.points) pa.set_eliminate(X.data());
      for (auto& X : b.points) pb.set_eliminate(X.data());
      bs::Options o;
      o.linear_solver = type;
      o.function_tolerance = 1e-12;
      const auto native = bs::solve(o, pa);
      const auto ceres = badet::ceres_backend::solve_with_ceres(o, pb);
      CAPTURE(ceres.message);
      CHECK(native.converged());
      CHECK(ceres.is_usable());
      CHECK(ceres.initial_cost == doctest::Approx(native.initial_cost).epsilon(1e-12));
      CHECK(ceres.final_cost == doctest::Approx(native.final_cost).epsilon(1e-6));
      for (std::size_t j = 0; j < a.points.size(); ++j) {
        for (std::size_t k = 0; k < 3; ++k) CHECK(a.points[j][k] == doctest::Approx(b.points[j][k]).epsilon(1e-5));
      }
    }
  }
}

TEST_CASE("Ceres backend maps badet's losses and statuses") {
  CHECK(badet::ceres_backend::to_ceres(bs::Loss::trivial()) == nullptr);
  for (const auto& l : {bs::Loss::huber(2.0), bs::Loss::cauchy(2.0), bs::Loss::tukey(2.0), bs::Loss::soft_l1(2.0),
                        bs::Loss::arctan(2.0)}) {
    std::unique_ptr<ceres::LossFunction> c(badet::ceres_backend::to_ceres(l));
    REQUIRE(c != nullptr);
    for (double s : {0.5, 3.0, 9.0}) {
      double rb[3], rc[3];
      l.evaluate(s, rb);
      c->Evaluate(s, rc);
      for (int i = 0; i < 3; ++i) CHECK(rb[i] == doctest::Approx(rc[i]).epsilon(1e-12));
    }
  }
}
