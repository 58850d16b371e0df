#include <cmath>

#include <doctest/doctest.h>

#include "badet/autodiff/jet.hpp"
#include "badet/geometry/so3.hpp"
#include "lie_test_util.hpp"
#include "test_util.hpp"

using badet::SO3;
using badet::test::Jet3;
using badet::test::num_cases;
using badet::test::rotation_vectors;
using badet::test::to;
using badet::test::tolerance;
using badet::test::value_of;
using Eigen::Matrix3d;
using Eigen::Vector3d;

namespace {

// y (-) x = log(x^-1 y), the right difference matching the right perturbation.
Vector3d rminus(const SO3<double>& y, const SO3<double>& x) { return (x.inverse() * y).log(); }

}  // namespace

TEST_CASE_TEMPLATE("SO3 exp/log round trip on identity, tiny, random and near-pi elements", Scalar, float, double,
                   Jet3) {
  const double tol = tolerance<Scalar>();
  for (const Vector3d& w : rotation_vectors(num_cases(50))) {
    const auto R = SO3<Scalar>::exp(to<Scalar>(w));
    const Vector3d w_back = value_of(R.log());
    CHECK((w_back - w).norm() <= tol * (1.0 + w.norm()));
    // The quaternion stays unit and the matrix orthonormal.
    CHECK(std::abs(static_cast<double>(badet::scalar_value(R.unit_quaternion().squaredNorm())) - 1.0) <= tol);
    const Matrix3d M = value_of(R.matrix());
    CHECK((M.transpose() * M - Matrix3d::Identity()).norm() <= tol);
    CHECK(M.determinant() == doctest::Approx(1.0).epsilon(tol));
  }
}

TEST_CASE_TEMPLATE("SO3 composition with the inverse gives the identity", Scalar, float, double, Jet3) {
  const double tol = tolerance<Scalar>();
  const auto ws = rotation_vectors(num_cases(50));
  for (std::size_t i = 0; i + 1 < ws.size(); ++i) {
    const auto A = SO3<Scalar>::exp(to<Scalar>(ws[i]));
    const auto B = SO3<Scalar>::exp(to<Scalar>(ws[i + 1]));
    CHECK(value_of((A * A.inverse()).log()).norm() <= tol);
    CHECK(value_of((A.inverse() * A).log()).norm() <= tol);
    // Associativity and agreement with matrix products.
    const Matrix3d AB = value_of((A * B).matrix());
    CHECK((AB - value_of(A.matrix()) * value_of(B.matrix())).norm() <= tol);
    const Vector3d p(0.3, -1.2, 2.0);
    CHECK((value_of(A * to<Scalar>(p)) - value_of(A.matrix()) * p).norm() <= tol * 3);
  }
}

TEST_CASE("SO3 hat, vee, Jacobian inverses and adjoint") {
  for (const Vector3d& w : rotation_vectors(20)) {
    CHECK((SO3<double>::vee(SO3<double>::hat(w)) - w).norm() == 0.0);
    CHECK((SO3<double>::hat(w) * Vector3d(1, 2, 3) - w.cross(Vector3d(1, 2, 3))).norm() <= 1e-12);
    CHECK((SO3<double>::right_jacobian(w) * SO3<double>::right_jacobian_inverse(w) - Matrix3d::Identity()).norm() <=
          1e-9 * (1 + w.squaredNorm()));
    CHECK((SO3<double>::left_jacobian(w) * SO3<double>::left_jacobian_inverse(w) - Matrix3d::Identity()).norm() <=
          1e-9 * (1 + w.squaredNorm()));
    const Vector3d v(0.7, -2.0, 1.1);
    CHECK((SO3<double>::left_jacobian_times(w, v) - SO3<double>::left_jacobian(w) * v).norm() <= 1e-12);
    CHECK((SO3<double>::left_jacobian_inverse_times(w, v) - SO3<double>::left_jacobian_inverse(w) * v).norm() <=
          1e-9 * (1 + w.squaredNorm()));
    // Jl(w) = R Jr(w).
    CHECK((SO3<double>::left_jacobian(w) - SO3<double>::exp(w).matrix() * SO3<double>::right_jacobian(w)).norm() <=
          1e-12);
    const SO3<double> R = SO3<double>::exp(w);
    const Vector3d d(0.01, -0.02, 0.03);
    CHECK(((R * SO3<double>::exp(d)).matrix() - (SO3<double>::exp(R.adjoint() * d) * R).matrix()).norm() <= 1e-12);
  }
}

TEST_CASE("SO3 analytic Jacobians match central differences") {
  const auto ws = rotation_vectors(num_cases(40));
  const Vector3d p(1.5, -0.7, 2.2);
  for (std::size_t i = 0; i + 1 < ws.size(); ++i) {
    const Vector3d& w = ws[i];
    CAPTURE(w.transpose());
    const SO3<double> R = SO3<double>::exp(w);
    const SO3<double> S = SO3<double>::exp(ws[i + 1]);
    const double tol = 1e-6;

    Matrix3d J;
    SO3<double>::exp(w, &J);
    auto f_exp = [&](const Vector3d& d) { return rminus(SO3<double>::exp(w + d), R); };
    CHECK((J - badet::test::numeric_jacobian<3, 3>(f_exp, Vector3d::Zero())).norm() <= tol);

    // Log near pi is discontinuous (the angle wraps); skip the last two elements there.
    if (w.norm() < 3.0) {
      R.log(&J);
      auto f_log = [&](const Vector3d& d) { return Vector3d((R * SO3<double>::exp(d)).log()); };
      CHECK((J - badet::test::numeric_jacobian<3, 3>(f_log, Vector3d::Zero())).norm() <= tol);
    }

    R.inverse(&J);
    auto f_inv = [&](const Vector3d& d) { return rminus((R * SO3<double>::exp(d)).inverse(), R.inverse()); };
    CHECK((J - badet::test::numeric_jacobian<3, 3>(f_inv, Vector3d::Zero())).norm() <= tol);

    Matrix3d J2;
    R.compose(S, &J, &J2);
    auto f_c1 = [&](const Vector3d& d) { return rminus(R * SO3<double>::exp(d) * S, R * S); };
    auto f_c2 = [&](const Vector3d& d) { return rminus(R * (S * SO3<double>::exp(d)), R * S); };
    CHECK((J - badet::test::numeric_jacobian<3, 3>(f_c1, Vector3d::Zero())).norm() <= tol);
    CHECK((J2 - badet::test::numeric_jacobian<3, 3>(f_c2, Vector3d::Zero())).norm() <= tol);

    R.act(p, &J, &J2);
    auto f_aR = [&](const Vector3d& d) { return Vector3d((R * SO3<double>::exp(d)) * p); };
    auto f_ap = [&](const Vector3d& d) { return Vector3d(R * (p + d)); };
    CHECK((J - badet::test::numeric_jacobian<3, 3>(f_aR, Vector3d::Zero())).norm() <= tol);
    CHECK((J2 - badet::test::numeric_jacobian<3, 3>(f_ap, Vector3d::Zero())).norm() <= tol);
  }
}

TEST_CASE("SO3 Jacobians agree with forward-mode autodiff through exp and log") {
  const Vector3d p(1.5, -0.7, 2.2);
  for (const Vector3d& w : rotation_vectors(num_cases(30))) {
    CAPTURE(w.transpose());
    const SO3<Jet3> R = SO3<Jet3>::exp(to<Jet3>(w));
    Eigen::Matrix<Jet3, 3, 1> d;
    for (int k = 0; k < 3; ++k) d[k] = Jet3(0.0, k);
    const SO3<Jet3> Rd = R * SO3<Jet3>::exp(d);

    // Action: derivative of (R Exp(d)) p at d = 0.
    const Eigen::Matrix<Jet3, 3, 1> q = Rd * to<Jet3>(p);
    Matrix3d J_auto;
    for (int r = 0; r < 3; ++r) J_auto.row(r) = q[r].v.transpose();
    Matrix3d J;
    SO3<double>::exp(w).act(p, &J);
    CHECK((J_auto - J).norm() <= 1e-9);

    // Log: derivative of log(R Exp(d)) at d = 0 is Jr^-1(w), including at identity (series).
    if (w.norm() < 3.0) {
      const Eigen::Matrix<Jet3, 3, 1> l = Rd.log();
      for (int r = 0; r < 3; ++r) J_auto.row(r) = l[r].v.transpose();
      SO3<double>::exp(w).log(&J);
      CHECK((J_auto - J).norm() <= 1e-8);
    }

    // Exp: derivative of Exp(w)^-1 Exp(w + d) through log is Jr(w).
    Eigen::Matrix<Jet3, 3, 1> wd = to<Jet3>(w);
    for (int k = 0; k < 3; ++k) wd[k] += d[k];
    const Eigen::Matrix<Jet3, 3, 1> e = (R.inverse() * SO3<Jet3>::exp(wd)).log();
    for (int r = 0; r < 3; ++r) J_auto.row(r) = e[r].v.transpose();
    SO3<double>::exp(w, &J);
    CHECK((J_auto - J).norm() <= 1e-8);
  }
}

TEST_CASE("SO3 rot_y matches the KITTI rotation_y matrix and survives renormalisation") {
  for (double yaw : {0.0, 0.3, -1.2, M_PI / 2, M_PI, -3.0}) {
    Matrix3d Ry;
    Ry << std::cos(yaw), 0, std::sin(yaw), 0, 1, 0, -std::sin(yaw), 0, std::cos(yaw);
    CHECK((SO3<double>::rot_y(yaw).matrix() - Ry).norm() <= 1e-14);
  }
  // A long product stays a rotation (compose renormalises).
  SO3<float> R;
  const SO3<float> step = SO3<float>::exp(Eigen::Vector3f(0.1f, 0.2f, -0.3f));
  for (int i = 0; i < 100000; ++i) R = R * step;
  CHECK(std::abs(R.unit_quaternion().norm() - 1.0f) <= 1e-5f);
}
