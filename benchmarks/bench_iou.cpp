// Throughput of the oriented-box overlap measures: the 100 x 100 pairwise matrix for each metric
// and single iou_3d calls on overlapping pairs. Items are box pairs.
#include <benchmark/benchmark.h>

#include <cmath>
#include <numbers>
#include <random>
#include <span>
#include <utility>
#include <vector>

#include "badet/geometry/iou.hpp"

namespace {

using badet::Box3D;

double uniform(std::mt19937_64& rng, double lo, double hi) {
  return std::uniform_real_distribution<double>(lo, hi)(rng);
}

/// Boxes of car-like sizes scattered over a 20 m x 20 m patch, so that a fair share of pairs
/// overlap and the rest are rejected early, as in detection matching.
std::vector<Box3D<double>> scene(std::size_t n, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::vector<Box3D<double>> boxes;
  boxes.reserve(n);
  for (std::size_t i = 0; i < n; ++i) {
    const double z = uniform(rng, 10, 30), y = uniform(rng, 0.5, 2);  // z, y, x: GCC's (unspecified) argument order
    boxes.push_back(Box3D<double>{
        Eigen::Vector3d(uniform(rng, -10, 10), y, z),
        uniform(rng, 3, 5), uniform(rng, 1.5, 2), uniform(rng, 1.4, 1.8),
        uniform(rng, -std::numbers::pi, std::numbers::pi)});
  }
  return boxes;
}

void BM_PairwiseIou(benchmark::State& state, badet::IouMetric metric) {
  const auto a = scene(100, 1);
  const auto b = scene(100, 2);
  Eigen::MatrixXd out(100, 100);
  for (auto _ : state) {
    badet::pairwise_iou<double>(a, b, metric, out);
    benchmark::DoNotOptimize(out.data());
    benchmark::ClobberMemory();
  }
  state.SetItemsProcessed(state.iterations() * 100 * 100);
}
BENCHMARK_CAPTURE(BM_PairwiseIou, iou_bev, badet::IouMetric::bev);
BENCHMARK_CAPTURE(BM_PairwiseIou, iou_3d, badet::IouMetric::iou_3d);
BENCHMARK_CAPTURE(BM_PairwiseIou, giou_3d, badet::IouMetric::giou_3d);

void BM_Iou3dOverlapping(benchmark::State& state) {
  std::mt19937_64 rng(3);
  std::vector<std::pair<Box3D<double>, Box3D<double>>> pairs;
  for (const auto& a : scene(1024, 4)) {
    Box3D<double> b = a;
    const double dz = uniform(rng, -1, 1), dy = uniform(rng, -0.3, 0.3);  // z, y, x (as above)
    b.center += Eigen::Vector3d(uniform(rng, -1, 1), dy, dz);
    b.yaw += uniform(rng, -0.5, 0.5);
    b.l *= uniform(rng, 0.8, 1.2);
    pairs.emplace_back(a, b);
  }
  std::size_t k = 0;
  for (auto _ : state) {
    const auto& [a, b] = pairs[k];
    benchmark::DoNotOptimize(badet::iou_3d(a, b));
    k = (k + 1) & 1023;
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_Iou3dOverlapping);

}  // namespace

BENCHMARK_MAIN();
