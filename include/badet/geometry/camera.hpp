// Pinhole camera (paper Eq. 1, the projection Pi(T, P, K)) and KITTI calibration parsing.
#pragma once

#include <array>
#include <cmath>
#include <optional>
#include <sstream>
#include <string>
#include <string_view>

#include <Eigen/Core>

#include "badet/common/error.hpp"
#include "badet/common/scalar.hpp"
#include "badet/geometry/se3.hpp"

namespace badet {

/// Pinhole intrinsics K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]; pixel (u, v) with u right, v down.
template <class Scalar>
struct PinholeCamera {
  using Vector2 = Eigen::Matrix<Scalar, 2, 1>;
  using Vector3 = Eigen::Matrix<Scalar, 3, 1>;
  using Matrix3 = Eigen::Matrix<Scalar, 3, 3>;
  using Matrix23 = Eigen::Matrix<Scalar, 2, 3>;
  using Matrix26 = Eigen::Matrix<Scalar, 2, 6>;

  Scalar fx{1}, fy{1}, cx{0}, cy{0};

  PinholeCamera() = default;
  /// Throws std::invalid_argument unless fx, fy are finite and positive and cx, cy finite.
  PinholeCamera(const Scalar& fx_, const Scalar& fy_, const Scalar& cx_, const Scalar& cy_)
      : fx(fx_), fy(fy_), cx(cx_), cy(cy_) {
    validate("PinholeCamera");
  }

  void validate(std::string_view where) const {
    detail::require_positive(fx, where, "fx");
    detail::require_positive(fy, where, "fy");
    detail::require_finite(cx, where, "cx");
    detail::require_finite(cy, where, "cy");
  }

  Matrix3 K() const {
    Matrix3 K;
    K << fx, Scalar(0), cx, Scalar(0), fy, cy, Scalar(0), Scalar(0), Scalar(1);
    return K;
  }

  /// Projects a camera-frame point: (fx x/z + cx, fy y/z + cy). Returns nullopt (the cheirality
  /// flag) when the point is at or behind the camera, z <= min_depth, or not finite; the
  /// Jacobian is then left untouched. J_px_p = [[fx/z, 0, -fx x/z^2], [0, fy/z, -fy y/z^2]].
  std::optional<Vector2> project(const Vector3& p_cam, Matrix23* J_px_p = nullptr,
                                 const Scalar& min_depth = Scalar(0)) const {
    if (!(scalar_value(p_cam.z()) > scalar_value(min_depth)) || !is_finite(p_cam.x()) ||
        !is_finite(p_cam.y()) || !is_finite(p_cam.z())) {
      return std::nullopt;
    }
    const Scalar inv_z = Scalar(1) / p_cam.z();
    const Scalar xn = p_cam.x() * inv_z;
    const Scalar yn = p_cam.y() * inv_z;
    if (J_px_p != nullptr) {
      *J_px_p << fx * inv_z, Scalar(0), -fx * xn * inv_z, Scalar(0), fy * inv_z, -fy * yn * inv_z;
    }
    return Vector2(fx * xn + cx, fy * yn + cy);
  }

  /// Projects an object-frame point through T_cam_obj: project(T_cam_obj * p_obj).
  /// J_px_T uses the right perturbation of T_cam_obj (see se3.hpp).
  std::optional<Vector2> project(const SE3<Scalar>& T_cam_obj, const Vector3& p_obj, Matrix26* J_px_T = nullptr,
                                 Matrix23* J_px_p = nullptr, const Scalar& min_depth = Scalar(0)) const {
    Eigen::Matrix<Scalar, 3, 6> J_pc_T;
    Matrix3 J_pc_p;
    const bool want = J_px_T != nullptr || J_px_p != nullptr;
    const Vector3 p_cam = T_cam_obj.act(p_obj, want ? &J_pc_T : nullptr, want ? &J_pc_p : nullptr);
    Matrix23 J_px_pc;
    auto px = project(p_cam, want ? &J_px_pc : nullptr, min_depth);
    if (px && J_px_T != nullptr) *J_px_T = J_px_pc * J_pc_T;
    if (px && J_px_p != nullptr) *J_px_p = J_px_pc * J_pc_p;
    return px;
  }

  /// The direction of the ray through pixel `px`, scaled to unit depth: ((u - cx) / fx,
  /// (v - cy) / fy, 1), the point at depth 1. Pixel coordinates are continuous (docs/conventions.md).
  Vector3 ray(const Vector2& px) const { return Vector3((px.x() - cx) / fx, (px.y() - cy) / fy, Scalar(1)); }

  /// The camera-frame point at pixel `px` and depth `depth` (z): ray(px) * depth. Returns nullopt
  /// unless the depth is finite and positive and the pixel finite.
  std::optional<Vector3> unproject(const Vector2& px, const Scalar& depth) const {
    if (!(scalar_value(depth) > 0) || !is_finite(depth) || !is_finite(px.x()) || !is_finite(px.y())) {
      return std::nullopt;
    }
    const Vector3 d = ray(px);
    return Vector3(d.x() * depth, d.y() * depth, depth);
  }

  template <class NewScalar>
  PinholeCamera<NewScalar> cast() const {
    PinholeCamera<NewScalar> c;
    c.fx = NewScalar(fx);
    c.fy = NewScalar(fy);
    c.cx = NewScalar(cx);
    c.cy = NewScalar(cy);
    return c;
  }
};

using PinholeCamerad = PinholeCamera<double>;

/// A KITTI projection matrix P = K [I | b] split into intrinsics and the offset b = K^-1 P.col(3)
/// of this camera from the rectified reference frame: p_this = p_rect + b.
struct KittiProjection {
  PinholeCamera<double> camera;
  Eigen::Vector3d t_cam_rect{Eigen::Vector3d::Zero()};
  Eigen::Matrix<double, 3, 4> P{Eigen::Matrix<double, 3, 4>::Zero()};

  /// T_cam_rect: rectified reference coordinates to this camera's coordinates.
  SE3<double> T_cam_rect() const { return SE3<double>(SO3<double>(), t_cam_rect); }
};

/// Parses one KITTI calibration line such as "P2: fx 0 cx tx 0 fy cy ty 0 0 1 tz" (12 numbers,
/// row-major; the "P2:" label is optional). Throws std::invalid_argument on a malformed line or
/// a matrix that is not of the form K [I | b] with K upper triangular, zero skew and K(2,2) = 1.
inline KittiProjection parse_kitti_projection(std::string_view line) {
  constexpr std::string_view where = "parse_kitti_projection";
  std::string text(line);
  if (const auto colon = text.find(':'); colon != std::string::npos) text = text.substr(colon + 1);
  std::istringstream is(text);
  std::array<double, 12> v{};
  for (std::size_t i = 0; i < v.size(); ++i) {
    detail::require(static_cast<bool>(is >> v[i]), where, "expected 12 numbers, got " + std::to_string(i));
    detail::require_finite(v[i], where, "entry " + std::to_string(i));
  }
  std::string rest;
  detail::require(!(is >> rest), where, "more than 12 numbers");
  KittiProjection kp;
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 4; ++c) kp.P(r, c) = v[static_cast<std::size_t>(4 * r + c)];
  }
  const auto& P = kp.P;
  const bool pinhole = P(0, 1) == 0 && P(1, 0) == 0 && P(2, 0) == 0 && P(2, 1) == 0 && P(2, 2) == 1;
  detail::require(pinhole, where, "not a zero-skew pinhole matrix K [I | b] with K(2,2) = 1");
  kp.camera = PinholeCamera<double>(P(0, 0), P(1, 1), P(0, 2), P(1, 2));
  kp.t_cam_rect = kp.camera.K().inverse() * P.col(3);
  detail::require(kp.t_cam_rect.allFinite(), where, "the offset K^-1 P(:, 3) overflows (focal length too small)");
  return kp;
}

}  // namespace badet
