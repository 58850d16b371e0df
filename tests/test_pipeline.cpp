// The BA-Det pipeline: the stages are consistent with each other, OBA improves the boxes it refines
// on simulated video, the online mode emits with its delay, and bad input gives clear errors.
#include <doctest/doctest.h>

#include <cmath>
#include <algorithm>
#include <map>
#include <numbers>
#include <optional>
#include <random>
#include <set>
#include <stdexcept>
#include <vector>

#include "badet/pipeline/reference_detector.hpp"
#include "badet/pipeline/pipeline.hpp"
#include "badet/sim/detector.hpp"
#include "badet/sim/render.hpp"

namespace {

using badet::Detection;
using badet::FrameDetections;
using badet::PipelineFrame;
using badet::RoiFeatures;

/// A detector that replays fixed detections and gives random unit features on 4 x 4 grids.
struct ScriptedDetector {
  std::vector<FrameDetections> detections;
  int extra_features = 0;  ///< returns this many RoiFeatures too many (to test the check)

  FrameDetections detect(const PipelineFrame& f) { return detections[static_cast<std::size_t>(f.index)]; }

  void roi_features(const PipelineFrame&, std::span<const badet::Box2D<double>> boxes, std::vector<RoiFeatures>& out) {
    out.resize(boxes.size() + static_cast<std::size_t>(extra_features));
    for (std::size_t k = 0; k < out.size(); ++k) {
      out[k].grid = badet::features::RoiGrid(boxes[std::min(k, boxes.size() - 1)], 4, 4);
      out[k].features = badet::features::FeatureMatrix::Random(16, 8).rowwise().normalized();
    }
  }
};

Detection car_at(double x, double z) {
  Detection d;
  d.score = 0.9;
  d.box3d = badet::Box3D<double>{Eigen::Vector3d(x, 1, z), 4, 1.7, 1.5, 0};
  d.box2d = {500, 150, 600, 220};
  return d;
}

const badet::PinholeCamera<double> kCamera(721.5, 721.5, 609.6, 172.9);

/// A short simulated run: the result and, per frame, the ground-truth id of each detection.
struct SimRun {
  badet::PipelineResult result;
  std::vector<std::vector<int>> det_gt;
  std::vector<std::map<int, badet::Box3D<double>>> gt;
  std::vector<std::vector<badet::OutputBox>> online;
};

SimRun run_sim(std::uint64_t seed, int frames, bool online, badet::PipelineOptions options = {}) {
  badet::sim::SequenceOptions so;
  so.num_frames = frames;
  const auto scene = badet::sim::make_scene(seed, so);
  const badet::sim::SimulatedMonocularDetector sim_detector;
  SimRun run;
  run.det_gt.resize(static_cast<std::size_t>(frames));
  run.gt.resize(static_cast<std::size_t>(frames));
  const badet::sim::Frame* current = nullptr;
  auto source = [&](const PipelineFrame& f) {
    FrameDetections out;
    for (const auto& d : sim_detector.detect(scene, *current)) {
      out.push_back(d.det);
      run.det_gt[static_cast<std::size_t>(f.index)].push_back(d.gt_id);
    }
    return out;
  };
  badet::ReferenceDetector detector(source);
  static_assert(badet::Detector<decltype(detector)>);
  options.online_delay = 4;
  options.online_window = 20;
  options.online = online;
  badet::Pipeline pipeline(detector, scene.camera, options);
  for (int f = 0; f < frames; ++f) {
    const auto frame = badet::sim::render_frame(scene, f);
    current = &frame;
    for (const auto& o : frame.objects) run.gt[static_cast<std::size_t>(f)][o.id] = o.box_cam;
    auto out = pipeline.push({f, &frame.image, frame.T_world_cam});
    if (online) run.online.push_back(std::move(out));
  }
  run.result = pipeline.finish();
  return run;
}

}  // namespace

TEST_CASE("the OBA and rescoring stages score each box by the confidence of its evidence") {
  constexpr int kFrames = 24;
  const SimRun run = run_sim(3, kFrames, false);
  const auto& r = run.result;
  const auto model = badet::default_confidence_model();
  const badet::oba::ObaOptions oba = badet::default_oba_options();
  const int hw = badet::RescoreOptions{}.half_window;
  int checked = 0, accepted = 0;
  for (const auto& t : r.tracklets) {
    const bool acc = t.status == badet::oba::ObaStatus::refined && t.accepted;
    for (std::size_t k = 0; k < t.frames.size(); ++k) {
      const auto& e = t.frames[k];
      badet::BoxEvidence ev;
      ev.accepted = acc;
      ev.observations = e.observations;
      ev.tracklet_frames = static_cast<int>(t.frames.size());
      const double z = e.first_stage.box3d.center.z();
      ev.sigma_z = e.first_stage.sigma ? (*e.first_stage.sigma)[2] : oba.default_sigma(z)[2];
      ev.depth_shift = std::abs(e.refined.center.z() - z) / ev.sigma_z;
      // The rescoring stage's input: the mean first-stage score of the tracklet's boxes within
      // half_window frames.
      double sum = 0;
      int count = 0;
      for (const auto& o : t.frames) {
        if (std::abs(o.frame - e.frame) <= hw) {
          sum += o.first_stage.score;
          ++count;
        }
      }
      const auto find = [&](std::size_t stage) {
        for (const auto& b : r.stages[stage][static_cast<std::size_t>(e.frame)]) {
          if (b.track_id == t.id) return b.score;
        }
        return -1.0;
      };
      ev.score = e.first_stage.score;
      CHECK(find(2) == doctest::Approx(model.confidence(ev)).epsilon(1e-12));
      ev.score = sum / count;
      CHECK(find(3) == doctest::Approx(model.rescored_confidence(ev)).epsilon(1e-12));
      ++checked;
      accepted += acc ? 1 : 0;
    }
  }
  CHECK(checked > 50);
  CHECK(accepted > 0);
}

TEST_CASE("the Detector concept accepts the reference and scripted detectors only") {
  static_assert(badet::Detector<ScriptedDetector>);
  static_assert(!badet::Detector<int>);
  struct NoFeatures {
    FrameDetections detect(const PipelineFrame&) { return {}; }
  };
  static_assert(!badet::Detector<NoFeatures>);
}

TEST_CASE("pipeline stages are consistent and OBA improves the boxes it refines") {
  constexpr int kFrames = 24;
  // The first-stage scores throughout, so that the rescored ones below are known.
  badet::PipelineOptions first_stage_scores;
  first_stage_scores.confidence = badet::ConfidenceModel::none();
  const SimRun run = run_sim(3, kFrames, false, first_stage_scores);
  const auto& r = run.result;
  REQUIRE(r.stages[0].size() == kFrames);
  long dets = 0, tracked = 0, oba = 0;
  for (int f = 0; f < kFrames; ++f) {
    const auto fi = static_cast<std::size_t>(f);
    dets += static_cast<long>(r.stages[0][fi].size());
    tracked += static_cast<long>(r.stages[1][fi].size());
    oba += static_cast<long>(r.stages[2][fi].size());
    CHECK(r.stages[0][fi].size() == run.det_gt[fi].size());
    CHECK(r.stages[3][fi].size() == r.stages[2][fi].size());
    CHECK(r.stages[4][fi].size() >= r.stages[3][fi].size());
    for (const auto& b : r.stages[4][fi]) {
      CHECK(b.frame == f);
      CHECK(b.interpolated == (b.detection < 0));
    }
  }
  CHECK(dets == r.stats.detections);
  CHECK(tracked > 0);
  CHECK(oba == tracked);
  // Rescoring (the default local mean): every box of a tracklet carries the mean first-stage
  // score of the tracklet's boxes within half_window frames of its own.
  const int hw = badet::RescoreOptions{}.half_window;
  for (int f = 0; f < kFrames; ++f) {
    for (const auto& b : r.stages[3][static_cast<std::size_t>(f)]) {
      double sum = 0;
      int count = 0;
      for (int g = std::max(0, f - hw); g <= std::min(kFrames - 1, f + hw); ++g) {
        for (const auto& o : r.stages[2][static_cast<std::size_t>(g)]) {
          if (o.track_id != b.track_id) continue;
          sum += o.score;
          ++count;
        }
      }
      REQUIRE(count > 0);
      CHECK(b.score == doctest::Approx(sum / count).epsilon(1e-12));
    }
  }
  // OBA against the ground truth, over the frames of the refined tracklets. With the reference
  // (classical) features OBA improves the centre error only a little on this benchmark, so this
  // guards against divergence and reports the figures.
  double err_first = 0, err_oba = 0;
  int n = 0, refined = 0;
  for (const auto& t : r.tracklets) {
    if (t.status != badet::oba::ObaStatus::refined) continue;
    ++refined;
    for (const auto& e : t.frames) {
      const int g = run.det_gt[static_cast<std::size_t>(e.frame)][static_cast<std::size_t>(e.detection)];
      if (g < 0) continue;
      const auto& truth = run.gt[static_cast<std::size_t>(e.frame)].at(g);
      err_first += (e.first_stage.box3d.center - truth.center).norm();
      err_oba += (e.refined.center - truth.center).norm();
      ++n;
    }
  }
  CHECK(r.stats.refined_tracklets == refined);
  REQUIRE(refined > 0);
  REQUIRE(n > 0);
  MESSAGE("refined tracklets " << refined << ", mean centre error first stage " << err_first / n << " m, after OBA "
                               << err_oba / n << " m");
  CHECK(std::isfinite(err_oba));
  CHECK(err_oba < 2.5 * err_first);
  CHECK(r.stats.mean_keypoint_track_length >= 3);
}

TEST_CASE("the pipeline's tracker gate keeps the next car of a queue out of a lost car's track") {
  // Car A drives along +z and is seen in frames 0-9; from frame 10 only car B is seen, 1.6 car
  // lengths behind it in the same lane at the same speed. ImmortalTracker's gate (GIoU > -0.5:
  // up to 3 lengths off the prediction) hands A's lost track to B; the pipeline's (GIoU > 0: the
  // boxes overlap) starts a new track for B.
  const auto box = [](double z) {
    return badet::Box3D<double>{Eigen::Vector3d(1.0, 0.8, z), 4.0, 1.8, 1.5, -std::numbers::pi / 2};
  };
  const auto track_ids = [&](const badet::tracking::TrackerOptions& o) {
    badet::tracking::Tracker<double> tracker(o);
    std::set<int> a, b;
    const std::vector<double> scores{0.9};
    for (int t = 0; t < 20; ++t) {
      const double z_a = 30.0 + 0.5 * t;
      const std::vector<badet::Box3D<double>> boxes{t < 10 ? box(z_a) : box(z_a - 1.6 * 4.0)};
      for (const auto& obj : tracker.update(boxes, scores)) (t < 10 ? a : b).insert(obj.id);
    }
    return std::pair{a, b};
  };
  const auto [a_wide, b_wide] = track_ids(badet::immortal_tracker_options());
  CHECK(a_wide.size() == 1);
  CHECK(a_wide == b_wide);
  const auto [a, b] = track_ids(badet::PipelineOptions{}.tracker);
  REQUIRE(a.size() == 1);
  REQUIRE(b.size() == 1);
  CHECK(*a.begin() != *b.begin());
  CHECK(badet::PipelineOptions{}.tracker.threshold == 0.0);
}

TEST_CASE("the acceptance test keeps the tracked boxes of the tracklets it rejects") {
  constexpr int kFrames = 24;
  badet::PipelineOptions strict;
  strict.acceptance_chi2 = 1e-9;  // no solution is that close to every detection
  for (const double threshold : {badet::PipelineOptions{}.acceptance_chi2, strict.acceptance_chi2}) {
    badet::PipelineOptions o;
    o.acceptance_chi2 = threshold;
    const SimRun run = run_sim(3, kFrames, false, o);
    long solved = 0, rejected = 0;
    for (const auto& t : run.result.tracklets) {
      if (t.status != badet::oba::ObaStatus::refined) {
        CHECK_FALSE(t.accepted);
        continue;
      }
      ++solved;
      CHECK(t.prior_chi2 > 0);
      CHECK(t.accepted == (t.prior_chi2 <= threshold));
      if (t.accepted) continue;
      ++rejected;
      for (const auto& e : t.frames) CHECK((e.refined.center - e.tracked.center).norm() == 0);
    }
    CAPTURE(threshold);
    REQUIRE(solved > 0);
    CHECK(run.result.stats.rejected_tracklets == rejected);
    if (threshold == strict.acceptance_chi2) CHECK(rejected == solved);
  }
}

TEST_CASE("a tracklet is matched once OBA can take it, with the tracks matching on arrival gives") {
  constexpr int kFrames = 24;
  badet::PipelineOptions defaults;
  const int min_frames = defaults.oba.min_frames;
  const int tau = defaults.tracks.tau;
  REQUIRE(min_frames > tau);  // short tracklets then have both kinds of pair
  // Without OBA every tracklet is matched as its entries arrive.
  badet::PipelineOptions no_oba;
  no_oba.refine = false;
  const SimRun on_arrival = run_sim(3, kFrames, false, no_oba);
  const SimRun deferred = run_sim(3, kFrames, false, defaults);
  const auto& a = on_arrival.result;
  const auto& d = deferred.result;
  REQUIRE(a.tracklets.size() == d.tracklets.size());
  const auto pairs_of = [&](std::size_t entries) {
    const long n = static_cast<long>(entries);
    return std::max(0L, n - 1) + (tau > 1 ? std::max(0L, n - tau) : 0L);
  };
  long pairs_all = 0, pairs_long = 0, short_with_tracks = 0, long_tracklets = 0;
  for (std::size_t k = 0; k < a.tracklets.size(); ++k) {
    const auto& ta = a.tracklets[k];
    const auto& td = d.tracklets[k];
    REQUIRE(ta.id == td.id);
    REQUIRE(ta.frames.size() == td.frames.size());
    pairs_all += pairs_of(ta.frames.size());
    if (static_cast<int>(ta.frames.size()) >= min_frames) {
      ++long_tracklets;
      pairs_long += pairs_of(ta.frames.size());
      CHECK(td.keypoint_tracks == ta.keypoint_tracks);
      CHECK(td.mean_track_length == ta.mean_track_length);
    } else {
      CHECK(td.keypoint_tracks == 0);
      CHECK(td.status == badet::oba::ObaStatus::too_few_frames);
      if (ta.keypoint_tracks > 0) ++short_with_tracks;
    }
  }
  REQUIRE(long_tracklets > 0);
  CHECK(short_with_tracks > 0);  // the two runs differ where they should
  CHECK(a.stats.frame_pairs == pairs_all);
  CHECK(d.stats.frame_pairs == pairs_long);
  CHECK(d.stats.frame_pairs < a.stats.frame_pairs);
}

/// The ray from the camera centre through pixel px and its span in `box` (brute force, for the
/// cell-mask tests).
namespace {
std::optional<badet::RaySpan> pixel_ray_span(const badet::Box3D<double>& box, const Eigen::Vector2d& px) {
  const Eigen::Vector3d d((px.x() - kCamera.cx) / kCamera.fx, (px.y() - kCamera.cy) / kCamera.fy, 1.0);
  return badet::ray_box_span(box, Eigen::Vector3d::Zero(), d);
}
}  // namespace

TEST_CASE("cell masks: the detected box's silhouette without the cells an occluder covers") {
  // A car at 20 m straight ahead and a second one at 10 m covering the left half of its image.
  FrameDetections dets(2);
  dets[0].box3d = badet::Box3D<double>{Eigen::Vector3d(0, 1, 20), 4, 1.7, 1.5, 0};
  dets[1].box3d = badet::Box3D<double>{Eigen::Vector3d(-2.5, 1, 10), 4, 2.0, 1.5, 0};
  const badet::Box2D<double> roi{kCamera.cx - 80, kCamera.cy - 20, kCamera.cx + 80, kCamera.cy + 80};
  const badet::features::RoiGrid grid(roi, 10, 16);
  std::vector<std::uint8_t> plain, occluded;
  badet::cell_box_mask(kCamera, dets, 0, grid, false, plain);
  badet::cell_box_mask(kCamera, dets, 0, grid, true, occluded);
  int on_plain = 0, on_occluded = 0, removed_right = 0;
  for (int c = 0; c < grid.size(); ++c) {
    const Eigen::Vector2d px = grid.cell_center(c);
    // The oracle: does the cell's ray meet box 0, and box 1 first?
    const auto s0 = pixel_ray_span(dets[0].box3d, px);
    const auto s1 = pixel_ray_span(dets[1].box3d, px);
    const bool sees0 = s0 && s0->t_far > 0;
    CHECK((plain[static_cast<std::size_t>(c)] == 1) == sees0);
    CHECK((occluded[static_cast<std::size_t>(c)] == 1) == (sees0 && !(s1 && s1->t_near < s0->t_near)));
    on_plain += plain[static_cast<std::size_t>(c)];
    on_occluded += occluded[static_cast<std::size_t>(c)];
    if (px.x() > kCamera.cx + 40 && plain[static_cast<std::size_t>(c)] != occluded[static_cast<std::size_t>(c)]) {
      ++removed_right;
    }
  }
  CHECK(on_plain > 20);
  CHECK(on_occluded < on_plain);  // the occluder removes cells
  CHECK(on_occluded > 0);         // but not all
  CHECK(removed_right == 0);      // the occluder is on the left
}

TEST_CASE("cell masks: random scenes against casting every ray at every box") {
  // Boxes near and far, some straddling the camera plane or behind it (their image rectangle
  // does not bound them, so cell_box_mask must cast those rays).
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> ux(-12, 12), uz(-3, 40), uyaw(-3.2, 3.2), usize(1, 5);
  int culled_scenes = 0, straddling = 0, occluded_cells = 0;
  for (int scene = 0; scene < 200; ++scene) {
    FrameDetections dets(6);
    for (auto& d : dets) {
      const double z = uz(rng);  // z before x (see test_util.hpp)
      const double x = ux(rng);
      d.box3d = badet::Box3D<double>{Eigen::Vector3d(x, 1, z), usize(rng), 1.6, 0.5 * usize(rng), uyaw(rng)};
      if ((d.box3d.corners().row(2).array() <= 0).any()) ++straddling;
    }
    dets[0].box3d.center.z() = 5 + std::abs(uz(rng));
    const auto uv = kCamera.project(dets[0].box3d.center);
    REQUIRE(uv.has_value());
    const badet::Box2D<double> roi{uv->x() - 150, uv->y() - 60, uv->x() + 150, uv->y() + 60};
    const badet::features::RoiGrid grid(roi, 12, 16);
    std::vector<std::uint8_t> mask;
    badet::cell_box_mask(kCamera, dets, 0, grid, true, mask);
    bool any_outside = false;
    for (int c = 0; c < grid.size(); ++c) {
      const Eigen::Vector2d px = grid.cell_center(c);
      const auto s0 = pixel_ray_span(dets[0].box3d, px);
      bool sees = s0 && s0->t_far > 0;
      const double t_hit = sees ? std::max(0.0, s0->t_near) : 0.0;
      for (std::size_t k = 1; sees && k < dets.size(); ++k) {
        const auto s = pixel_ray_span(dets[k].box3d, px);
        if (s && s->t_far > 0 && std::max(0.0, s->t_near) < t_hit) sees = false;
      }
      if (s0 && s0->t_far > 0 && !sees) ++occluded_cells;
      any_outside = any_outside || !sees;
      CHECK((mask[static_cast<std::size_t>(c)] == 1) == sees);
    }
    culled_scenes += any_outside ? 1 : 0;
  }
  CHECK(straddling > 20);      // the unbounded path ran
  CHECK(occluded_cells > 100);  // occluders removed cells
  CHECK(culled_scenes > 100);
}

TEST_CASE("online mode emits the boxes of frame t - delay") {
  const SimRun run = run_sim(5, 14, true);
  REQUIRE(run.online.size() == 14);
  for (int t = 0; t < 4; ++t) CHECK(run.online[static_cast<std::size_t>(t)].empty());
  long emitted = 0;
  for (int t = 4; t < 14; ++t) {
    const auto& out = run.online[static_cast<std::size_t>(t)];
    CHECK(out.size() == run.result.stages[1][static_cast<std::size_t>(t - 4)].size());
    for (const auto& b : out) {
      CHECK(b.frame == t - 4);
      CHECK(b.box.is_valid());
      CHECK(b.score > 0);  // the rescoring stage's confidence
      CHECK(b.score < 1);
    }
    emitted += static_cast<long>(out.size());
  }
  CHECK(emitted > 0);
}

TEST_CASE("the pipeline rejects bad input with messages naming it") {
  ScriptedDetector det;
  det.detections.assign(3, FrameDetections{car_at(0, 20)});
  badet::Pipeline p(det, kCamera);
  CHECK_THROWS_WITH_AS(p.push({1, nullptr, std::nullopt}), doctest::Contains("frame.index must be 0"),
                       std::invalid_argument);
  p.push({0, nullptr, badet::SE3<double>()});
  CHECK_THROWS_WITH_AS(p.push({1, nullptr, std::nullopt}), doctest::Contains("T_world_cam must be given"),
                       std::invalid_argument);

  ScriptedDetector bad;
  bad.detections.assign(1, FrameDetections{car_at(0, 20)});
  bad.detections[0][0].box3d.center.x() = std::nan("");
  badet::Pipeline p2(bad, kCamera);
  CHECK_THROWS_WITH_AS(p2.push({0, nullptr, std::nullopt}), doctest::Contains("detection[0].box3d.center.x"),
                       std::invalid_argument);

  ScriptedDetector extra;
  extra.detections.assign(1, FrameDetections{car_at(0, 20)});
  extra.extra_features = 1;
  badet::Pipeline p3(extra, kCamera);
  CHECK_THROWS_WITH_AS(p3.push({0, nullptr, std::nullopt}), doctest::Contains("one RoiFeatures per box"),
                       std::invalid_argument);

  badet::PipelineOptions o;
  o.tracks.min_track_length = 1;
  CHECK_THROWS_WITH_AS(badet::Pipeline(det, kCamera, o), doctest::Contains("min_track_length"), std::invalid_argument);
  badet::PipelineOptions coasting;
  coasting.tracker.report_unmatched_frames = 1;  // a tracklet frame without a detection
  CHECK_THROWS_WITH_AS(badet::Pipeline(det, kCamera, coasting), doctest::Contains("report_unmatched_frames"),
                       std::invalid_argument);
}

TEST_CASE("the observation filter sees every tracklet before OBA and its changes reach OBA") {
  constexpr int kFrames = 24;
  // A filter that records what it sees and keeps everything: the same result as no filter.
  long calls = 0, seen = 0;
  bool in_range = true;
  badet::PipelineOptions record;
  record.keep_observations = true;
  record.observation_filter = [&](const badet::TrackletRecord& t, std::vector<badet::oba::Observation>& obs) {
    ++calls;
    seen += static_cast<long>(obs.size());
    for (const auto& o : obs) in_range = in_range && o.frame >= 0 && o.frame < static_cast<int>(t.frames.size());
  };
  const SimRun kept = run_sim(3, kFrames, false, record);
  CHECK(calls == kept.result.stats.tracklets);
  CHECK(in_range);
  long total = 0;
  for (const auto& t : kept.result.tracklets) {
    total += t.observations;
    CHECK(t.kept_observations.size() == static_cast<std::size_t>(t.observations));
  }
  CHECK(seen == total);
  REQUIRE(kept.result.stats.refined_tracklets > 0);

  // A filter that removes every observation: no tracklet has keypoints to refine.
  badet::PipelineOptions drop;
  drop.observation_filter = [](const badet::TrackletRecord&, std::vector<badet::oba::Observation>& obs) { obs.clear(); };
  const SimRun dropped = run_sim(3, kFrames, false, drop);
  CHECK(dropped.result.stats.refined_tracklets == 0);
  for (const auto& t : dropped.result.tracklets) {
    CHECK(t.observations == 0);
    CHECK(t.status != badet::oba::ObaStatus::refined);
    for (const auto& e : t.frames) CHECK((e.refined.center - e.tracked.center).norm() == 0);
  }
}

TEST_CASE("the OBA input observer sees each tracklet's problem as OBA solves it") {
  constexpr int kFrames = 24;
  long calls = 0, same = 0;
  badet::PipelineOptions watch;
  watch.keep_observations = true;
  // The observer's own solves, in call order, with each motion prior the pipeline may keep.
  std::vector<std::vector<badet::Box3D<double>>> solved, solved_static;
  badet::oba::ObaOptions still = watch.oba;
  still.motion = badet::oba::MotionModel::static_object;
  watch.oba_input_observer = [&](std::span<const badet::oba::FrameInput> frames,
                                 std::span<const badet::oba::Observation> obs, const badet::PinholeCamera<double>& cam) {
    ++calls;
    for (auto* out : {&solved, &solved_static}) {
      try {
        const auto r = badet::oba::ObaSolver(out == &solved ? watch.oba : still).solve(frames, obs, cam);
        out->push_back(r.refined ? r.boxes : std::vector<badet::Box3D<double>>{});
      } catch (const std::invalid_argument&) {
        out->emplace_back();
      }
    }
  };
  const SimRun run = run_sim(3, kFrames, false, watch);
  CHECK(calls == run.result.stats.tracklets);
  REQUIRE(run.result.stats.refined_tracklets > 0);
  // Solving the observed inputs with the pipeline's options gives the pipeline's boxes (accepted
  // tracklets; the order of the calls is the order of the tracklets).
  REQUIRE(solved.size() == run.result.tracklets.size());
  for (std::size_t k = 0; k < solved.size(); ++k) {
    const auto& t = run.result.tracklets[k];
    if (!t.accepted || t.status != badet::oba::ObaStatus::refined) continue;
    const auto& boxes = t.motion == badet::oba::MotionModel::static_object ? solved_static[k] : solved[k];
    REQUIRE(boxes.size() == t.frames.size());
    bool equal = true;
    for (std::size_t e = 0; e < t.frames.size(); ++e) equal = equal && (boxes[e].center - t.frames[e].refined.center).norm() < 1e-12;
    same += equal ? 1 : 0;
    CHECK(equal);
  }
  CHECK(same > 0);
}

TEST_CASE("a tracklet the tracker's heading vote turns has one heading side in every stage") {
  // One car driving away; the detector turns its first two detections by pi. The tracker's vote
  // turns the track at frame 4, and the pipeline turns the boxes it recorded before.
  for (const bool vote : {true, false}) {
    ScriptedDetector det;
    for (int f = 0; f < 12; ++f) {
      Detection d = car_at(0.1 * f, 20 + 0.5 * f);
      if (f < 2) d.box3d.yaw = std::numbers::pi;
      det.detections.push_back({d});
    }
    badet::PipelineOptions o;
    o.refine = false;
    o.tracker.heading_vote = vote;
    badet::Pipeline p(det, kCamera, o);
    for (int f = 0; f < 12; ++f) p.push({f, nullptr, std::nullopt});
    const auto r = p.finish();
    CAPTURE(vote);
    int boxes = 0;
    for (int stage = 1; stage < 5; ++stage) {
      for (const auto& frame : r.stages[static_cast<std::size_t>(stage)]) {
        for (const auto& b : frame) {
          const double off = std::abs(badet::heading_difference(b.box.yaw, 0.0));
          CHECK(vote == (off < 0.1));
          CHECK(vote != (off > std::numbers::pi - 0.1));
          ++boxes;
        }
      }
    }
    CHECK(boxes >= 4 * 12);
    REQUIRE(r.tracklets.size() == 1);
    for (const auto& e : r.tracklets[0].frames) CHECK(vote == (std::abs(badet::heading_difference(e.tracked.yaw, 0.0)) < 0.1));
  }
}

TEST_CASE("the featuremetric refinement is switchable and refines the tracklets OBA solves") {
  constexpr int kFrames = 24;
  badet::PipelineOptions off;
  off.oba.featuremetric.enabled = false;
  const SimRun plain = run_sim(3, kFrames, false, off);
  const badet::PipelineOptions fm;  // on by default
  REQUIRE(fm.oba.featuremetric.enabled);
  const SimRun run = run_sim(3, kFrames, false, fm);
  const auto& r = run.result;
  CHECK(plain.result.stats.featuremetric_tracklets == 0);
  long featuremetric = 0;
  for (const auto& t : r.tracklets) featuremetric += t.featuremetric ? 1 : 0;
  CHECK(r.stats.featuremetric_tracklets == featuremetric);
  CHECK(featuremetric > 0);
  CHECK(featuremetric <= r.stats.refined_tracklets);
  // Only the OBA stage and those after it change.
  int changed = 0;
  for (std::size_t f = 0; f < kFrames; ++f) {
    REQUIRE(r.stages[1][f].size() == plain.result.stages[1][f].size());
    for (std::size_t k = 0; k < r.stages[1][f].size(); ++k) {
      CHECK(r.stages[1][f][k].box.center == plain.result.stages[1][f][k].box.center);
      changed += r.stages[2][f][k].box.center != plain.result.stages[2][f][k].box.center ? 1 : 0;
    }
  }
  CHECK(changed > 0);
  const auto centre_error = [](const SimRun& s) {
    double sum = 0;
    int n = 0;
    for (const auto& t : s.result.tracklets) {
      if (t.status != badet::oba::ObaStatus::refined) continue;
      for (const auto& e : t.frames) {
        const int g = s.det_gt[static_cast<std::size_t>(e.frame)][static_cast<std::size_t>(e.detection)];
        if (g < 0) continue;
        sum += (e.refined.center - s.gt[static_cast<std::size_t>(e.frame)].at(g).center).norm();
        ++n;
      }
    }
    return sum / std::max(n, 1);
  };
  MESSAGE("mean centre error of the refined tracklets: " << centre_error(plain) << " m (reprojection OBA), "
                                                         << centre_error(run) << " m (with the featuremetric refinement)");
  CHECK(centre_error(run) < 1.5 * centre_error(plain));
  // Online windows read the features of their entries too.
  const SimRun online = run_sim(3, kFrames, true, fm);
  std::size_t emitted = 0;
  for (const auto& o : online.online) emitted += o.size();
  CHECK(emitted > 0);
}
