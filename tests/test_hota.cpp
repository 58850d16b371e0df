// HOTA on hand-worked sequences (the values derived in the comments from the definitions of
// eval/hota.hpp), the combination of sequences, bad input, and HOTA inside the KITTI evaluation.
// python/tests/test_hota.py compares the same computation with TrackEval's on random sequences.
#include <cmath>
#include <limits>
#include <vector>

#include <doctest/doctest.h>

#include "badet/eval/clear_mot.hpp"
#include "badet/eval/hota.hpp"

using badet::eval::evaluate_hota;
using badet::eval::HotaFrame;
using badet::eval::HotaSequence;

namespace {

HotaFrame frame(std::vector<int> gt, std::vector<int> tr, std::vector<double> sim) {
  HotaFrame f;
  f.gt_ids = std::move(gt);
  f.tracker_ids = std::move(tr);
  f.similarity.resize(static_cast<Eigen::Index>(f.gt_ids.size()), static_cast<Eigen::Index>(f.tracker_ids.size()));
  for (Eigen::Index i = 0; i < f.similarity.rows(); ++i) {
    for (Eigen::Index j = 0; j < f.similarity.cols(); ++j) {
      f.similarity(i, j) = sim[static_cast<std::size_t>(i * f.similarity.cols() + j)];
    }
  }
  return f;
}

}  // namespace

TEST_CASE("HOTA of a perfect track is 1; at similarity 0.6 the 12 alphas up to 0.6 count") {
  HotaSequence s{1, 1, {frame({0}, {0}, {1.0}), frame({0}, {0}, {1.0}), frame({0}, {0}, {1.0})}};
  const auto r = evaluate_hota(s);
  CHECK(r.hota == doctest::Approx(1.0));
  CHECK(r.deta == doctest::Approx(1.0));
  CHECK(r.assa == doctest::Approx(1.0));
  CHECK(r.loca == doctest::Approx(1.0));
  for (auto& f : s.frames) f.similarity(0, 0) = 0.6;
  const auto p = evaluate_hota(s);
  CHECK(p.hota == doctest::Approx(12.0 / 19.0));
  CHECK(p.tp[11] == 3);  // alpha 0.60
  CHECK(p.tp[12] == 0);  // alpha 0.65: 3 misses and 3 false positives
  CHECK(p.fn[12] == 3);
  CHECK(p.fp[12] == 3);
  // LocA: 0.6 where there are true positives, 1 (TrackEval's max(1e-10, .) / max(1e-10, .)) where not.
  CHECK(p.loca == doctest::Approx((12 * 0.6 + 7 * 1.0) / 19.0));
}

TEST_CASE("an identity switch halves AssA: HOTA = sqrt(1/2)") {
  // One object over 4 frames, tracker id 0 on frames 0-1 and id 1 on frames 2-3, exact boxes:
  // DetA = 1; each true positive's association IoU = 2 / (4 + 2 - 2) = 1/2.
  const HotaSequence s{1, 2, {frame({0}, {0}, {1}), frame({0}, {0}, {1}), frame({0}, {1}, {1}), frame({0}, {1}, {1})}};
  const auto r = evaluate_hota(s);
  CHECK(r.deta == doctest::Approx(1.0));
  CHECK(r.assa == doctest::Approx(0.5));
  CHECK(r.assre == doctest::Approx(0.5));  // 2 of the object's 4 frames per id
  CHECK(r.asspr == doctest::Approx(1.0));  // each id only ever on this object
  CHECK(r.hota == doctest::Approx(std::sqrt(0.5)));
}

TEST_CASE("the matching follows the alignment over the sequence, not the best overlap of one frame") {
  // Object 0 over 3 frames, tracker 0 on it throughout at similarity 0.7, tracker 1 only in frame
  // 2 at 0.8. Alignment: A(0, 0) = (1 + 1 + 0.7 / 1.5) / (3 + 3 - 2.4667) = 0.698, A(0, 1) =
  // (0.8 / 1.5) / (3 + 1 - 0.5333) = 0.154, so frame 2 matches tracker 0 (0.489 > 0.123) and
  // tracker 1 is a false positive. For the 14 alphas up to 0.70: DetA = 3 / 4, AssA = 1.
  const HotaSequence s{1, 2, {frame({0}, {0}, {0.7}), frame({0}, {0}, {0.7}), frame({0}, {0, 1}, {0.7, 0.8})}};
  const auto r = evaluate_hota(s);
  CHECK(r.hota_alpha[0] == doctest::Approx(std::sqrt(0.75)));
  CHECK(r.assa_alpha[0] == doctest::Approx(1.0));
  CHECK(r.fp[0] == 1);
  CHECK(r.hota == doctest::Approx(14.0 * std::sqrt(0.75) / 19.0));
  // A frame-by-frame best-overlap matching would have taken tracker 1 in frame 2: AssA below 1.
}

TEST_CASE("sequences combine with TP-weighted AssA and summed counts") {
  const HotaSequence a{1, 1, {frame({0}, {0}, {1}), frame({0}, {0}, {1})}};
  const HotaSequence b{1, 2, {frame({0}, {0}, {1}), frame({0}, {1}, {1})}};
  badet::eval::HotaAccumulator acc;
  acc.add(a);
  acc.add(b);
  const auto r = acc.result();
  // a: 2 TPs with association IoU 1; b: 2 TPs with 1 / (2 + 1 - 1) = 1/2. AssA = (2 + 1) / 4.
  CHECK(r.assa == doctest::Approx(0.75));
  CHECK(r.deta == doctest::Approx(1.0));
  CHECK(r.tp[0] == 4);
}

TEST_CASE("empty frames count as misses or false positives; bad input is rejected") {
  const HotaSequence s{1, 1, {frame({0}, {}, {}), frame({}, {0}, {}), frame({0}, {0}, {1})}};
  const auto r = evaluate_hota(s);
  CHECK(r.tp[0] == 1);
  CHECK(r.fn[0] == 1);
  CHECK(r.fp[0] == 1);
  CHECK(r.deta == doctest::Approx(1.0 / 3.0));
  HotaSequence bad_id{1, 1, {frame({1}, {0}, {1})}};
  CHECK_THROWS_WITH_AS(evaluate_hota(bad_id), doctest::Contains("gt_ids out of range"), std::invalid_argument);
  HotaSequence bad_sim{1, 1, {frame({0}, {0}, {std::numeric_limits<double>::quiet_NaN()})}};
  CHECK_THROWS_WITH_AS(evaluate_hota(bad_sim), doctest::Contains("[0, 1]"), std::invalid_argument);
  HotaSequence bad_shape{1, 1, {frame({0}, {0}, {1})}};
  bad_shape.frames[0].similarity.resize(2, 1);
  CHECK_THROWS_WITH_AS(evaluate_hota(bad_shape), doctest::Contains("gt_ids x tracker_ids"), std::invalid_argument);
}

TEST_CASE("HOTA in the KITTI evaluation leaves out what CLEAR MOT ignores") {
  using badet::eval::KittiLabel;
  using badet::eval::KittiTrackingResult;
  auto label = [](int frame, int id, const char* type, double x, int truncated = 0) {
    KittiLabel l;
    l.frame = frame;
    l.track_id = id;
    l.type = type;
    l.truncated = truncated;
    l.box2d = {100, 100, 200, 200};
    l.box3d = badet::Box3D<double>{Eigen::Vector3d(x, 1.0, 20.0), 4.0, 1.8, 1.5, 0.0};
    return l;
  };
  auto result = [](int frame, int id, double x) {
    KittiTrackingResult r;
    r.frame = frame;
    r.track_id = id;
    r.box2d = {100, 100, 200, 200};
    r.box3d = badet::Box3D<double>{Eigen::Vector3d(x, 1.0, 20.0), 4.0, 1.8, 1.5, 0.0};
    r.score = 1;
    return r;
  };
  badet::eval::MotSequence seq;
  seq.name = "s";
  for (int f = 0; f < 3; ++f) {
    seq.ground_truth.push_back(label(f, 0, "Car", 0.0));
    seq.ground_truth.push_back(label(f, 1, "Van", 10.0));        // neighbour class: ignored
    seq.ground_truth.push_back(label(f, 2, "Car", 20.0, 1));     // truncated: ignored
    seq.results.push_back(result(f, 7, 0.0));
    seq.results.push_back(result(f, 8, 10.0));  // on the van: neither TP nor FP
    seq.results.push_back(result(f, 9, 20.0));  // on the truncated car
  }
  const auto r = badet::eval::evaluate_clear_mot(std::span<const badet::eval::MotSequence>(&seq, 1), {});
  CHECK(r.tp == 3);
  CHECK(r.fp == 0);
  REQUIRE(r.hota.has_value());
  CHECK(r.hota->hota == doctest::Approx(1.0));
  CHECK(r.hota->fp[0] == 0);
}
