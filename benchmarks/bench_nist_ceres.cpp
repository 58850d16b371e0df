// NIST StRD subset from start 1: badet's Levenberg-Marquardt (dense QR) beside Ceres 2.1's
// (DENSE_QR), both with tolerances 1e-13 and forward-mode autodiff over the same residual
// functors. Each iteration builds the problem and solves it; the counters give the LRE reached
// and the solver iterations. Data: $BADET_DATA_DIR/nist or ../shared/data/nist.
#include <algorithm>
#include <array>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>

#include <benchmark/benchmark.h>
#include <ceres/ceres.h>
#include <glog/logging.h>

#include "nist_strd.hpp"
#include "badet/solver/levenberg_marquardt.hpp"

namespace fs = std::filesystem;
namespace bs = badet::solver;
namespace nist = badet::nist;

namespace {

// Both solvers: the tolerances of the Ceres reference, and the same iteration limit.
constexpr double kTolerance = 1e-13;
constexpr int kMaxIterations = 1000;

fs::path nist_dir() {
  if (const char* env = std::getenv("BADET_DATA_DIR")) return fs::path(env) / "nist";
  return fs::path("..") / "shared" / "data" / "nist";
}

template <class Model>
void BM_native(benchmark::State& state, const nist::Dataset& d) {
  constexpr int P = Model::kNumParameters;
  bs::Options options;
  options.linear_solver = bs::LinearSolverType::dense_qr;
  options.function_tolerance = kTolerance;
  options.gradient_tolerance = kTolerance;
  options.parameter_tolerance = kTolerance;
  options.max_iterations = kMaxIterations;
  std::array<double, P> b{};
  int iterations = 0;
  for (auto _ : state) {
    std::copy(d.start1.begin(), d.start1.end(), b.begin());
    bs::Problem problem;
    for (std::size_t i = 0; i < d.y.size(); ++i) {
      problem.add_autodiff_residual<1, P>(nist::make_residual<Model>(d, i), bs::Loss::trivial(), b.data());
    }
    iterations = bs::solve(options, problem).iterations;
    benchmark::DoNotOptimize(b);
  }
  state.counters["lre"] = nist::log_relative_error(d, b.data());
  state.counters["iterations"] = iterations;
}

template <class Model>
void BM_ceres(benchmark::State& state, const nist::Dataset& d) {
  constexpr int P = Model::kNumParameters;
  using F = nist::NistResidual<Model>;
  ceres::Solver::Options options;
  options.linear_solver_type = ceres::DENSE_QR;
  options.function_tolerance = kTolerance;
  options.gradient_tolerance = kTolerance;
  options.parameter_tolerance = kTolerance;
  options.max_num_iterations = kMaxIterations;
  options.num_threads = 1;
  options.logging_type = ceres::SILENT;
  std::array<double, P> b{};
  int iterations = 0;
  for (auto _ : state) {
    std::copy(d.start1.begin(), d.start1.end(), b.begin());
    ceres::Problem problem;
    for (std::size_t i = 0; i < d.y.size(); ++i) {
      problem.AddResidualBlock(new ceres::AutoDiffCostFunction<F, 1, P>(new F(nist::make_residual<Model>(d, i))),
                               nullptr, b.data());
    }
    ceres::Solver::Summary summary;
    ceres::Solve(options, &problem, &summary);
    iterations = static_cast<int>(summary.iterations.size()) - 1;
    benchmark::DoNotOptimize(b);
  }
  state.counters["lre"] = nist::log_relative_error(d, b.data());
  state.counters["iterations"] = iterations;
}

template <class Model>
void register_model(const fs::path& dir) {
  static const nist::Dataset d = nist::read_dataset(dir / (std::string(Model::kName) + ".dat"));
  const std::string name = std::string("NIST_") + Model::kName + "_start1";
  benchmark::RegisterBenchmark((name + "_native").c_str(), [](benchmark::State& s) { BM_native<Model>(s, d); })
      ->Unit(benchmark::kMicrosecond);
  benchmark::RegisterBenchmark((name + "_ceres").c_str(), [](benchmark::State& s) { BM_ceres<Model>(s, d); })
      ->Unit(benchmark::kMicrosecond);
}

}  // namespace

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  FLAGS_minloglevel = google::GLOG_ERROR;  // Ceres warns on each non-finite trial residual
  const fs::path dir = nist_dir();
  if (!fs::is_directory(dir)) {
    std::fprintf(stderr, "NIST data folder not found: %s (set BADET_DATA_DIR)\n", dir.string().c_str());
    return 2;
  }
  register_model<nist::Misra1a>(dir);
  register_model<nist::Thurber>(dir);
  register_model<nist::MGH09>(dir);
  register_model<nist::Eckerle4>(dir);
  register_model<nist::BoxBOD>(dir);
  register_model<nist::Rat43>(dir);
  register_model<nist::Bennett5>(dir);
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
