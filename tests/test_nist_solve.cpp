// NIST StRD regression test of the native Levenberg-Marquardt: the 27 problems from both starting
// points (54 runs), automatic derivatives, dense QR. The target is LRE >= 4 (four correct
// digits of every parameter) on all 54; Ceres 2.1 (LM, DENSE_QR, tolerances 1e-13) reaches 52.
// With certified-accuracy tolerances the native LM reaches all 54 (with the restart of
// Options::restart_on_vanished_column and the damping-aware function test); each case lists the
// missed runs. With the default tolerances (function 1e-6) the count is a measured floor.
#include <algorithm>
#include <array>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include <doctest/doctest.h>

#include "nist_strd.hpp"
#include "badet/solver/levenberg_marquardt.hpp"
#include "test_util.hpp"

namespace fs = std::filesystem;
namespace bs = badet::solver;
namespace nist = badet::nist;

namespace {

struct Tally {
  int runs = 0;
  int solved = 0;  // LRE >= 4
  std::vector<std::string> missed;
};

template <class Model>
double solve(const nist::Dataset& d, int start, const bs::Options& options, bs::Summary& summary) {
  constexpr int P = Model::kNumParameters;
  std::array<double, P> b{};
  std::copy(d.start(start).begin(), d.start(start).end(), b.begin());
  bs::Problem problem;
  for (std::size_t i = 0; i < d.y.size(); ++i) {
    problem.add_autodiff_residual<1, P>(nist::make_residual<Model>(d, i), bs::Loss::trivial(), b.data());
  }
  summary = bs::solve(options, problem);
  const double lre = nist::log_relative_error(d, b.data());
  if (lre >= 4.0) {
    // A solved run sits at the certified minimum, up to the round-off floor of the double
    // residuals (Lanczos1's certified RSS, 1.4e-25, is below it).
    double sum_y2 = 0.0;
    for (const double y : d.y) sum_y2 += y * y;
    CHECK(nist::residual_sum_of_squares<Model>(d, b.data()) <= d.certified_rss * (1.0 + 1e-6) + 1e-20 * sum_y2);
  }
  return lre;
}

Tally solve_all(const fs::path& dir, const bs::Options& options) {
  Tally t;
  nist::for_each_model([&]<class Model>() {
    const auto d = nist::read_dataset(dir / (std::string(Model::kName) + ".dat"));
    for (int start : {1, 2}) {
      const std::string run = std::string(Model::kName) + " start " + std::to_string(start);
      CAPTURE(run);
      bs::Summary summary;
      const double lre = solve<Model>(d, start, options, summary);
      CHECK(summary.iterations >= 1);
      CHECK(summary.final_cost <= summary.initial_cost);
      ++t.runs;
      if (lre >= 4.0) {
        ++t.solved;
      } else {
        t.missed.push_back(run + " (LRE " + std::to_string(lre) + ", " + bs::to_string(summary.status) + ")");
      }
    }
  });
  for (const auto& m : t.missed) MESSAGE("missed: " << m);
  return t;
}

/// The NIST data folder; nullopt, with a message that the test is skipped, where it is missing.
std::optional<fs::path> nist_dir() {
  const auto data = badet::test::data_dir();
  if (!data || !fs::is_directory(*data / "nist")) {
    MESSAGE("skipped: NIST data not found (set BADET_DATA_DIR to the shared data folder)");
    return std::nullopt;
  }
  return *data / "nist";
}

/// LM with the given linear solver, the function, gradient and parameter tolerances all `tol`,
/// and up to 1000 iterations.
bs::Options tight_options(bs::LinearSolverType solver, double tol) {
  bs::Options options;
  options.linear_solver = solver;
  options.function_tolerance = options.gradient_tolerance = options.parameter_tolerance = tol;
  options.max_iterations = 1000;
  return options;
}

}  // namespace

TEST_CASE("nist: native LM, tolerances 1e-13 (as the Ceres reference), on the 54 StRD runs") {
  const auto dir = nist_dir();
  if (!dir) return;
  const bs::Options options = tight_options(bs::LinearSolverType::dense_qr, 1e-13);
  const Tally t = solve_all(*dir, options);
  CHECK(t.runs == 54);
  // Before the restart and the damping-aware function test: 52 (BoxBOD and MGH10 from start 1
  // missed, as by Ceres).
  CHECK(t.solved == 54);
}

TEST_CASE("nist: native LM, tolerances 1e-15, dense normal equations, on the 54 StRD runs") {
  const auto dir = nist_dir();
  if (!dir) return;
  const bs::Options options = tight_options(bs::LinearSolverType::dense_normal, 1e-15);
  const Tally t = solve_all(*dir, options);
  CHECK(t.runs == 54);
  CHECK(t.solved == 54);
}

TEST_CASE("nist: BoxBOD from start 1 needs the restart, and gets it") {
  const auto dir = nist_dir();
  if (!dir) return;
  const auto d = nist::read_dataset(*dir / "BoxBOD.dat");
  bs::Options options = tight_options(bs::LinearSolverType::dense_qr, 1e-13);
  bs::Summary with, without;
  CHECK(solve<nist::BoxBOD>(d, 1, options, with) >= 4.0);
  CHECK(with.restarted);
  options.restart_on_vanished_column = false;
  CHECK(solve<nist::BoxBOD>(d, 1, options, without) < 1.0);
  CHECK_FALSE(without.restarted);
  // Starting from start 2 nothing vanishes: no restart.
  bs::Summary second;
  options.restart_on_vanished_column = true;
  CHECK(solve<nist::BoxBOD>(d, 2, options, second) >= 4.0);
  CHECK_FALSE(second.restarted);
}

TEST_CASE("nist: native LM, default options, on the 54 StRD runs") {
  const auto dir = nist_dir();
  if (!dir) return;
  bs::Options options;
  options.linear_solver = bs::LinearSolverType::dense_qr;
  const Tally t = solve_all(*dir, options);
  CHECK(t.runs == 54);
  // Measured 39 (38 before the damping-aware function test): function_tolerance 1e-6 and 200
  // iterations stop most runs at 2 to 4 correct digits.
  CHECK(t.solved >= 39);
  WARN_MESSAGE(t.solved == 54, "issue target (all 54 runs at LRE >= 4) not reached: " << t.solved << " of 54");
}
