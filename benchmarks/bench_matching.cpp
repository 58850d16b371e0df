// Dense matching throughput for RoI grids 24 x 32 and 60 x 80 with 64 channels (the paper's
// 60 x 80 x 64 RoI features) and the reference detector's 12 x 16 x 136: Matcher::match (the
// product C = A B^T, row and column argmax, mutual check, top-k and the softmax of the kept
// rows) against the plain Eigen product of the same size in the same run, both reported in
// GFLOP/s of the product (2 N^2 C flops). Also the feature-track graph build time against the
// number of edges, and the dense descriptor per RoI.
#include <benchmark/benchmark.h>

#include <random>
#include <vector>

#include "badet/features/descriptor.hpp"
#include "badet/features/matching.hpp"
#include "badet/features/tracks.hpp"

namespace {

namespace bf = badet::features;

bf::FeatureMatrix random_unit_rows(int n, int c, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<float> g;
  bf::FeatureMatrix f(n, c);
  for (int i = 0; i < n; ++i) {
    for (int j = 0; j < c; ++j) f(i, j) = g(rng);
    f.row(i).normalize();
  }
  return f;
}

void set_flops(benchmark::State& state, double n, double c) {
  state.counters["GFLOP/s"] = benchmark::Counter(2 * n * n * c * 1e-9, benchmark::Counter::kIsIterationInvariantRate);
}

// state.range(0) x state.range(1) cells, state.range(2) channels; state.range(3): softmax
// probabilities on (1) or off (0, as the pipeline runs it). 12 x 16 x 136 is the reference
// detector's grid and descriptor.
void BM_Matcher(benchmark::State& state) {
  const int n = static_cast<int>(state.range(0) * state.range(1));
  const int c = static_cast<int>(state.range(2));
  const auto a = random_unit_rows(n, c, 1), b = random_unit_rows(n, c, 2);
  bf::MatchOptions o;
  o.probabilities = state.range(3) != 0;
  bf::Matcher m(o);
  std::vector<bf::FeatureMatch> out;
  for (auto _ : state) {
    m.match(a, b, out);
    benchmark::DoNotOptimize(out.data());
  }
  set_flops(state, n, c);
}
BENCHMARK(BM_Matcher)
    ->Args({12, 16, 136, 1})
    ->Args({12, 16, 136, 0})
    ->Args({24, 32, 64, 1})
    ->Args({60, 80, 64, 1})
    ->Unit(benchmark::kMillisecond);

void BM_EigenProduct(benchmark::State& state) {
  const int n = static_cast<int>(state.range(0) * state.range(1));
  const int c = static_cast<int>(state.range(2));
  const auto a = random_unit_rows(n, c, 1), b = random_unit_rows(n, c, 2);
  bf::FeatureMatrix S(n, n);
  for (auto _ : state) {
    S.noalias() = a * b.transpose();
    benchmark::DoNotOptimize(S.data());
  }
  set_flops(state, n, c);
}
BENCHMARK(BM_EigenProduct)->Args({12, 16, 136})->Args({24, 32, 64})->Args({60, 80, 64})->Unit(benchmark::kMillisecond);

// Random edges between consecutive frames of 100 frames; items are edges.
void BM_TrackBuild(benchmark::State& state) {
  const auto ne = static_cast<int>(state.range(0));
  const int frames = 100, cells = std::max(1, ne / 200);
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> uw(0, 1);
  bf::FeatureTrackBuilder b;
  for (int f = 0; f < frames; ++f) b.add_frame(cells);
  for (int k = 0; k < ne; ++k) {
    const int f = static_cast<int>(rng() % (frames - 1));
    const int c = static_cast<int>(rng() % cells);
    b.add_edge(f, c, f + 1, k % 3 == 0 ? static_cast<int>(rng() % cells) : c, uw(rng));
  }
  for (auto _ : state) {
    auto t = b.build(2);
    benchmark::DoNotOptimize(t.tracks.data());
  }
  state.SetItemsProcessed(state.iterations() * ne);
}
BENCHMARK(BM_TrackBuild)->RangeMultiplier(10)->Range(1000, 1000000)->Unit(benchmark::kMillisecond);

// The dense descriptor of one RoI (rows x cols cells, default options) from a prebuilt pyramid
// of a KITTI-sized image, and the pyramid itself.
badet::ImageF noise_image() {
  std::mt19937 rng(4);
  std::uniform_real_distribution<float> u(0, 1);
  badet::ImageF img(375, 1242);
  for (int i = 0; i < img.size(); ++i) img.data()[i] = u(rng);
  return img;
}

void BM_DenseDescriptor(benchmark::State& state) {
  const auto img = noise_image();
  const bf::GradientPyramid pyr(img);
  const bf::RoiGrid grid(badet::Box2D<double>{500, 150, 660, 270}, static_cast<int>(state.range(0)),
                         static_cast<int>(state.range(1)));
  bf::FeatureMatrix out;
  for (auto _ : state) {
    bf::dense_descriptor(pyr, grid, bf::DenseDescriptorOptions{}, out);
    benchmark::DoNotOptimize(out.data());
  }
}
BENCHMARK(BM_DenseDescriptor)->Args({16, 16})->Args({24, 32})->Unit(benchmark::kMicrosecond);

void BM_GradientPyramid(benchmark::State& state) {
  const auto img = noise_image();
  bf::GradientPyramid pyr;
  for (auto _ : state) {
    pyr.build(img);
    benchmark::DoNotOptimize(&pyr);
  }
}
BENCHMARK(BM_GradientPyramid)->Unit(benchmark::kMillisecond);

}  // namespace

BENCHMARK_MAIN();
