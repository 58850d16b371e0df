// The featuremetric OBA (ObaOptions::featuremetric): the native refinement against the same
// problem in Ceres 2.1 (badet/ceres/oba.hpp: dynamic-size autodiff through the same sampler,
// DENSE_SCHUR, one thread), timed in the same loop. Scenes of tests/featuremetric_scene.hpp: a
// car 10-40 m ahead with a smooth 136-channel feature field on its surface (the reference
// detector's channel count) rendered on a 12 x 16 RoI grid per frame, observations at the centres
// of the cells the visible keypoints fall in. Each benchmark iteration refines the same 8 tracklets
// from their reprojection OBA solution, with the pipeline's solver options (Cauchy reprojection
// loss, schur_pcg, function tolerance 1e-2). Counters: ms_per_frame (native; the target
// for OBA with the refinement: <= 1 ms), iterations (mean native LM iterations), ceres_over_native
// (time ratio), cost_gap (largest relative difference of the final costs).
#include <algorithm>
#include <chrono>
#include <cmath>
#include <stdexcept>
#include <utility>
#include <vector>

#include <benchmark/benchmark.h>

#include "badet/ceres/oba.hpp"
#include "badet/geometry/yaw_pose.hpp"
#include "badet/oba/solver.hpp"
#include "badet/pipeline/pipeline.hpp"
#include "featuremetric_scene.hpp"

namespace {

using namespace badet::oba;
constexpr int kTracklets = 8;

struct Case {
  FeaturemetricScene scene;
  ObaState start;  // the reprojection OBA's solution
};

std::vector<Case> cases(int T, int m, const ObaOptions& options) {
  std::vector<Case> out;
  for (int k = 0, seed = 0; k < kTracklets && seed < 100; ++seed) {
    FeaturemetricSceneOptions so;
    so.tracklet.num_frames = T;
    so.tracklet.num_keypoints = m;
    so.tracklet.seed = static_cast<unsigned>(9000 + 97 * T + m + seed);
    so.tracklet.min_depth = 10;
    so.tracklet.max_depth = 40;
    so.channels = 136;
    Case c{make_featuremetric_scene(so), {}};
    ObaSolver solver(options);
    ObaResult r;
    try {
      r = solver.solve(c.scene.tracklet.frames, c.scene.quantised, c.scene.tracklet.camera);
    } catch (const std::invalid_argument&) {
      continue;
    }
    if (!r.refined) continue;
    const ObaProblem& pb = solver.problem();
    c.start.T_cam_obj = r.T_cam_obj;
    c.start.size = r.size;
    for (const int id : pb.point_id) c.start.points.push_back(r.keypoints_obj[static_cast<std::size_t>(id)]);
    out.push_back(std::move(c));
    ++k;
  }
  if (out.size() != kTracklets) throw std::runtime_error("bench_oba_featuremetric_ceres: too few usable scenes");
  return out;
}

void Featuremetric_Compare(benchmark::State& state) {
  const int T = static_cast<int>(state.range(0)), m = static_cast<int>(state.range(1));
  const ObaOptions o = badet::default_oba_options();
  const auto data = cases(T, m, o);
  ObaSolver native(o), other(o);
  using Clock = std::chrono::steady_clock;
  double native_s = 0, ceres_s = 0, iterations = 0, gap = 0;
  for (auto _ : state) {
    for (const auto& c : data) {
      const auto& sc = c.scene;
      auto t0 = Clock::now();
      const ObaResult r = native.refine_featuremetric(sc.tracklet.frames, sc.quantised, sc.tracklet.camera, c.start);
      native_s += std::chrono::duration<double>(Clock::now() - t0).count();
      iterations += r.featuremetric_summary.iterations;
      t0 = Clock::now();
      other.prepare(sc.tracklet.frames, sc.quantised, sc.tracklet.camera);
      badet::ceres_backend::CeresOba ceres_oba(other.prepare_featuremetric(c.start), o);
      std::vector<Eigen::Vector4d> poses;
      for (const auto& X : c.start.T_cam_obj) {
        poses.emplace_back(X.translation().x(), X.translation().y(), X.translation().z(), badet::YawPose<double>::from_se3(X).yaw);
      }
      ceres_oba.set_state(poses, c.start.size, c.start.points);
      const auto summary = ceres_oba.solve();
      ceres_s += std::chrono::duration<double>(Clock::now() - t0).count();
      const double f = r.featuremetric_summary.final_cost;
      gap = std::max(gap, std::abs(summary.final_cost - f) / f);
    }
  }
  const double solves = static_cast<double>(state.iterations()) * kTracklets;
  state.counters["ms_per_frame"] = 1e3 * native_s / (solves * T);
  state.counters["iterations"] = iterations / solves;
  state.counters["ceres_over_native"] = ceres_s / native_s;
  state.counters["cost_gap"] = gap;
}

BENCHMARK(Featuremetric_Compare)
    ->Args({20, 150})
    ->Args({40, 150})
    ->Args({40, 300})
    ->Args({100, 300})
    ->ArgNames({"T", "m"})
    ->Unit(benchmark::kMillisecond);

}  // namespace

BENCHMARK_MAIN();
