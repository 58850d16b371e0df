// SE(3): rigid transforms T = (R, t), p' = R p + t, with exp/log, composition, inverse and the
// action on points, each with optional Jacobians.
//
// Tangent vectors are xi = [rho; theta] (translation part first, as Sophus and manif order them),
// Exp(xi) = (Exp(theta), Jl(theta) rho). Jacobians with respect to a transform use the right
// perturbation T (+) d = T * Exp(d), d in R^6 (docs/conventions.md). Names are frame-explicit:
// `T_cam_obj` maps object coordinates to camera coordinates.
#pragma once

#include <cmath>

#include <Eigen/Core>

#include "badet/common/scalar.hpp"
#include "badet/geometry/so3.hpp"

namespace badet {

template <class Scalar>
class SE3 {
 public:
  using Vector3 = Eigen::Matrix<Scalar, 3, 1>;
  using Vector6 = Eigen::Matrix<Scalar, 6, 1>;
  using Matrix3 = Eigen::Matrix<Scalar, 3, 3>;
  using Matrix4 = Eigen::Matrix<Scalar, 4, 4>;
  using Matrix6 = Eigen::Matrix<Scalar, 6, 6>;
  using Matrix36 = Eigen::Matrix<Scalar, 3, 6>;
  static constexpr int DoF = 6;

  SE3() : t_(Vector3::Zero()) {}
  SE3(const SO3<Scalar>& R, const Vector3& t) : R_(R), t_(t) {}

  static SE3 identity() { return SE3(); }

  /// From a 4x4 homogeneous matrix; the rotation block is orthonormalised (callers that take
  /// user input check orthonormality first).
  static SE3 from_matrix(const Matrix4& T) {
    return SE3(SO3<Scalar>::from_matrix(T.template topLeftCorner<3, 3>()), T.template topRightCorner<3, 1>());
  }

  /// Exp: R^6 -> SE(3). J_T_xi is the right Jacobian Jr(xi): Exp(xi + d) = Exp(xi) Exp(Jr d).
  static SE3 exp(const Vector6& xi, Matrix6* J_T_xi = nullptr) {
    const Vector3 rho = xi.template head<3>();
    const Vector3 theta = xi.template tail<3>();
    if (J_T_xi != nullptr) *J_T_xi = right_jacobian(xi);
    return SE3(SO3<Scalar>::exp(theta), SO3<Scalar>::left_jacobian_times(theta, rho));
  }

  /// Log: SE(3) -> R^6, rotation angle in [0, pi]. J_xi_T = Jr(xi)^-1.
  Vector6 log(Matrix6* J_xi_T = nullptr) const {
    const Vector3 theta = R_.log();
    Vector6 xi;
    xi << SO3<Scalar>::left_jacobian_inverse_times(theta, t_), theta;
    if (J_xi_T != nullptr) *J_xi_T = right_jacobian_inverse(xi);
    return xi;
  }

  /// Inverse (R^T, -R^T t). J_inv_T = -Ad_T.
  SE3 inverse(Matrix6* J_inv_T = nullptr) const {
    if (J_inv_T != nullptr) *J_inv_T = -adjoint();
    const SO3<Scalar> R_inv = R_.inverse();
    return SE3(R_inv, -(R_inv * t_));
  }

  /// Composition this * other. J_out_this = Ad_{other^-1}, J_out_other = I.
  SE3 compose(const SE3& other, Matrix6* J_out_this = nullptr, Matrix6* J_out_other = nullptr) const {
    if (J_out_this != nullptr) *J_out_this = other.inverse().adjoint();
    if (J_out_other != nullptr) J_out_other->setIdentity();
    return SE3(R_ * other.R_, R_ * other.t_ + t_);
  }

  /// Transforms a point: R p + t. J_out_T = [R, -R [p]x], J_out_p = R.
  Vector3 act(const Vector3& p, Matrix36* J_out_T = nullptr, Matrix3* J_out_p = nullptr) const {
    const Matrix3 R = R_.matrix();
    if (J_out_T != nullptr) {
      J_out_T->template leftCols<3>() = R;
      J_out_T->template rightCols<3>() = -R * SO3<Scalar>::hat(p);
    }
    if (J_out_p != nullptr) *J_out_p = R;
    return R * p + t_;
  }

  SE3 operator*(const SE3& other) const { return compose(other); }
  Vector3 operator*(const Vector3& p) const { return R_ * p + t_; }

  /// Adjoint for [rho; theta]: Ad_T = [[R, [t]x R], [0, R]], so T Exp(d) = Exp(Ad_T d) T.
  Matrix6 adjoint() const {
    const Matrix3 R = R_.matrix();
    Matrix6 Ad;
    Ad << R, SO3<Scalar>::hat(t_) * R, Matrix3::Zero(), R;
    return Ad;
  }

  Matrix4 matrix() const {
    Matrix4 T = Matrix4::Identity();
    T.template topLeftCorner<3, 3>() = R_.matrix();
    T.template topRightCorner<3, 1>() = t_;
    return T;
  }
  const SO3<Scalar>& so3() const { return R_; }
  const Vector3& translation() const { return t_; }
  Vector3& translation() { return t_; }
  Matrix3 rotation_matrix() const { return R_.matrix(); }

  template <class NewScalar>
  SE3<NewScalar> cast() const {
    return SE3<NewScalar>(R_.template cast<NewScalar>(), t_.template cast<NewScalar>());
  }

  /// Right Jacobian of Exp at xi = [rho; theta]: [[Jr(theta), Q(-rho, -theta)], [0, Jr(theta)]].
  static Matrix6 right_jacobian(const Vector6& xi) {
    const Vector3 theta = xi.template tail<3>();
    const Matrix3 Jr = SO3<Scalar>::right_jacobian(theta);
    Matrix6 J;
    J << Jr, q_block(-xi.template head<3>(), -theta), Matrix3::Zero(), Jr;
    return J;
  }

  /// Inverse of the right Jacobian: [[Jr^-1, -Jr^-1 Q Jr^-1], [0, Jr^-1]].
  static Matrix6 right_jacobian_inverse(const Vector6& xi) {
    const Vector3 theta = xi.template tail<3>();
    const Matrix3 Jr_inv = SO3<Scalar>::right_jacobian_inverse(theta);
    Matrix6 J;
    J << Jr_inv, -Jr_inv * q_block(-xi.template head<3>(), -theta) * Jr_inv, Matrix3::Zero(), Jr_inv;
    return J;
  }

  /// The coupling block Q(rho, theta) of the left Jacobian of SE(3) (Barfoot, State Estimation for
  /// Robotics, eq. 7.86), with a = |theta|:
  /// Q = 1/2 P + c1 (W P + P W + W P W) + c2 (W W P + P W W - 3 W P W) + c3 (W P W W + W W P W),
  /// P = [rho]x, W = [theta]x, c1 = (a - sin a)/a^3, c2 = (a^2 + 2 cos a - 2)/(2 a^4),
  /// c3 = (2 a - 3 sin a + a cos a)/(2 a^5).
  static Matrix3 q_block(const Vector3& rho, const Vector3& theta) {
    using std::cos;
    using std::sin;
    using std::sqrt;
    const Matrix3 P = SO3<Scalar>::hat(rho);
    const Matrix3 W = SO3<Scalar>::hat(theta);
    const Scalar a2 = theta.squaredNorm();
    Scalar c1, c2, c3;
    if (scalar_value(a2) < q_series_threshold()) {
      c1 = Scalar(1) / Scalar(6) - a2 / Scalar(120) + a2 * a2 / Scalar(5040) - a2 * a2 * a2 / Scalar(362880);
      c2 = Scalar(1) / Scalar(24) - a2 / Scalar(720) + a2 * a2 / Scalar(40320) - a2 * a2 * a2 / Scalar(3628800);
      c3 = Scalar(1) / Scalar(120) - a2 / Scalar(2520) + a2 * a2 / Scalar(120960) - a2 * a2 * a2 / Scalar(9979200);
    } else {
      const Scalar a = sqrt(a2);
      const Scalar s = sin(a);
      const Scalar c = cos(a);
      c1 = (a - s) / (a2 * a);
      c2 = (a2 + Scalar(2) * c - Scalar(2)) / (Scalar(2) * a2 * a2);
      c3 = (Scalar(2) * a - Scalar(3) * s + a * c) / (Scalar(2) * a2 * a2 * a);
    }
    const Matrix3 WP = W * P;
    const Matrix3 PW = P * W;
    const Matrix3 WPW = WP * W;
    return Scalar(0.5) * P + c1 * (WP + PW + WPW) + c2 * (W * WP + PW * W - Scalar(3) * WPW) +
           c3 * (WPW * W + W * WPW);
  }

 private:
  // The closed forms of c2 and c3 cancel to a^4 / 12 and a^5 / 60, losing eps / a^4 relative;
  // their four-term series are off by about a^8 / 12!. The two errors, weighted by the powers of
  // a that multiply them in Q, balance at a^10 = 12! eps: a^2 < (4.8e8 eps)^(1/5), capped at 1
  // (0.04 for double, 1 for float).
  static auto q_series_threshold() {
    using std::pow;
    using Real = typename ScalarTraits<Scalar>::Real;
    const Real balanced = static_cast<Real>(pow(4.79001600e8 * static_cast<double>(real_epsilon<Scalar>()), 0.2));
    return balanced < Real(1) ? balanced : Real(1);
  }

  SO3<Scalar> R_;
  Vector3 t_;
};

using SE3d = SE3<double>;
using SE3f = SE3<float>;

}  // namespace badet
