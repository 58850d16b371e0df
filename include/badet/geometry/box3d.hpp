// 2D image boxes and oriented 3D boxes in the KITTI camera frame (x right, y down, z forward).
//
// A Box3D is stored by its geometric centre, its dimensions l (along the object x axis), w (along
// the object z axis) and h (along the object y axis), and its yaw about the camera y axis. KITTI
// labels use the bottom centre instead; from_kitti and kitti_bottom_center convert.
#pragma once

#include <cmath>
#include <limits>
#include <numbers>
#include <sstream>
#include <string>
#include <string_view>

#include <Eigen/Core>

#include "badet/common/error.hpp"
#include "badet/common/scalar.hpp"

namespace badet {

/// Wraps an angle into (-pi, pi]. Angles already in range are returned unchanged; the result
/// has derivative 1 for autodiff scalars. Any finite angle is wrapped: beyond 2^20 rad, where
/// subtracting 2 pi floor((a + pi) / 2 pi) would lose more than 2^-32 rad (and for the largest
/// doubles leave the range altogether), by the IEEE remainder, which is exact.
template <class Scalar>
Scalar wrap_angle(Scalar a) {
  using std::floor;
  using Real = typename ScalarTraits<Scalar>::Real;
  constexpr Real pi = std::numbers::pi_v<Real>;
  constexpr Real two_pi = 2 * pi;
  const auto v = scalar_value(a);
  if (-pi < v && v <= pi) return a;
  Scalar r = a;
  if (std::abs(v) <= Real(1 << 20)) {
    r = a - Scalar(two_pi) * floor((a + Scalar(pi)) / Scalar(two_pi));
  } else {
    r = (a - Scalar(v)) + Scalar(std::remainder(v, two_pi));
  }
  if (scalar_value(r) <= -pi) {
    r = r + Scalar(two_pi);
  } else if (scalar_value(r) > pi) {
    r = r - Scalar(two_pi);
  }
  return r;
}

/// The signed difference a - b of two headings, wrapped into (-pi, pi]. Headings out of range are
/// wrapped first, so that the difference of two finite ones never overflows.
template <class Scalar>
Scalar heading_difference(Scalar a, Scalar b) {
  return wrap_angle(Scalar(wrap_angle(a) - wrap_angle(b)));
}

/// The heading turned by pi (the same box axis, the other direction), wrapped into (-pi, pi]: a
/// detector's front/back flip undone, or made.
template <class Scalar>
Scalar opposite_heading(Scalar a) {
  return wrap_angle(Scalar(a + std::numbers::pi_v<typename ScalarTraits<Scalar>::Real>));
}

/// An axis-aligned image box in continuous pixel coordinates, (x1, y1) top left and (x2, y2)
/// bottom right; a box of width x2 - x1 (no +1 convention).
template <class Scalar>
struct Box2D {
  Scalar x1{0}, y1{0}, x2{0}, y2{0};

  Scalar width() const { return x2 - x1; }
  Scalar height() const { return y2 - y1; }
  Scalar area() const { return width() * height(); }

  /// True when every coordinate is finite and x2 >= x1, y2 >= y1.
  bool is_valid() const {
    return is_finite(x1) && is_finite(y1) && is_finite(x2) && is_finite(y2) &&
           scalar_value(x2) >= scalar_value(x1) && scalar_value(y2) >= scalar_value(y1);
  }

  /// Throws std::invalid_argument("<where>: <prefix><field> ...") naming the first bad field.
  void validate(std::string_view where, std::string_view prefix = {}) const {
    if (is_valid()) return;
    const std::string p(prefix);
    detail::require_finite(x1, where, p + "x1");
    detail::require_finite(y1, where, p + "y1");
    detail::require_finite(x2, where, p + "x2");
    detail::require_finite(y2, where, p + "y2");
    detail::require(scalar_value(x2) >= scalar_value(x1), where, p + "x2 must be >= " + p + "x1");
    detail::require(scalar_value(y2) >= scalar_value(y1), where, p + "y2 must be >= " + p + "y1");
  }
};

/// An oriented 3D box in the camera frame.
///
/// Object frame: x forward along the length, y down, z along the width. A point q in the object
/// frame is rotation() * q + center in the camera frame, with rotation() = R_y(yaw).
template <class Scalar>
struct Box3D {
  using Vector3 = Eigen::Matrix<Scalar, 3, 1>;
  using Matrix3 = Eigen::Matrix<Scalar, 3, 3>;
  using Vector7 = Eigen::Matrix<Scalar, 7, 1>;
  using Corners = Eigen::Matrix<Scalar, 3, 8>;

  Vector3 center = Vector3::Zero();  ///< geometric centre, camera frame
  Scalar l{0};                       ///< length, along the object x axis
  Scalar w{0};                       ///< width, along the object z axis
  Scalar h{0};                       ///< height, along the object (and camera) y axis
  Scalar yaw{0};                     ///< rotation about the camera y axis (KITTI rotation_y)

  /// From a KITTI label: dimensions (h, w, l), bottom centre (x, y, z), rotation_y.
  static Box3D from_kitti(Scalar h, Scalar w, Scalar l, Scalar x, Scalar y, Scalar z, Scalar ry) {
    return Box3D{Vector3(x, y - h / Scalar(2), z), l, w, h, ry};
  }

  /// The KITTI bottom centre: the centre moved down (+y) by h / 2.
  Vector3 kitti_bottom_center() const {
    return Vector3(center.x(), center.y() + h / Scalar(2), center.z());
  }

  /// R_y(yaw) = [[c, 0, s], [0, 1, 0], [-s, 0, c]], object frame to camera frame.
  Matrix3 rotation() const {
    using std::cos;
    using std::sin;
    const Scalar c = cos(yaw);
    const Scalar s = sin(yaw);
    const Scalar zero(0);
    const Scalar one(1);
    Matrix3 R;
    R << c, zero, s, zero, one, zero, -s, zero, c;
    return R;
  }

  /// The 8 corners in the camera frame, one per column, in the KITTI devkit order: columns 0-3
  /// are the bottom face (object y = +h/2, y points down), columns 4-7 the top face (y = -h/2);
  /// within each face the object (x, z) offsets are (+l/2, +w/2), (+l/2, -w/2), (-l/2, -w/2),
  /// (-l/2, +w/2).
  Corners corners() const {
    const Scalar hl = l / Scalar(2);
    const Scalar hw = w / Scalar(2);
    const Scalar hh = h / Scalar(2);
    Corners local;
    local << hl, hl, -hl, -hl, hl, hl, -hl, -hl,  //
        hh, hh, hh, hh, -hh, -hh, -hh, -hh,       //
        hw, -hw, -hw, hw, hw, -hw, -hw, hw;
    Corners out = rotation() * local;
    out.colwise() += center;
    return out;
  }

  Scalar volume() const { return l * w * h; }

  using Real = typename ScalarTraits<Scalar>::Real;
  /// The range of the numbers of a valid box: |centre| <= kMaxMagnitude and kMinSize <= l, w, h <=
  /// kMaxMagnitude. Overlap measures form products of up to three lengths (volumes, the enclosing
  /// prism of two boxes: up to about (4 kMaxMagnitude)^3); within this range every such product is a
  /// finite normal number, so IoU and GIoU never meet an overflow, an underflow to zero or a NaN.
  /// For double, 2^336 (about 1.4e101) and 2^-339 (about 8.9e-103).
  static constexpr Real kMaxMagnitude = static_cast<Real>(
      detail::pow2(std::numeric_limits<Real>::max_exponent / 3 - 5));
  static constexpr Real kMinSize = static_cast<Real>(detail::pow2(std::numeric_limits<Real>::min_exponent / 3 + 1));

  /// True when the centre and yaw are finite, |centre| <= kMaxMagnitude and l, w, h are in
  /// [kMinSize, kMaxMagnitude].
  bool is_valid() const {
    return coordinate_in_range(center.x()) && coordinate_in_range(center.y()) && coordinate_in_range(center.z()) &&
           is_finite(yaw) && size_in_range(l) && size_in_range(w) && size_in_range(h);
  }

  /// Throws std::invalid_argument("<where>: <prefix><field> must be ...") naming the first bad
  /// field among center.x, center.y, center.z, yaw, l, w, h.
  void validate(std::string_view where, std::string_view prefix = {}) const {
    if (is_valid()) return;
    const std::string p(prefix);
    const auto require_range = [&](bool ok, const Scalar& v, Real lo, Real hi, const std::string& name) {
      if (ok) return;
      std::ostringstream os;
      os << name << " must be in [" << static_cast<double>(lo) << ", " << static_cast<double>(hi) << "], got "
         << static_cast<double>(scalar_value(v));
      detail::require(false, where, os.str());
    };
    detail::require_finite(center.x(), where, p + "center.x");
    detail::require_finite(center.y(), where, p + "center.y");
    detail::require_finite(center.z(), where, p + "center.z");
    detail::require_finite(yaw, where, p + "yaw");
    detail::require_positive(l, where, p + "l");
    detail::require_positive(w, where, p + "w");
    detail::require_positive(h, where, p + "h");
    require_range(coordinate_in_range(center.x()), center.x(), -kMaxMagnitude, kMaxMagnitude, p + "center.x");
    require_range(coordinate_in_range(center.y()), center.y(), -kMaxMagnitude, kMaxMagnitude, p + "center.y");
    require_range(coordinate_in_range(center.z()), center.z(), -kMaxMagnitude, kMaxMagnitude, p + "center.z");
    require_range(size_in_range(l), l, kMinSize, kMaxMagnitude, p + "l");
    require_range(size_in_range(w), w, kMinSize, kMaxMagnitude, p + "w");
    require_range(size_in_range(h), h, kMinSize, kMaxMagnitude, p + "h");
  }

  /// A finite coordinate with |v| <= kMaxMagnitude.
  static bool coordinate_in_range(const Scalar& v) {
    return is_finite(v) && std::abs(static_cast<Real>(scalar_value(v))) <= kMaxMagnitude;
  }

  /// A size in [kMinSize, kMaxMagnitude] (false for NaN).
  static bool size_in_range(const Scalar& v) {
    const Real r = static_cast<Real>(scalar_value(v));
    return r >= kMinSize && r <= kMaxMagnitude;
  }

  /// (x, y, z, l, w, h, yaw) with (x, y, z) the geometric centre.
  Vector7 to_vector() const {
    Vector7 v;
    v << center.x(), center.y(), center.z(), l, w, h, yaw;
    return v;
  }

  /// Inverse of to_vector.
  static Box3D from_vector(const Vector7& v) {
    return Box3D{Vector3(v[0], v[1], v[2]), v[3], v[4], v[5], v[6]};
  }

  template <class T>
  Box3D<T> cast() const {
    return Box3D<T>{center.template cast<T>(), static_cast<T>(l), static_cast<T>(w),
                    static_cast<T>(h), static_cast<T>(yaw)};
  }

  /// True when the camera-frame point lies inside the box or on its boundary.
  bool contains(const Vector3& p_cam) const {
    const Vector3 q = rotation().transpose() * (p_cam - center);
    const auto hl = scalar_value(l) / 2;
    const auto hh = scalar_value(h) / 2;
    const auto hw = scalar_value(w) / 2;
    const auto qx = scalar_value(q.x());
    const auto qy = scalar_value(q.y());
    const auto qz = scalar_value(q.z());
    return -hl <= qx && qx <= hl && -hh <= qy && qy <= hh && -hw <= qz && qz <= hw;
  }
};

}  // namespace badet
