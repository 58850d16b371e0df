#include <filesystem>
#include <fstream>

#include <doctest/doctest.h>

#include "badet/solver/bal.hpp"
#include "badet/solver/levenberg_marquardt.hpp"
#include "test_util.hpp"

namespace bs = badet::solver;
namespace fs = std::filesystem;

TEST_CASE("the tiny BAL problem is solved to zero cost by every Schur variant and the dense solvers") {
  const auto data = badet::test::data_dir();
  const fs::path file = data ? *data / "bal" / "dubrovnik-3-7-pre.txt" : fs::path();
  if (!data || !fs::exists(file)) {
    MESSAGE("skipped: BAL data not found (set BADET_DATA_DIR)");
    return;
  }
  const bs::BalProblem original = bs::read_bal(file);
  CHECK(original.num_cameras() == 3);
  CHECK(original.num_points() == 7);
  CHECK(original.observations.size() == 19);
  for (const auto type : {bs::LinearSolverType::schur_dense, bs::LinearSolverType::schur_sparse,
                          bs::LinearSolverType::schur_pcg, bs::LinearSolverType::dense_normal,
                          bs::LinearSolverType::dense_qr}) {
    CAPTURE(bs::to_string(type));
    bs::BalProblem bal = original;
    bs::Problem problem;
    bs::add_bal_residuals(bal, problem);
    bs::Options o;
    o.linear_solver = type;
    const auto s = bs::solve(o, problem);
    CAPTURE(s.message);
    CHECK(s.initial_cost == doctest::Approx(2.764220e+03).epsilon(1e-6));
    CHECK(s.converged());
    CHECK(s.final_cost < 1e-10);
  }
}

TEST_CASE("read_bal rejects malformed files") {
  const fs::path dir = fs::temp_directory_path() / "badet_bal_test";
  fs::create_directories(dir);
  std::ofstream(dir / "truncated.txt") << "1 1 2\n0 0 1.0 2.0\n";
  CHECK_THROWS_AS(bs::read_bal(dir / "truncated.txt"), std::invalid_argument);
  std::ofstream(dir / "range.txt") << "1 1 1\n0 3 1.0 2.0\n";
  CHECK_THROWS_WITH_AS(bs::read_bal(dir / "range.txt"), doctest::Contains("out of range"), std::invalid_argument);
  CHECK_THROWS_AS(bs::read_bal(dir / "missing.txt"), std::invalid_argument);
  fs::remove_all(dir);
}
