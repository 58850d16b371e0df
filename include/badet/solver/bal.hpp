// Bundle Adjustment in the Large (Agarwal et al., ECCV 2010) problems: the file reader and the
// reprojection residual of its camera model, the classic BA of paper Eq. 2.
//
// File: `num_cameras num_points num_observations`, then `camera point x y` per observation,
// then 9 numbers per camera (angle-axis rotation, translation, f, k1, k2), then 3 per point.
// Model: P = R X + t, p = -P.xy / P.z, d = 1 + k1 |p|^2 + k2 |p|^4, predicted = f d p.
#pragma once

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "badet/common/error.hpp"
#include "badet/solver/problem.hpp"

namespace badet::solver {

struct BalObservation {
  int camera{0};
  int point{0};
  double x{0}, y{0};
};

/// A BAL problem; cameras and points are the parameter memory a Problem refers to.
struct BalProblem {
  std::vector<BalObservation> observations;
  std::vector<double> cameras;  ///< 9 per camera
  std::vector<double> points;   ///< 3 per point

  int num_cameras() const { return static_cast<int>(cameras.size() / 9); }
  int num_points() const { return static_cast<int>(points.size() / 3); }
  double* camera(int i) { return cameras.data() + 9 * static_cast<std::ptrdiff_t>(i); }
  double* point(int j) { return points.data() + 3 * static_cast<std::ptrdiff_t>(j); }
};

/// Reads a BAL text file. Throws std::invalid_argument naming the file on a malformed,
/// truncated or inconsistent file (indices out of range, non-finite numbers).
inline BalProblem read_bal(const std::filesystem::path& file) {
  const std::string where = "read_bal(" + file.string() + ")";
  std::unique_ptr<std::FILE, int (*)(std::FILE*)> f(std::fopen(file.string().c_str(), "r"), &std::fclose);
  badet::detail::require(f != nullptr, where, "cannot open the file");
  int nc = 0, np = 0, no = 0;
  badet::detail::require(std::fscanf(f.get(), "%d %d %d", &nc, &np, &no) == 3, where, "missing header");
  badet::detail::require(nc > 0 && np > 0 && no > 0, where, "header counts must be positive");
  BalProblem p;
  p.observations.resize(static_cast<std::size_t>(no));
  for (auto& o : p.observations) {
    badet::detail::require(std::fscanf(f.get(), "%d %d %lf %lf", &o.camera, &o.point, &o.x, &o.y) == 4, where,
                           "truncated observations");
    badet::detail::require(o.camera >= 0 && o.camera < nc && o.point >= 0 && o.point < np, where,
                           "observation index out of range");
    badet::detail::require(std::isfinite(o.x) && std::isfinite(o.y), where, "non-finite observation");
  }
  p.cameras.resize(9 * static_cast<std::size_t>(nc));
  p.points.resize(3 * static_cast<std::size_t>(np));
  for (double& v : p.cameras) {
    badet::detail::require(std::fscanf(f.get(), "%lf", &v) == 1 && std::isfinite(v), where, "truncated or bad cameras");
  }
  for (double& v : p.points) {
    badet::detail::require(std::fscanf(f.get(), "%lf", &v) == 1 && std::isfinite(v), where, "truncated or bad points");
  }
  return p;
}

/// The BAL reprojection residual (predicted - observed), templated for autodiff by badet or Ceres.
struct BalReprojection {
  double x, y;

  template <class T>
  bool operator()(const T* camera, const T* point, T* residual) const {
    using std::cos;
    using std::sin;
    using std::sqrt;
    // Rodrigues' rotation of the point by the angle-axis camera[0..2].
    const T theta_sq = camera[0] * camera[0] + camera[1] * camera[1] + camera[2] * camera[2];
    T P[3];
    const T wx = camera[0], wy = camera[1], wz = camera[2];
    const T cx = wy * point[2] - wz * point[1];
    const T cy = wz * point[0] - wx * point[2];
    const T cz = wx * point[1] - wy * point[0];
    if (theta_sq > T(1e-16)) {
      const T theta = sqrt(theta_sq);
      const T c = cos(theta);
      const T s = sin(theta) / theta;
      const T k = (T(1.0) - c) / theta_sq * (wx * point[0] + wy * point[1] + wz * point[2]);
      P[0] = point[0] * c + cx * s + wx * k;
      P[1] = point[1] * c + cy * s + wy * k;
      P[2] = point[2] * c + cz * s + wz * k;
    } else {
      P[0] = point[0] + cx;
      P[1] = point[1] + cy;
      P[2] = point[2] + cz;
    }
    P[0] += camera[3];
    P[1] += camera[4];
    P[2] += camera[5];
    const T px = -P[0] / P[2];
    const T py = -P[1] / P[2];
    const T r2 = px * px + py * py;
    const T d = T(1.0) + r2 * (camera[7] + camera[8] * r2);
    residual[0] = camera[6] * d * px - T(x);
    residual[1] = camera[6] * d * py - T(y);
    return true;
  }
};

/// Adds every observation of `bal` to `problem` (cameras 9-vectors, points eliminated 3-vectors).
inline void add_bal_residuals(BalProblem& bal, Problem& problem, Loss loss = Loss::trivial()) {
  for (const auto& o : bal.observations) {
    problem.add_autodiff_residual<2, 9, 3>(BalReprojection{o.x, o.y}, loss, bal.camera(o.camera), bal.point(o.point));
  }
  for (int j = 0; j < bal.num_points(); ++j) problem.set_eliminate(bal.point(j));
}

}  // namespace badet::solver
