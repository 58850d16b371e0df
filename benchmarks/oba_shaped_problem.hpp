// An OBA-shaped problem (paper Eq. 7): one object seen over 20 frames, 50 keypoints in the object
// frame each observed in every frame (1000 observations), yaw-only poses T_cam_obj[t], and a
// first-stage detection prior on every pose whose depth uncertainty grows with distance.
#pragma once

#include <array>
#include <cmath>
#include <random>
#include <vector>

#include <Eigen/Core>

namespace badet::bench {

/// Reprojection of keypoint P (object frame) through the yaw-only pose (x, y, z, yaw).
struct YawReprojection {
  double u, v, fx, fy, cx, cy;
  template <class T>
  bool operator()(const T* pose, const T* P, T* r) const {
    using std::cos;
    using std::sin;
    const T c = cos(pose[3]);
    const T s = sin(pose[3]);
    const T X = c * P[0] + s * P[2] + pose[0];
    const T Y = P[1] + pose[1];
    const T Z = -s * P[0] + c * P[2] + pose[2];
    if (!(Z > T(0.1))) return false;
    r[0] = T(fx) * X / Z + T(cx) - T(u);
    r[1] = T(fy) * Y / Z + T(cy) - T(v);
    return true;
  }
};

/// Whitened prior of a pose on its first-stage detection (x, y, z, yaw).
struct PosePrior {
  std::array<double, 4> mean, inv_sigma;
  template <class T>
  bool operator()(const T* pose, T* r) const {
    for (int i = 0; i < 4; ++i) {
      r[i] = (pose[i] - T(mean[static_cast<std::size_t>(i)])) * T(inv_sigma[static_cast<std::size_t>(i)]);
    }
    return true;
  }
};

struct ObaShapedProblem {
  static constexpr double kFx = 720.0, kFy = 720.0, kCx = 621.0, kCy = 187.0;
  std::vector<std::array<double, 4>> poses;
  std::vector<std::array<double, 3>> points;
  std::vector<std::array<double, 4>> priors_mean, priors_inv_sigma;
  struct Obs {
    int frame, point;
    double u, v;
  };
  std::vector<Obs> obs;

  ObaShapedProblem(int frames = 20, int keypoints = 50, unsigned seed = 1) {
    std::mt19937_64 rng(seed);
    std::normal_distribution<double> n;
    std::uniform_real_distribution<double> u(-1.0, 1.0);
    std::vector<std::array<double, 4>> truth;
    for (int t = 0; t < frames; ++t) truth.push_back({2.0 + 0.1 * t, 1.6, 15.0 + 1.2 * t, 0.3 + 0.01 * t});
    std::vector<std::array<double, 3>> pts;
    for (int i = 0; i < keypoints; ++i) pts.push_back({2.0 * u(rng), 0.75 * u(rng), 0.9 * u(rng)});
    for (int t = 0; t < frames; ++t) {
      const auto& p = truth[static_cast<std::size_t>(t)];
      for (int i = 0; i < keypoints; ++i) {
        const auto& P = pts[static_cast<std::size_t>(i)];
        const double c = std::cos(p[3]), s = std::sin(p[3]);
        const double X = c * P[0] + s * P[2] + p[0], Y = P[1] + p[1], Z = -s * P[0] + c * P[2] + p[2];
        obs.push_back({t, i, kFx * X / Z + kCx + 0.5 * n(rng), kFy * Y / Z + kCy + 0.5 * n(rng)});
      }
      // Monocular detections: depth error about 5% of the distance, lateral 0.2 m, yaw 0.1 rad.
      const std::array<double, 4> sigma{0.2, 0.1, 0.05 * p[2], 0.1};
      std::array<double, 4> det{}, inv{};
      for (std::size_t k = 0; k < 4; ++k) {
        det[k] = p[k] + sigma[k] * n(rng);
        inv[k] = 1.0 / sigma[k];
      }
      priors_mean.push_back(det);
      priors_inv_sigma.push_back(inv);
    }
    // Start from the detections; keypoints at the object origin, as the paper does.
    poses = priors_mean;
    points.assign(static_cast<std::size_t>(keypoints), {0.0, 0.0, 0.0});
    for (std::size_t i = 0; i < points.size(); ++i) points[i] = {0.3 * u(rng), 0.2 * u(rng), 0.3 * u(rng)};
  }
};

}  // namespace badet::bench
