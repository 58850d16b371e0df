// The yaw-only object pose of the flat-ground model BA-Det uses: T_cam_obj = (R_y(yaw), t),
// parameterised by (x, y, z, yaw), with conversions to and from SE3.
#pragma once

#include <cmath>

#include <Eigen/Core>

#include "badet/geometry/se3.hpp"
#include "badet/geometry/so3.hpp"

namespace badet {

template <class Scalar>
struct YawPose {
  using Vector3 = Eigen::Matrix<Scalar, 3, 1>;
  using Vector4 = Eigen::Matrix<Scalar, 4, 1>;
  using Matrix3 = Eigen::Matrix<Scalar, 3, 3>;
  static constexpr int DoF = 4;

  Vector3 t{Vector3::Zero()};  ///< object origin in the camera frame
  Scalar yaw{0};               ///< rotation about the camera y axis (KITTI rotation_y)

  YawPose() = default;
  YawPose(const Vector3& translation, const Scalar& yaw_angle) : t(translation), yaw(yaw_angle) {}

  /// From parameters (x, y, z, yaw).
  static YawPose from_vector(const Vector4& v) { return {v.template head<3>(), v[3]}; }
  Vector4 to_vector() const {
    Vector4 v;
    v << t, yaw;
    return v;
  }

  /// As an SE3. J_T_pose (6x4) is the Jacobian of the right SE3 perturbation with respect to
  /// (x, y, z, yaw): [[R^T, 0], [0, e_y]], since R_y(a + b) = R_y(a) R_y(b).
  SE3<Scalar> to_se3(Eigen::Matrix<Scalar, 6, 4>* J_T_pose = nullptr) const {
    const SO3<Scalar> R = SO3<Scalar>::rot_y(yaw);
    if (J_T_pose != nullptr) {
      J_T_pose->setZero();
      J_T_pose->template topLeftCorner<3, 3>() = R.matrix().transpose();
      (*J_T_pose)(4, 3) = Scalar(1);
    }
    return SE3<Scalar>(R, t);
  }

  /// The closest yaw-only pose to T (in the Frobenius norm of the rotation):
  /// yaw = atan2(R02 - R20, R00 + R22). `tilt`, when given, receives the angle of the rotation
  /// left over, R_y(yaw)^T R, which is zero exactly when T is yaw-only.
  static YawPose from_se3(const SE3<Scalar>& T, Scalar* tilt = nullptr) {
    using std::atan2;
    const Matrix3 R = T.rotation_matrix();
    const Scalar yaw_angle = atan2(R(0, 2) - R(2, 0), R(0, 0) + R(2, 2));
    if (tilt != nullptr) {
      *tilt = (SO3<Scalar>::rot_y(yaw_angle).inverse() * T.so3()).log().norm();
    }
    return {T.translation(), yaw_angle};
  }

  /// Transforms a point: R_y(yaw) p + t. J_out_pose = [I, R_y(yaw) (e_y x p)], J_out_p = R_y(yaw).
  Vector3 act(const Vector3& p, Eigen::Matrix<Scalar, 3, 4>* J_out_pose = nullptr,
              Matrix3* J_out_p = nullptr) const {
    using std::cos;
    using std::sin;
    const Scalar c = cos(yaw);
    const Scalar s = sin(yaw);
    Matrix3 R;
    R << c, Scalar(0), s, Scalar(0), Scalar(1), Scalar(0), -s, Scalar(0), c;
    if (J_out_pose != nullptr) {
      J_out_pose->template leftCols<3>().setIdentity();
      const Vector3 ey_cross_p(p.z(), Scalar(0), -p.x());
      J_out_pose->col(3) = R * ey_cross_p;
    }
    if (J_out_p != nullptr) *J_out_p = R;
    return R * p + t;
  }

  template <class NewScalar>
  YawPose<NewScalar> cast() const {
    return {t.template cast<NewScalar>(), static_cast<NewScalar>(yaw)};
  }
};

using YawPosed = YawPose<double>;

}  // namespace badet
