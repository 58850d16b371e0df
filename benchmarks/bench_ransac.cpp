// Throughput of the two-view estimators: minimal solvers alone (items are samples) and whole
// RANSAC runs on synthetic 300-match problems at 50% outliers and 0.5 px noise (items are runs),
// with and without local optimisation; the upright 3-point and the 5-point estimators also on
// one upright scene (rotation about y), BA-Det's case. The OpenCV comparison on real pairs, in the same run, is
// examples/ransac_eval (benchmarks link badet alone).
#include <benchmark/benchmark.h>

#include <algorithm>
#include <array>
#include <random>
#include <vector>

#include "badet/ransac/essential.hpp"
#include "badet/ransac/fundamental.hpp"
#include "badet/ransac/homography.hpp"
#include "badet/ransac/upright_essential.hpp"

namespace {

using Vec2 = Eigen::Vector2d;
using namespace badet::ransac;

struct Problem {
  std::vector<Vec2> h1, h2;  // homography pair, pixels
  std::vector<Vec2> p1, p2;  // calibrated scene, pixels (K below)
  std::vector<Vec2> u1, u2;  // the same points under an upright motion (R = R_y)
};

const badet::PinholeCamera<double> camera(700, 700, 320, 240);

Problem make_problem() {
  std::mt19937_64 rng(1);
  std::uniform_real_distribution<double> u(0, 1);
  std::normal_distribution<double> n(0, 0.5);
  Problem p;
  Eigen::Matrix3d H;
  H << 1.05, 0.04, 12, -0.03, 0.97, 8, 1e-4, -5e-5, 1;
  const Eigen::Matrix3d R = badet::SO3<double>::exp(Eigen::Vector3d(0.05, -0.1, 0.02)).matrix();
  const Eigen::Vector3d t = Eigen::Vector3d(1, 0.1, 0.05).normalized();
  const Eigen::Matrix3d Ru = badet::SO3<double>::rot_y(-0.1).matrix();
  for (int i = 0; i < 300; ++i) {
    // One draw per statement, the last coordinate first: function arguments are evaluated in an
    // unspecified order, and this is the order GCC used, so the problems stay the same under Clang.
    auto noise2 = [&] {
      const double y = n(rng);
      return Vec2(n(rng), y);
    };
    const double ay = 480 * u(rng);
    const Vec2 a(640 * u(rng), ay);
    const double oy = 480 * u(rng);
    const Vec2 outlier(640 * u(rng), oy);
    p.h1.push_back(a + noise2());
    p.h2.push_back(i % 2 == 0 ? Vec2((H * a.homogeneous()).hnormalized() + noise2()) : outlier);
    const double Pz = 4 + 8 * u(rng), Py = 6 * u(rng) - 3;
    const Eigen::Vector3d P(8 * u(rng) - 4, Py, Pz);
    const Eigen::Vector3d Q = R * P + t;
    p.p1.push_back(Vec2(700 * P.x() / P.z() + 320, 700 * P.y() / P.z() + 240) + noise2());
    p.p2.push_back(i % 2 == 0 ? Vec2(Vec2(700 * Q.x() / Q.z() + 320, 700 * Q.y() / Q.z() + 240) + noise2()) : outlier);
    const Eigen::Vector3d Qu = Ru * P + t;
    p.u1.push_back(p.p1.back());
    p.u2.push_back(i % 2 == 0 ? Vec2(Vec2(700 * Qu.x() / Qu.z() + 320, 700 * Qu.y() / Qu.z() + 240) + noise2())
                              : outlier);
  }
  return p;
}

const Problem& problem() {
  static const Problem p = make_problem();
  return p;
}

// Samples of distinct inlier indices (even ones), cycled through by the solver benchmarks.
template <int m>
std::vector<std::array<int, m>> samples() {
  std::mt19937_64 rng(2);
  std::vector<std::array<int, m>> out(256);
  for (auto& s : out) {
    for (int j = 0; j < m; ++j) {
      bool fresh = false;
      while (!fresh) {
        s[static_cast<std::size_t>(j)] = 2 * static_cast<int>(rng() % 150);
        fresh = std::find(s.begin(), s.begin() + j, s[static_cast<std::size_t>(j)]) == s.begin() + j;
      }
    }
  }
  return out;
}

template <class E>
void BM_MinimalSolver(benchmark::State& state, const E& est) {
  const auto ss = samples<E::sample_size>();
  std::array<typename E::Model, E::max_models> models;
  std::size_t k = 0;
  for (auto _ : state) {
    benchmark::DoNotOptimize(est.minimal_solve(ss[k], models.data()));
    k = (k + 1) & 255;
  }
  state.SetItemsProcessed(state.iterations());
}

void BM_Homography4pt(benchmark::State& state) { BM_MinimalSolver(state, HomographyEstimator(problem().h1, problem().h2)); }
void BM_Fundamental7pt(benchmark::State& state) {
  BM_MinimalSolver(state, FundamentalEstimator(problem().p1, problem().p2));
}
std::vector<Vec2> normalised(const std::vector<Vec2>& x) {
  std::vector<Vec2> out;
  for (const auto& p : x) out.emplace_back((p.x() - 320) / 700, (p.y() - 240) / 700);
  return out;
}
void BM_Essential5pt(benchmark::State& state) {
  BM_MinimalSolver(state, EssentialEstimator(normalised(problem().p1), normalised(problem().p2)));
}
void BM_Upright3pt(benchmark::State& state) {
  BM_MinimalSolver(state, UprightEssentialEstimator(normalised(problem().u1), normalised(problem().u2)));
}
BENCHMARK(BM_Homography4pt);
BENCHMARK(BM_Fundamental7pt);
BENCHMARK(BM_Essential5pt);
BENCHMARK(BM_Upright3pt);

RansacOptions options(bool lo, double threshold) {
  RansacOptions o;
  o.local_optimization = lo;
  o.threshold = threshold;
  return o;
}

void BM_FindHomography(benchmark::State& state) {
  const auto o = options(state.range(0) != 0, 2.0);
  for (auto _ : state) benchmark::DoNotOptimize(find_homography(problem().h1, problem().h2, o).stats.num_inliers);
  state.SetItemsProcessed(state.iterations());
}
void BM_FindFundamental(benchmark::State& state) {
  const auto o = options(state.range(0) != 0, 2.0);
  for (auto _ : state) benchmark::DoNotOptimize(find_fundamental(problem().p1, problem().p2, o).stats.num_inliers);
  state.SetItemsProcessed(state.iterations());
}
void BM_FindEssential(benchmark::State& state) {
  const auto o = options(state.range(0) != 0, 2.0);
  for (auto _ : state) {
    benchmark::DoNotOptimize(find_essential(problem().p1, problem().p2, camera, camera, o).stats.num_inliers);
  }
  state.SetItemsProcessed(state.iterations());
}
// The upright scene by both calibrated estimators.
void BM_FindEssentialUprightScene(benchmark::State& state) {
  const auto o = options(state.range(0) != 0, 2.0);
  for (auto _ : state) {
    benchmark::DoNotOptimize(find_essential(problem().u1, problem().u2, camera, camera, o).stats.num_inliers);
  }
  state.SetItemsProcessed(state.iterations());
}
void BM_FindUprightEssential(benchmark::State& state) {
  const auto o = options(state.range(0) != 0, 2.0);
  for (auto _ : state) {
    benchmark::DoNotOptimize(find_upright_essential(problem().u1, problem().u2, camera, camera, o).stats.num_inliers);
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_FindHomography)->ArgName("lo")->Arg(0)->Arg(1)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_FindFundamental)->ArgName("lo")->Arg(0)->Arg(1)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_FindEssential)->ArgName("lo")->Arg(0)->Arg(1)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_FindEssentialUprightScene)->ArgName("lo")->Arg(0)->Arg(1)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_FindUprightEssential)->ArgName("lo")->Arg(0)->Arg(1)->Unit(benchmark::kMicrosecond);

}  // namespace

BENCHMARK_MAIN();
