// Synthetic OBA tracklets for tests and benchmarks: one car driving in front of a moving camera,
// keypoints on the car's surface, each seen in one contiguous run of frames, pixel noise, and
// first-stage detections whose noise grows with depth (as a monocular detector's does).
#pragma once

#include <algorithm>
#include <cmath>
#include <numbers>
#include <random>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "badet/geometry/box3d.hpp"
#include "badet/geometry/camera.hpp"
#include "badet/geometry/se3.hpp"
#include "badet/geometry/so3.hpp"
#include "badet/geometry/yaw_pose.hpp"
#include "badet/oba/options.hpp"

namespace badet::oba {

/// What make_synthetic_tracklet generates. Noise standard deviations of the detections are
/// sigma = a + b z per component (the same form as ObaOptions' default priors).
struct SyntheticOptions {
  int num_frames{20};
  int num_keypoints{50};
  unsigned seed{1};
  double pixel_noise{0.7};                 ///< pixels
  double min_depth{10}, max_depth{70};     ///< the car's start depth is uniform in [min, max]
  double min_visible_fraction{0.3};        ///< a track covers at least this fraction of the frames
  double lateral_a{0.05}, lateral_b{0.01};  ///< detection noise, metres (x, y)
  double depth_a{0.1}, depth_b{0.05};       ///< detection noise, metres (z)
  double size_a{0.05}, size_b{0.003};       ///< detection noise, metres (l, w, h)
  double yaw_a{0.05}, yaw_b{0.001};         ///< detection noise, radians
  double noise_scale{1};                   ///< multiplies every detection noise (0: exact detections)
  bool with_ego_poses{true};
  /// Share of the frames the detector misses (never the first or the last): they are left out
  /// of the tracklet, whose frames carry their time stamps (0.1 s per frame).
  double miss_probability{0};
  double max_speed{8};  ///< the car's speed is uniform in [0, max_speed] m/s (0: a parked car)
  double min_ego_speed{0};  ///< the ego's speed is uniform in [min_ego_speed, 10] m/s
};

/// A tracklet with its ground truth.
struct SyntheticTracklet {
  PinholeCamera<double> camera;
  std::vector<FrameInput> frames;           ///< detections with sigma set to the noise's std dev
  std::vector<Observation> observations;
  std::vector<Box3D<double>> truth;         ///< camera frame, per frame
  std::vector<Eigen::Vector3d> keypoints;   ///< object frame, per keypoint id
};

/// One random tracklet; deterministic in the options (seed included).
inline SyntheticTracklet make_synthetic_tracklet(const SyntheticOptions& o) {
  std::mt19937_64 rng(o.seed);
  std::uniform_real_distribution<double> U(0.0, 1.0);
  std::normal_distribution<double> N(0.0, 1.0);
  SyntheticTracklet out;
  out.camera = PinholeCamera<double>(721.5, 721.5, 609.6, 172.9);
  const double l = 3.9 + 0.6 * U(rng), w = 1.6 + 0.2 * U(rng), h = 1.45 + 0.2 * U(rng);
  const double z0 = o.min_depth + (o.max_depth - o.min_depth) * U(rng);
  const double x0 = (U(rng) - 0.5) * 0.3 * z0;
  const double dt = 0.1;  // frames at 10 Hz
  const int T = o.num_frames;
  // Motions are drawn until the car stays at least 5 m ahead over the whole tracklet.
  double heading = 0, speed = 0, ego_speed = 0;
  for (int attempt = 0; attempt < 100; ++attempt) {
    heading = 2.0 * std::numbers::pi * U(rng) - std::numbers::pi;
    speed = o.max_speed * U(rng);
    ego_speed = o.min_ego_speed + (10.0 - o.min_ego_speed) * U(rng);
    if (z0 + (-speed * std::sin(heading) - ego_speed) * dt * (T - 1) >= 5.0) break;
    speed = 0;
    ego_speed = 0;
  }
  const double ego_yaw_rate = 0.02 * (U(rng) - 0.5);  // rad per frame
  // Keypoints on the box surface: a random face, a random point on it.
  out.keypoints.resize(static_cast<std::size_t>(o.num_keypoints));
  const Eigen::Vector3d half(l / 2, h / 2, w / 2);
  for (auto& P : out.keypoints) {
    for (int k = 0; k < 3; ++k) P[k] = (2 * U(rng) - 1) * half[k];
    const int face = static_cast<int>(U(rng) * 3) % 3;
    P[face] = (U(rng) < 0.5 ? -1 : 1) * half[face];
  }
  const Eigen::Vector3d p_world0(x0, 0.8, z0);
  for (int t = 0; t < T; ++t) {
    const double psi = ego_yaw_rate * t;
    const SE3<double> T_world_cam(SO3<double>::rot_y(psi), Eigen::Vector3d(0, 0, ego_speed * dt * t));
    // The car moves along its heading: object x axis in the world is R_y(heading) e_x.
    const Eigen::Vector3d dir(std::cos(heading), 0, -std::sin(heading));
    const SE3<double> T_world_obj(SO3<double>::rot_y(heading), p_world0 + speed * dt * t * dir);
    const SE3<double> T_cam_obj = T_world_cam.inverse() * T_world_obj;
    Box3D<double> truth;
    truth.center = T_cam_obj.translation();
    truth.l = l, truth.w = w, truth.h = h;
    truth.yaw = YawPose<double>::from_se3(T_cam_obj).yaw;
    out.truth.push_back(truth);
    const double z = std::max(truth.center.z(), 1.0);
    Eigen::Matrix<double, 7, 1> sigma;
    const double lat = o.lateral_a + o.lateral_b * z, sz = o.size_a + o.size_b * z;
    sigma << lat, lat, o.depth_a + o.depth_b * z, sz, sz, sz, o.yaw_a + o.yaw_b * z;
    Eigen::Matrix<double, 7, 1> v = truth.to_vector();
    for (int k = 0; k < 7; ++k) v[k] += o.noise_scale * sigma[k] * N(rng);
    FrameInput f;
    f.detection = Box3D<double>::from_vector(v);
    f.detection.yaw = wrap_angle(f.detection.yaw);
    f.sigma = sigma;
    if (o.with_ego_poses) f.T_world_cam = T_world_cam;
    f.time = dt * t;
    out.frames.push_back(f);
  }
  // Visibility: each keypoint in one contiguous run of frames.
  const int min_len = std::max(2, static_cast<int>(std::ceil(o.min_visible_fraction * T)));
  for (int i = 0; i < o.num_keypoints; ++i) {
    const int len = std::min(T, min_len + static_cast<int>(U(rng) * (T - min_len + 1)));
    const int begin = static_cast<int>(U(rng) * (T - len + 1));
    for (int t = begin; t < std::min(T, begin + len); ++t) {
      const auto& b = out.truth[static_cast<std::size_t>(t)];
      const Eigen::Vector3d p_cam = b.rotation() * out.keypoints[static_cast<std::size_t>(i)] + b.center;
      const auto px = out.camera.project(p_cam, nullptr, 0.5);
      if (!px) continue;
      Observation ob;
      ob.frame = t;
      ob.keypoint = i;
      // y drawn before x, in its own statement (the order of function arguments is unspecified;
      // this is the order GCC used, so the tracklets stay those GCC made).
      const double noise_y = N(rng);
      ob.px = *px + o.pixel_noise * Eigen::Vector2d(N(rng), noise_y);
      out.observations.push_back(ob);
    }
  }
  if (o.miss_probability > 0 && T > 2) {
    // Drop missed frames and renumber the observations' frames.
    std::vector<int> new_index(static_cast<std::size_t>(T), -1);
    SyntheticTracklet kept;
    kept.camera = out.camera;
    kept.keypoints = out.keypoints;
    for (int t = 0; t < T; ++t) {
      if (t > 0 && t + 1 < T && U(rng) < o.miss_probability) continue;
      new_index[static_cast<std::size_t>(t)] = static_cast<int>(kept.frames.size());
      kept.frames.push_back(out.frames[static_cast<std::size_t>(t)]);
      kept.truth.push_back(out.truth[static_cast<std::size_t>(t)]);
    }
    for (auto ob : out.observations) {
      ob.frame = new_index[static_cast<std::size_t>(ob.frame)];
      if (ob.frame >= 0) kept.observations.push_back(ob);
    }
    out = std::move(kept);
  }
  return out;
}

}  // namespace badet::oba
