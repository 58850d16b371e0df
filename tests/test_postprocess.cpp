// Tracklet rescoring and interpolation against hand-worked values and world/camera round trips.
#include <doctest/doctest.h>

#include <cmath>
#include <numbers>
#include <random>
#include <stdexcept>
#include <vector>

#include "badet/pipeline/postprocess.hpp"

using badet::Box3D;
using badet::SE3;
using badet::SO3;
using badet::TrackletBox;

namespace {

Box3D<double> box_at(double x, double z, double yaw, double l = 4) {
  return Box3D<double>{Eigen::Vector3d(x, 1, z), l, 1.6, 1.5, yaw};
}

}  // namespace

TEST_CASE("rescoring by the maximum (the paper's rule) gives every box the tracklet's maximum score") {
  std::vector<TrackletBox> t{{0, box_at(0, 10, 0), 0.2}, {1, box_at(0, 11, 0), 0.9}, {3, box_at(0, 12, 0), 0.5}};
  badet::rescore_tracklet(t, {badet::RescoreRule::max});
  for (const auto& b : t) CHECK(b.score == 0.9);
  std::vector<TrackletBox> empty;
  badet::rescore_tracklet(empty);
  CHECK(empty.empty());
}

TEST_CASE("the default rescoring is the mean over 5 frames either side") {
  std::vector<TrackletBox> t{{0, box_at(0, 10, 0), 0.2}, {1, box_at(0, 11, 0), 0.9}, {6, box_at(0, 12, 0), 0.5}};
  badet::rescore_tracklet(t);
  CHECK(t[0].score == doctest::Approx(0.55));
  CHECK(t[1].score == doctest::Approx((0.2 + 0.9 + 0.5) / 3));
  CHECK(t[2].score == doctest::Approx((0.9 + 0.5) / 2));
}

TEST_CASE("rescoring by the mean: every box takes the mean score of the boxes within the window") {
  // A brute-force oracle over random tracklets with gaps and repeated frames.
  std::mt19937 rng(7);
  std::uniform_int_distribution<int> step(0, 3);
  std::uniform_real_distribution<double> score(0.05, 0.95);
  for (int trial = 0; trial < 50; ++trial) {
    std::vector<TrackletBox> t;
    int frame = step(rng);
    const int n = 1 + trial % 17;
    for (int k = 0; k < n; ++k, frame += step(rng)) t.push_back({frame, box_at(0, 10, 0), score(rng)});
    for (const int half_window : {-1, 0, 1, 5}) {
      std::vector<TrackletBox> got = t;
      badet::rescore_tracklet(got, {badet::RescoreRule::mean, half_window});
      for (std::size_t k = 0; k < t.size(); ++k) {
        double sum = 0;
        int count = 0;
        for (const auto& b : t) {
          if (half_window < 0 || std::abs(b.frame - t[k].frame) <= half_window) {
            sum += b.score;
            ++count;
          }
        }
        CHECK(got[k].score == doctest::Approx(sum / count).epsilon(1e-12));
        CHECK(got[k].frame == t[k].frame);
      }
    }
  }
  std::vector<TrackletBox> t{{0, box_at(0, 10, 0), 0.2}, {1, box_at(0, 11, 0), 0.9}};
  badet::rescore_tracklet(t, {badet::RescoreRule::none, 5});
  CHECK(t[0].score == 0.2);
  CHECK(t[1].score == 0.9);
  std::vector<TrackletBox> unsorted{{3, box_at(0, 10, 0), 0.2}, {1, box_at(0, 11, 0), 0.9}};
  CHECK_THROWS_AS(badet::rescore_tracklet(unsorted, {badet::RescoreRule::mean, 2}), std::invalid_argument);
  badet::rescore_tracklet(unsorted, {badet::RescoreRule::mean, -1});  // the whole tracklet needs no order
  CHECK(unsorted[0].score == doctest::Approx(0.55));
}

TEST_CASE("interpolation in camera coordinates is linear in centre, size and yaw") {
  const std::vector<TrackletBox> t{{2, box_at(0, 10, 0.1, 4.0), 0.8}, {6, box_at(4, 18, 0.5, 5.0), 0.6}};
  const auto out = badet::interpolate_tracklet(t, {});
  REQUIRE(out.size() == 5);
  for (int k = 0; k < 5; ++k) CHECK(out[static_cast<std::size_t>(k)].frame == 2 + k);
  CHECK_FALSE(out.front().interpolated);
  CHECK_FALSE(out.back().interpolated);
  const auto& mid = out[2];  // frame 4, halfway
  CHECK(mid.interpolated);
  CHECK(mid.box.center.x() == doctest::Approx(2.0));
  CHECK(mid.box.center.z() == doctest::Approx(14.0));
  CHECK(mid.box.l == doctest::Approx(4.5));
  CHECK(mid.box.yaw == doctest::Approx(0.3));
  CHECK(mid.score == 0.6);
  CHECK(out[1].box.center.z() == doctest::Approx(12.0));  // a quarter of the way
}

TEST_CASE("yaw is interpolated the short way round across +-pi") {
  const double pi = std::numbers::pi;
  const std::vector<TrackletBox> t{{0, box_at(0, 10, pi - 0.1), 1}, {2, box_at(0, 10, -pi + 0.1), 1}};
  const auto out = badet::interpolate_tracklet(t, {});
  REQUIRE(out.size() == 3);
  CHECK(std::abs(std::abs(out[1].box.yaw) - pi) < 1e-9);
}

TEST_CASE("interpolation happens in the world frame when ego poses are given") {
  // The ego turns and drives; a parked car stays put in the world. Its camera-frame boxes in the
  // observed frames are exact; the interpolated frames must be exact too, which a camera-frame
  // interpolation would not be.
  std::vector<SE3<double>> T_world_cam;
  for (int f = 0; f < 6; ++f) {
    const double yaw = 0.08 * f;
    T_world_cam.emplace_back(SO3<double>::rot_y(yaw), Eigen::Vector3d(0.5 * f, 0, 2.0 * f));
  }
  const Box3D<double> parked_world = box_at(3, 30, 0.4);
  const auto cam_box = [&](int f) { return badet::transform_box(T_world_cam[static_cast<std::size_t>(f)].inverse(), parked_world); };
  const std::vector<TrackletBox> t{{0, cam_box(0), 1}, {5, cam_box(5), 1}};
  const auto out = badet::interpolate_tracklet(t, T_world_cam);
  REQUIRE(out.size() == 6);
  for (int f = 1; f < 5; ++f) {
    const auto& b = out[static_cast<std::size_t>(f)].box;
    const auto truth = cam_box(f);
    CHECK((b.center - truth.center).norm() < 1e-9);
    CHECK(std::abs(badet::heading_difference(b.yaw, truth.yaw)) < 1e-9);
  }
  // Without the poses the same observations interpolate to the wrong place.
  const auto naive = badet::interpolate_tracklet(t, {});
  CHECK((naive[2].box.center - cam_box(2).center).norm() > 0.5);
}

TEST_CASE("gaps longer than max_gap are left empty") {
  const std::vector<TrackletBox> t{{0, box_at(0, 10, 0), 1}, {5, box_at(0, 15, 0), 1}, {7, box_at(0, 17, 0), 1}};
  badet::InterpolationOptions o;
  o.max_gap = 3;
  const auto out = badet::interpolate_tracklet(t, {}, o);
  REQUIRE(out.size() == 4);  // 0, 5, 6, 7
  CHECK(out[2].frame == 6);
  CHECK(out[2].interpolated);
}

TEST_CASE("interpolation rejects bad input with a message naming it") {
  const std::vector<TrackletBox> unsorted{{3, box_at(0, 10, 0), 1}, {1, box_at(0, 11, 0), 1}};
  CHECK_THROWS_WITH_AS(badet::interpolate_tracklet(unsorted, {}),
                       doctest::Contains("boxes[1].frame must be greater"), std::invalid_argument);
  std::vector<TrackletBox> nan_box{{0, box_at(0, 10, 0), 1}};
  nan_box[0].box.center.x() = std::nan("");
  CHECK_THROWS_WITH_AS(badet::interpolate_tracklet(nan_box, {}), doctest::Contains("boxes[0].box.center.x"),
                       std::invalid_argument);
  const std::vector<TrackletBox> t{{0, box_at(0, 10, 0), 1}, {4, box_at(0, 11, 0), 1}};
  const std::vector<SE3<double>> poses(2);
  CHECK_THROWS_WITH_AS(badet::interpolate_tracklet(t, poses), doctest::Contains("no pose"), std::invalid_argument);
  badet::InterpolationOptions o;
  o.max_gap = -1;
  CHECK_THROWS_AS(badet::interpolate_tracklet(t, {}, o), std::invalid_argument);
}
