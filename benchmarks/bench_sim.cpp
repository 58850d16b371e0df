// Cost of the simulated benchmark's pieces on KITTI-sized frames (1242 x 375): a full render
// (ray cast, shading, depth), the ray cast alone (ground truth and visibility, render = false),
// the simulated detector on one frame, and ApEvaluator::add_frame on its detections. Single thread.
#include <benchmark/benchmark.h>

#include <vector>

#include "badet/eval/ap3d.hpp"
#include "badet/sim/detector.hpp"
#include "badet/sim/render.hpp"

namespace {

void BM_RenderFrame(benchmark::State& state, bool render) {
  badet::sim::SequenceOptions o;
  o.render = render;
  const auto scene = badet::sim::make_scene(static_cast<std::uint64_t>(state.range(0)), o);
  int k = 0;
  for (auto _ : state) {
    auto f = badet::sim::render_frame(scene, k);
    benchmark::DoNotOptimize(f.objects.data());
    k = (k + 7) % o.num_frames;
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK_CAPTURE(BM_RenderFrame, shaded, true)->Arg(0)->Arg(7)->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_RenderFrame, cast_only, false)->Arg(0)->Arg(7)->Unit(benchmark::kMillisecond);

void BM_DetectAndEvaluate(benchmark::State& state) {
  badet::sim::SequenceOptions o;
  o.render = false;
  const auto scene = badet::sim::make_scene(0, o);
  const auto frame = badet::sim::render_frame(scene, 40);
  const badet::sim::SimulatedMonocularDetector detector;
  std::vector<badet::eval::GroundTruthBox> gts;
  for (const auto& g : frame.objects) gts.push_back({g.box_cam, g.cls, g.visibility < 0.1});
  for (auto _ : state) {
    const auto dets = detector.detect(scene, frame);
    std::vector<badet::Detection> d;
    for (const auto& x : dets) d.push_back(x.det);
    badet::eval::ApEvaluator ev;
    ev.add_frame(d, gts);
    benchmark::DoNotOptimize(ev.result().overall.ap.data());
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_DetectAndEvaluate)->Unit(benchmark::kMicrosecond);

}  // namespace

BENCHMARK_MAIN();
