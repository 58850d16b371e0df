// Object-centric bundle adjustment: the native solver (badet/oba/solver.hpp) against the same
// problem in Ceres 2.1 (badet/ceres/oba.hpp, DENSE_SCHUR, one thread), on synthetic tracklets
// (tests/oba_synthetic.hpp: one car 10-70 m ahead, keypoints seen in contiguous runs of frames,
// 0.7 px noise, detection noise growing with depth) of T = 10, 20, 40 frames and m = 20, 50, 100
// keypoints, and of T = 60, 100, 150 for native schur_pcg against Ceres's DENSE_SCHUR and
// ITERATIVE_SCHUR (against DENSE_SCHUR also at the short sizes: the pipeline's options at every
// size). Each benchmark iteration solves the same 8 tracklets. Counters: ms_per_frame
// (the target: <= 1 ms), iterations (mean LM iterations), and in OBA_Compare* both solvers
// timed in the same loop with ceres_over_native (target >= 3).
#include <chrono>
#include <stdexcept>
#include <utility>
#include <vector>

#include <benchmark/benchmark.h>

#include "badet/ceres/oba.hpp"
#include "badet/oba/solver.hpp"
#include "oba_synthetic.hpp"

namespace {

using namespace badet::oba;
constexpr int kTracklets = 8;

// Over 60 or more frames the generator's ego rotation can turn a car out of view or put a noisy
// detection behind min_depth; such seeds are skipped (ObaProblem::assign rejects them).
std::vector<SyntheticTracklet> tracklets(int T, int m) {
  std::vector<SyntheticTracklet> out;
  for (int k = 0, seed = 0; k < kTracklets; ++seed) {
    SyntheticOptions so;
    so.num_frames = T;
    so.num_keypoints = m;
    so.seed = static_cast<unsigned>(7000 + 97 * T + m + seed);
    so.pixel_noise = 0.5 + 0.5 * k / (kTracklets - 1);
    auto tr = make_synthetic_tracklet(so);
    try {
      ObaSolver(ObaOptions{}).prepare(tr.frames, tr.observations, tr.camera);
    } catch (const std::invalid_argument&) {
      continue;
    }
    out.push_back(std::move(tr));
    ++k;
  }
  return out;
}

void set_counters(benchmark::State& state, int T, double iterations) {
  const double solves = static_cast<double>(state.iterations()) * kTracklets;
  state.counters["ms_per_frame"] =
      benchmark::Counter(kTracklets * T / 1e3, benchmark::Counter::kIsIterationInvariantRate | benchmark::Counter::kInvert);
  state.counters["iterations"] = iterations / solves;
}

void OBA_Native(benchmark::State& state, PoseModel model) {
  const int T = static_cast<int>(state.range(0)), m = static_cast<int>(state.range(1));
  const auto data = tracklets(T, m);
  ObaOptions o;
  o.pose_model = model;
  ObaSolver solver(o);
  double iterations = 0;
  for (auto _ : state) {
    for (const auto& tr : data) {
      const auto res = solver.solve(tr.frames, tr.observations, tr.camera);
      iterations += res.summary.iterations;
      benchmark::DoNotOptimize(res.boxes.data());
    }
  }
  set_counters(state, T, iterations);
}

void OBA_NativeYaw(benchmark::State& state) { OBA_Native(state, PoseModel::yaw_only); }
void OBA_NativeSE3(benchmark::State& state) { OBA_Native(state, PoseModel::se3); }

void OBA_Ceres(benchmark::State& state) {
  const int T = static_cast<int>(state.range(0)), m = static_cast<int>(state.range(1));
  const auto data = tracklets(T, m);
  ObaOptions o;
  std::vector<ObaProblem> problems;
  for (const auto& tr : data) {
    ObaSolver s(o);
    problems.push_back(s.prepare(tr.frames, tr.observations, tr.camera));
  }
  double iterations = 0;
  for (auto _ : state) {
    for (const auto& pb : problems) {
      badet::ceres_backend::CeresOba c(pb, o);  // building the problem is part of the cost
      const auto summary = c.solve();
      iterations += static_cast<double>(summary.iterations.size()) - 1;
      benchmark::DoNotOptimize(c.poses().data());
    }
  }
  set_counters(state, T, iterations);
}

// Both in one loop, so that the ratio is measured under the same machine load. `native` and
// `ceres` are the two solvers' options (they differ only in the linear solver).
void compare(benchmark::State& state, const ObaOptions& native, const ObaOptions& ceres) {
  using Clock = std::chrono::steady_clock;
  const int T = static_cast<int>(state.range(0)), m = static_cast<int>(state.range(1));
  const auto data = tracklets(T, m);
  ObaSolver solver(native);
  double t_native = 0, t_ceres = 0, cost_gap = 0, iterations = 0, linear_iterations = 0, cost_sum_native = 0,
         cost_sum_ceres = 0;
  for (auto _ : state) {
    for (const auto& tr : data) {
      const auto t0 = Clock::now();
      const auto res = solver.solve(tr.frames, tr.observations, tr.camera);
      const auto t1 = Clock::now();
      badet::ceres_backend::CeresOba c(solver.problem(), ceres);
      const auto summary = c.solve();
      const auto t2 = Clock::now();
      t_native += std::chrono::duration<double>(t1 - t0).count();
      t_ceres += std::chrono::duration<double>(t2 - t1).count();
      iterations += res.summary.iterations;
      linear_iterations += res.summary.linear_iterations;
      cost_gap = std::max(cost_gap, std::abs(summary.final_cost - res.summary.final_cost) / res.summary.final_cost);
      cost_sum_native += res.summary.final_cost;
      cost_sum_ceres += summary.final_cost;
    }
  }
  const double solves = static_cast<double>(state.iterations()) * kTracklets;
  state.counters["native_over_ceres_cost"] = cost_sum_native / cost_sum_ceres;
  const double frames = solves * T;
  state.counters["native_ms_per_frame"] = 1e3 * t_native / frames;
  state.counters["ceres_ms_per_frame"] = 1e3 * t_ceres / frames;
  state.counters["ceres_over_native"] = t_ceres / t_native;
  state.counters["max_rel_cost_gap"] = cost_gap;
  state.counters["iterations"] = iterations / solves;
  state.counters["cg_per_iteration"] = iterations > 0 ? linear_iterations / iterations : 0;
}

void OBA_Compare(benchmark::State& state) { compare(state, ObaOptions{}, ObaOptions{}); }

// Long tracklets: native schur_pcg (the pipeline's default) against Ceres's best on them,
// DENSE_SCHUR, and against Ceres's ITERATIVE_SCHUR (SCHUR_JACOBI, the same eta).
ObaOptions with_pcg() {
  ObaOptions o;
  o.solver.linear_solver = badet::solver::LinearSolverType::schur_pcg;
  return o;
}
// CG on every step (no exact steps where eliminating the poses first would cost less).
ObaOptions with_pcg_only() {
  ObaOptions o = with_pcg();
  o.elimination = Elimination::keypoints;
  return o;
}
void OBA_ComparePcgDense(benchmark::State& state) { compare(state, with_pcg(), ObaOptions{}); }
void OBA_ComparePcgIterative(benchmark::State& state) { compare(state, with_pcg_only(), with_pcg_only()); }

void sizes(benchmark::internal::Benchmark* b) {
  for (const int T : {10, 20, 40}) {
    for (const int m : {20, 50, 100}) b->Args({T, m});
  }
  b->ArgNames({"T", "m"})->Unit(benchmark::kMillisecond);
}

BENCHMARK(OBA_NativeYaw)->Apply(sizes);
BENCHMARK(OBA_NativeSE3)->Apply(sizes);
BENCHMARK(OBA_Ceres)->Apply(sizes);
BENCHMARK(OBA_Compare)->Apply(sizes);

void long_sizes(benchmark::internal::Benchmark* b) {
  for (const int T : {60, 100, 150}) {
    for (const int m : {50, 100}) b->Args({T, m});
  }
  b->ArgNames({"T", "m"})->Unit(benchmark::kMillisecond);
}
// The pipeline's options (schur_pcg, dense below iterative_min_size unknowns) at every size.
BENCHMARK(OBA_ComparePcgDense)->Apply(sizes)->Apply(long_sizes);
BENCHMARK(OBA_ComparePcgIterative)->Apply(long_sizes);

}  // namespace

BENCHMARK_MAIN();
