// Every native linear solver reaches Ceres's final cost on bundle-adjustment problems of every size
// cut from the shared BAL files (bal_subproblem: the first K cameras). A sequence such as ladybug
// gives reduced systems with zero blocks (cameras that share no point) at every width, the case a
// factorisation that wrote into the Schur complement's zero blocks got wrong.
// glog (through Ceres's headers) defines CHECK and REQUIRE-like macros of its own: doctest's are
// spelled out here.
#include <cstdlib>
#include <filesystem>
#include <string>

#include <doctest/doctest.h>

#include "badet/ceres/solver.hpp"
#include "badet/solver/bal.hpp"
#include "badet/solver/levenberg_marquardt.hpp"
#include "test_util.hpp"

namespace bs = badet::solver;
namespace fs = std::filesystem;

namespace {

struct CutSource {
  const char* file;
  int point_stride;  // keeps the longest cuts to about two thousand points
};

// dense_normal factors all of the Jacobian's columns: it runs on the cuts up to this width.
// dense_qr (about a second at 282 columns, 20 at 800) runs on the tiny problem of test_bal.cpp
// only. The iterative Schur solver costs ten times the direct ones on the wider cuts: it runs on
// every camera count under BADET_STRESS, on every sixth otherwise.
constexpr int kMaxDenseColumns = 800;

bool runs(bs::LinearSolverType type, int num_cameras, int columns) {
  if (type == bs::LinearSolverType::dense_normal) return columns <= kMaxDenseColumns;
  if (type == bs::LinearSolverType::schur_pcg) {
    return std::getenv("BADET_STRESS") != nullptr || num_cameras % 6 == 3 || num_cameras == 49;
  }
  return true;
}

double solve(const bs::BalProblem& original, bs::LinearSolverType type, const bs::Loss& loss, bool ceres,
             std::string& message) {
  bs::BalProblem bal = original;
  bs::Problem problem;
  bs::add_bal_residuals(bal, problem, loss);
  bs::Options o;
  o.linear_solver = type;
  o.max_iterations = 500;
  const bs::Summary s = ceres ? badet::ceres_backend::solve_with_ceres(o, problem) : bs::solve(o, problem);
  message = std::string(bs::to_string(s.status)) + ": " + s.message;
  return s.is_usable() ? s.final_cost : -1.0;
}

}  // namespace

TEST_CASE("every linear solver reaches Ceres's final cost on BAL cuts of 3 to 49 cameras, with and without a loss") {
  const auto data = badet::test::data_dir();
  if (!data || !fs::exists(*data / "bal" / "ladybug-49-7776-pre.txt")) {
    MESSAGE("skipped: BAL data not found (set BADET_DATA_DIR)");
    return;
  }
  int cuts = 0;
  for (const CutSource src : {CutSource{"ladybug-49-7776-pre.txt", 4}, CutSource{"dubrovnik-16-2211-stride10-pre.txt", 1}}) {
    const bs::BalProblem full = bs::read_bal(*data / "bal" / src.file);
    for (int k = 3; k <= full.num_cameras(); ++k) {
      const bs::BalProblem cut = bs::bal_subproblem(full, k, src.point_stride);
      const int columns = 9 * cut.num_cameras() + 3 * cut.num_points();
      for (const bool huber : {false, true}) {
        const bs::Loss loss = huber ? bs::Loss::huber(1.0) : bs::Loss::trivial();
        const std::string file = src.file;
        CAPTURE(file);
        CAPTURE(k);
        CAPTURE(huber);
        std::string ceres_message;
        const double ceres_cost = solve(cut, bs::LinearSolverType::schur_sparse, loss, true, ceres_message);
        CAPTURE(ceres_message);
        DOCTEST_REQUIRE(ceres_cost >= 0.0);
        for (const auto type : {bs::LinearSolverType::schur_dense, bs::LinearSolverType::schur_sparse,
                                bs::LinearSolverType::schur_pcg, bs::LinearSolverType::dense_normal}) {
          if (!runs(type, k, columns)) continue;
          const std::string solver = bs::to_string(type);
          CAPTURE(solver);
          std::string message;
          const double cost = solve(cut, type, loss, false, message);
          CAPTURE(message);
          DOCTEST_CHECK(cost >= 0.0);
          DOCTEST_CHECK(cost <= ceres_cost * (1.0 + 1e-3));
        }
        ++cuts;
      }
    }
  }
  DOCTEST_CHECK(cuts == 2 * (47 + 14));
}
