#include <cmath>
#include <limits>
#include <stdexcept>

#include <doctest/doctest.h>

#include "badet/autodiff/jet.hpp"
#include "badet/geometry/camera.hpp"
#include "lie_test_util.hpp"
#include "test_util.hpp"

using badet::PinholeCamera;
using badet::SE3;
using Eigen::Vector2d;
using Eigen::Vector3d;
using Vector6d = Eigen::Matrix<double, 6, 1>;

namespace {
const PinholeCamera<double> kCam(721.5377, 721.5377, 609.5593, 172.854);
}

TEST_CASE_TEMPLATE("project and unproject are inverse for points in front", Scalar, float, double,
                   badet::test::Jet3) {
  const auto cam = kCam.cast<Scalar>();
  const double tol = badet::test::tolerance<Scalar>();
  for (const Vector3d& p : {Vector3d(0, 0, 1), Vector3d(3.2, 1.6, 25.0), Vector3d(-20, -2, 80), Vector3d(1e-3, 0, 1e-3)}) {
    const auto px = cam.project(badet::test::to<Scalar>(p));
    REQUIRE(px.has_value());
    const auto back = cam.unproject(*px, Scalar(p.z()));
    REQUIRE(back.has_value());
    CHECK((badet::test::value_of(*back) - p).norm() <= tol * (1.0 + p.norm()));
  }
}

TEST_CASE("project flags points at or behind the camera and non-finite points, never returning NaN") {
  CHECK_FALSE(kCam.project(Vector3d(1, 1, 0)).has_value());
  CHECK_FALSE(kCam.project(Vector3d(1, 1, -5)).has_value());
  CHECK_FALSE(kCam.project(Vector3d(1, 1, 0.5), nullptr, 1.0).has_value());
  CHECK_FALSE(kCam.project(Vector3d(std::nan(""), 1, 5)).has_value());
  CHECK_FALSE(kCam.project(Vector3d(1, std::numeric_limits<double>::infinity(), 5)).has_value());
  CHECK_FALSE(kCam.project(Vector3d(1, 1, std::nan(""))).has_value());
  CHECK_FALSE(kCam.unproject(Vector2d(10, 10), 0.0).has_value());
  CHECK_FALSE(kCam.unproject(Vector2d(10, 10), -1.0).has_value());
  CHECK_FALSE(kCam.unproject(Vector2d(std::nan(""), 10), 2.0).has_value());
  // Behind the camera through a pose as well.
  const SE3<double> T(badet::SO3<double>(), Vector3d(0, 0, -10));
  CHECK_FALSE(kCam.project(T, Vector3d(0, 0, 5)).has_value());
}

TEST_CASE("camera intrinsics are validated") {
  CHECK_THROWS_AS(PinholeCamera<double>(0, 700, 600, 170), std::invalid_argument);
  CHECK_THROWS_AS(PinholeCamera<double>(700, -1, 600, 170), std::invalid_argument);
  CHECK_THROWS_AS(PinholeCamera<double>(700, 700, std::nan(""), 170), std::invalid_argument);
  CHECK_THROWS_WITH_AS(PinholeCamera<double>(std::numeric_limits<double>::infinity(), 700, 600, 170),
                       doctest::Contains("fx must be finite"), std::invalid_argument);
}

TEST_CASE("projection Jacobians match central differences") {
  const Vector3d p(3.2, 1.6, 25.0);
  Eigen::Matrix<double, 2, 3> J = Eigen::Matrix<double, 2, 3>::Zero();
  REQUIRE(kCam.project(p, &J).has_value());
  auto f = [&](const Vector3d& q) { return Vector2d(*kCam.project(q)); };
  CHECK((J - badet::test::numeric_jacobian<2, 3>(f, p)).norm() <= 1e-6);

  const SE3<double> T = SE3<double>::exp((Vector6d() << 1.0, 1.5, 20.0, 0.1, 0.8, -0.05).finished());
  const Vector3d p_obj(1.9, -0.7, 0.8);
  Eigen::Matrix<double, 2, 6> J_T = Eigen::Matrix<double, 2, 6>::Zero();
  Eigen::Matrix<double, 2, 3> J_p = Eigen::Matrix<double, 2, 3>::Zero();
  REQUIRE(kCam.project(T, p_obj, &J_T, &J_p).has_value());
  auto fT = [&](const Vector6d& d) { return Vector2d(*kCam.project(T * SE3<double>::exp(d), p_obj)); };
  auto fp = [&](const Vector3d& q) { return Vector2d(*kCam.project(T, q)); };
  CHECK((J_T - badet::test::numeric_jacobian<2, 6>(fT, Vector6d::Zero())).norm() <= 1e-4);
  CHECK((J_p - badet::test::numeric_jacobian<2, 3>(fp, p_obj)).norm() <= 1e-5);
}

TEST_CASE("parse_kitti_projection reads a P2 line and splits off the stereo offset") {
  const auto kp = badet::parse_kitti_projection(
      "P2: 7.215377000000e+02 0.000000000000e+00 6.095593000000e+02 4.485728000000e+01 0.000000000000e+00 "
      "7.215377000000e+02 1.728540000000e+02 2.163791000000e-01 0.000000000000e+00 0.000000000000e+00 "
      "1.000000000000e+00 2.745884000000e-03");
  CHECK(kp.camera.fx == doctest::Approx(721.5377));
  CHECK(kp.camera.cy == doctest::Approx(172.854));
  CHECK(kp.t_cam_rect.z() == doctest::Approx(2.745884e-3));
  // K [I | b] reproduces P times a homogeneous point.
  const Eigen::Vector4d X(2.0, 1.5, 20.0, 1.0);
  const Eigen::Vector3d x = kp.P * X;
  const auto px = kp.camera.project(kp.T_cam_rect() * X.head<3>());
  REQUIRE(px.has_value());
  CHECK((*px - x.hnormalized()).norm() <= 1e-9);

  CHECK_THROWS_AS(badet::parse_kitti_projection("P2: 1 2 3"), std::invalid_argument);
  CHECK_THROWS_AS(badet::parse_kitti_projection("P2: 1 0 0 0 0 1 0 0 0 0 1 0 5"), std::invalid_argument);
  CHECK_THROWS_AS(badet::parse_kitti_projection("P2: 1 0 0 0 0 1 0 0 0 0 2 0"), std::invalid_argument);
  CHECK_THROWS_AS(badet::parse_kitti_projection("P2: 1 0 0 0 0 1 0 0 0 0 1 nan"), std::invalid_argument);
  CHECK_THROWS_AS(badet::parse_kitti_projection("P2: 0 0 0 0 0 1 0 0 0 0 1 0"), std::invalid_argument);
  // Fuzzing found a subnormal focal length accepted, giving a NaN offset; a tiny normal one with an
  // offset column overflows the offset instead.
  CHECK_THROWS_WITH_AS(badet::parse_kitti_projection("P2: 1e-320 0 0 0 0 1 0 0 0 0 1 0"),
                       doctest::Contains("fx must be a normal number"), std::invalid_argument);
  CHECK_THROWS_WITH_AS(badet::parse_kitti_projection("P2: 1e-300 0 0 1e10 0 1 0 0 0 0 1 0"),
                       doctest::Contains("overflows"), std::invalid_argument);
}

TEST_CASE("ray(px) is the unit-depth point at px: projecting it gives px back, and unproject scales it") {
  for (const Vector2d& px : {Vector2d(0, 0), Vector2d(609.5593, 172.854), Vector2d(1241.5, 374.25), Vector2d(-30, 500)}) {
    const Vector3d d = kCam.ray(px);
    CHECK(d.z() == 1.0);
    const auto back = kCam.project(d);
    REQUIRE(back.has_value());
    CHECK((*back - px).norm() < 1e-9);
    for (const double z : {0.5, 7.0, 80.0}) {
      const auto p = kCam.unproject(px, z);
      REQUIRE(p.has_value());
      CHECK(p->x() == d.x() * z);
      CHECK(p->y() == d.y() * z);
      CHECK(p->z() == z);
    }
  }
}
