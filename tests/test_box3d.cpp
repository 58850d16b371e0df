#include <doctest/doctest.h>

#include <cmath>
#include <limits>
#include <numbers>
#include <random>
#include <stdexcept>
#include <string>

#include "badet/autodiff/jet.hpp"
#include "badet/geometry/box3d.hpp"
#include "test_util.hpp"

namespace {

using badet::Box2D;
using badet::Box3D;

using badet::test::invalid_argument_message;

template <class T>
T tol() {
  return std::is_same_v<T, float> ? T(2e-5) : T(1e-12);
}

template <class T>
Box3D<T> sample_box() {
  using V = typename Box3D<T>::Vector3;
  return Box3D<T>{V(T(1), T(2), T(3)), T(4), T(2), T(1.5), T(0)};
}

}  // namespace

TEST_CASE("opposite_heading turns by pi, stays in (-pi, pi] and undoes itself") {
  using badet::heading_difference;
  using badet::opposite_heading;
  constexpr double pi = std::numbers::pi;
  CHECK(opposite_heading(0.0) == pi);
  CHECK(opposite_heading(pi) == doctest::Approx(0.0).epsilon(1e-15));
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> U(-20, 20);
  for (int i = 0; i < 1000; ++i) {
    const double a = U(rng);
    const double b = opposite_heading(a);
    CHECK(b > -pi);
    CHECK(b <= pi);
    CHECK(std::abs(std::abs(heading_difference(b, a)) - pi) < 1e-12);
    CHECK(std::abs(heading_difference(opposite_heading(b), a)) < 1e-12);
  }
}

TEST_CASE_TEMPLATE("wrap_angle maps into (-pi, pi]", T, float, double) {
  using badet::wrap_angle;
  constexpr T pi = std::numbers::pi_v<T>;
  const T eps = std::numeric_limits<T>::epsilon();

  CHECK(wrap_angle(pi) == pi);
  CHECK(wrap_angle(-pi) == pi);
  CHECK(wrap_angle(T(0)) == T(0));
  const T tiny = std::numeric_limits<T>::denorm_min();
  CHECK(wrap_angle(tiny) == tiny);
  CHECK(wrap_angle(-tiny) == -tiny);
  CHECK(wrap_angle(T(1e-30)) == T(1e-30));

  for (const T a : {T(3) * pi, T(-3) * pi, T(5) * pi}) {
    const T r = wrap_angle(a);
    CHECK(r > -pi);
    CHECK(r <= pi);
    CHECK(std::abs(std::abs(r) - pi) <= T(16) * eps * pi);
  }
  CHECK(std::abs(wrap_angle(T(2) * pi)) <= T(4) * eps * pi);
  CHECK(wrap_angle(pi + T(0.5)) == doctest::Approx(-pi + T(0.5)).epsilon(tol<T>()));
  CHECK(wrap_angle(-pi - T(0.5)) == doctest::Approx(pi - T(0.5)).epsilon(tol<T>()));
  CHECK(wrap_angle(T(7)) == doctest::Approx(T(7) - T(2) * pi).epsilon(tol<T>()));

  std::mt19937_64 rng(20240501);
  std::uniform_real_distribution<T> dist(T(-60), T(60));
  for (int i = 0; i < badet::test::num_cases(2000); ++i) {
    const T a = dist(rng);
    const T r = wrap_angle(a);
    REQUIRE(r > -pi);
    REQUIRE(r <= pi);
    CHECK(std::abs(std::cos(r) - std::cos(a)) < T(100) * tol<T>());
    CHECK(std::abs(std::sin(r) - std::sin(a)) < T(100) * tol<T>());
  }
}

TEST_CASE_TEMPLATE("heading_difference wraps the difference", T, float, double) {
  using badet::heading_difference;
  constexpr T pi = std::numbers::pi_v<T>;
  CHECK(heading_difference(T(0.1), T(-0.1)) == doctest::Approx(T(0.2)).epsilon(tol<T>()));
  CHECK(heading_difference(pi - T(0.1), -pi + T(0.1)) == doctest::Approx(T(-0.2)).epsilon(1e-5));
  CHECK(heading_difference(-pi + T(0.1), pi - T(0.1)) == doctest::Approx(T(0.2)).epsilon(1e-5));
  CHECK(heading_difference(pi, -pi) == T(0));
  CHECK(heading_difference(pi, T(0)) == pi);
  CHECK(heading_difference(T(0), pi) == pi);
}

TEST_CASE_TEMPLATE("Box2D accessors and validation", T, float, double) {
  const Box2D<T> b{T(10), T(20), T(40), T(30)};
  CHECK(b.width() == T(30));
  CHECK(b.height() == T(10));
  CHECK(b.area() == T(300));
  CHECK_NOTHROW(b.validate("test"));
  CHECK_NOTHROW((Box2D<T>{T(1), T(1), T(1), T(1)}.validate("test")));

  const T nan = std::numeric_limits<T>::quiet_NaN();
  CHECK(invalid_argument_message([&] { Box2D<T>{T(5), T(0), T(4), T(1)}.validate("f"); }) ==
        "f: x2 must be >= x1");
  CHECK(invalid_argument_message([&] { Box2D<T>{T(0), T(2), T(4), T(1)}.validate("f", "b."); }) ==
        "f: b.y2 must be >= b.y1");
  CHECK(invalid_argument_message([&] { Box2D<T>{T(0), nan, T(4), T(1)}.validate("f"); })
            .starts_with("f: y1 must be finite"));
}

TEST_CASE_TEMPLATE("KITTI label round trip", T, float, double) {
  const Box3D<T> b = Box3D<T>::from_kitti(T(1.5), T(1.6), T(3.9), T(1), T(1.7), T(10), T(0.3));
  CHECK(b.h == T(1.5));
  CHECK(b.w == T(1.6));
  CHECK(b.l == T(3.9));
  CHECK(b.yaw == T(0.3));
  CHECK(b.center.x() == T(1));
  CHECK(b.center.y() == doctest::Approx(T(0.95)).epsilon(tol<T>()));
  CHECK(b.center.z() == T(10));
  const auto bottom = b.kitti_bottom_center();
  CHECK(bottom.x() == T(1));
  CHECK(bottom.y() == doctest::Approx(T(1.7)).epsilon(tol<T>()));
  CHECK(bottom.z() == T(10));

  const auto v = b.to_vector();
  CHECK(v[0] == b.center.x());
  CHECK(v[1] == b.center.y());
  CHECK(v[2] == b.center.z());
  CHECK(v[3] == b.l);
  CHECK(v[4] == b.w);
  CHECK(v[5] == b.h);
  CHECK(v[6] == b.yaw);
  const Box3D<T> r = Box3D<T>::from_vector(v);
  CHECK(r.to_vector() == v);

  const Box3D<double> d = b.template cast<double>();
  CHECK(d.l == static_cast<double>(b.l));
  CHECK(d.center.y() == static_cast<double>(b.center.y()));
  CHECK(d.template cast<T>().to_vector() == v);
}

TEST_CASE_TEMPLATE("rotation is R_y(yaw)", T, float, double) {
  Box3D<T> b = sample_box<T>();
  b.yaw = T(0.7);
  const auto R = b.rotation();
  const T c = std::cos(T(0.7));
  const T s = std::sin(T(0.7));
  CHECK(R(0, 0) == doctest::Approx(c));
  CHECK(R(0, 2) == doctest::Approx(s));
  CHECK(R(2, 0) == doctest::Approx(-s));
  CHECK(R(2, 2) == doctest::Approx(c));
  CHECK(R(1, 1) == T(1));
  CHECK(R(0, 1) == T(0));
  CHECK(R(1, 0) == T(0));
  CHECK(R(1, 2) == T(0));
  CHECK(R(2, 1) == T(0));
  CHECK((R.transpose() * R - Eigen::Matrix<T, 3, 3>::Identity()).norm() < tol<T>());
}

TEST_CASE_TEMPLATE("corners for yaw 0 and pi/2", T, float, double) {
  using M = Eigen::Matrix<T, 3, 8>;
  Box3D<T> b = sample_box<T>();  // centre (1, 2, 3), l 4, w 2, h 1.5
  M expected0;
  expected0 << 3, 3, -1, -1, 3, 3, -1, -1,                  //
      2.75, 2.75, 2.75, 2.75, 1.25, 1.25, 1.25, 1.25,  //
      4, 2, 2, 4, 4, 2, 2, 4;
  CHECK((b.corners() - expected0).cwiseAbs().maxCoeff() < tol<T>());

  b.yaw = std::numbers::pi_v<T> / T(2);  // object x maps to camera -z, object z to camera +x
  M expected90;
  expected90 << 2, 0, 0, 2, 2, 0, 0, 2,                     //
      2.75, 2.75, 2.75, 2.75, 1.25, 1.25, 1.25, 1.25,  //
      1, 1, 5, 5, 1, 1, 5, 5;
  CHECK((b.corners() - expected90).cwiseAbs().maxCoeff() < T(1e-5));

  // The bottom face has the larger y (y points down).
  const auto c = b.corners();
  for (int i = 0; i < 4; ++i) CHECK(c(1, i) > c(1, i + 4));
}

TEST_CASE_TEMPLATE("volume and contains", T, float, double) {
  Box3D<T> b = sample_box<T>();
  CHECK(b.volume() == T(12));
  b.yaw = T(-2.1);
  CHECK(b.volume() == T(12));
  CHECK(b.contains(b.center));
  const auto c = b.corners();
  for (int i = 0; i < 8; ++i) {
    const typename Box3D<T>::Vector3 corner = c.col(i);
    const typename Box3D<T>::Vector3 inner = b.center + T(0.999) * (corner - b.center);
    const typename Box3D<T>::Vector3 outer = b.center + T(1.001) * (corner - b.center);
    CHECK(b.contains(inner));
    CHECK_FALSE(b.contains(outer));
  }
  // Along the object axes: just inside and just outside each face.
  const auto R = b.rotation();
  const T half[3] = {b.l / 2, b.h / 2, b.w / 2};
  for (int axis = 0; axis < 3; ++axis) {
    for (const T sign : {T(-1), T(1)}) {
      const typename Box3D<T>::Vector3 dir = sign * R.col(axis);
      CHECK(b.contains(b.center + (half[axis] - T(0.01)) * dir));
      CHECK_FALSE(b.contains(b.center + (half[axis] + T(0.01)) * dir));
    }
  }
}

TEST_CASE_TEMPLATE("validate names the bad field", T, float, double) {
  const T nan = std::numeric_limits<T>::quiet_NaN();
  const T inf = std::numeric_limits<T>::infinity();
  const Box3D<T> good = sample_box<T>();
  CHECK(good.is_valid());
  CHECK_NOTHROW(good.validate("test"));

  const auto message = [](const Box3D<T>& b) {
    return invalid_argument_message([&] { b.validate("where", "a."); });
  };
  Box3D<T> b = good;
  b.l = T(0);
  CHECK(message(b) == "where: a.l must be positive, got 0");
  b = good;
  b.w = T(-2);
  CHECK(message(b) == "where: a.w must be positive, got -2");
  b = good;
  b.h = nan;
  CHECK(message(b).starts_with("where: a.h must be finite"));
  b = good;
  b.l = inf;
  CHECK(message(b) == "where: a.l must be finite, got inf");
  b = good;
  b.w = -inf;
  CHECK(message(b) == "where: a.w must be finite, got -inf");
  b = good;
  b.center.x() = nan;
  CHECK(message(b).starts_with("where: a.center.x must be finite"));
  b = good;
  b.center.y() = inf;
  CHECK(message(b).starts_with("where: a.center.y must be finite"));
  b = good;
  b.center.z() = nan;
  CHECK(message(b).starts_with("where: a.center.z must be finite"));
  b = good;
  b.yaw = nan;
  CHECK(message(b).starts_with("where: a.yaw must be finite"));
  CHECK_FALSE(b.is_valid());
  CHECK_THROWS_AS(b.validate("where"), std::invalid_argument);
  CHECK(invalid_argument_message([&] { b.validate("where"); }).starts_with("where: yaw must be"));

  // A default-constructed box has zero dimensions and is rejected.
  CHECK_FALSE(Box3D<T>{}.is_valid());
}

TEST_CASE("Box3D and wrap_angle with autodiff scalars") {
  using J = badet::Jet<double, 7>;
  Eigen::Matrix<double, 7, 1> x;
  x << 1.0, 1.2, 15.0, 3.9, 1.6, 1.5, 2.8;
  Eigen::Matrix<J, 7, 1> xj;
  for (int i = 0; i < 7; ++i) xj[i] = J(x[i], i);
  const Box3D<J> b = Box3D<J>::from_vector(xj);
  CHECK_NOTHROW(b.validate("jet"));

  // d volume / d (l, w, h) = (w h, l h, l w).
  const J v = b.volume();
  CHECK(v.a == doctest::Approx(3.9 * 1.6 * 1.5));
  CHECK(v.v[3] == doctest::Approx(1.6 * 1.5));
  CHECK(v.v[4] == doctest::Approx(3.9 * 1.5));
  CHECK(v.v[5] == doctest::Approx(3.9 * 1.6));
  CHECK(v.v[6] == doctest::Approx(0.0));

  // Corner Jacobian against central differences.
  const auto corners_of = [](const Eigen::Matrix<double, 7, 1>& p) {
    const Eigen::Matrix<double, 3, 8> c = Box3D<double>::from_vector(p).corners();
    return Eigen::Matrix<double, 24, 1>(Eigen::Map<const Eigen::Matrix<double, 24, 1>>(c.data()));
  };
  const Eigen::Matrix<double, 24, 7> numeric = badet::test::numeric_jacobian<24, 7>(corners_of, x);
  const auto cj = b.corners();
  for (int k = 0; k < 8; ++k) {
    for (int r = 0; r < 3; ++r) {
      CHECK(cj(r, k).a == doctest::Approx(Box3D<double>::from_vector(x).corners()(r, k)));
      CHECK((cj(r, k).v.transpose() - numeric.row(3 * k + r)).norm() < 1e-7);
    }
  }

  // Wrapping keeps the derivative.
  const J wrapped = badet::wrap_angle(J(7.0, 0));
  CHECK(wrapped.a == doctest::Approx(7.0 - 2 * std::numbers::pi));
  CHECK(wrapped.v[0] == 1.0);
  CHECK(badet::heading_difference(J(3.0, 0), J(-3.0, 1)).v[1] == -1.0);

  CHECK(b.contains(b.center));
  const Box3D<J> from_double = Box3D<double>::from_vector(x).cast<J>();
  CHECK(from_double.yaw.a == 2.8);
  const Box3D<J> k = Box3D<J>::from_kitti(J(1.5), J(1.6), J(3.9), J(1.0), J(1.7), J(10.0), J(0.3));
  CHECK(k.kitti_bottom_center().y().a == doctest::Approx(1.7));
  Box3D<J> bad = b;
  bad.h = J(-1.0);
  CHECK(invalid_argument_message([&] { bad.validate("jet"); }) ==
        "jet: h must be positive, got -1");
}

TEST_CASE_TEMPLATE("wrap_angle and heading_difference take any finite angle", T, float, double) {
  // Fuzzing found the tracker's filter turning NaN on a yaw of -1.8e308: the floor formula left
  // such angles out of range, and the difference of two opposite huge headings overflowed.
  constexpr T pi = std::numbers::pi_v<T>;
  const T big = std::numeric_limits<T>::max();
  for (const T a : {big, -big, T(1e30), T(-3e20), T(1 << 21) + T(0.5), T(123456789)}) {
    CAPTURE(a);
    const T w = badet::wrap_angle(a);
    CHECK(w > -pi);
    CHECK(w <= pi);
    // Exact: the IEEE remainder by the rounded 2 pi.
    CHECK(std::abs(w - std::remainder(a, T(2) * pi)) <= T(2) * pi * std::numeric_limits<T>::epsilon());
    const T d = badet::heading_difference(a, -a);
    CHECK(std::isfinite(d));
    CHECK(std::abs(d) <= pi);
  }
}

TEST_CASE_TEMPLATE("a box's range: sizes and coordinates of safe magnitude", T, float, double) {
  const Box3D<T> good = sample_box<T>();
  Box3D<T> b = good;
  b.l = Box3D<T>::kMinSize;
  CHECK(b.is_valid());
  b.l = Box3D<T>::kMinSize / T(2);
  CHECK_FALSE(b.is_valid());
  CHECK(invalid_argument_message([&] { b.validate("where"); }).starts_with("where: l must be in ["));
  b = good;
  b.center.x() = -Box3D<T>::kMaxMagnitude;
  CHECK(b.is_valid());
  b.center.x() = Box3D<T>::kMaxMagnitude * T(2);
  CHECK_FALSE(b.is_valid());
  CHECK(invalid_argument_message([&] { b.validate("where"); }).starts_with("where: center.x must be in ["));
  b = good;
  b.h = std::numeric_limits<T>::denorm_min();
  CHECK(invalid_argument_message([&] { b.validate("where"); }).starts_with("where: h must be a normal number"));
}
