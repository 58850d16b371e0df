// CLEAR-MOT with KITTI's rules on small hand-made sequences, each metric worked out by hand in
// the comments; AB3DMOT's recall-step thresholds and sAMOTA; the detection reader and the result
// writer / reader; bad input.
#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <span>
#include <string>
#include <vector>

#include <doctest/doctest.h>

#include "badet/eval/clear_mot.hpp"
#include "badet/eval/kitti_io.hpp"

namespace fs = std::filesystem;
using badet::eval::ClearMotOptions;
using badet::eval::KittiLabel;
using badet::eval::KittiTrackingResult;
using badet::eval::MotSequence;

namespace {

// Boxes 4 m long (along x, yaw 0), 2 m wide, 1.5 m high at (x, 0.8, 20): two of them shifted by
// 1 m along x overlap 3 x 2 x 1.5 = 9 of a union 12 + 12 - 9 = 15, IoU 0.6.
badet::Box3D<double> box_at(double x) { return {Eigen::Vector3d(x, 0.8, 20.0), 4.0, 2.0, 1.5, 0.0}; }

KittiLabel gt(int frame, int id, double x, const std::string& type = "Car", double truncated = 0, int occluded = 0) {
  KittiLabel l;
  l.frame = frame;
  l.track_id = id;
  l.type = type;
  l.truncated = truncated;
  l.occluded = occluded;
  l.box2d = {100, 100, 200, 200};
  l.box3d = box_at(x);
  return l;
}

KittiLabel dont_care(int frame, badet::Box2D<double> b) {
  KittiLabel l;
  l.frame = frame;
  l.type = "DontCare";
  l.box2d = b;
  l.box3d = badet::Box3D<double>::from_kitti(-1, -1, -1, -1000, -1000, -1000, -10);
  return l;
}

KittiTrackingResult res(int frame, int id, double x, double score = 1.0,
                        badet::Box2D<double> b = {100, 100, 200, 200}, const std::string& type = "Car") {
  return {frame, id, type, -10.0, b, box_at(x), score};
}

badet::eval::ClearMotResult eval(const MotSequence& s, const ClearMotOptions& o = {},
                           double recall = 1.0) {
  return badet::eval::evaluate_clear_mot(std::span<const MotSequence>(&s, 1), o,
                                   -std::numeric_limits<double>::infinity(), recall);
}

// Ground-truth car 0 in frames 0-3 at x = 0. Tracker: id 1 exact in frame 0 and 1 m off in frame
// 1 (IoU 0.6), nothing in frame 2, id 2 exact in frame 3; and id 9 far away in frame 1.
MotSequence sequence_a() {
  MotSequence s;
  s.name = "a";
  for (int f = 0; f < 4; ++f) s.ground_truth.push_back(gt(f, 0, 0.0));
  s.results = {res(0, 1, 0.0), res(1, 1, 1.0), res(1, 9, 50.0), res(3, 2, 0.0)};
  return s;
}

}  // namespace

TEST_CASE("sequence a at IoU 0.25: a miss, a false positive and a fragmentation, no ID switch") {
  const auto r = eval(sequence_a());
  // Matches in frames 0, 1, 3: TP 3; frame 2 missed: FN 1; id 9: FP 1. Trajectory [1, 1, -1, 2]:
  // the id changes across a gap, which KITTI counts as a fragmentation (at the last frame), not
  // an ID switch (it needs the previous frame matched).
  CHECK(r.num_gt == 4);
  CHECK(r.tp == 3);
  CHECK(r.fn == 1);
  CHECK(r.fp == 1);
  CHECK(r.id_switches == 0);
  CHECK(r.fragments == 1);
  CHECK(r.num_tracker == 4);
  // MOTA = 1 - (1 + 1 + 0) / 4 = 0.5; MOTP = (1 + 0.6 + 1) / 3; precision = recall = 3 / 4.
  CHECK(r.mota == doctest::Approx(0.5));
  CHECK(r.moda == doctest::Approx(0.5));
  CHECK(r.motp == doctest::Approx(2.6 / 3.0));
  CHECK(r.precision == doctest::Approx(0.75));
  CHECK(r.recall == doctest::Approx(0.75));
  CHECK(r.f1 == doctest::Approx(0.75));
  // Tracked in 3 of 4 frames: partly tracked.
  CHECK(r.trajectories == 1);
  CHECK(r.partly_tracked == 1);
  CHECK(r.mostly_tracked == 0);
  // sMOTA at recall target 0.75: 1 - (2 - 0.25 * 4) / (0.75 * 4) = 2 / 3.
  CHECK(eval(sequence_a(), {}, 0.75).smota == doctest::Approx(2.0 / 3.0));
  // At recall target 1 sMOTA equals MOTA when MOTA is in [0, 1].
  CHECK(r.smota == doctest::Approx(0.5));
}

TEST_CASE("sequence a at IoU 0.7: the 0.6 overlap no longer matches") {
  ClearMotOptions o;
  o.min_overlap = 0.7;
  const auto r = eval(sequence_a(), o);
  // TP 2 (frames 0, 3); FN 2 (frames 1, 2); FP 2 (id 1 in frame 1, id 9). MOTA = 1 - 4 / 4 = 0.
  CHECK(r.tp == 2);
  CHECK(r.fn == 2);
  CHECK(r.fp == 2);
  CHECK(r.mota == doctest::Approx(0.0));
  // Trajectory [1, -1, -1, 2]: one fragmentation, no switch; tracked 2 / 4: partly tracked.
  CHECK(r.id_switches == 0);
  CHECK(r.fragments == 1);
  CHECK(r.partly_tracked == 1);
}

TEST_CASE("an id change between consecutive matched frames is an ID switch and a fragmentation") {
  MotSequence s;
  for (int f = 0; f < 3; ++f) s.ground_truth.push_back(gt(f, 0, 0.0));
  s.results = {res(0, 5, 0.0), res(1, 5, 0.0), res(2, 6, 0.0)};
  const auto r = eval(s);
  // Trajectory [5, 5, 6]: switch at frame 2 (frame 1 matched); the last-frame rule adds a
  // fragmentation. MOTA = 1 - 1 / 3; tracked 3 / 3: mostly tracked.
  CHECK(r.tp == 3);
  CHECK(r.id_switches == 1);
  CHECK(r.fragments == 1);
  CHECK(r.mota == doctest::Approx(2.0 / 3.0));
  CHECK(r.mostly_tracked == 1);
}

TEST_CASE("KITTI's ignore rules: Van, truncation, occlusion, DontCare, 25 px height, other classes") {
  MotSequence s;
  s.ground_truth = {
      gt(0, 0, 0.0),                    // car, matched by tracker 1: TP
      gt(0, 1, 10.0, "Van"),            // van, matched by tracker 2: neither TP nor FP
      gt(0, 2, 20.0, "Van"),            // van, unmatched: no miss
      gt(0, 3, 30.0, "Car", 1.0),       // truncated, unmatched: no miss
      gt(0, 4, 40.0, "Car", 0.0, 3),    // occlusion unknown (3 > 2), matched by tracker 3: ignored
      gt(0, 5, 50.0, "Car", 0.0, 2),    // largely occluded (2 is allowed), unmatched: FN
      gt(0, 6, 100.0, "Pedestrian"),    // another class: not evaluated at all
      dont_care(0, {500, 100, 600, 200}),
  };
  s.results = {
      res(0, 1, 0.0),
      res(0, 2, 10.0),
      res(0, 3, 40.0),
      res(0, 4, 60.0, 1.0, {510, 110, 590, 190}),  // inside the DontCare region: ignored
      res(0, 5, 70.0, 1.0, {505, 100, 700, 200}),  // 95 x 100 of 195 x 100 = 0.487 inside: FP
      res(0, 6, 80.0, 1.0, {100, 100, 200, 125}),  // 25 px high: ignored
      res(0, 7, 90.0, 1.0, {100, 100, 200, 126}),  // 26 px high: FP
      res(0, 8, 0.0, 1.0, {100, 100, 200, 200}, "Pedestrian"),  // another class: not loaded
  };
  const auto r = eval(s);
  CHECK(r.num_gt == 2);           // cars 0 and 5
  CHECK(r.tp == 1);
  CHECK(r.fn == 1);
  CHECK(r.fp == 2);               // trackers 5 and 7
  CHECK(r.ignored_gt == 4);       // 1, 2, 3, 4
  CHECK(r.ignored_tp == 2);       // trackers 2 and 3
  CHECK(r.ignored_tracker == 2);  // trackers 4 and 6
  CHECK(r.num_tracker == 7);
  CHECK(r.mota == doctest::Approx(1.0 - 3.0 / 2.0));
  CHECK(r.trajectories == 2);     // 1-4 are ignored throughout
  CHECK(r.mostly_tracked == 1);
  CHECK(r.mostly_lost == 1);
  // With the DontCare rule off (AB3DMOT's 3D mode), tracker 4 becomes a false positive.
  ClearMotOptions no_dc;
  no_dc.dontcare_min_overlap = 1.0;
  CHECK(eval(s, no_dc).fp == 3);
  // Max truncation 1 makes car 3 a miss.
  ClearMotOptions trunc;
  trunc.max_truncation = 1;
  CHECK(eval(s, trunc).fn == 2);
}

TEST_CASE("AB3DMOT's recall-step thresholds, worked by hand") {
  // Scores 0.9 0.8 0.7 0.6 of 4 ground-truth boxes, 4 steps. The rank i point (recall (i+1)/4)
  // is taken for the current step while the next point is not nearer: rank 0 for step 0
  // (dropped), rank 1 for 0.25, rank 2 for 0.5, rank 3 (last) for 0.75.
  const auto t = badet::eval::recall_step_thresholds({0.6, 0.9, 0.7, 0.8}, 4, 4);
  REQUIRE(t.size() == 3);
  CHECK(t[0].first == doctest::Approx(0.25));
  CHECK(t[0].second == 0.8);
  CHECK(t[1].first == doctest::Approx(0.5));
  CHECK(t[1].second == 0.7);
  CHECK(t[2].first == doctest::Approx(0.75));
  CHECK(t[2].second == 0.6);
  CHECK(badet::eval::recall_step_thresholds({}, 4, 40).empty());
  CHECK(badet::eval::recall_step_thresholds({1.0}, 0, 40).empty());
}

TEST_CASE("sAMOTA, AMOTA and the best-MOTA threshold on a sequence with a low-scored false track") {
  // Car 0 in frames 0-3, tracked exactly by id 1 (score 2); id 2 (score 1) is a false track in
  // frames 0-1. With every box: TP 4, FP 2, MOTA 1 - 2 / 4 = 0.5. Matched track scores [2, 2, 2,
  // 2] over 4 boxes give, with 4 steps, thresholds 2 at recalls 0.25, 0.5, 0.75. At threshold 2
  // track 2 (mean 1) is dropped: MOTA 1, and sMOTA = clamp(1 + (1 - r) / r) = 1 at each step.
  // sAMOTA = AMOTA = (1 + 1 + 1 + 0) / 4 = 0.75 (the fourth step is never reached).
  MotSequence s;
  for (int f = 0; f < 4; ++f) {
    s.ground_truth.push_back(gt(f, 0, 0.0));
    s.results.push_back(res(f, 1, 0.0, 2.0));
  }
  s.results.push_back(res(0, 2, 50.0, 1.0));
  s.results.push_back(res(1, 2, 50.0, 1.0));
  ClearMotOptions o;
  o.recall_steps = 4;
  const auto sum = badet::eval::evaluate_kitti_mot(std::span<const MotSequence>(&s, 1), o);
  CHECK(sum.all.mota == doctest::Approx(0.5));
  CHECK(sum.all.fp == 2);
  REQUIRE(sum.thresholds.size() == 3);
  CHECK(sum.thresholds[0] == 2.0);
  CHECK(sum.samota == doctest::Approx(0.75));
  CHECK(sum.amota == doctest::Approx(0.75));
  CHECK(sum.amotp == doctest::Approx(0.75));
  CHECK(sum.best.mota == doctest::Approx(1.0));
  CHECK(sum.best.score_threshold == 2.0);
  CHECK(sum.best.fp == 0);
}

TEST_CASE("evaluation rejects bad options and bad boxes, naming them") {
  MotSequence s = sequence_a();
  ClearMotOptions o;
  o.min_overlap = 0;
  CHECK_THROWS_WITH_AS(eval(s, o), doctest::Contains("min_overlap"), std::invalid_argument);
  s.results[2].score = std::nan("");
  CHECK_THROWS_WITH_AS(eval(s), doctest::Contains("sequences[0].results[2].score"), std::invalid_argument);
  s = sequence_a();
  s.ground_truth[1].box3d.h = 0;
  CHECK_THROWS_WITH_AS(eval(s), doctest::Contains("sequences[0].ground_truth[1].box3d.h"), std::invalid_argument);
  CHECK_THROWS_WITH_AS(eval(sequence_a(), {}, 0.0), doctest::Contains("recall_target"), std::invalid_argument);
}

TEST_CASE("detection reader, result writer and reader round trip; malformed files name the line") {
  const fs::path dir = fs::temp_directory_path() / "badet_clear_mot_test";
  fs::create_directories(dir);
  {
    std::ofstream(dir / "det.txt")
        << "1,2,298.3125,165.1800,458.2292,293.4391,8.2981,1.9605,1.8137,4.7549,-4.5720,1.8435,13.5308,-2.1125,-1.7867\n"
        << "0,2,10,20,30,40,-0.45,1.5,1.6,3.9,1.0,1.7,20.0,0.1,0.2\n";
  }
  const auto dets = badet::eval::read_kitti_detections(dir / "det.txt");
  REQUIRE(dets.size() == 2);
  CHECK(dets[0].frame == 0);  // sorted by frame
  CHECK(dets[1].score == doctest::Approx(8.2981));
  CHECK(dets[1].box3d.l == doctest::Approx(4.7549));
  CHECK(dets[1].box3d.center.y() == doctest::Approx(1.8435 - 1.9605 / 2));  // bottom centre moved up
  CHECK(dets[1].box2d.x2 == doctest::Approx(458.2292));
  CHECK(dets[1].alpha == doctest::Approx(-1.7867));

  std::vector<KittiTrackingResult> rows{{3, 7, "Car", -1.5, {10, 20, 30, 40}, box_at(1.25), 8.5}};
  rows[0].box3d.yaw = 0.75;
  badet::eval::write_kitti_tracking_results(dir / "res.txt", rows);
  const auto back = badet::eval::read_kitti_tracking_results(dir / "res.txt");
  REQUIRE(back.size() == 1);
  CHECK(back[0].frame == 3);
  CHECK(back[0].track_id == 7);
  CHECK(back[0].type == "Car");
  CHECK(back[0].score == doctest::Approx(8.5));
  CHECK((back[0].box3d.center - rows[0].box3d.center).norm() < 1e-5);
  CHECK(back[0].box3d.yaw == doctest::Approx(0.75));
  // The written file is also a valid label file (its first 17 fields).
  const auto as_labels = badet::eval::read_kitti_labels(dir / "res.txt");
  CHECK(as_labels[0].box3d.l == doctest::Approx(4.0));

  { std::ofstream(dir / "short.txt") << "0,2,10,20,30,40,-0.45,1.5,1.6,3.9,1.0,1.7,20.0,0.1,0.2\n0,2,10,20\n"; }
  CHECK_THROWS_WITH_AS(badet::eval::read_kitti_detections(dir / "short.txt"), doctest::Contains("short.txt:2"),
                       std::invalid_argument);
  { std::ofstream(dir / "long.txt") << "0,2,10,20,30,40,-0.45,1.5,1.6,3.9,1.0,1.7,20.0,0.1,0.2,9\n"; }
  CHECK_THROWS_WITH_AS(badet::eval::read_kitti_detections(dir / "long.txt"), doctest::Contains("got more"),
                       std::invalid_argument);
  { std::ofstream(dir / "neg.txt") << "0,2,10,20,30,40,-0.45,1.5,-1.6,3.9,1.0,1.7,20.0,0.1,0.2\n"; }
  CHECK_THROWS_WITH_AS(badet::eval::read_kitti_detections(dir / "neg.txt"), doctest::Contains("w must be positive"),
                       std::invalid_argument);
  { std::ofstream(dir / "nan.txt") << "0,2,10,20,30,40,nan,1.5,1.6,3.9,1.0,1.7,20.0,0.1,0.2\n"; }
  CHECK_THROWS_AS(badet::eval::read_kitti_detections(dir / "nan.txt"), std::invalid_argument);
  { std::ofstream(dir / "bad_res.txt") << "0 1 Car -1 -1 0 10 20 30 40 1.5 1.6 3.9 1 1.7 20 0.1\n"; }
  CHECK_THROWS_WITH_AS(badet::eval::read_kitti_tracking_results(dir / "bad_res.txt"), doctest::Contains("18 fields"),
                       std::invalid_argument);
  CHECK_THROWS_AS(badet::eval::read_kitti_detections(dir / "missing.txt"), std::invalid_argument);
  rows[0].type = "Big Car";
  CHECK_THROWS_WITH_AS(badet::eval::write_kitti_tracking_results(dir / "x.txt", rows), doctest::Contains("one word"),
                       std::invalid_argument);
  fs::remove_all(dir);
}
