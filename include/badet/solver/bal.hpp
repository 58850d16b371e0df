// Bundle Adjustment in the Large (Agarwal et al., ECCV 2010) problems: the file reader and the
// reprojection residual of its camera model, the classic BA of paper Eq. 2.
//
// File: `num_cameras num_points num_observations`, then `camera point x y` per observation,
// then 9 numbers per camera (angle-axis rotation, translation, f, k1, k2), then 3 per point.
// Model: P = R X + t, p = -P.xy / P.z, d = 1 + k1 |p|^2 + k2 |p|^4, predicted = f d p.
#pragma once

#include <cmath>
#include <cstdint>
#include <filesystem>
#include <limits>
#include <string>
#include <string_view>
#include <vector>

#include "badet/common/error.hpp"
#include "badet/common/text.hpp"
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
  const double* camera(int i) const { return cameras.data() + 9 * static_cast<std::ptrdiff_t>(i); }
  const double* point(int j) const { return points.data() + 3 * static_cast<std::ptrdiff_t>(j); }
};

/// Reads a BAL text file. Throws std::invalid_argument naming the file and line on a malformed,
/// truncated or inconsistent file: a count or index that is not an integer in range, counts that
/// need more numbers than the file holds (checked before anything is allocated), non-finite numbers.
inline BalProblem read_bal(const std::filesystem::path& file) {
  const std::string text = badet::detail::read_text_file(file, "read_bal(" + file.string() + ")");
  badet::detail::NumberCursor in(text, file.string());
  constexpr int kMax = std::numeric_limits<int>::max();
  const int nc = in.next_int<int>("the camera count", 1, kMax);
  const int np = in.next_int<int>("the point count", 1, kMax);
  const int no = in.next_int<int>("the observation count", 1, kMax);
  const std::uint64_t numbers = 4 * static_cast<std::uint64_t>(no) + 9 * static_cast<std::uint64_t>(nc) +
                                3 * static_cast<std::uint64_t>(np);
  if (numbers > in.max_tokens_left()) {
    in.fail("the header's counts need " + std::to_string(numbers) + " numbers, but the rest of the file can hold at most " +
            std::to_string(in.max_tokens_left()));
  }
  BalProblem p;
  p.observations.resize(static_cast<std::size_t>(no));
  for (auto& o : p.observations) {
    o.camera = in.next_int<int>("an observation's camera index", 0, nc - 1);
    o.point = in.next_int<int>("an observation's point index", 0, np - 1);
    o.x = in.next_double("an observation's x");
    o.y = in.next_double("an observation's y");
  }
  p.cameras.resize(9 * static_cast<std::size_t>(nc));
  p.points.resize(3 * static_cast<std::size_t>(np));
  for (double& v : p.cameras) v = in.next_double("a camera parameter");
  for (double& v : p.points) v = in.next_double("a point coordinate");
  if (!in.at_end()) in.fail("unexpected data after the last point");
  return p;
}

/// The sub-problem of the first `num_cameras` cameras of `bal` and every `point_stride`-th point
/// that at least two of them observe, with those observations, renumbered in their original order.
/// A way to cut problems of every size from one file. Throws std::invalid_argument unless
/// 1 <= num_cameras <= bal.num_cameras() and point_stride >= 1, or when no point remains.
inline BalProblem bal_subproblem(const BalProblem& bal, int num_cameras, int point_stride = 1) {
  constexpr std::string_view where = "bal_subproblem";
  badet::detail::require(num_cameras >= 1 && num_cameras <= bal.num_cameras(), where,
                         "num_cameras must be in [1, " + std::to_string(bal.num_cameras()) + "], got " +
                             std::to_string(num_cameras));
  badet::detail::require(point_stride >= 1, where, "point_stride must be >= 1, got " + std::to_string(point_stride));
  std::vector<int> seen(static_cast<std::size_t>(bal.num_points()), 0);
  for (const auto& o : bal.observations) {
    if (o.camera < num_cameras && o.point % point_stride == 0) ++seen[static_cast<std::size_t>(o.point)];
  }
  BalProblem out;
  std::vector<int> new_index(seen.size(), -1);
  for (std::size_t j = 0; j < seen.size(); ++j) {
    if (seen[j] < 2) continue;
    new_index[j] = static_cast<int>(out.points.size() / 3);
    out.points.insert(out.points.end(), bal.points.begin() + static_cast<std::ptrdiff_t>(3 * j),
                      bal.points.begin() + static_cast<std::ptrdiff_t>(3 * j + 3));
  }
  badet::detail::require(!out.points.empty(), where, "no point is observed by two of the kept cameras");
  out.cameras.assign(bal.cameras.begin(), bal.cameras.begin() + 9 * static_cast<std::ptrdiff_t>(num_cameras));
  for (const auto& o : bal.observations) {
    if (o.camera < num_cameras && new_index[static_cast<std::size_t>(o.point)] >= 0) {
      out.observations.push_back({o.camera, new_index[static_cast<std::size_t>(o.point)], o.x, o.y});
    }
  }
  return out;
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
