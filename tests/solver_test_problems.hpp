// Small synthetic least-squares problems shared by the solver tests and benchmarks.
#pragma once

#include <array>
#include <cmath>
#include <random>
#include <tuple>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "badet/geometry/se3.hpp"
#include "badet/solver/problem.hpp"

namespace badet::test {

/// y = a exp(b x) + c, one residual per sample: parameters [a, b, c].
struct ExpResidual {
  double x, y;
  template <class T>
  bool operator()(const T* p, T* r) const {
    using std::exp;
    r[0] = T(y) - (p[0] * exp(p[1] * x) + p[2]);
    return true;
  }
};

/// Pinhole reprojection of a point through a pose stored as SE3 [qx, qy, qz, qw, tx, ty, tz].
struct PoseReprojection {
  double u, v;
  template <class T>
  bool operator()(const T* pose, const T* point, T* r) const {
    const Eigen::Quaternion<T> q(pose[3], pose[0], pose[1], pose[2]);
    const Eigen::Matrix<T, 3, 1> p =
        q * Eigen::Matrix<T, 3, 1>(point[0], point[1], point[2]) + Eigen::Matrix<T, 3, 1>(pose[4], pose[5], pose[6]);
    if (!(p.z() > T(0.1))) return false;
    r[0] = T(500.0) * p.x() / p.z() + T(320.0) - T(u);
    r[1] = T(500.0) * p.y() / p.z() + T(240.0) - T(v);
    return true;
  }
};

/// A camera moving sideways past a cloud of points; every point seen in every frame.
struct SyntheticBA {
  std::vector<std::array<double, 7>> poses, poses_true;
  std::vector<std::array<double, 3>> points, points_true;
  std::vector<std::tuple<int, int, double, double>> obs;

  SyntheticBA(int num_poses, int num_points, unsigned seed, double noise_px = 0.5) {
    std::mt19937_64 rng(seed);
    std::normal_distribution<double> n;
    for (int i = 0; i < num_poses; ++i) {
      const auto T = SE3<double>::exp((Eigen::Matrix<double, 6, 1>() << 0.3 * i, 0.05 * n(rng), 0.1 * n(rng),
                                       0.02 * n(rng), 0.05 * i, 0.02 * n(rng))
                                          .finished());
      std::array<double, 7> x{};
      Eigen::Map<Eigen::Vector4d>{x.data()} = T.so3().unit_quaternion().coeffs();
      Eigen::Map<Eigen::Vector3d>{x.data() + 4} = T.translation();
      poses_true.push_back(x);
    }
    for (int j = 0; j < num_points; ++j) points_true.push_back({2.0 * n(rng), 1.0 * n(rng), 8.0 + 2.0 * n(rng)});
    for (int i = 0; i < num_poses; ++i) {
      const auto& x = poses_true[static_cast<std::size_t>(i)];
      const Eigen::Quaterniond q(x[3], x[0], x[1], x[2]);
      for (int j = 0; j < num_points; ++j) {
        const auto& X = points_true[static_cast<std::size_t>(j)];
        const Eigen::Vector3d p = q * Eigen::Vector3d(X[0], X[1], X[2]) + Eigen::Vector3d(x[4], x[5], x[6]);
        const double noise_v = noise_px * n(rng);  // v before u (see test_util.hpp)
        obs.emplace_back(i, j, 500.0 * p.x() / p.z() + 320.0 + noise_px * n(rng), 500.0 * p.y() / p.z() + 240.0 + noise_v);
      }
    }
    poses = poses_true;
    points = points_true;
    for (std::size_t i = 2; i < poses.size(); ++i) {
      for (std::size_t k = 4; k < 7; ++k) poses[i][k] += 0.05 * n(rng);
    }
    for (auto& X : points) {
      for (double& c : X) c += 0.1 * n(rng);
    }
  }

  /// Poses on the SE3 manifold, the first two held constant (they fix the gauge and scale).
  void add_to(solver::Problem& problem, solver::Loss loss = solver::Loss::trivial()) {
    for (auto& p : poses) problem.add_parameter_block(p.data(), 7, solver::Manifold::se3());
    for (const auto& [i, j, u, v] : obs) {
      problem.add_autodiff_residual<2, 7, 3>(PoseReprojection{u, v}, loss, poses[static_cast<std::size_t>(i)].data(),
                                             points[static_cast<std::size_t>(j)].data());
    }
    problem.set_constant(poses[0].data());
    problem.set_constant(poses[1].data());
  }
};

}  // namespace badet::test
