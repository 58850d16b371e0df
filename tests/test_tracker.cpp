// Tracker on synthetic scenes with known answers (constant-velocity cars, a heading flip, gaps
// under both policies, association metrics, a moving ego frame), bad input, determinism, and a
// real-data check on KITTI sequence 0000 when the data is present.
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <map>
#include <numbers>
#include <random>
#include <string>
#include <vector>

#include <doctest/doctest.h>

#include <limits>

#include "badet/eval/clear_mot.hpp"
#include "badet/eval/kitti_io.hpp"
#include "badet/tracking/tracker.hpp"
#include "test_util.hpp"

namespace fs = std::filesystem;
using Box = badet::Box3D<double>;
using badet::tracking::Tracker;
using badet::tracking::TrackerOptions;

namespace {

// Car k at frame t: x = 3k - 3 + vx t, z = 15 + 5k + vz t, yaw -pi/2 (facing +z).
Box car(int k, int t, double vx = 0.1, double vz = 0.5) {
  return Box{Eigen::Vector3d(3.0 * k - 3.0 + vx * t, 0.8, 15.0 + 5.0 * k + vz * t), 4.0, 1.8, 1.5,
             -std::numbers::pi / 2};
}

std::vector<badet::tracking::TrackedObject<double>> step(Tracker<double>& tr, const std::vector<Box>& boxes) {
  const std::vector<double> scores(boxes.size(), 1.0);
  const auto out = tr.update(boxes, scores);
  return {out.begin(), out.end()};
}

}  // namespace

TEST_CASE("the constant-velocity prediction equals KalmanFilter::predict with F = I + velocity coupling") {
  using KF = badet::tracking::KalmanFilter<double, 10, 7>;
  std::mt19937_64 rng(4);
  std::normal_distribution<double> n;
  KF::StateMatrix F = KF::StateMatrix::Identity();
  F.block<3, 3>(0, 7).setIdentity();
  const Eigen::MatrixXd A = Eigen::MatrixXd::NullaryExpr(10, 10, [&] { return n(rng); });
  const KF::StateMatrix P0 = A * A.transpose();
  const KF::StateVector x0 = KF::StateVector::NullaryExpr([&] { return n(rng); });
  const KF::StateMatrix Q = KF::StateVector::NullaryExpr([&] { return std::abs(n(rng)); }).asDiagonal();
  KF a(x0, P0);
  KF b(x0, P0);
  for (int k = 0; k < 3; ++k) {
    a.predict(F, Q);
    badet::tracking::predict_constant_velocity(b, Q);
  }
  CHECK((a.state() - b.state()).norm() < 1e-12 * (1 + a.state().norm()));
  CHECK((a.covariance() - b.covariance()).norm() < 1e-12 * (1 + a.covariance().norm()));
}

TEST_CASE("three constant-velocity cars keep their ids, are reported after min_hits, and are filtered") {
  Tracker<double> tr(badet::tracking::ab3dmot_v1_options());  // max_age 2, min_hits 3
  std::map<int, int> id_of_car;
  for (int t = 0; t < 30; ++t) {
    const auto out = step(tr, {car(0, t), car(1, t), car(2, t)});
    // Frames 1-3 (t < 3) are within min_hits of the start, so everything matched is reported.
    REQUIRE(out.size() == 3);
    for (const auto& o : out) {
      const int k = o.detection;
      if (t == 0) id_of_car[k] = o.id;
      CHECK(o.id == id_of_car[k]);
      if (t > 10) {
        CHECK((o.box.center - car(k, t).center).norm() < 1e-3);
        CHECK(std::abs(badet::heading_difference(o.box.yaw, car(k, t).yaw)) < 1e-6);
      }
    }
  }
  CHECK(tr.num_tracks() == 3);
  CHECK(tr.stats().tracks_started == 3);
  CHECK(tr.stats().matches == 87);
  const auto tracklets = tr.tracklets();
  REQUIRE(tracklets.size() == 3);
  CHECK(tracklets[0].id == 1);
  CHECK(tracklets[0].entries.size() == 30);
}

TEST_CASE("without record_history the tracker reports the same tracks and keeps no entries") {
  TrackerOptions o;
  o.record_history = false;
  Tracker<double> with;
  Tracker<double> without(o);
  for (int t = 0; t < 30; ++t) {
    const std::vector<Box> cars = t < 20 ? std::vector{car(0, t), car(1, t)} : std::vector{car(0, t)};
    const auto a = step(with, cars);
    const auto b = step(without, cars);
    REQUIRE(a.size() == b.size());
    for (std::size_t k = 0; k < a.size(); ++k) {
      CHECK(a[k].id == b[k].id);
      CHECK(a[k].box.center == b[k].box.center);
      CHECK(a[k].box.yaw == b[k].box.yaw);
    }
  }
  const auto kept = with.tracklets();
  const auto bare = without.tracklets();
  REQUIRE(kept.size() == bare.size());
  for (std::size_t k = 0; k < kept.size(); ++k) {
    CHECK(kept[k].id == bare[k].id);
    CHECK_FALSE(kept[k].entries.empty());
    CHECK(bare[k].entries.empty());
  }
}

TEST_CASE("new tracks are reported only after min_hits consecutive matches") {
  TrackerOptions o;
  o.min_hits = 3;
  Tracker<double> tr(o);
  for (int t = 0; t < 5; ++t) step(tr, {car(0, t)});
  // A second car appears at t = 5: frames 5 and 6 unreported (hit streak 1, 2), reported at 7.
  CHECK(step(tr, {car(0, 5), car(1, 5)}).size() == 1);
  CHECK(step(tr, {car(0, 6), car(1, 6)}).size() == 1);
  CHECK(step(tr, {car(0, 7), car(1, 7)}).size() == 2);
}

TEST_CASE("a heading flipped by pi is turned back and keeps the track") {
  Tracker<double> tr;
  int id = -1;
  for (int t = 0; t < 20; ++t) {
    Box b = car(0, t);
    if (t == 12) b.yaw = badet::wrap_angle(b.yaw + std::numbers::pi);  // detector's heading ambiguity
    const auto out = step(tr, {b});
    REQUIRE(out.size() == 1);
    if (t == 0) id = out[0].id;
    CHECK(out[0].id == id);
    CHECK(std::abs(badet::heading_difference(out[0].box.yaw, -std::numbers::pi / 2)) < 1e-6);
  }
  CHECK(tr.stats().yaw_flips == 1);
}

TEST_CASE("a track started from a turned detection is turned back by the heading vote, its history with it") {
  for (const bool vote : {true, false}) {
    TrackerOptions o;
    o.heading_vote = vote;
    Tracker<double> tr(o);
    Box first = car(0, 0);
    first.yaw = badet::wrap_angle(first.yaw + std::numbers::pi);  // the detector turned the first one
    step(tr, {first});
    const auto one = step(tr, {car(0, 1)});
    REQUIRE(one.size() == 1);
    CHECK(std::abs(badet::heading_difference(one[0].box.yaw, first.yaw)) < 1e-6);  // a tie keeps the side
    for (int t = 2; t < 10; ++t) {
      const auto out = step(tr, {car(0, t)});
      REQUIRE(out.size() == 1);
      const double truth_off = std::abs(badet::heading_difference(out[0].box.yaw, -std::numbers::pi / 2));
      if (vote) {
        CHECK(truth_off < 1e-6);
      } else {
        CHECK(truth_off > std::numbers::pi - 1e-6);
      }
    }
    CAPTURE(vote);
    CHECK(tr.stats().heading_turns == (vote ? 1 : 0));
    const auto tracklets = tr.tracklets();
    REQUIRE(tracklets.size() == 1);
    for (const auto& e : tracklets[0].entries) {
      const double off = std::abs(badet::heading_difference(e.box.yaw, -std::numbers::pi / 2));
      CHECK(vote == (off < 1e-6));
      CHECK(vote != (off > std::numbers::pi - 1e-6));
    }
  }
}

TEST_CASE("max_age deletes a track after max_age unmatched frames; immortal tracks come back") {
  auto run = [](TrackerOptions o, int gap) {
    Tracker<double> tr(o);
    std::vector<int> ids;
    for (int t = 0; t < 30; ++t) {
      const bool visible = t < 10 || t >= 10 + gap;
      const auto out = step(tr, visible ? std::vector<Box>{car(0, t)} : std::vector<Box>{});
      if (visible && !out.empty()) ids.push_back(out[0].id);
    }
    return ids;
  };
  TrackerOptions ab3d;
  ab3d.max_age = 2;
  const auto one_missed = run(ab3d, 1);
  CHECK(one_missed.front() == one_missed.back());
  const auto two_missed = run(ab3d, 2);
  CHECK(two_missed.front() != two_missed.back());
  TrackerOptions immortal;
  immortal.policy = badet::tracking::TrackPolicy::immortal;
  const auto long_gap = run(immortal, 8);  // predicted on at constant velocity for 8 frames
  CHECK(long_gap.front() == long_gap.back());
}

TEST_CASE("GIoU and centre distance associate a car too fast for IoU at its second frame") {
  // 5 m per frame along its 4 m length: the new track's zero-velocity prediction never overlaps.
  auto ids = [](TrackerOptions o) {
    Tracker<double> tr(o);
    std::vector<int> out;
    for (int t = 0; t < 6; ++t) {
      for (const auto& x : step(tr, {car(0, t, 0.0, 5.0)})) out.push_back(x.id);
    }
    return out;
  };
  TrackerOptions iou;
  CHECK(ids(iou).front() != ids(iou).back());
  TrackerOptions giou;
  giou.metric = badet::tracking::AssociationMetric::giou_3d;
  giou.threshold = -0.5;
  CHECK(ids(giou).front() == ids(giou).back());
  TrackerOptions dist;
  dist.metric = badet::tracking::AssociationMetric::center_distance;
  dist.threshold = 6.0;
  CHECK(ids(dist).front() == ids(dist).back());
  TrackerOptions greedy = dist;
  greedy.assignment = badet::tracking::AssignmentMethod::greedy;
  CHECK(ids(greedy) == ids(dist));
}

TEST_CASE("GIoU association skips only inadmissible pairs: it equals the assignment on the full GIoU matrix") {
  // Frame 0 starts one track per box (zero velocity, so its prediction is its box); frame 1
  // re-detects the near ones, moved, among new boxes. The tracker skips tracks out of reach and
  // pairs whose GIoU bound is below the threshold; the ids it reports must still be those of the
  // optimal assignment on the GIoU of every pair.
  std::mt19937_64 rng(17);
  auto uni = [&](double lo, double hi) { return std::uniform_real_distribution<double>(lo, hi)(rng); };
  auto random_car = [&](double z_max) {
    return Box{Eigen::Vector3d(uni(-30, 30), uni(0.5, 2.0), uni(4, z_max)), uni(3, 5), uni(1.5, 2.2), uni(1.3, 2.0),
               uni(-std::numbers::pi, std::numbers::pi)};
  };
  int matched = 0, near_threshold = 0;
  for (const double tau : {-0.9, -0.5, 0.0, 0.3}) {
    for (int scene = 0; scene < 10; ++scene) {
      CAPTURE(tau);
      CAPTURE(scene);
      std::vector<Box> first;
      for (int i = 0; i < 60; ++i) first.push_back(random_car(120));
      std::vector<Box> second;
      for (const auto& b : first) {
        if (b.center.z() > 50 || uni(0, 1) < 0.2) continue;
        Box m = b;
        m.center += Eigen::Vector3d(uni(-4, 4), uni(-0.3, 0.3), uni(-4, 4));
        m.yaw += uni(-0.5, 0.5);
        second.push_back(m);
      }
      for (int i = 0; i < 15; ++i) second.push_back(random_car(50));
      std::shuffle(second.begin(), second.end(), rng);

      TrackerOptions o;
      o.metric = badet::tracking::AssociationMetric::giou_3d;
      o.threshold = tau;
      o.policy = badet::tracking::TrackPolicy::immortal;
      Tracker<double> tr(o);
      REQUIRE(step(tr, first).size() == first.size());
      const auto out = step(tr, second);

      Eigen::MatrixXd cost(first.size(), second.size());
      for (std::size_t i = 0; i < first.size(); ++i) {
        for (std::size_t j = 0; j < second.size(); ++j) {
          const double g = badet::giou_3d(first[i], second[j]);
          cost(static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(j)) = -g;
          if (std::abs(g - tau) < 0.05) ++near_threshold;
        }
      }
      badet::tracking::LinearAssignment<double> la;
      std::vector<int> expected_id(second.size(), 0);  // 0: a new track
      for (const auto& p : la.solve(cost, -tau, badet::tracking::AssignmentMethod::optimal)) {
        expected_id[static_cast<std::size_t>(p.col)] = p.row + 1;
        ++matched;
      }
      REQUIRE(out.size() == second.size());
      for (const auto& x : out) {
        const int want = expected_id[static_cast<std::size_t>(x.detection)];
        CAPTURE(x.detection);
        if (want > 0) {
          CHECK(x.id == want);
        } else {
          CHECK(x.id > static_cast<int>(first.size()));
        }
      }
    }
  }
  // Not vacuous: many matches, and pairs close to every threshold.
  CHECK(matched > 400);
  CHECK(near_threshold > 100);
}

TEST_CASE("with ego poses, a parked car seen from a moving camera has zero world velocity") {
  Tracker<double> tr;
  const Eigen::Vector3d p_world(2.0, 0.8, 30.0);
  for (int t = 0; t < 15; ++t) {
    // The camera drives forward 1 m per frame and turns 0.02 rad per frame about y.
    const double a = 0.02 * t;
    const badet::SE3<double> T_world_cam(badet::SO3<double>::rot_y(a), Eigen::Vector3d(0, 0, 1.0 * t));
    const badet::SE3<double> T_cam_world = T_world_cam.inverse();
    Box b{T_cam_world * p_world, 4.0, 1.8, 1.5, badet::wrap_angle(0.3 - a)};
    const std::vector<Box> boxes{b};
    const std::vector<double> scores{2.0};
    const auto out = tr.update(boxes, scores, &T_world_cam);
    REQUIRE(out.size() == 1);
    CHECK(out[0].id == 1);
    CHECK((out[0].box.center - b.center).norm() < 1e-6);
    CHECK(std::abs(badet::heading_difference(out[0].box.yaw, b.yaw)) < 1e-9);
  }
}

TEST_CASE("bad input and bad options throw std::invalid_argument naming the argument") {
  Tracker<double> tr;
  std::vector<Box> boxes{car(0, 0), car(1, 0)};
  std::vector<double> one{1.0};
  CHECK_THROWS_WITH_AS(tr.update(boxes, one), doctest::Contains("same length"), std::invalid_argument);
  std::vector<double> two{1.0, 1.0};
  boxes[1].w = -1.0;
  CHECK_THROWS_WITH_AS(tr.update(boxes, two), doctest::Contains("boxes[1].w"), std::invalid_argument);
  boxes[1] = car(1, 0);
  boxes[0].center.x() = std::nan("");
  CHECK_THROWS_WITH_AS(tr.update(boxes, two), doctest::Contains("boxes[0].center.x"), std::invalid_argument);
  boxes[0] = car(0, 0);
  two[1] = std::nan("");
  CHECK_THROWS_WITH_AS(tr.update(boxes, two), doctest::Contains("scores[1]"), std::invalid_argument);
  CHECK(tr.stats().frames == 0);  // nothing was processed
  TrackerOptions o;
  o.min_hits = 0;
  CHECK_THROWS_WITH_AS(Tracker<double>{o}, doctest::Contains("min_hits"), std::invalid_argument);
  o = {};
  o.metric = badet::tracking::AssociationMetric::center_distance;
  o.threshold = -1;
  CHECK_THROWS_WITH_AS(Tracker<double>{o}, doctest::Contains("threshold"), std::invalid_argument);
  CHECK_FALSE(badet::tracking::parse_association_metric("iou3d").has_value());
  CHECK(badet::tracking::parse_track_policy("immortal") == badet::tracking::TrackPolicy::immortal);
}

TEST_CASE("headings of any finite size keep the tracks finite") {
  // Fuzzing found a track turning NaN when one detection's yaw was -7.7e307 and the next -1.8e308.
  TrackerOptions o;
  o.min_hits = 1;
  Tracker<double> tr(o);
  int id = -1;
  for (const double yaw : {-7.7e307, -std::numeric_limits<double>::max(), 1e300, 0.3}) {
    Box b = car(0, 0);
    b.yaw = yaw;
    const std::vector<Box> boxes{b};
    const std::vector<double> scores{1.0};
    const auto out = tr.update(boxes, scores);
    REQUIRE(out.size() == 1);
    CHECK(out[0].box.is_valid());
    if (id < 0) id = out[0].id;
    CHECK(out[0].id == id);  // one track throughout
  }
}

TEST_CASE("score gating drops low detections and the tracker is deterministic") {
  TrackerOptions o;
  o.score_threshold = 0.5;
  auto run = [&] {
    Tracker<double> tr(o);
    std::vector<int> ids;
    for (int t = 0; t < 12; ++t) {
      const std::vector<Box> boxes{car(0, t), car(1, t), car(2, t)};
      const std::vector<double> scores{1.0, 0.2, t % 4 == 0 ? 0.1 : 0.9};
      for (const auto& x : tr.update(boxes, scores)) {
        CHECK(x.detection != 1);
        ids.push_back(x.id * 100 + x.detection);
      }
    }
    return ids;
  };
  const auto a = run();
  CHECK(a == run());
  CHECK(!a.empty());
}

TEST_CASE("KITTI 0000: the default tracker reaches the measured MOTA and sAMOTA") {
  const auto data = badet::test::data_dir();
  const fs::path root = data ? *data / "kitti-tracking" : fs::path();
  if (!data || !fs::is_regular_file(root / "detections" / "pointrcnn_Car" / "0000.txt")) {
    MESSAGE("skipped: KITTI tracking data not found (set BADET_DATA_DIR to the shared data folder)");
    return;
  }
  badet::eval::MotSequence seq;
  seq.name = "0000";
  seq.ground_truth = badet::eval::read_kitti_labels(root / "label_02" / "0000.txt");
  const auto dets = badet::eval::read_kitti_detections(root / "detections" / "pointrcnn_Car" / "0000.txt");
  for (const auto& g : seq.ground_truth) seq.num_frames = std::max(seq.num_frames, g.frame + 1);
  for (const auto& d : dets) seq.num_frames = std::max(seq.num_frames, d.frame + 1);
  Tracker<double> tr;
  std::size_t k = 0;
  for (int f = 0; f < seq.num_frames; ++f) {
    std::vector<Box> boxes;
    std::vector<double> scores;
    std::vector<const badet::eval::KittiDetection*> rows;
    for (; k < dets.size() && dets[k].frame == f; ++k) {
      boxes.push_back(dets[k].box3d);
      scores.push_back(dets[k].score);
      rows.push_back(&dets[k]);
    }
    for (const auto& o : tr.update(boxes, scores)) {
      const auto& d = *rows[static_cast<std::size_t>(o.detection)];
      seq.results.push_back({f, o.id, "Car", d.alpha, d.box2d, o.box, o.score});
    }
  }
  const auto s = badet::eval::evaluate_kitti_mot(std::span<const badet::eval::MotSequence>(&seq, 1), badet::eval::ClearMotOptions{});
  MESSAGE("KITTI 0000: sAMOTA " << s.samota << ", MOTA " << s.best.mota << ", IDS " << s.best.id_switches);
  // Thresholds below the figures of docs/benchmarks.md ("Tracking on KITTI"), with room for noise.
  CHECK(s.samota > 0.90);
  CHECK(s.best.mota > 0.80);
  CHECK(s.best.id_switches <= 2);
}

namespace {

// A box at x along the camera x axis (z = 20), 4 m long: boxes at the same y, z and size overlap
// as intervals, 3D IoU = overlap / (8 - overlap).
Box at_x(double x) { return Box{Eigen::Vector3d(x, 0.8, 20.0), 4.0, 1.8, 1.5, 0.0}; }

}  // namespace

TEST_CASE("gating after the assignment (AB3DMOT) takes the largest total overlap, then undoes the pairs below the gate") {
  // Tracks T1 at x = 0 and T2 at 5.5; detections D1 at 2.0 (IoU 1/3 with T1, 1/15 with T2), D2 at
  // -2.2 (0.29 with T1), D3 far away. The largest total is T1-D2 + T2-D1 (0.357 > 1/3), and T2-D1
  // falls under the gate 0.1; the admissible pairs first give T1-D1.
  REQUIRE(badet::iou_3d(at_x(0), at_x(2.0)) == doctest::Approx(1.0 / 3.0));
  REQUIRE(badet::iou_3d(at_x(0), at_x(-2.2)) == doctest::Approx(1.8 / 6.2));
  REQUIRE(badet::iou_3d(at_x(5.5), at_x(2.0)) == doctest::Approx(0.5 / 7.5));
  auto run = [](bool after) {
    TrackerOptions o;
    o.threshold = 0.1;
    o.gate_after_assignment = after;
    Tracker<double> tr(o);
    step(tr, {at_x(0), at_x(5.5)});
    return step(tr, {at_x(2.0), at_x(-2.2), at_x(60.0)});
  };
  const auto detection_of = [](const auto& out, int id) {
    for (const auto& o : out) {
      if (o.id == id) return o.detection;
    }
    return -2;
  };
  const auto before = run(false);
  CHECK(detection_of(before, 1) == 0);  // T1 takes D1
  CHECK(detection_of(before, 3) == 1);  // D2 starts track 3, D3 track 4
  CHECK(detection_of(before, 4) == 2);
  const auto after = run(true);
  CHECK(detection_of(after, 1) == 1);  // T1 takes D2
  CHECK(detection_of(after, 2) == -2);  // T2-D1 undone: T2 unmatched, not reported
  // AB3DMOT's start order: the detections left unassigned (D3) before the undone ones (D1).
  CHECK(detection_of(after, 3) == 2);
  CHECK(detection_of(after, 4) == 0);
}

TEST_CASE("AB3DMOT v1's reporting: every match counts towards min_hits, one predicted frame after a miss") {
  Tracker<double> tr(badet::tracking::ab3dmot_v1_options());
  for (int t = 0; t < 6; ++t) REQUIRE(step(tr, {car(0, t)}).size() == 1);
  // Missed once: reported with the prediction (moved by the velocity), no detection, the last score.
  const auto coast = step(tr, {});
  REQUIRE(coast.size() == 1);
  CHECK(coast[0].detection == -1);
  CHECK(coast[0].score == 1.0);
  CHECK((coast[0].box.center - car(0, 6).center).norm() < 0.05);
  // Matched again: reported at once, since the 7 matches count, not the run of 1 since the miss.
  CHECK(step(tr, {car(0, 7)}).size() == 1);
  TrackerOptions streak = badet::tracking::ab3dmot_v1_options();
  streak.count_all_hits = false;
  Tracker<double> tr2(streak);
  for (int t = 0; t < 6; ++t) step(tr2, {car(0, t)});
  step(tr2, {});
  CHECK(step(tr2, {car(0, 7)}).empty());  // run of 1 < min_hits 3
  // Missed twice: deleted (max_age 2); the new track is reported from its third match on.
  step(tr, {});
  step(tr, {});
  CHECK(step(tr, {car(0, 10)}).empty());
  CHECK(step(tr, {car(0, 11)}).empty());
  const auto reborn = step(tr, {car(0, 12)});
  REQUIRE(reborn.size() == 1);
  CHECK(reborn[0].id == 2);
}

TEST_CASE("flip_track turns the track's heading to the detection's side instead of the detection") {
  auto last_yaw = [](bool flip_track) {
    TrackerOptions o;
    o.flip_track = flip_track;
    o.heading_vote = false;
    Tracker<double> tr(o);
    double yaw = 0;
    for (int t = 0; t < 6; ++t) {
      Box b = car(0, t);
      if (t >= 3) b.yaw = badet::opposite_heading(b.yaw);
      const auto out = step(tr, {b});
      REQUIRE(out.size() == 1);
      yaw = out[0].box.yaw;
    }
    return yaw;
  };
  const double side = -std::numbers::pi / 2;
  CHECK(std::abs(badet::heading_difference(last_yaw(false), side)) < 1e-9);
  CHECK(std::abs(badet::heading_difference(last_yaw(true), badet::opposite_heading(side))) < 1e-9);
}

TEST_CASE("bottom_center_state filters KITTI's bottom centre: a car on the road keeps its bottom while h changes") {
  // Detections with the bottom at y = 1.6 and the height alternating 1.4 / 1.8.
  auto bottoms = [](bool bottom_state) {
    TrackerOptions o;
    o.bottom_center_state = bottom_state;
    Tracker<double> tr(o);
    std::vector<double> out;
    for (int t = 0; t < 8; ++t) {
      const double h = t % 2 == 0 ? 1.4 : 1.8;
      const Box b{Eigen::Vector3d(0.0, 1.6 - h / 2, 20.0), 4.0, 1.8, h, 0.0};
      const auto r = step(tr, {b});
      REQUIRE(r.size() == 1);
      out.push_back(r[0].box.kitti_bottom_center().y());
    }
    return out;
  };
  double spread_bottom = 0, spread_centre = 0;
  for (double y : bottoms(true)) spread_bottom = std::max(spread_bottom, std::abs(y - 1.6));
  for (double y : bottoms(false)) spread_centre = std::max(spread_centre, std::abs(y - 1.6));
  CHECK(spread_bottom < 1e-9);
  CHECK(spread_centre > 0.01);
}

TEST_CASE("birth_score_threshold: a low-scored detection continues a track but starts none") {
  TrackerOptions o;
  o.birth_score_threshold = 0.5;
  Tracker<double> tr(o);
  const std::vector<Box> two{car(0, 0), car(1, 0)};
  const std::vector<double> scores{0.9, 0.1};
  CHECK(tr.update(two, scores).size() == 1);  // car 1 is too weak to start a track
  CHECK(tr.num_tracks() == 1);
  const std::vector<Box> one{car(0, 1)};
  const std::vector<double> weak{0.1};
  const auto out = tr.update(one, weak);
  REQUIRE(out.size() == 1);
  CHECK(out[0].id == 1);
}

TEST_CASE("option checks of the AB3DMOT rules") {
  TrackerOptions o;
  o.gate_after_assignment = true;
  o.metric = badet::tracking::AssociationMetric::giou_3d;
  CHECK_THROWS_WITH_AS(Tracker<double>{o}, doctest::Contains("gate_after_assignment"), std::invalid_argument);
  TrackerOptions r;
  r.report_unmatched_frames = -1;
  CHECK_THROWS_WITH_AS(Tracker<double>{r}, doctest::Contains("report_unmatched_frames"), std::invalid_argument);
  TrackerOptions b;
  b.birth_score_threshold = std::numeric_limits<double>::quiet_NaN();
  CHECK_THROWS_WITH_AS(Tracker<double>{b}, doctest::Contains("birth_score_threshold"), std::invalid_argument);
}
