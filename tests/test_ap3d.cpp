// 3D AP / APH evaluator: the 40-point integration rule on hand-made precision-recall curves, a
// hand-worked frame (true and false positives, an ignored box, heading weights, distance bands),
// pose errors, and bad input.
#include <cmath>
#include <functional>
#include <limits>
#include <numbers>
#include <stdexcept>
#include <string>
#include <vector>

#include <doctest/doctest.h>

#include "badet/eval/ap3d.hpp"

using badet::Detection;
using badet::eval::ApEvaluator;
using badet::eval::ApOptions;
using badet::eval::GroundTruthBox;
using Box = badet::Box3D<double>;

namespace {

Detection det(const Box& b, double score) {
  Detection d;
  d.box3d = b;
  d.score = score;
  return d;
}

std::string message_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return "";
}

}  // namespace

TEST_CASE("interpolated_ap follows the 40-point rule on hand-made curves") {
  // 4 ground truths; detections TP, FP, TP, TP: recall .25 .25 .5 .75, precision 1 .5 2/3 .75.
  // Recall points 1..10 / 40 see max precision 1, 11..30 see 0.75, 31..40 are not reached:
  // AP = (10 * 1 + 20 * 0.75) / 40 = 0.625. With 4 points: (1 + .75 + .75 + 0) / 4 = 0.625 too.
  const std::vector<double> r{0.25, 0.25, 0.5, 0.75};
  const std::vector<double> p{1.0, 0.5, 2.0 / 3.0, 0.75};
  CHECK(badet::eval::interpolated_ap(r, p, 40) == doctest::Approx(0.625));
  CHECK(badet::eval::interpolated_ap(r, p, 4) == doctest::Approx(0.625));
  // 11 points (PASCAL VOC's 0, .1, ..., 1 without 0): .1 .2 -> 1, .3 .. .7 -> .75, .8 .9 1 -> 0.
  CHECK(badet::eval::interpolated_ap(r, p, 10) == doctest::Approx((2 * 1.0 + 5 * 0.75) / 10));
  // A perfect detector, and one whose recall only reaches 1/3 + 1/3 + 1/3 by rounding.
  CHECK(badet::eval::interpolated_ap(std::vector<double>{0.5, 1.0}, std::vector<double>{1.0, 1.0}) == doctest::Approx(1.0));
  const double third = 1.0 / 3.0;
  CHECK(badet::eval::interpolated_ap(std::vector<double>{third, third + third, third + third + third},
                                     std::vector<double>{1.0, 1.0, 1.0}) == doctest::Approx(1.0));
  // Empty curve.
  CHECK(badet::eval::interpolated_ap(std::vector<double>{}, std::vector<double>{}) == 0.0);
  CHECK_THROWS_AS(badet::eval::interpolated_ap(std::vector<double>{0.1}, std::vector<double>{}), std::invalid_argument);
}

TEST_CASE("a hand-worked frame gives the expected AP, APH, counts and bands") {
  const Box gt1{Eigen::Vector3d(0, 0, 10), 2, 2, 2, 0};    // square footprint, band [0, 30)
  const Box gt2{Eigen::Vector3d(3, 0, 20), 4, 2, 1.5, 0};  // band [0, 30)
  const Box gt3{Eigen::Vector3d(0, 0, 60), 4, 2, 1.5, 0};  // band [50, inf), missed
  const Box gt4{Eigen::Vector3d(0, 0, 35), 4, 2, 1.5, 0};  // ignored
  Box d1 = gt1;
  d1.yaw = std::numbers::pi / 2;  // the same box (IoU 1), heading off by pi/2: weight 0.5
  Box d2 = gt2;
  d2.center.x() += 1.0;  // along its length: IoU (4 - 1) / (4 + 1) = 0.6
  const Box d3{Eigen::Vector3d(10, 0, 40), 4, 2, 1.5, 0};  // false positive in [30, 50)
  const std::vector<Detection> dets{det(d2, 0.8), det(d1, 0.9), det(d3, 0.95), det(gt4, 0.5)};
  const std::vector<GroundTruthBox> gts{{gt1}, {gt2}, {gt3}, {gt4, badet::ObjectClass::car, true}};
  CHECK(badet::iou_3d(d2, gt2) == doctest::Approx(0.6));
  ApEvaluator ev;
  ev.add_frame(dets, gts);
  const auto r = ev.result();
  REQUIRE(r.bands.size() == 3);
  CHECK(r.num_frames == 1);
  CHECK(r.num_detections == 4);
  const auto& b0 = r.bands[0];
  CHECK(b0.num_gt == 2);
  // IoU 0.7: d1 TP (h 0.5), d2 FP. Recall .5 .5, precision 1 .5: AP = 20 / 40; APH = 20 * 0.5 / 40.
  CHECK(b0.ap[0] == doctest::Approx(0.5));
  CHECK(b0.aph[0] == doctest::Approx(0.25));
  CHECK(b0.tp[0] == 1);
  CHECK(b0.fp[0] == 1);
  // IoU 0.5: both TP. AP 1; heading precision .5 then .75, interpolated to .75 everywhere.
  CHECK(b0.ap[1] == doctest::Approx(1.0));
  CHECK(b0.aph[1] == doctest::Approx(0.75));
  // [30, 50): no ground truth left (gt4 ignored, its detection dropped), one false positive.
  CHECK(r.bands[1].num_gt == 0);
  CHECK(std::isnan(r.bands[1].ap[0]));
  CHECK(r.bands[1].fp[1] == 1);
  CHECK(r.bands[1].tp[1] == 0);
  // [50, inf): one missed ground truth.
  CHECK(r.bands[2].num_gt == 1);
  CHECK(r.bands[2].ap[1] == 0.0);
  CHECK(r.bands[2].fp[1] == 0);
  // Overall at 0.5: FP (.95), TP (.9), TP (.8) over 3 ground truths: recall 0, 1/3, 2/3, precision
  // 0, 1/2, 2/3; recall points 1..26 / 40 see 2/3: AP = 26 * (2/3) / 40.
  CHECK(r.overall.num_gt == 3);
  CHECK(r.overall.ap[1] == doctest::Approx(26.0 * (2.0 / 3.0) / 40.0));
  CHECK(r.overall.fp[1] == 1);
  CHECK(r.overall.tp[1] == 2);
  // The curves the AP integrates, in score order: the overall one at 0.5 as worked out above.
  const std::vector<double> rec{0.0, 1.0 / 3.0, 2.0 / 3.0}, prec{0.0, 0.5, 2.0 / 3.0};
  REQUIRE(r.overall.recall[1].size() == 3);
  for (std::size_t k = 0; k < 3; ++k) {
    CHECK(r.overall.recall[1][k] == doctest::Approx(rec[k]));
    CHECK(r.overall.precision[1][k] == doctest::Approx(prec[k]));
  }
  CHECK(r.bands[1].recall[1].empty());  // no ground truth: no curve
  for (const auto* b : {&r.bands[0], &r.bands[2], &r.overall}) {
    for (std::size_t t = 0; t < 2; ++t) {
      CHECK(badet::eval::interpolated_ap(b->recall[t], b->precision[t]) == doctest::Approx(b->ap[t]));
    }
  }
}

TEST_CASE("greedy matching by score: the higher-scored duplicate takes the ground truth") {
  const Box gt{Eigen::Vector3d(0, 0, 10), 4, 2, 1.5, 0};
  Box worse = gt;
  worse.center.x() += 0.5;  // IoU 3.5 / 4.5
  ApEvaluator ev;
  const std::vector<Detection> dets{det(gt, 0.4), det(worse, 0.6)};
  const std::vector<GroundTruthBox> gts{{gt}};
  ev.add_frame(dets, gts);
  const auto r = ev.result();
  // The worse box scores higher and matches first at both thresholds; the exact copy is an FP.
  CHECK(r.bands[0].tp[0] == 1);
  CHECK(r.bands[0].fp[0] == 1);
  CHECK(r.bands[0].ap[0] == doctest::Approx(1.0));
  // match_class keeps a van detection off a car.
  ApOptions o;
  o.match_class = true;
  ApEvaluator ev2(o);
  Detection van = det(gt, 0.9);
  van.cls = badet::ObjectClass::van;
  const std::vector<Detection> d2{van};
  ev2.add_frame(d2, gts);
  CHECK(ev2.result().bands[0].tp[0] == 0);
  ev2.reset();
  CHECK(ev2.result().num_frames == 0);
}

TEST_CASE("pose errors of matched detections by band") {
  const Box gt_near{Eigen::Vector3d(1, 0.5, 20), 4, 2, 1.5, 0.1};
  const Box gt_far{Eigen::Vector3d(-2, 0.5, 60), 4, 2, 1.5, 0.1};
  Box d_near = gt_near;
  d_near.center.z() += 1.0;
  d_near.center.x() -= 0.2;
  d_near.l = 4.5;
  Box d_far = gt_far;
  d_far.center.z() -= 5.0;  // within the gate 2 + 0.1 * 60 = 8 m although the IoU is 0
  d_far.yaw = 0.1 + std::numbers::pi;
  Box d_out = gt_far;
  d_out.center.z() += 30;  // outside the gate of every ground truth
  ApEvaluator ev;
  const std::vector<Detection> dets{det(d_near, 0.9), det(d_far, 0.8), det(d_out, 0.7)};
  const std::vector<GroundTruthBox> gts{{gt_near}, {gt_far}};
  ev.add_frame(dets, gts);
  const auto r = ev.result();
  const auto& pn = r.bands[0].pose;
  CHECK(pn.count == 1);
  CHECK(pn.depth_abs_mean == doctest::Approx(1.0));
  CHECK(pn.depth_mean == doctest::Approx(1.0));
  CHECK(pn.depth_rel_mean == doctest::Approx(0.05));
  CHECK(pn.lateral_abs_mean == doctest::Approx(0.2));
  CHECK(pn.l_abs_mean == doctest::Approx(0.5));
  CHECK(pn.yaw_abs_mean == doctest::Approx(0.0));
  const auto& pf = r.bands[2].pose;
  CHECK(pf.count == 1);
  CHECK(pf.depth_mean == doctest::Approx(-5.0));
  CHECK(pf.flip_rate == doctest::Approx(1.0));
  CHECK(pf.yaw_abs_mean == doctest::Approx(std::numbers::pi));
  CHECK(r.bands[1].pose.count == 0);
  CHECK(std::isnan(r.bands[1].pose.depth_abs_mean));
  CHECK(r.overall.pose.count == 2);
  CHECK(r.overall.pose.depth_abs_median == doctest::Approx(3.0));
}

TEST_CASE("bad input gives a clear error and adds nothing") {
  ApEvaluator ev;
  const Box good{Eigen::Vector3d(0, 0, 10), 4, 2, 1.5, 0};
  Box bad = good;
  bad.center.x() = std::numeric_limits<double>::quiet_NaN();
  const std::vector<GroundTruthBox> gts{{good}};
  const std::vector<Detection> nan_box{det(good, 0.5), det(bad, 0.5)};
  CHECK(message_of([&] { ev.add_frame(nan_box, gts); }).find("detections[1].box3d.center.x") != std::string::npos);
  const std::vector<Detection> nan_score{det(good, std::numeric_limits<double>::infinity())};
  CHECK(message_of([&] { ev.add_frame(nan_score, gts); }).find("detections[0].score") != std::string::npos);
  Box flat = good;
  flat.h = 0;
  const std::vector<GroundTruthBox> bad_gt{{flat}};
  CHECK(message_of([&] { ev.add_frame(std::vector<Detection>{}, bad_gt); }).find("ground_truth[0].box.h") != std::string::npos);
  CHECK(ev.result().num_frames == 0);
  CHECK(ev.result().overall.num_gt == 0);
  ApOptions o;
  o.iou_thresholds = {0.7, 1.5};
  CHECK_THROWS_AS(ApEvaluator{o}, std::invalid_argument);
  o = ApOptions{};
  o.band_edges = {50, 30};
  CHECK(message_of([&] { ApEvaluator e2(o); }).find("band_edges") != std::string::npos);
}
