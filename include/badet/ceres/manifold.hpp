// Ceres manifolds for badet's Lie groups (target badet::ceres; needs Ceres 2.1 or later). They
// use the same right perturbation as the core, x (+) d = x * Exp(d), so a Ceres solve and a
// badet solve move the parameters the same way.
//
// Storage: SO3 as Eigen quaternion coefficients [qx, qy, qz, qw]; SE3 as [qx, qy, qz, qw, tx, ty, tz].
#pragma once

#include <ceres/manifold.h>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "badet/geometry/se3.hpp"
#include "badet/geometry/so3.hpp"

namespace badet::ceres_backend {

namespace detail {

inline SO3<double> so3_from(const double* x) { return SO3<double>(Eigen::Quaterniond(x[3], x[0], x[1], x[2])); }

inline void store(const SO3<double>& R, double* x) {
  Eigen::Map<Eigen::Vector4d>{x} = R.unit_quaternion().coeffs();
}

// d(q * [d/2; 1]) / dd at d = 0, rows in [qx, qy, qz, qw] order: 0.5 [[w I + [v]x], [-v^T]].
inline Eigen::Matrix<double, 4, 3> quaternion_plus_jacobian(const double* x) {
  const Eigen::Vector3d v(x[0], x[1], x[2]);
  Eigen::Matrix<double, 4, 3> J;
  J.topRows<3>() = 0.5 * (x[3] * Eigen::Matrix3d::Identity() + SO3<double>::hat(v));
  J.bottomRows<1>() = -0.5 * v.transpose();
  return J;
}

}  // namespace detail

/// SO(3) on a unit quaternion [qx, qy, qz, qw]: Plus(x, d) = x * Exp(d), Minus(y, x) = Log(x^-1 y).
class SO3Manifold final : public ceres::Manifold {
 public:
  int AmbientSize() const override { return 4; }
  int TangentSize() const override { return 3; }

  bool Plus(const double* x, const double* delta, double* x_plus_delta) const override {
    detail::store(detail::so3_from(x) * SO3<double>::exp(Eigen::Map<const Eigen::Vector3d>(delta)), x_plus_delta);
    return true;
  }
  bool PlusJacobian(const double* x, double* jacobian) const override {
    Eigen::Map<Eigen::Matrix<double, 4, 3, Eigen::RowMajor>>{jacobian} = detail::quaternion_plus_jacobian(x);
    return true;
  }
  bool Minus(const double* y, const double* x, double* y_minus_x) const override {
    Eigen::Map<Eigen::Vector3d>{y_minus_x} = (detail::so3_from(x).inverse() * detail::so3_from(y)).log();
    return true;
  }
  /// The left inverse of PlusJacobian: 4 PlusJacobian^T (its columns are orthogonal, norm 1/2).
  bool MinusJacobian(const double* x, double* jacobian) const override {
    Eigen::Map<Eigen::Matrix<double, 3, 4, Eigen::RowMajor>>{jacobian} =
        4.0 * detail::quaternion_plus_jacobian(x).transpose();
    return true;
  }
};

/// SE(3) on [qx, qy, qz, qw, tx, ty, tz] with tangent [rho; theta]:
/// Plus(x, d) = x * Exp(d), Minus(y, x) = Log(x^-1 y).
class SE3Manifold final : public ceres::Manifold {
 public:
  int AmbientSize() const override { return 7; }
  int TangentSize() const override { return 6; }

  bool Plus(const double* x, const double* delta, double* x_plus_delta) const override {
    store(load(x) * SE3<double>::exp(Eigen::Map<const Eigen::Matrix<double, 6, 1>>(delta)), x_plus_delta);
    return true;
  }
  /// At d = 0: dq/dtheta = quaternion Plus Jacobian, dt/drho = R, the other blocks zero.
  bool PlusJacobian(const double* x, double* jacobian) const override {
    Eigen::Map<Eigen::Matrix<double, 7, 6, Eigen::RowMajor>> J(jacobian);
    J.setZero();
    J.block<4, 3>(0, 3) = detail::quaternion_plus_jacobian(x);
    J.block<3, 3>(4, 0) = detail::so3_from(x).matrix();
    return true;
  }
  bool Minus(const double* y, const double* x, double* y_minus_x) const override {
    Eigen::Map<Eigen::Matrix<double, 6, 1>>{y_minus_x} = (load(x).inverse() * load(y)).log();
    return true;
  }
  bool MinusJacobian(const double* x, double* jacobian) const override {
    Eigen::Map<Eigen::Matrix<double, 6, 7, Eigen::RowMajor>> J(jacobian);
    J.setZero();
    J.block<3, 4>(3, 0) = 4.0 * detail::quaternion_plus_jacobian(x).transpose();
    J.block<3, 3>(0, 4) = detail::so3_from(x).matrix().transpose();
    return true;
  }

  /// Reads an SE3 from the 7-number storage.
  static SE3<double> load(const double* x) {
    return SE3<double>(detail::so3_from(x), Eigen::Map<const Eigen::Vector3d>(x + 4));
  }
  /// Writes an SE3 into the 7-number storage.
  static void store(const SE3<double>& T, double* x) {
    detail::store(T.so3(), x);
    Eigen::Map<Eigen::Vector3d>(x + 4) = T.translation();
  }
};

}  // namespace badet::ceres_backend
