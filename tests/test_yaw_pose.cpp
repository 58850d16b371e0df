#include <cmath>

#include <doctest/doctest.h>

#include "badet/autodiff/jet.hpp"
#include "badet/geometry/yaw_pose.hpp"
#include "lie_test_util.hpp"
#include "test_util.hpp"

using badet::SE3;
using badet::SO3;
using badet::YawPose;
using Eigen::Vector3d;
using Eigen::Vector4d;

TEST_CASE_TEMPLATE("YawPose converts to and from SE3", Scalar, float, double, badet::test::Jet3) {
  const double tol = badet::test::tolerance<Scalar>();
  for (double yaw : {0.0, 1e-9, 0.4, -2.0, M_PI - 1e-6, -M_PI + 1e-6}) {
    const YawPose<Scalar> pose(badet::test::to<Scalar>(Vector3d(1.0, 1.6, 22.0)), Scalar(yaw));
    const SE3<Scalar> T = pose.to_se3();
    Scalar tilt(1);
    const YawPose<Scalar> back = YawPose<Scalar>::from_se3(T, &tilt);
    CHECK(std::abs(static_cast<double>(badet::scalar_value(back.yaw)) - yaw) <= tol);
    CHECK(static_cast<double>(badet::scalar_value(tilt)) <= tol);
    CHECK((badet::test::value_of(back.t) - Vector3d(1.0, 1.6, 22.0)).norm() <= tol * 22);
    const Vector3d p(0.5, -0.2, 1.0);
    const Vector3d a = badet::test::value_of(pose.act(badet::test::to<Scalar>(p)));
    const Vector3d b = badet::test::value_of(T * badet::test::to<Scalar>(p));
    CHECK((a - b).norm() <= tol * 22);
  }
}

TEST_CASE("YawPose from a tilted SE3 projects onto the closest yaw and reports the tilt") {
  const SO3<double> tilt_rot = SO3<double>::exp(Vector3d(0.05, 0.0, 0.0));
  const SE3<double> T(SO3<double>::rot_y(0.7) * tilt_rot, Vector3d(1, 2, 3));
  double tilt = 0;
  const auto pose = YawPose<double>::from_se3(T, &tilt);
  CHECK(pose.yaw == doctest::Approx(0.7).epsilon(1e-12));
  CHECK(tilt == doctest::Approx(0.05).epsilon(1e-9));
}

TEST_CASE("YawPose Jacobians match central differences") {
  const YawPose<double> pose(Vector3d(-2.0, 1.5, 30.0), 0.9);
  const Vector3d p(2.0, -0.7, 0.8);
  Eigen::Matrix<double, 3, 4> J;
  Eigen::Matrix3d Jp;
  pose.act(p, &J, &Jp);
  auto f = [&](const Vector4d& v) { return Vector3d(YawPose<double>::from_vector(pose.to_vector() + v).act(p)); };
  CHECK((J - badet::test::numeric_jacobian<3, 4>(f, Vector4d::Zero())).norm() <= 1e-7);
  auto fp = [&](const Vector3d& d) { return Vector3d(pose.act(p + d)); };
  CHECK((Jp - badet::test::numeric_jacobian<3, 3>(fp, Vector3d::Zero())).norm() <= 1e-7);

  // to_se3's Jacobian: the right SE3 perturbation that moving (x, y, z, yaw) amounts to.
  Eigen::Matrix<double, 6, 4> J_T;
  const SE3<double> T = pose.to_se3(&J_T);
  auto g = [&](const Vector4d& v) {
    return Eigen::Matrix<double, 6, 1>((T.inverse() * YawPose<double>::from_vector(pose.to_vector() + v).to_se3()).log());
  };
  CHECK((J_T - badet::test::numeric_jacobian<6, 4>(g, Vector4d::Zero())).norm() <= 1e-7);
}
