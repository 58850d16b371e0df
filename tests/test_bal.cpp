#include <filesystem>
#include <fstream>
#include <stdexcept>
#include <string>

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

namespace {

/// The message of the std::invalid_argument read_bal throws on a file holding `text`.
std::string read_bal_error(const std::string& text) {
  const fs::path file = fs::temp_directory_path() / "badet_bal_test.txt";
  std::ofstream(file, std::ios::binary) << text;
  std::string message;
  try {
    (void)bs::read_bal(file);
  } catch (const std::invalid_argument& e) {
    message = e.what();
  }
  fs::remove(file);
  return message;
}

// One camera, one point, one observation: 4 + 9 + 3 numbers after the header.
const std::string kCamera = "0 0 0 0 0 -5 500 0 0\n";
const std::string kPoint = "1 2 3\n";

}  // namespace

TEST_CASE("read_bal reads a well-formed file and rejects malformed ones, naming file and line") {
  const fs::path file = fs::temp_directory_path() / "badet_bal_good.txt";
  std::ofstream(file) << "1 1 1\n0 0 +1.5 -2e1\n" + kCamera + kPoint;
  const bs::BalProblem p = bs::read_bal(file);
  CHECK(p.num_cameras() == 1);
  CHECK(p.num_points() == 1);
  CHECK(p.observations[0].x == 1.5);
  CHECK(p.observations[0].y == -20.0);
  CHECK(p.camera(0)[6] == 500.0);
  CHECK(p.point(0)[2] == 3.0);
  fs::remove(file);

  CHECK(read_bal_error("1 1 2\n0 0 1.0 2.0\n").find("the header's counts need 20 numbers") != std::string::npos);
  CHECK(read_bal_error("1 1 1\n0 3 1.0 2.0\n" + kCamera + kPoint)
            .find("badet_bal_test.txt:2: an observation's point index must be in [0, 0], got 3") != std::string::npos);
  CHECK(read_bal_error("1 1 1\n0 0 1.0 nan\n" + kCamera + kPoint).find(":2: expected a number") != std::string::npos);
  CHECK(read_bal_error("1 1 1\n0 0 1.0 2.0\n" + kCamera + "1 2\n").find("the file ends before a point coordinate") !=
        std::string::npos);
  CHECK(read_bal_error("1 1 1\n0 0 1.0 2.0\n" + kCamera + kPoint + "7\n").find(":5: unexpected data") !=
        std::string::npos);
  CHECK(read_bal_error("1 0 1\n").find("the point count must be in [1,") != std::string::npos);
  CHECK(read_bal_error("").find("the file ends before the camera count") != std::string::npos);
  CHECK(read_bal_error("1.5 1 1\n").find("expected an integer for the camera count") != std::string::npos);
  // Fuzzing found these: a 13-byte header that made the reader allocate about 13.6 GB before it
  // read any observation, and a count past INT_MAX that fscanf("%d") wrapped to 3.
  CHECK(read_bal_error("3 7 565313060").find("the header's counts need 2261252288 numbers") != std::string::npos);
  CHECK(read_bal_error("4294967299 1 1\n").find("the camera count is out of range") != std::string::npos);
  CHECK_THROWS_AS(bs::read_bal("/nonexistent/missing.txt"), std::invalid_argument);
}

TEST_CASE("bal_subproblem keeps the first cameras and the points two of them see") {
  bs::BalProblem full;
  full.cameras.assign(9 * 3, 0.0);
  for (int j = 0; j < 4; ++j) full.points.insert(full.points.end(), {double(j), 0.0, 0.0});
  // Point 0: cameras 0, 1; point 1: camera 0 only; point 2: cameras 0, 1, 2; point 3: cameras 1, 2.
  full.observations = {{0, 0, 1, 1}, {1, 0, 2, 2}, {0, 1, 3, 3}, {0, 2, 4, 4}, {1, 2, 5, 5}, {2, 2, 6, 6}, {1, 3, 7, 7}, {2, 3, 8, 8}};
  const bs::BalProblem cut = bs::bal_subproblem(full, 2);
  CHECK(cut.num_cameras() == 2);
  REQUIRE(cut.num_points() == 2);
  CHECK(cut.point(0)[0] == 0.0);
  CHECK(cut.point(1)[0] == 2.0);
  REQUIRE(cut.observations.size() == 4);
  CHECK(cut.observations[2].point == 1);
  CHECK(cut.observations[2].x == 4.0);
  const bs::BalProblem strided = bs::bal_subproblem(full, 3, 2);  // points 0 and 2
  CHECK(strided.num_points() == 2);
  CHECK(strided.observations.size() == 5);
  CHECK_THROWS_AS(bs::bal_subproblem(full, 0), std::invalid_argument);
  CHECK_THROWS_AS(bs::bal_subproblem(full, 4), std::invalid_argument);
  CHECK_THROWS_AS(bs::bal_subproblem(full, 1), std::invalid_argument);  // no point seen twice
}
