// Native LM variants against Ceres 2.1 (the peer, with its own autodiff of the same functors and
// the matching linear solver, one thread) and NLopt, on the same problems: the OBA-shaped problem
// (20 yaw-only poses, 50 keypoints, 1000 observations plus pose priors) and the two BAL files.
// Each measurement builds the problem and solves it from the same start; the final cost is
// reported as a counter so that "the same cost" can be checked next to the time.
#include <cstdlib>
#include <filesystem>
#include <string>

#include <benchmark/benchmark.h>
#include <ceres/ceres.h>

#include "badet/ceres/solver.hpp"
#include "badet/nlopt/solver.hpp"
#include "badet/solver/bal.hpp"
#include "badet/solver/levenberg_marquardt.hpp"
#include "oba_shaped_problem.hpp"

namespace bs = badet::solver;
using badet::bench::ObaShapedProblem;

namespace {

void add_oba(ObaShapedProblem& p, bs::Problem& problem) {
  for (auto& x : p.poses) problem.add_parameter_block(x.data(), 4, bs::Manifold::yaw_pose());
  for (const auto& o : p.obs) {
    problem.add_autodiff_residual<2, 4, 3>(
        badet::bench::YawReprojection{o.u, o.v, ObaShapedProblem::kFx, ObaShapedProblem::kFy, ObaShapedProblem::kCx,
                                      ObaShapedProblem::kCy},
        bs::Loss::trivial(), p.poses[static_cast<std::size_t>(o.frame)].data(),
        p.points[static_cast<std::size_t>(o.point)].data());
  }
  for (std::size_t t = 0; t < p.poses.size(); ++t) {
    problem.add_autodiff_residual<4, 4>(badet::bench::PosePrior{p.priors_mean[t], p.priors_inv_sigma[t]},
                                        bs::Loss::trivial(), p.poses[t].data());
  }
  for (auto& X : p.points) problem.set_eliminate(X.data());
}

bs::Options oba_options(bs::LinearSolverType type) {
  bs::Options o;
  o.linear_solver = type;
  o.max_iterations = 200;
  return o;
}

void OBA_native(benchmark::State& state, bs::LinearSolverType type) {
  const ObaShapedProblem original;
  double cost = 0;
  int iterations = 0;
  for (auto _ : state) {
    ObaShapedProblem p = original;
    bs::Problem problem;
    add_oba(p, problem);
    const auto s = bs::solve(oba_options(type), problem);
    cost = s.final_cost;
    iterations = s.iterations;
  }
  state.counters["final_cost"] = cost;
  state.counters["iterations"] = iterations;
}

void OBA_ceres(benchmark::State& state, bs::LinearSolverType type) {
  const ObaShapedProblem original;
  double cost = 0;
  int iterations = 0;
  for (auto _ : state) {
    ObaShapedProblem p = original;
    ceres::Problem problem;
    for (const auto& o : p.obs) {
      problem.AddResidualBlock(new ceres::AutoDiffCostFunction<badet::bench::YawReprojection, 2, 4, 3>(
                                   new badet::bench::YawReprojection{o.u, o.v, ObaShapedProblem::kFx, ObaShapedProblem::kFy,
                                                                     ObaShapedProblem::kCx, ObaShapedProblem::kCy}),
                               nullptr, p.poses[static_cast<std::size_t>(o.frame)].data(),
                               p.points[static_cast<std::size_t>(o.point)].data());
    }
    for (std::size_t t = 0; t < p.poses.size(); ++t) {
      problem.AddResidualBlock(new ceres::AutoDiffCostFunction<badet::bench::PosePrior, 4, 4>(
                                   new badet::bench::PosePrior{p.priors_mean[t], p.priors_inv_sigma[t]}),
                               nullptr, p.poses[t].data());
    }
    auto co = badet::ceres_backend::to_ceres(oba_options(type));
    auto ordering = std::make_shared<ceres::ParameterBlockOrdering>();
    for (auto& X : p.points) ordering->AddElementToGroup(X.data(), 0);
    for (auto& x : p.poses) ordering->AddElementToGroup(x.data(), 1);
    co.linear_solver_ordering = ordering;
    ceres::Solver::Summary cs;
    ceres::Solve(co, &problem, &cs);
    cost = cs.final_cost;
    iterations = static_cast<int>(cs.iterations.size()) - 1;
  }
  state.counters["final_cost"] = cost;
  state.counters["iterations"] = iterations;
}

void OBA_nlopt(benchmark::State& state, badet::nlopt_backend::Algorithm algo) {
  const ObaShapedProblem original;
  double cost = 0;
  int evaluations = 0;
  for (auto _ : state) {
    ObaShapedProblem p = original;
    bs::Problem problem;
    add_oba(p, problem);
    badet::nlopt_backend::Options o;
    o.algorithm = algo;
    o.max_evaluations = 20000;
    const auto s = badet::nlopt_backend::solve_with_nlopt(o, problem);
    cost = s.final_cost;
    evaluations = s.iterations;
  }
  state.counters["final_cost"] = cost;
  state.counters["evaluations"] = evaluations;
}

std::filesystem::path bal_file(const char* name) {
  const char* dir = std::getenv("BADET_DATA_DIR");
  return std::filesystem::path(dir != nullptr ? dir : "../shared/data") / "bal" / name;
}

void BAL_native(benchmark::State& state, const char* name, bs::LinearSolverType type) {
  const auto file = bal_file(name);
  if (!std::filesystem::exists(file)) {
    state.SkipWithError("BAL data not found (set BADET_DATA_DIR)");
    return;
  }
  const bs::BalProblem original = bs::read_bal(file);
  double cost = 0;
  int iterations = 0;
  for (auto _ : state) {
    bs::BalProblem bal = original;
    bs::Problem problem;
    bs::add_bal_residuals(bal, problem);
    bs::Options o;
    o.linear_solver = type;
    const auto s = bs::solve(o, problem);
    cost = s.final_cost;
    iterations = s.iterations;
  }
  state.counters["final_cost"] = cost;
  state.counters["iterations"] = iterations;
}

void BAL_ceres(benchmark::State& state, const char* name, bs::LinearSolverType type) {
  const auto file = bal_file(name);
  if (!std::filesystem::exists(file)) {
    state.SkipWithError("BAL data not found (set BADET_DATA_DIR)");
    return;
  }
  const bs::BalProblem original = bs::read_bal(file);
  double cost = 0;
  int iterations = 0;
  for (auto _ : state) {
    bs::BalProblem bal = original;
    ceres::Problem problem;
    for (const auto& o : bal.observations) {
      problem.AddResidualBlock(
          new ceres::AutoDiffCostFunction<bs::BalReprojection, 2, 9, 3>(new bs::BalReprojection{o.x, o.y}), nullptr,
          bal.camera(o.camera), bal.point(o.point));
    }
    bs::Options o;
    o.linear_solver = type;
    auto co = badet::ceres_backend::to_ceres(o);
    auto ordering = std::make_shared<ceres::ParameterBlockOrdering>();
    for (int j = 0; j < bal.num_points(); ++j) ordering->AddElementToGroup(bal.point(j), 0);
    for (int i = 0; i < bal.num_cameras(); ++i) ordering->AddElementToGroup(bal.camera(i), 1);
    co.linear_solver_ordering = ordering;
    ceres::Solver::Summary cs;
    ceres::Solve(co, &problem, &cs);
    cost = cs.final_cost;
    iterations = static_cast<int>(cs.iterations.size()) - 1;
  }
  state.counters["final_cost"] = cost;
  state.counters["iterations"] = iterations;
}

constexpr auto kDense = bs::LinearSolverType::schur_dense;
constexpr auto kSparse = bs::LinearSolverType::schur_sparse;
constexpr auto kPcg = bs::LinearSolverType::schur_pcg;
constexpr const char* kDubrovnik = "dubrovnik-16-2211-stride10-pre.txt";
constexpr const char* kLadybug = "ladybug-49-7776-pre.txt";

}  // namespace

BENCHMARK_CAPTURE(OBA_native, schur_dense, kDense)->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(OBA_ceres, schur_dense, kDense)->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(OBA_native, schur_sparse, kSparse)->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(OBA_ceres, schur_sparse, kSparse)->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(OBA_native, dense_normal, bs::LinearSolverType::dense_normal)->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(OBA_ceres, dense_normal, bs::LinearSolverType::dense_normal)->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(OBA_native, schur_pcg, kPcg)->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(OBA_nlopt, lbfgs, badet::nlopt_backend::Algorithm::lbfgs)->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BAL_native, dubrovnik_schur_dense, kDubrovnik, kDense)->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BAL_ceres, dubrovnik_schur_dense, kDubrovnik, kDense)->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BAL_native, dubrovnik_schur_sparse, kDubrovnik, kSparse)->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BAL_ceres, dubrovnik_schur_sparse, kDubrovnik, kSparse)->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BAL_native, ladybug_schur_dense, kLadybug, kDense)->Unit(benchmark::kMillisecond)->Iterations(2);
BENCHMARK_CAPTURE(BAL_ceres, ladybug_schur_dense, kLadybug, kDense)->Unit(benchmark::kMillisecond)->Iterations(2);
BENCHMARK_CAPTURE(BAL_native, ladybug_schur_sparse, kLadybug, kSparse)->Unit(benchmark::kMillisecond)->Iterations(2);
BENCHMARK_CAPTURE(BAL_ceres, ladybug_schur_sparse, kLadybug, kSparse)->Unit(benchmark::kMillisecond)->Iterations(2);
BENCHMARK_MAIN();
