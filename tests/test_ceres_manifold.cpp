#include <random>

#include <ceres/ceres.h>
#include <doctest/doctest.h>

#include "badet/ceres/manifold.hpp"
#include "test_util.hpp"

using badet::SE3;
using badet::SO3;
using badet::ceres_backend::SE3Manifold;
using badet::ceres_backend::SO3Manifold;
using Vector6d = Eigen::Matrix<double, 6, 1>;
using Vector7d = Eigen::Matrix<double, 7, 1>;

namespace {

Vector7d storage_of(const SE3<double>& T) {
  Vector7d x;
  SE3Manifold::store(T, x.data());
  return x;
}

// Residual of a transformed point against its observation: T * p - q, T in SE3 storage.
struct PointAlignment {
  Eigen::Vector3d p, q;
  template <class T>
  bool operator()(const T* x, T* r) const {
    const Eigen::Quaternion<T> rot(x[3], x[0], x[1], x[2]);
    const Eigen::Matrix<T, 3, 1> t(x[4], x[5], x[6]);
    Eigen::Map<Eigen::Matrix<T, 3, 1>>{r} = rot * p.cast<T>() + t - q.cast<T>();
    return true;
  }
};

}  // namespace

TEST_CASE("SE3Manifold: Plus and Minus invert each other and the Jacobians match differences") {
  const SE3Manifold M;
  std::mt19937_64 rng(3);
  std::normal_distribution<double> n;
  for (int k = 0; k < 20; ++k) {
    Vector6d xi, d;
    for (int i = 0; i < 6; ++i) {
      xi[i] = n(rng);
      d[i] = 0.1 * n(rng);
    }
    const Vector7d x = storage_of(SE3<double>::exp(xi));
    Vector7d y = Vector7d::Zero();
    REQUIRE(M.Plus(x.data(), d.data(), y.data()));
    Vector6d back = Vector6d::Zero();
    REQUIRE(M.Minus(y.data(), x.data(), back.data()));
    CHECK((back - d).norm() <= 1e-10);

    Eigen::Matrix<double, 7, 6, Eigen::RowMajor> P = decltype(P)::Zero();
    Eigen::Matrix<double, 6, 7, Eigen::RowMajor> Mi = decltype(Mi)::Zero();
    REQUIRE(M.PlusJacobian(x.data(), P.data()));
    REQUIRE(M.MinusJacobian(x.data(), Mi.data()));
    auto plus = [&](const Vector6d& e) {
      Vector7d out = Vector7d::Zero();
      M.Plus(x.data(), e.data(), out.data());
      return out;
    };
    CHECK((P - badet::test::numeric_jacobian<7, 6>(plus, Vector6d::Zero())).norm() <= 1e-7);
    CHECK((Mi * P - Eigen::Matrix<double, 6, 6>::Identity()).norm() <= 1e-10);
  }
}

TEST_CASE("SO3Manifold: Plus matches badet's right perturbation") {
  const SO3Manifold M;
  const SO3<double> R = SO3<double>::exp(Eigen::Vector3d(0.3, -1.0, 2.0));
  const Eigen::Vector3d d(0.01, 0.02, -0.03);
  Eigen::Vector4d x = R.unit_quaternion().coeffs();
  Eigen::Vector4d y = Eigen::Vector4d::Zero();
  REQUIRE(M.Plus(x.data(), d.data(), y.data()));
  CHECK(((R * SO3<double>::exp(d)).matrix() - Eigen::Quaterniond(y).toRotationMatrix()).norm() <= 1e-12);
  Eigen::Vector3d back = Eigen::Vector3d::Zero();
  REQUIRE(M.Minus(y.data(), x.data(), back.data()));
  CHECK((back - d).norm() <= 1e-12);
}

TEST_CASE("Ceres recovers a rigid transform from point pairs on SE3Manifold") {
  std::mt19937_64 rng(9);
  std::normal_distribution<double> n;
  const SE3<double> truth = SE3<double>::exp((Vector6d() << 1.0, -0.5, 12.0, 0.2, 1.1, -0.3).finished());
  ceres::Problem problem;
  Vector7d x = storage_of(SE3<double>());
  for (int i = 0; i < 50; ++i) {
    const double pz = 2 * n(rng), py = n(rng);  // z, y, x (see test_util.hpp)
    const Eigen::Vector3d p(2 * n(rng), py, pz);
    const Eigen::Vector3d q = truth * p + 1e-3 * badet::test::draw<3>([&] { return n(rng); });
    problem.AddResidualBlock(new ceres::AutoDiffCostFunction<PointAlignment, 3, 7>(new PointAlignment{p, q}), nullptr,
                             x.data());
  }
  problem.SetManifold(x.data(), new SE3Manifold);
  ceres::Solver::Options options;
  options.linear_solver_type = ceres::DENSE_QR;
  ceres::Solver::Summary summary;
  ceres::Solve(options, &problem, &summary);
  CHECK(summary.IsSolutionUsable());
  const Vector6d err = (truth.inverse() * SE3Manifold::load(x.data())).log();
  CHECK(err.norm() <= 1e-3);
}
