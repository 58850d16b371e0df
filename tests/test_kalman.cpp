// KalmanFilter: hand-worked scalar steps, the Joseph form against the textbook formulas on
// random systems (float and double), failure on an indefinite innovation covariance, and no
// allocation (every global allocation in this executable is counted).
#include <random>

#include <doctest/doctest.h>

#include <Eigen/Dense>

#include "badet/tracking/kalman.hpp"
#include "alloc_counter.hpp"
#include "test_util.hpp"

TEST_CASE("one-dimensional filter: predict and update worked by hand") {
  using KF = badet::tracking::KalmanFilter<double, 1, 1>;
  KF kf(KF::StateVector(0.0), KF::StateMatrix(1.0));
  const KF::StateMatrix F(1.0), Q(1.0);
  const KF::ObsMatrix H(1.0);
  const KF::MeasMatrix R(2.0);
  kf.predict(F, Q);  // x = 0, P = 1 + 1 = 2
  CHECK(kf.covariance()(0, 0) == doctest::Approx(2.0));
  // z = 1: y = 1, S = 2 + 2 = 4, y^2 / S = 0.25.
  CHECK(*kf.mahalanobis_sq(KF::MeasVector(1.0), H, R) == doctest::Approx(0.25));
  REQUIRE(kf.update(KF::MeasVector(1.0), H, R));
  // K = 2 / 4 = 0.5: x = 0.5; Joseph P = (1 - 0.5)^2 * 2 + 0.5^2 * 2 = 1.
  CHECK(kf.state()(0) == doctest::Approx(0.5));
  CHECK(kf.covariance()(0, 0) == doctest::Approx(1.0));
}

TEST_CASE("constant-velocity filter: position and velocity worked by hand") {
  // State (p, v), F = [[1, 1], [0, 1]], Q = 0, measure p with R = 1, P0 = I, x0 = 0.
  using KF = badet::tracking::KalmanFilter<double, 2, 1>;
  KF kf(KF::StateVector::Zero(), KF::StateMatrix::Identity());
  KF::StateMatrix F;
  F << 1, 1, 0, 1;
  const KF::ObsMatrix H(1.0, 0.0);
  kf.predict(F, KF::StateMatrix::Zero());
  // P = F F^T = [[2, 1], [1, 1]].
  CHECK(kf.covariance()(0, 0) == doctest::Approx(2.0));
  CHECK(kf.covariance()(0, 1) == doctest::Approx(1.0));
  REQUIRE(kf.update(KF::MeasVector(3.0), H, KF::MeasMatrix(1.0)));
  // S = 3, K = (2/3, 1/3): x = (2, 1); P = [[2/3, 1/3], [1/3, 2/3]].
  CHECK(kf.state()(0) == doctest::Approx(2.0));
  CHECK(kf.state()(1) == doctest::Approx(1.0));
  CHECK(kf.covariance()(0, 0) == doctest::Approx(2.0 / 3.0));
  CHECK(kf.covariance()(0, 1) == doctest::Approx(1.0 / 3.0));
  CHECK(kf.covariance()(1, 1) == doctest::Approx(2.0 / 3.0));
}

TEST_CASE_TEMPLATE("Joseph update equals the textbook update on random systems", Scalar, float, double) {
  constexpr int NX = 10;
  constexpr int NZ = 7;
  using KF = badet::tracking::KalmanFilter<Scalar, NX, NZ>;
  using MatD = Eigen::MatrixXd;
  std::mt19937_64 rng(7);
  std::normal_distribution<double> n;
  const double tol = std::is_same_v<Scalar, float> ? 2e-3 : 1e-9;
  for (int c = 0; c < badet::test::num_cases(50); ++c) {
    MatD A = MatD::NullaryExpr(NX, NX, [&] { return n(rng); });
    MatD P0 = A * A.transpose() + MatD::Identity(NX, NX);
    MatD F = MatD::Identity(NX, NX) + 0.1 * MatD::NullaryExpr(NX, NX, [&] { return n(rng); });
    MatD B = MatD::NullaryExpr(NX, NX, [&] { return n(rng); });
    MatD Q = 0.1 * B * B.transpose();
    MatD H = MatD::NullaryExpr(NZ, NX, [&] { return n(rng); });
    MatD C = MatD::NullaryExpr(NZ, NZ, [&] { return n(rng); });
    MatD R = C * C.transpose() + MatD::Identity(NZ, NZ);
    Eigen::VectorXd x0 = Eigen::VectorXd::NullaryExpr(NX, [&] { return n(rng); });
    Eigen::VectorXd z = Eigen::VectorXd::NullaryExpr(NZ, [&] { return n(rng); });

    KF kf(x0.cast<Scalar>(), P0.cast<Scalar>());
    kf.predict(F.cast<Scalar>(), Q.cast<Scalar>());
    const auto d2 = kf.mahalanobis_sq(z.cast<Scalar>(), H.cast<Scalar>(), R.cast<Scalar>());
    REQUIRE(kf.update(z.cast<Scalar>(), H.cast<Scalar>(), R.cast<Scalar>()));

    // Oracle: dynamic-size textbook formulas with an explicit inverse, in double.
    Eigen::VectorXd x = F * x0;
    MatD P = F * P0 * F.transpose() + Q;
    const MatD S = H * P * H.transpose() + R;
    const Eigen::VectorXd y = z - H * x;
    const MatD K = P * H.transpose() * S.inverse();
    const double d2_ref = y.dot(S.inverse() * y);
    x += K * y;
    P = (MatD::Identity(NX, NX) - K * H) * P;
    REQUIRE(d2.has_value());
    CHECK(static_cast<double>(*d2) == doctest::Approx(d2_ref).epsilon(tol));
    const double scale = 1.0 + P.norm();
    CHECK((kf.state().template cast<double>() - x).norm() <= tol * (1.0 + x.norm()) * 10);
    CHECK((kf.covariance().template cast<double>() - P).norm() <= tol * scale * 10);
    // Joseph form keeps P symmetric.
    CHECK((kf.covariance() - kf.covariance().transpose()).norm() <= Scalar(tol) * Scalar(scale));
  }
}

TEST_CASE_TEMPLATE("update_head equals update with H = [I 0]", Scalar, float, double) {
  using KF = badet::tracking::KalmanFilter<Scalar, 10, 7>;
  std::mt19937_64 rng(9);
  std::normal_distribution<double> n;
  const double tol = std::is_same_v<Scalar, float> ? 1e-3 : 1e-10;
  typename KF::ObsMatrix H = KF::ObsMatrix::Zero();
  H.template leftCols<7>().setIdentity();
  for (int c = 0; c < badet::test::num_cases(50); ++c) {
    const Eigen::MatrixXd A = Eigen::MatrixXd::NullaryExpr(10, 10, [&] { return n(rng); });
    const Eigen::MatrixXd P0 = A * A.transpose() + Eigen::MatrixXd::Identity(10, 10);
    const Eigen::VectorXd x0 = Eigen::VectorXd::NullaryExpr(10, [&] { return n(rng); });
    const Eigen::VectorXd z = Eigen::VectorXd::NullaryExpr(7, [&] { return n(rng); });
    const typename KF::MeasMatrix R = KF::MeasMatrix::Identity() * Scalar(0.5 + c % 3);
    KF a(x0.cast<Scalar>(), P0.cast<Scalar>());
    KF b = a;
    REQUIRE(a.update(z.cast<Scalar>(), H, R));
    REQUIRE(b.update_head(z.cast<Scalar>() - b.state().template head<7>(), R));
    CHECK((a.state() - b.state()).template cast<double>().norm() <= tol * (1 + a.state().template cast<double>().norm()));
    CHECK((a.covariance() - b.covariance()).template cast<double>().norm() <=
          tol * (1 + a.covariance().template cast<double>().norm()));
  }
  KF bad(KF::StateVector::Zero(), KF::StateMatrix::Identity());
  CHECK_FALSE(bad.update_head(KF::MeasVector::Ones(), -KF::MeasMatrix::Identity()));
  CHECK(bad.state() == KF::StateVector::Zero());
}

TEST_CASE("update refuses an innovation covariance that is not positive definite") {
  using KF = badet::tracking::KalmanFilter<double, 2, 1>;
  KF kf(KF::StateVector(1.0, 2.0), KF::StateMatrix::Identity());
  const KF::ObsMatrix H(1.0, 0.0);
  const KF::MeasMatrix R(-1.0);  // S = 1 - 1 = 0
  CHECK_FALSE(kf.update(KF::MeasVector(5.0), H, R));
  CHECK_FALSE(kf.mahalanobis_sq(KF::MeasVector(5.0), H, R).has_value());
  CHECK(kf.state()(0) == 1.0);
  CHECK(kf.covariance() == KF::StateMatrix::Identity());
}

TEST_CASE("predict, gate and update allocate nothing") {
  using KF = badet::tracking::KalmanFilter<double, 10, 7>;
  KF::StateMatrix F = KF::StateMatrix::Identity();
  F.block<3, 3>(0, 7).setIdentity();
  const KF::StateMatrix Q = KF::StateMatrix::Identity() * 0.1;
  KF::ObsMatrix H = KF::ObsMatrix::Zero();
  H.leftCols<7>().setIdentity();
  const KF::MeasMatrix R = KF::MeasMatrix::Identity();
  KF kf(KF::StateVector::Zero(), KF::StateMatrix::Identity() * 10);
  double sink = 0;
  const badet::test::AllocationScope allocs;
  for (int k = 0; k < 200; ++k) {
    kf.predict(F, Q);
    KF::MeasVector z = KF::MeasVector::Constant(0.5 * k);
    if (const auto d2 = kf.mahalanobis_sq(z, H, R)) sink += *d2;
    sink += kf.update(z, H, R) ? 1.0 : 0.0;
    sink += kf.update_head(z - kf.state().head<7>(), R) ? 1.0 : 0.0;
  }
  CHECK(allocs.count() == 0);
  CHECK(sink > 0);
  // The velocity converges to the measured 0.5 per frame.
  CHECK(kf.state()(7) == doctest::Approx(0.5).epsilon(1e-3));
}
