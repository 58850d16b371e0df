// Manifolds of parameter blocks: how a step in the tangent space moves a parameter block.
//
// A block is stored in its ambient form and stepped with the right perturbation of the core
// (docs/conventions.md), x (+) d = x * Exp(d):
//   euclidean(n)  ambient n, tangent n, x + d
//   so3           ambient 4 [qx, qy, qz, qw], tangent 3
//   se3           ambient 7 [qx, qy, qz, qw, tx, ty, tz], tangent 6 [rho; theta]
//   yaw_pose      ambient 4 [x, y, z, yaw], tangent 4, x + d with the yaw wrapped to (-pi, pi]
// The storage of so3 and se3 matches badet::ceres_backend::{SO3,SE3}Manifold, so the same
// parameter memory can be handed to Ceres. Dispatch is by a tag, not a virtual call.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "badet/geometry/box3d.hpp"
#include "badet/geometry/se3.hpp"
#include "badet/geometry/so3.hpp"

namespace badet::solver {

enum class ManifoldKind { euclidean, so3, se3, yaw_pose };

/// A parameter block's manifold. Euclidean blocks take their size from the block.
struct Manifold {
  ManifoldKind kind{ManifoldKind::euclidean};

  static Manifold euclidean() { return {ManifoldKind::euclidean}; }
  static Manifold so3() { return {ManifoldKind::so3}; }
  static Manifold se3() { return {ManifoldKind::se3}; }
  static Manifold yaw_pose() { return {ManifoldKind::yaw_pose}; }

  /// Ambient size for a block of `size` numbers (the block's own size; fixed for so3/se3).
  int ambient_size(int size) const {
    switch (kind) {
      case ManifoldKind::so3: return 4;
      case ManifoldKind::se3: return 7;
      case ManifoldKind::yaw_pose: return 4;
      case ManifoldKind::euclidean: break;
    }
    return size;
  }
  int tangent_size(int size) const {
    switch (kind) {
      case ManifoldKind::so3: return 3;
      case ManifoldKind::se3: return 6;
      case ManifoldKind::yaw_pose: return 4;
      case ManifoldKind::euclidean: break;
    }
    return size;
  }
  /// True when the plus Jacobian is the identity (no multiplication needed).
  bool is_identity_jacobian() const { return kind == ManifoldKind::euclidean || kind == ManifoldKind::yaw_pose; }

  /// x_plus = x (+) delta. Templated so that the step can be differentiated with Jets.
  template <class T>
  void plus(const T* x, const T* delta, T* x_plus, int size) const {
    switch (kind) {
      case ManifoldKind::euclidean:
        for (int i = 0; i < size; ++i) x_plus[i] = x[i] + delta[i];
        return;
      case ManifoldKind::yaw_pose:
        for (int i = 0; i < 3; ++i) x_plus[i] = x[i] + delta[i];
        x_plus[3] = wrap_angle(T(x[3] + delta[3]));
        return;
      case ManifoldKind::so3: {
        const SO3<T> R = so3_from(x) * SO3<T>::exp(Eigen::Map<const Eigen::Matrix<T, 3, 1>>(delta));
        Eigen::Map<Eigen::Matrix<T, 4, 1>>{x_plus} = R.unit_quaternion().coeffs();
        return;
      }
      case ManifoldKind::se3: {
        const SE3<T> X(so3_from(x), Eigen::Map<const Eigen::Matrix<T, 3, 1>>(x + 4));
        const SE3<T> Y = X * SE3<T>::exp(Eigen::Map<const Eigen::Matrix<T, 6, 1>>(delta));
        Eigen::Map<Eigen::Matrix<T, 4, 1>>{x_plus} = Y.so3().unit_quaternion().coeffs();
        Eigen::Map<Eigen::Matrix<T, 3, 1>>{x_plus + 4} = Y.translation();
        return;
      }
    }
  }

  /// y_minus_x = y (-) x, the tangent vector with x (+) (y (-) x) = y.
  void minus(const double* y, const double* x, double* y_minus_x, int size) const {
    switch (kind) {
      case ManifoldKind::euclidean:
        for (int i = 0; i < size; ++i) y_minus_x[i] = y[i] - x[i];
        return;
      case ManifoldKind::yaw_pose:
        for (int i = 0; i < 3; ++i) y_minus_x[i] = y[i] - x[i];
        y_minus_x[3] = heading_difference(y[3], x[3]);
        return;
      case ManifoldKind::so3:
        Eigen::Map<Eigen::Vector3d>{y_minus_x} = (so3_from(x).inverse() * so3_from(y)).log();
        return;
      case ManifoldKind::se3: {
        const SE3<double> X(so3_from(x), Eigen::Map<const Eigen::Vector3d>(x + 4));
        const SE3<double> Y(so3_from(y), Eigen::Map<const Eigen::Vector3d>(y + 4));
        Eigen::Map<Eigen::Matrix<double, 6, 1>>{y_minus_x} = (X.inverse() * Y).log();
        return;
      }
    }
  }

  /// d(x (+) delta)/d delta at delta = 0, row-major ambient x tangent, into `J`.
  void plus_jacobian(const double* x, double* J, int size) const {
    const int a = ambient_size(size);
    const int t = tangent_size(size);
    Eigen::Map<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>> M(J, a, t);
    M.setZero();
    switch (kind) {
      case ManifoldKind::euclidean:
      case ManifoldKind::yaw_pose:
        M.setIdentity();
        return;
      case ManifoldKind::so3:
        M.block<4, 3>(0, 0) = quaternion_plus_jacobian(x);
        return;
      case ManifoldKind::se3:
        M.block<4, 3>(0, 3) = quaternion_plus_jacobian(x);
        M.block<3, 3>(4, 0) = so3_from(x).matrix();
        return;
    }
  }

  template <class T>
  static SO3<T> so3_from(const T* x) {
    return SO3<T>(Eigen::Quaternion<T>(x[3], x[0], x[1], x[2]));
  }

  /// d(q * [d/2; 1]) / dd at d = 0 in [qx, qy, qz, qw] order: 0.5 [[w I + [v]x], [-v^T]].
  static Eigen::Matrix<double, 4, 3> quaternion_plus_jacobian(const double* x) {
    const Eigen::Vector3d v(x[0], x[1], x[2]);
    Eigen::Matrix<double, 4, 3> J;
    J.topRows<3>() = 0.5 * (x[3] * Eigen::Matrix3d::Identity() + SO3<double>::hat(v));
    J.bottomRows<1>() = -0.5 * v.transpose();
    return J;
  }
};

}  // namespace badet::solver
