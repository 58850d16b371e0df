// A fixed-size linear Kalman filter: state x (NX), covariance P, measurements z (NZ).
//
//   predict:  x <- F x,  P <- F P F^T + Q
//   update:   y = z - H x (innovation),  S = H P H^T + R,  K = P H^T S^-1,
//             x <- x + K y,  P <- (I - K H) P (I - K H)^T + K R K^T   (Joseph form)
//
// update_head is the same update for H = [I 0] (the first NZ state components are measured), with
// H's products taken as blocks. Everything is a fixed-size Eigen matrix: no call allocates. S is factored by Cholesky (LDLT for
// robustness); update and mahalanobis_sq return false / nullopt when S is not positive definite.
#pragma once

#include <optional>

#include <Eigen/Cholesky>
#include <Eigen/Core>

namespace badet::tracking {

template <class Scalar, int NX, int NZ>
class KalmanFilter {
  static_assert(NX > 0 && NZ > 0 && NZ <= NX, "KalmanFilter: need 0 < NZ <= NX");

 public:
  using StateVector = Eigen::Matrix<Scalar, NX, 1>;
  using StateMatrix = Eigen::Matrix<Scalar, NX, NX>;
  using MeasVector = Eigen::Matrix<Scalar, NZ, 1>;
  using MeasMatrix = Eigen::Matrix<Scalar, NZ, NZ>;
  using ObsMatrix = Eigen::Matrix<Scalar, NZ, NX>;
  using GainMatrix = Eigen::Matrix<Scalar, NX, NZ>;

  KalmanFilter() = default;
  KalmanFilter(const StateVector& x0, const StateMatrix& P0) : x_(x0), P_(P0) {}

  const StateVector& state() const { return x_; }
  const StateMatrix& covariance() const { return P_; }
  /// Mutable access, e.g. to wrap an angle component after a step.
  StateVector& state() { return x_; }
  StateMatrix& covariance() { return P_; }

  /// x <- F x, P <- F P F^T + Q.
  void predict(const StateMatrix& F, const StateMatrix& Q) {
    x_ = F * x_;
    P_ = F * P_ * F.transpose() + Q;
  }

  /// The innovation y = z - H x.
  MeasVector innovation(const MeasVector& z, const ObsMatrix& H) const { return z - H * x_; }

  /// The innovation covariance S = H P H^T + R.
  MeasMatrix innovation_covariance(const ObsMatrix& H, const MeasMatrix& R) const {
    return H * P_ * H.transpose() + R;
  }

  /// Squared Mahalanobis distance y^T S^-1 y of a measurement, for gating; nullopt when S is
  /// not positive definite.
  std::optional<Scalar> mahalanobis_sq(const MeasVector& z, const ObsMatrix& H, const MeasMatrix& R) const {
    return mahalanobis_sq_of_innovation(innovation(z, H), H, R);
  }

  /// As mahalanobis_sq, for an innovation the caller has already formed (e.g. with a wrapped
  /// angle component).
  std::optional<Scalar> mahalanobis_sq_of_innovation(const MeasVector& y, const ObsMatrix& H,
                                                     const MeasMatrix& R) const {
    const Eigen::LDLT<MeasMatrix> ldlt(innovation_covariance(H, R));
    if (!positive_definite(ldlt)) return std::nullopt;
    return y.dot(ldlt.solve(y));
  }

  /// The Joseph-form update with measurement z; false (and no change) when S is not positive
  /// definite.
  bool update(const MeasVector& z, const ObsMatrix& H, const MeasMatrix& R) {
    return update_with_innovation(innovation(z, H), H, R);
  }

  /// The Joseph-form update with an innovation y the caller has already formed.
  bool update_with_innovation(const MeasVector& y, const ObsMatrix& H, const MeasMatrix& R) {
    const Eigen::Matrix<Scalar, NX, NZ> PHt = P_ * H.transpose();
    const Eigen::LDLT<MeasMatrix> ldlt(H * PHt + R);
    if (!positive_definite(ldlt)) return false;
    // K = P H^T S^-1, i.e. K^T = S^-1 (H P) since S and P are symmetric.
    const GainMatrix K = ldlt.solve(PHt.transpose()).transpose();
    x_ += K * y;
    const StateMatrix I_KH = StateMatrix::Identity() - K * H;
    P_ = I_KH * P_ * I_KH.transpose() + K * R * K.transpose();
    return true;
  }

  /// The Joseph-form update for H = [I 0] with innovation y = z - x.head<NZ>() (formed by the
  /// caller, e.g. with a wrapped angle); false (and no change) when S is not positive definite.
  bool update_head(const MeasVector& y, const MeasMatrix& R) {
    const Eigen::Matrix<Scalar, NX, NZ> PHt = P_.template leftCols<NZ>();
    const Eigen::LDLT<MeasMatrix> ldlt(MeasMatrix(P_.template topLeftCorner<NZ, NZ>()) + R);
    if (!positive_definite(ldlt)) return false;
    const GainMatrix K = ldlt.solve(PHt.transpose()).transpose();
    x_ += K * y;
    // (I - K H) P (I - K H)^T with H = [I 0]: A = P - K (H P), then A - (A H^T) K^T, as
    // coefficient-wise fixed-size products (Eigen's blocked product kernel costs more at this size).
    const StateMatrix A = P_ - K.lazyProduct(P_.template topRows<NZ>());
    const GainMatrix KR = K.lazyProduct(R);
    P_ = A - A.template leftCols<NZ>().lazyProduct(K.transpose()) + KR.lazyProduct(K.transpose());
    return true;
  }

 private:
  static bool positive_definite(const Eigen::LDLT<MeasMatrix>& ldlt) {
    if (ldlt.info() != Eigen::Success || !ldlt.isPositive()) return false;
    const auto d = ldlt.vectorD();
    for (int i = 0; i < NZ; ++i) {
      if (!(d[i] > Scalar(0))) return false;
    }
    return true;
  }

  StateVector x_ = StateVector::Zero();
  StateMatrix P_ = StateMatrix::Identity();
};

}  // namespace badet::tracking
