// SO(3): 3D rotations as unit quaternions, with exp/log, composition, inverse and the action on
// points, each with optional Jacobians.
//
// Perturbation convention (docs/conventions.md): Jacobians with respect to a group element R are
// taken on the right, R (+) d = R * Exp(d), d in R^3 (as manif and Ceres's manifolds do), so that
// J_out_R = d out(R * Exp(d)) / d d at d = 0. Jacobians with respect to vectors are ordinary ones.
#pragma once

#include <cmath>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "badet/common/scalar.hpp"

namespace badet {

template <class Scalar>
class SO3 {
 public:
  using Vector3 = Eigen::Matrix<Scalar, 3, 1>;
  using Matrix3 = Eigen::Matrix<Scalar, 3, 3>;
  using Quaternion = Eigen::Quaternion<Scalar>;
  static constexpr int DoF = 3;

  /// The identity rotation.
  SO3() : q_(Scalar(1), Scalar(0), Scalar(0), Scalar(0)) {}
  /// From a unit quaternion; it is normalised here, so a slightly drifted one is accepted.
  explicit SO3(const Quaternion& q) : q_(q) { q_.normalize(); }

  static SO3 identity() { return SO3(); }

  /// Rotation by `yaw` about the y axis: R_y(yaw) = [[c, 0, s], [0, 1, 0], [-s, 0, c]].
  static SO3 rot_y(const Scalar& yaw) {
    using std::cos;
    using std::sin;
    const Scalar half = yaw * Scalar(0.5);
    return from_unit_quaternion(Quaternion(cos(half), Scalar(0), sin(half), Scalar(0)));
  }

  /// From a rotation matrix (orthonormalised through the quaternion).
  static SO3 from_matrix(const Matrix3& R) { return SO3(Quaternion(R)); }

  /// Exp: R^3 -> SO(3), omega = angle * axis. J_R_omega is the right Jacobian Jr(omega):
  /// Exp(omega + d) = Exp(omega) * Exp(Jr(omega) d) to first order.
  static SO3 exp(const Vector3& omega, Matrix3* J_R_omega = nullptr) {
    using std::cos;
    using std::sin;
    using std::sqrt;
    const Scalar theta_sq = omega.squaredNorm();
    Scalar w, s;  // q = (w, s * omega)
    if (scalar_value(theta_sq) < small_angle_sq_threshold<Scalar>()) {
      const Scalar t2 = theta_sq;
      w = Scalar(1) - t2 / Scalar(8) + t2 * t2 / Scalar(384) - t2 * t2 * t2 / Scalar(46080);
      s = Scalar(0.5) - t2 / Scalar(48) + t2 * t2 / Scalar(3840) - t2 * t2 * t2 / Scalar(645120);
    } else {
      const Scalar theta = sqrt(theta_sq);
      w = cos(theta * Scalar(0.5));
      s = sin(theta * Scalar(0.5)) / theta;
    }
    if (J_R_omega != nullptr) *J_R_omega = right_jacobian(omega);
    return from_unit_quaternion(Quaternion(w, s * omega.x(), s * omega.y(), s * omega.z()));
  }

  /// Log: SO(3) -> R^3 with angle in [0, pi]. J_omega_R = Jr(omega)^-1.
  Vector3 log(Matrix3* J_omega_R = nullptr) const {
    using std::atan2;
    using std::sqrt;
    // q and -q are the same rotation; take w >= 0 so that the angle is at most pi.
    const Scalar sign = q_.w() < Scalar(0) ? Scalar(-1) : Scalar(1);
    const Scalar w = sign * q_.w();
    const Vector3 v = sign * q_.vec();
    const Scalar n_sq = v.squaredNorm();
    Scalar factor;  // omega = factor * v
    if (scalar_value(n_sq) < small_angle_sq_threshold<Scalar>()) {
      // 2 atan(n / w) / n = (2 / w) (1 - x/3 + x^2/5 - x^3/7), x = n^2 / w^2.
      const Scalar x = n_sq / (w * w);
      factor = Scalar(2) / w * (Scalar(1) - x / Scalar(3) + x * x / Scalar(5) - x * x * x / Scalar(7));
    } else {
      const Scalar n = sqrt(n_sq);
      factor = Scalar(2) * atan2(n, w) / n;
    }
    const Vector3 omega = factor * v;
    if (J_omega_R != nullptr) *J_omega_R = right_jacobian_inverse(omega);
    return omega;
  }

  /// Inverse. J_inv_R = -R (right perturbation: (R Exp(d))^-1 = R^-1 Exp(-R d)).
  SO3 inverse(Matrix3* J_inv_R = nullptr) const {
    if (J_inv_R != nullptr) *J_inv_R = -matrix();
    return from_unit_quaternion(q_.conjugate());
  }

  /// Composition this * other. J_out_this = other^-1 as a matrix, J_out_other = I.
  SO3 compose(const SO3& other, Matrix3* J_out_this = nullptr, Matrix3* J_out_other = nullptr) const {
    if (J_out_this != nullptr) *J_out_this = other.matrix().transpose();
    if (J_out_other != nullptr) J_out_other->setIdentity();
    Quaternion q = q_ * other.q_;
    // Renormalise with one Newton step on |q| so long products do not drift.
    const Scalar n_sq = q.squaredNorm();
    q.coeffs() *= Scalar(0.5) * (Scalar(3) - n_sq);
    return from_unit_quaternion(q);
  }

  /// Rotates a point: R p. J_out_R = -R [p]x, J_out_p = R.
  Vector3 act(const Vector3& p, Eigen::Matrix<Scalar, 3, 3>* J_out_R = nullptr,
              Matrix3* J_out_p = nullptr) const {
    const Matrix3 R = matrix();
    if (J_out_R != nullptr) *J_out_R = -R * hat(p);
    if (J_out_p != nullptr) *J_out_p = R;
    return R * p;
  }

  SO3 operator*(const SO3& other) const { return compose(other); }
  Vector3 operator*(const Vector3& p) const { return q_ * p; }

  /// Adjoint: Ad_R = R, so that R Exp(d) = Exp(Ad_R d) R.
  Matrix3 adjoint() const { return matrix(); }

  Matrix3 matrix() const { return q_.toRotationMatrix(); }
  const Quaternion& unit_quaternion() const { return q_; }

  template <class NewScalar>
  SO3<NewScalar> cast() const {
    return SO3<NewScalar>(q_.template cast<NewScalar>());
  }

  /// [w]x, the skew-symmetric matrix with [w]x p = w x p.
  static Matrix3 hat(const Vector3& w) {
    Matrix3 W;
    W << Scalar(0), -w.z(), w.y(), w.z(), Scalar(0), -w.x(), -w.y(), w.x(), Scalar(0);
    return W;
  }
  static Vector3 vee(const Matrix3& W) { return Vector3(W(2, 1), W(0, 2), W(1, 0)); }

  /// Right Jacobian Jr(w) = I - (1 - cos t)/t^2 [w]x + (t - sin t)/t^3 [w]x^2, t = |w|.
  static Matrix3 right_jacobian(const Vector3& w) { return jacobian(w, Scalar(-1)); }
  /// Left Jacobian Jl(w) = Jr(-w) = I + (1 - cos t)/t^2 [w]x + (t - sin t)/t^3 [w]x^2.
  static Matrix3 left_jacobian(const Vector3& w) { return jacobian(w, Scalar(1)); }

  /// Jl(w) v by cross products, without forming the matrix: v + a (w x v) + b w x (w x v).
  static Vector3 left_jacobian_times(const Vector3& w, const Vector3& v) {
    Scalar a, b;
    jacobian_coefficients(w.squaredNorm(), a, b);
    const Vector3 wv = w.cross(v);
    return v + a * wv + b * w.cross(wv);
  }

  /// Jl(w)^-1 v by cross products: v - 1/2 (w x v) + c w x (w x v).
  static Vector3 left_jacobian_inverse_times(const Vector3& w, const Vector3& v) {
    const Scalar c = jacobian_inverse_coefficient(w.squaredNorm());
    const Vector3 wv = w.cross(v);
    return v - Scalar(0.5) * wv + c * w.cross(wv);
  }

  /// Jr(w)^-1 = I + 1/2 [w]x + (1/t^2 - cot(t/2) / (2 t)) [w]x^2; finite up to t = pi.
  static Matrix3 right_jacobian_inverse(const Vector3& w) { return jacobian_inverse(w, Scalar(-1)); }
  /// Jl(w)^-1 = Jr(-w)^-1.
  static Matrix3 left_jacobian_inverse(const Vector3& w) { return jacobian_inverse(w, Scalar(1)); }

 private:
  struct Unchecked {};
  SO3(const Quaternion& q, Unchecked) : q_(q) {}
  static SO3 from_unit_quaternion(const Quaternion& q) { return SO3(q, Unchecked{}); }

  // (1 - cos t)/t^2 and (t - sin t)/t^3 with their series below the small-angle threshold.
  static void jacobian_coefficients(const Scalar& t2, Scalar& a, Scalar& b) {
    using std::cos;
    using std::sin;
    using std::sqrt;
    if (scalar_value(t2) < small_angle_sq_threshold<Scalar>()) {
      a = Scalar(0.5) - t2 / Scalar(24) + t2 * t2 / Scalar(720) - t2 * t2 * t2 / Scalar(40320);
      b = Scalar(1) / Scalar(6) - t2 / Scalar(120) + t2 * t2 / Scalar(5040) - t2 * t2 * t2 / Scalar(362880);
    } else {
      const Scalar t = sqrt(t2);
      a = (Scalar(1) - cos(t)) / t2;
      b = (t - sin(t)) / (t2 * t);
    }
  }

  static Matrix3 jacobian(const Vector3& w, const Scalar& side) {
    Scalar a, b;
    jacobian_coefficients(w.squaredNorm(), a, b);
    const Matrix3 W = hat(w);
    return Matrix3::Identity() + side * a * W + b * W * W;
  }

  // 1/t^2 - cot(t/2) / (2 t), with its series below the small-angle threshold.
  static Scalar jacobian_inverse_coefficient(const Scalar& t2) {
    using std::cos;
    using std::sin;
    using std::sqrt;
    if (scalar_value(t2) < small_angle_sq_threshold<Scalar>()) {
      return Scalar(1) / Scalar(12) + t2 / Scalar(720) + t2 * t2 / Scalar(30240) + t2 * t2 * t2 / Scalar(1209600);
    }
    const Scalar t = sqrt(t2);
    const Scalar half = t * Scalar(0.5);
    return Scalar(1) / t2 - cos(half) / (Scalar(2) * t * sin(half));
  }

  static Matrix3 jacobian_inverse(const Vector3& w, const Scalar& side) {
    const Scalar c = jacobian_inverse_coefficient(w.squaredNorm());
    const Matrix3 W = hat(w);
    return Matrix3::Identity() - side * Scalar(0.5) * W + c * W * W;
  }

  Quaternion q_;
};

using SO3d = SO3<double>;
using SO3f = SO3<float>;

}  // namespace badet
