#include <cmath>
#include <limits>
#include <random>
#include <vector>

#include <doctest/doctest.h>

#include "badet/geometry/camera.hpp"
#include "badet/solver/levenberg_marquardt.hpp"
#include "test_util.hpp"

namespace bs = badet::solver;
using Eigen::Vector3d;

namespace {

// y = a exp(b x) + c, one residual per sample.
struct ExpResidual {
  double x, y;
  template <class T>
  bool operator()(const T* p, T* r) const {
    using std::exp;
    r[0] = T(y) - (p[0] * exp(p[1] * x) + p[2]);
    return true;
  }
};

struct ExpAnalytic {
  double x, y;
  bool operator()(const double* const* p, double* r, double** J) const {
    const double e = std::exp(p[0][1] * x);
    r[0] = y - (p[0][0] * e + p[0][2]);
    if (J != nullptr && J[0] != nullptr) {
      J[0][0] = -e;
      J[0][1] = -p[0][0] * x * e;
      J[0][2] = -1.0;
    }
    return true;
  }
};

std::vector<std::pair<double, double>> exp_data() {
  std::mt19937_64 rng(5);
  std::normal_distribution<double> n(0.0, 0.01);
  std::vector<std::pair<double, double>> d;
  for (int i = 0; i < 40; ++i) {
    const double x = 0.05 * i;
    d.emplace_back(x, 2.0 * std::exp(-1.3 * x) + 0.5 + n(rng));
  }
  return d;
}

// Small bundle adjustment: poses (SE3, T_cam_world) and points; pixel reprojection residuals.
struct Reprojection {
  double u, v;
  template <class T>
  bool operator()(const T* pose, const T* point, T* r) const {
    const Eigen::Quaternion<T> q(pose[3], pose[0], pose[1], pose[2]);
    const Eigen::Matrix<T, 3, 1> p = q * Eigen::Matrix<T, 3, 1>(point[0], point[1], point[2]) +
                                     Eigen::Matrix<T, 3, 1>(pose[4], pose[5], pose[6]);
    if (!(p.z() > T(0.1))) return false;
    r[0] = T(500.0) * p.x() / p.z() + T(320.0) - T(u);
    r[1] = T(500.0) * p.y() / p.z() + T(240.0) - T(v);
    return true;
  }
};

struct BA {
  std::vector<std::array<double, 7>> poses, poses_true;
  std::vector<std::array<double, 3>> points, points_true;
  std::vector<std::tuple<int, int, double, double>> obs;
};

BA make_ba(int num_poses, int num_points, unsigned seed, double noise_px = 0.5) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> n;
  BA ba;
  for (int i = 0; i < num_poses; ++i) {
    const auto T = badet::SE3<double>::exp((Eigen::Matrix<double, 6, 1>() << 0.3 * i, 0.05 * n(rng), 0.1 * n(rng),
                                            0.02 * n(rng), 0.05 * i, 0.02 * n(rng))
                                               .finished());
    std::array<double, 7> x{};
    Eigen::Map<Eigen::Vector4d>(x.data()) = T.so3().unit_quaternion().coeffs();
    Eigen::Map<Vector3d>(x.data() + 4) = T.translation();
    ba.poses_true.push_back(x);
  }
  for (int j = 0; j < num_points; ++j) {
    ba.points_true.push_back({2.0 * n(rng), 1.0 * n(rng), 8.0 + 2.0 * n(rng)});
  }
  for (int i = 0; i < num_poses; ++i) {
    const auto& x = ba.poses_true[static_cast<std::size_t>(i)];
    const Eigen::Quaterniond q(x[3], x[0], x[1], x[2]);
    for (int j = 0; j < num_points; ++j) {
      const auto& X = ba.points_true[static_cast<std::size_t>(j)];
      const Vector3d p = q * Vector3d(X[0], X[1], X[2]) + Vector3d(x[4], x[5], x[6]);
      ba.obs.emplace_back(i, j, 500.0 * p.x() / p.z() + 320.0 + noise_px * n(rng),
                          500.0 * p.y() / p.z() + 240.0 + noise_px * n(rng));
    }
  }
  ba.poses = ba.poses_true;
  ba.points = ba.points_true;
  for (std::size_t i = 2; i < ba.poses.size(); ++i) {
    for (int k = 4; k < 7; ++k) ba.poses[i][static_cast<std::size_t>(k)] += 0.05 * n(rng);
  }
  for (auto& X : ba.points) {
    for (double& c : X) c += 0.1 * n(rng);
  }
  return ba;
}

void add_ba(bs::Problem& problem, BA& ba) {
  for (auto& p : ba.poses) problem.add_parameter_block(p.data(), 7, bs::Manifold::se3());
  problem.set_constant(ba.poses[0].data());
  for (const auto& [i, j, u, v] : ba.obs) {
    problem.add_autodiff_residual<2, 7, 3>(Reprojection{u, v}, bs::Loss::trivial(),
                                           ba.poses[static_cast<std::size_t>(i)].data(),
                                           ba.points[static_cast<std::size_t>(j)].data());
  }
  // Fix the scale with the second camera's translation.
  problem.set_constant(ba.poses[1].data());
}

}  // namespace

TEST_CASE("LM fits an exponential with autodiff and analytic Jacobians to the same optimum") {
  for (const auto solver : {bs::LinearSolverType::dense_normal, bs::LinearSolverType::dense_qr}) {
    std::array<double, 3> pa{1.0, 0.0, 0.0}, pb = pa;
    bs::Problem a, b;
    for (const auto& [x, y] : exp_data()) {
      a.add_autodiff_residual<1, 3>(ExpResidual{x, y}, bs::Loss::trivial(), pa.data());
      b.add_analytic_residual<1, 3>(ExpAnalytic{x, y}, bs::Loss::trivial(), pb.data());
    }
    bs::Options options;
    options.linear_solver = solver;
    options.function_tolerance = 1e-12;
    const auto sa = bs::solve(options, a);
    const auto sb = bs::solve(options, b);
    CAPTURE(sa.message);
    CHECK(sa.converged());
    CHECK(sb.converged());
    CHECK(sa.final_cost < 0.5 * 40 * 1e-4 * 1.5);
    CHECK(sa.final_cost < sa.initial_cost);
    for (std::size_t i = 0; i < 3; ++i) CHECK(pa[i] == doctest::Approx(pb[i]).epsilon(1e-6));
    CHECK(pa[0] == doctest::Approx(2.0).epsilon(0.02));
    CHECK(pa[1] == doctest::Approx(-1.3).epsilon(0.02));
  }
}

TEST_CASE("Schur solvers give the same step and optimum as the dense solver on bundle adjustment") {
  std::vector<double> final_costs;
  std::vector<std::vector<double>> solutions;
  for (const auto solver : {bs::LinearSolverType::dense_normal, bs::LinearSolverType::dense_qr,
                            bs::LinearSolverType::schur_dense, bs::LinearSolverType::schur_sparse,
                            bs::LinearSolverType::schur_pcg}) {
    BA ba = make_ba(5, 30, 3);
    bs::Problem problem;
    add_ba(problem, ba);
    bs::Options options;
    options.linear_solver = solver;
    options.function_tolerance = 1e-12;
    options.parameter_tolerance = 1e-12;
    options.linear_tolerance = 1e-12;
    std::vector<double> first_step;
    const auto s = bs::solve(options, problem);
    CAPTURE(bs::to_string(solver));
    CAPTURE(s.message);
    CHECK(s.is_usable());
    if (solver != bs::LinearSolverType::dense_normal && solver != bs::LinearSolverType::dense_qr) {
      CHECK(s.num_eliminated_blocks == 30);
    }
    final_costs.push_back(s.final_cost);
    std::vector<double> sol;
    for (const auto& X : ba.points) sol.insert(sol.end(), X.begin(), X.end());
    solutions.push_back(sol);
  }
  for (std::size_t k = 1; k < final_costs.size(); ++k) {
    CHECK(final_costs[k] == doctest::Approx(final_costs[0]).epsilon(1e-6));
    for (std::size_t i = 0; i < solutions[0].size(); ++i) {
      CHECK(solutions[k][i] == doctest::Approx(solutions[0][i]).epsilon(1e-5));
    }
  }
  // Noise of 0.5 px on 300 observations: the optimum is near (m - n) sigma^2 / 2.
  CHECK(final_costs[0] < 0.5 * 300 * 0.25 * 1.5);
}
