#include <cmath>

#include <doctest/doctest.h>

#include "badet/autodiff/jet.hpp"
#include "badet/geometry/se3.hpp"
#include "lie_test_util.hpp"
#include "test_util.hpp"

using badet::SE3;
using badet::test::Jet6;
using badet::test::num_cases;
using badet::test::rotation_vectors;
using badet::test::to;
using badet::test::tolerance;
using badet::test::translation_for;
using badet::test::value_of;
using Matrix6d = Eigen::Matrix<double, 6, 6>;
using Vector6d = Eigen::Matrix<double, 6, 1>;
using Eigen::Vector3d;

namespace {

std::vector<Vector6d> tangents(int num_random) {
  std::vector<Vector6d> out;
  const auto ws = rotation_vectors(num_random);
  for (std::size_t i = 0; i < ws.size(); ++i) {
    Vector6d xi;
    xi << translation_for(i), ws[i];
    out.push_back(xi);
  }
  return out;
}

Vector6d rminus(const SE3<double>& y, const SE3<double>& x) { return (x.inverse() * y).log(); }

}  // namespace

TEST_CASE_TEMPLATE("SE3 exp/log round trip on identity, tiny, random and near-pi elements", Scalar, float, double,
                   Jet6) {
  const double tol = tolerance<Scalar>();
  for (const Vector6d& xi : tangents(num_cases(50))) {
    CAPTURE(xi.transpose());
    const auto T = SE3<Scalar>::exp(to<Scalar>(xi));
    const Vector6d back = value_of(T.log());
    // Near pi, rho = Jl(theta)^-1 t amplifies round-off by about 1 / (pi - |theta|).
    const double amp = 1.0 / std::max(0.01, M_PI - xi.tail<3>().norm());
    CHECK((back - xi).norm() <= tol * amp * (1.0 + xi.norm()));
  }
}

TEST_CASE_TEMPLATE("SE3 group identities", Scalar, float, double, Jet6) {
  const double tol = tolerance<Scalar>();
  const auto xs = tangents(num_cases(30));
  for (std::size_t i = 0; i + 1 < xs.size(); ++i) {
    const auto A = SE3<Scalar>::exp(to<Scalar>(xs[i]));
    const auto B = SE3<Scalar>::exp(to<Scalar>(xs[i + 1]));
    const double scale = 1.0 + xs[i].head<3>().norm() + xs[i + 1].head<3>().norm();
    CHECK(value_of((A * A.inverse()).log()).norm() <= tol * scale);
    CHECK((value_of((A * B).matrix()) - value_of(A.matrix()) * value_of(B.matrix())).norm() <= tol * scale);
    const Vector3d p(0.3, -1.2, 2.0);
    const Eigen::Vector4d ph(p.x(), p.y(), p.z(), 1.0);
    CHECK((value_of(A * to<Scalar>(p)) - (value_of(A.matrix()) * ph).topRows(3)).norm() <= tol * scale);
    // Adjoint: T Exp(d) = Exp(Ad d) T.
    const Vector6d d = (Vector6d() << 0.01, -0.02, 0.03, 0.02, 0.01, -0.01).finished();
    const auto lhs = value_of((A * SE3<Scalar>::exp(to<Scalar>(d))).matrix());
    const auto rhs = value_of((SE3<Scalar>::exp(A.adjoint() * to<Scalar>(d)) * A).matrix());
    CHECK((lhs - rhs).norm() <= tol * scale);
  }
}

TEST_CASE("SE3 analytic Jacobians match central differences") {
  const auto xs = tangents(num_cases(40));
  const Vector3d p(1.5, -0.7, 2.2);
  for (std::size_t i = 0; i + 1 < xs.size(); ++i) {
    const Vector6d& xi = xs[i];
    CAPTURE(xi.transpose());
    const SE3<double> T = SE3<double>::exp(xi);
    const SE3<double> S = SE3<double>::exp(xs[i + 1]);
    const double tol = 1e-6 * (1.0 + xi.head<3>().norm());
    const Vector6d zero = Vector6d::Zero();

    Matrix6d J, J2;
    SE3<double>::exp(xi, &J);
    auto f_exp = [&](const Vector6d& d) { return rminus(SE3<double>::exp(xi + d), T); };
    CHECK((J - badet::test::numeric_jacobian<6, 6>(f_exp, zero)).norm() <= tol);

    if (xi.tail<3>().norm() < 3.0) {
      T.log(&J);
      auto f_log = [&](const Vector6d& d) { return Vector6d((T * SE3<double>::exp(d)).log()); };
      CHECK((J - badet::test::numeric_jacobian<6, 6>(f_log, zero)).norm() <= tol);
      CHECK((SE3<double>::right_jacobian(xi) * SE3<double>::right_jacobian_inverse(xi) - Matrix6d::Identity()).norm() <=
            1e-9 * (1.0 + xi.squaredNorm()));
    }

    T.inverse(&J);
    auto f_inv = [&](const Vector6d& d) { return rminus((T * SE3<double>::exp(d)).inverse(), T.inverse()); };
    CHECK((J - badet::test::numeric_jacobian<6, 6>(f_inv, zero)).norm() <= tol);

    T.compose(S, &J, &J2);
    auto f_c1 = [&](const Vector6d& d) { return rminus(T * SE3<double>::exp(d) * S, T * S); };
    auto f_c2 = [&](const Vector6d& d) { return rminus(T * (S * SE3<double>::exp(d)), T * S); };
    CHECK((J - badet::test::numeric_jacobian<6, 6>(f_c1, zero)).norm() <= tol);
    CHECK((J2 - badet::test::numeric_jacobian<6, 6>(f_c2, zero)).norm() <= tol);

    Eigen::Matrix<double, 3, 6> Ja;
    Eigen::Matrix3d Jp;
    T.act(p, &Ja, &Jp);
    auto f_aT = [&](const Vector6d& d) { return Vector3d((T * SE3<double>::exp(d)) * p); };
    auto f_ap = [&](const Vector3d& d) { return Vector3d(T * (p + d)); };
    CHECK((Ja - badet::test::numeric_jacobian<3, 6>(f_aT, zero)).norm() <= tol);
    CHECK((Jp - badet::test::numeric_jacobian<3, 3>(f_ap, Vector3d::Zero())).norm() <= tol);
  }
}

TEST_CASE("SE3 exp Jacobian agrees with forward-mode autodiff, including the series branch of Q") {
  for (const Vector6d& xi : tangents(num_cases(30))) {
    CAPTURE(xi.transpose());
    Eigen::Matrix<Jet6, 6, 1> x = to<Jet6>(xi);
    for (int k = 0; k < 6; ++k) x[k] += Jet6(0.0, k);
    const auto T = SE3<Jet6>::exp(to<Jet6>(xi));
    const Eigen::Matrix<Jet6, 6, 1> e = (T.inverse() * SE3<Jet6>::exp(x)).log();
    Matrix6d J_auto;
    for (int r = 0; r < 6; ++r) J_auto.row(r) = e[r].v.transpose();
    Matrix6d J;
    SE3<double>::exp(xi, &J);
    CHECK((J_auto - J).norm() <= 1e-8 * (1.0 + xi.head<3>().norm()));
  }
}

TEST_CASE("SE3 Q block: closed form and series agree at the switch-over angle") {
  const Vector3d rho(0.4, -1.1, 2.3);
  const Vector3d axis = Vector3d(1, 2, -0.5).normalized();
  const double a_switch = std::sqrt(std::pow(4.79001600e8 * std::numeric_limits<double>::epsilon(), 0.2));
  for (double f : {1 - 1e-12, 1 + 1e-12}) {
    const Vector3d theta = axis * a_switch * f;
    const auto exact = SE3<long double>::q_block(rho.cast<long double>(), theta.cast<long double>());
    CHECK((SE3<double>::q_block(rho, theta) - exact.cast<double>()).norm() <= 1e-13);
  }
  // Against long double evaluation of the closed form away from the switch.
  const auto at = SE3<long double>::q_block(rho.cast<long double>(), (axis * 0.5).cast<long double>());
  CHECK((SE3<double>::q_block(rho, axis * 0.5) - at.cast<double>()).norm() <= 1e-13);
}
