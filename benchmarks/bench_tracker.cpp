// Tracking benchmarks: the 10-state Kalman step, optimal against greedy assignment (the peer in
// the same run), the tracker on a synthetic scene, and the tracker over the real KITTI sequences
// (frames per second, single-threaded; skipped when the data is absent).
#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <numbers>
#include <random>
#include <vector>

#include <benchmark/benchmark.h>

#include "badet/eval/kitti_io.hpp"
#include "badet/tracking/assignment.hpp"
#include "badet/tracking/kalman.hpp"
#include "badet/tracking/tracker.hpp"

namespace fs = std::filesystem;
using Box = badet::Box3D<double>;

namespace {

void BM_KalmanPredictUpdate(benchmark::State& state) {
  using KF = badet::tracking::KalmanFilter<double, 10, 7>;
  KF::StateMatrix F = KF::StateMatrix::Identity();
  F.block<3, 3>(0, 7).setIdentity();
  const KF::StateMatrix Q = KF::StateMatrix::Identity();
  KF::ObsMatrix H = KF::ObsMatrix::Zero();
  H.leftCols<7>().setIdentity();
  const KF::MeasMatrix R = KF::MeasMatrix::Identity();
  KF kf(KF::StateVector::Zero(), KF::StateMatrix::Identity() * 10);
  double k = 0;
  for (auto _ : state) {
    kf.predict(F, Q);
    benchmark::DoNotOptimize(kf.update(KF::MeasVector::Constant(k += 0.5), H, R));
  }
}
BENCHMARK(BM_KalmanPredictUpdate);

template <badet::tracking::AssignmentMethod Method>
void BM_Assignment(benchmark::State& state) {
  const auto n = static_cast<int>(state.range(0));
  std::mt19937_64 rng(1);
  std::uniform_real_distribution<double> u(0, 1);
  const Eigen::MatrixXd C = Eigen::MatrixXd::NullaryExpr(n, n, [&] { return u(rng); });
  badet::tracking::LinearAssignment<double> solver;
  std::vector<badet::tracking::AssignmentPair> pairs;
  for (auto _ : state) {
    solver.solve(C, 0.5, Method, pairs);
    benchmark::DoNotOptimize(pairs.data());
  }
}
BENCHMARK(BM_Assignment<badet::tracking::AssignmentMethod::optimal>)->Name("BM_AssignmentOptimal")->Arg(10)->Arg(50)->Arg(200);
BENCHMARK(BM_Assignment<badet::tracking::AssignmentMethod::greedy>)->Name("BM_AssignmentGreedy")->Arg(10)->Arg(50)->Arg(200);

// `n` cars on parallel lanes at constant velocity with 5 cm noise; one iteration is one frame.
void BM_TrackerSynthetic(benchmark::State& state) {
  const auto n = static_cast<int>(state.range(0));
  std::mt19937_64 rng(2);
  std::normal_distribution<double> noise(0, 0.05);
  constexpr int frames = 256;
  std::vector<std::vector<Box>> boxes(frames);
  for (int t = 0; t < frames; ++t) {
    for (int k = 0; k < n; ++k) {
      const double dz = noise(rng);  // z before x, as GCC evaluated the arguments (their order is unspecified)
      boxes[static_cast<std::size_t>(t)].push_back(
          Box{Eigen::Vector3d(3.5 * (k % 8) - 12 + noise(rng), 0.8, 10 + 8.0 * (k / 8) + 0.4 * t + dz), 4.0, 1.8, 1.5,
              -std::numbers::pi / 2 + 0.5 * noise(rng)});
    }
  }
  const std::vector<double> scores(static_cast<std::size_t>(n), 1.0);
  badet::tracking::Tracker<double> tracker;
  std::size_t t = 0;
  for (auto _ : state) {
    if (t == frames) {
      state.PauseTiming();
      tracker.reset();
      t = 0;
      state.ResumeTiming();
    }
    benchmark::DoNotOptimize(tracker.update(boxes[t++], scores).size());
  }
  state.SetItemsProcessed(state.iterations());
  state.counters["frames_per_second"] = benchmark::Counter(static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_TrackerSynthetic)->Arg(5)->Arg(20)->Arg(50);

struct KittiFrames {
  std::vector<std::vector<std::vector<Box>>> boxes;  // sequence, frame, detection
  std::vector<std::vector<std::vector<double>>> scores;
  long frames = 0;
};

const KittiFrames* kitti_frames() {
  static const KittiFrames data = [] {
    KittiFrames d;
    fs::path root = fs::path("..") / "shared" / "data" / "kitti-tracking";
    if (const char* env = std::getenv("BADET_DATA_DIR")) root = fs::path(env) / "kitti-tracking";
    const fs::path dir = root / "detections" / "pointrcnn_Car";
    if (!fs::is_directory(dir)) return d;
    std::vector<fs::path> files;
    for (const auto& e : fs::directory_iterator(dir)) files.push_back(e.path());
    std::sort(files.begin(), files.end());
    for (const auto& f : files) {
      const auto dets = badet::eval::read_kitti_detections(f);
      int n = 0;
      for (const auto& x : dets) n = std::max(n, x.frame + 1);
      if (fs::is_regular_file(root / "label_02" / f.filename())) {
        for (const auto& l : badet::eval::read_kitti_labels(root / "label_02" / f.filename())) n = std::max(n, l.frame + 1);
      }
      std::vector<std::vector<Box>> b(static_cast<std::size_t>(n));
      std::vector<std::vector<double>> s(static_cast<std::size_t>(n));
      for (const auto& x : dets) {
        b[static_cast<std::size_t>(x.frame)].push_back(x.box3d);
        s[static_cast<std::size_t>(x.frame)].push_back(x.score);
      }
      d.frames += n;
      d.boxes.push_back(std::move(b));
      d.scores.push_back(std::move(s));
    }
    return d;
  }();
  return &data;
}

// Every KITTI sequence in the data folder; one iteration tracks them all. Arg 0: badet's default;
// 1: AB3DMOT v1 (ab3dmot_v1_options); 2: the default with the immortal policy; 3: ImmortalTracker's
// settings (3D GIoU >= -0.5, immortal, min_hits 1).
void BM_TrackerKitti(benchmark::State& state) {
  const auto* d = kitti_frames();
  if (d->frames == 0) {
    state.SkipWithError("KITTI tracking data not found (set BADET_DATA_DIR)");
    return;
  }
  badet::tracking::TrackerOptions o;
  const char* label = "default";
  if (state.range(0) == 1) {
    o = badet::tracking::ab3dmot_v1_options();
    label = "ab3dmot (AB3DMOT v1)";
  }
  if (state.range(0) >= 2) {
    o.policy = badet::tracking::TrackPolicy::immortal;
    label = "default, immortal";
  }
  if (state.range(0) == 3) {
    o.metric = badet::tracking::AssociationMetric::giou_3d;
    o.threshold = -0.5;
    label = "giou immortal (ImmortalTracker)";
  }
  for (auto _ : state) {
    for (std::size_t s = 0; s < d->boxes.size(); ++s) {
      badet::tracking::Tracker<double> tracker(o);
      for (std::size_t f = 0; f < d->boxes[s].size(); ++f) {
        benchmark::DoNotOptimize(tracker.update(d->boxes[s][f], d->scores[s][f]).size());
      }
    }
  }
  state.counters["frames_per_second"] =
      benchmark::Counter(static_cast<double>(state.iterations() * d->frames), benchmark::Counter::kIsRate);
  state.SetLabel(label);
}
BENCHMARK(BM_TrackerKitti)->Arg(0)->Arg(1)->Arg(2)->Arg(3)->Unit(benchmark::kMillisecond);

}  // namespace

BENCHMARK_MAIN();
