// The featuremetric OBA loss (paper Eq. 12) and its gradient against finite differences and a
// hand-worked value, the ground-truth correspondences (identity, a known motion, invalid cells),
// the batched loss, and the featuremetric residual (paper Eq. 9) with its Jacobians against
// finite differences.
#include <cmath>
#include <limits>
#include <random>
#include <vector>

#include <doctest/doctest.h>

#include "badet/features/featuremetric_loss.hpp"
#include "test_util.hpp"

namespace bf = badet::features;
using badet::Box2D;
using badet::SE3;

TEST_CASE("correspondence loss: hand value, gradient against finite differences, ignored rows") {
  Eigen::MatrixXd C = Eigen::MatrixXd::Zero(2, 4);
  std::vector<int> target{1, -1};
  CHECK(bf::correspondence_loss(C, target) == doctest::Approx(std::log(4.0)));
  std::mt19937 rng(4);
  std::normal_distribution<double> g;
  for (int trial = 0; trial < badet::test::num_cases(5); ++trial) {
    Eigen::MatrixXd L(6, 9);
    for (int i = 0; i < L.size(); ++i) L.data()[i] = 3 * g(rng);
    std::vector<int> t{0, 8, -1, 3, 3, -1};
    Eigen::MatrixXd grad;
    int valid = 0;
    const double loss = bf::correspondence_loss(L, t, &grad, &valid);
    CHECK(valid == 4);
    CHECK(loss > 0);
    const double h = 1e-6;
    for (int i = 0; i < L.rows(); ++i) {
      for (int j = 0; j < L.cols(); ++j) {
        Eigen::MatrixXd Lp = L, Lm = L;
        Lp(i, j) += h;
        Lm(i, j) -= h;
        const double fd = (bf::correspondence_loss(Lp, t) - bf::correspondence_loss(Lm, t)) / (2 * h);
        CHECK(grad(i, j) == doctest::Approx(fd).epsilon(1e-6).scale(1));
      }
    }
    CHECK(grad.row(2).norm() == 0);
    // Batched over pairs: the sum of the pairs' losses and their own gradients.
    const Eigen::MatrixXd L2 = L.reverse();
    const std::vector<bf::CorrespondencePair> pairs{{&L, t}, {&L2, t}};
    const auto batch = bf::featuremetric_oba_loss(pairs);
    CHECK(batch.loss == doctest::Approx(loss + bf::correspondence_loss(L2, t)));
    CHECK(batch.num_valid == 8);
    CHECK((batch.grad[0] - grad).norm() == doctest::Approx(0));
  }
  // Huge logits stay finite (max-shifted log-sum-exp).
  Eigen::MatrixXd big = Eigen::MatrixXd::Zero(1, 3);
  big << 1000, 0, -1000;
  CHECK(bf::correspondence_loss(big, std::vector<int>{1}) == doctest::Approx(1000));
  CHECK_THROWS_AS(bf::correspondence_loss(big, std::vector<int>{3}), std::invalid_argument);
  CHECK_THROWS_AS(bf::correspondence_loss(big, std::vector<int>{0, 0}), std::invalid_argument);
  big(0, 2) = std::numeric_limits<double>::infinity();
  CHECK_THROWS_AS(bf::correspondence_loss(big, std::vector<int>{0}), std::invalid_argument);
}

TEST_CASE("ground-truth correspondences: identity, a known motion, and invalid cells") {
  const badet::PinholeCamera<double> cam(700, 700, 320, 240);
  const bf::RoiGrid ga(Box2D<double>{280, 200, 360, 260}, 6, 8);
  const SE3<double> T_a(badet::SO3<double>::rot_y(0.3), Eigen::Vector3d(0.5, 0.2, 12));
  std::vector<double> depth(static_cast<std::size_t>(ga.size()), 12.0);
  depth[3] = std::nan("");
  depth[4] = -1;
  // Same pose, same grid: every cell with depth maps to itself.
  const auto same = bf::ground_truth_correspondences(ga, ga, cam, T_a, T_a, depth);
  for (int i = 0; i < ga.size(); ++i) CHECK(same[static_cast<std::size_t>(i)] == (i == 3 || i == 4 ? -1 : i));
  // The object moves right by 10 cm and turns: each target is the cell of the moved centre.
  const SE3<double> T_b = SE3<double>(badet::SO3<double>::rot_y(0.02), Eigen::Vector3d(0.1, 0, 0)) * T_a;
  const bf::RoiGrid gb(Box2D<double>{285, 200, 365, 260}, 6, 8);
  const auto moved = bf::ground_truth_correspondences(ga, gb, cam, T_a, T_b, depth);
  int valid = 0;
  for (int i = 0; i < ga.size(); ++i) {
    const auto p_obj = bf::lift_to_object(cam, T_a, ga.cell_center(i), depth[static_cast<std::size_t>(i)]);
    if (!p_obj) {
      CHECK(moved[static_cast<std::size_t>(i)] == -1);
      continue;
    }
    const auto px = cam.project(Eigen::Vector3d(T_b * *p_obj));
    const auto c = gb.cell_of(*px);
    CHECK(moved[static_cast<std::size_t>(i)] == (c ? *c : -1));
    valid += c ? 1 : 0;
  }
  CHECK(valid > ga.size() / 2);
  // Behind the camera in frame b: invalid.
  const SE3<double> T_behind(badet::SO3<double>(), Eigen::Vector3d(0, 0, -30));
  const auto behind = bf::ground_truth_correspondences(ga, gb, cam, T_a, T_behind * T_a, depth);
  for (int v : behind) CHECK(v == -1);
  CHECK_THROWS_AS(bf::ground_truth_correspondences(ga, gb, cam, T_a, T_b, std::vector<double>(3, 1.0)),
                  std::invalid_argument);
}

TEST_CASE("featuremetric residual: value at a cell centre, Jacobians against finite differences") {
  const badet::PinholeCamera<double> cam(700, 700, 320, 240);
  const bf::RoiGrid g(Box2D<double>{250, 180, 390, 300}, 12, 14);
  std::mt19937 rng(8);
  std::normal_distribution<float> gf;
  bf::FeatureMatrix feat(g.size(), 5);
  for (int i = 0; i < feat.size(); ++i) feat.data()[i] = gf(rng);
  const SE3<double> T = SE3<double>::exp((Eigen::Matrix<double, 6, 1>() << 0.2, -0.1, 10, 0.05, 0.3, -0.02).finished());
  // A point lifted from a cell centre projects back onto it: the residual is f_ref - f[cell].
  const int cell = 5 * 14 + 6;
  const auto p_c = bf::lift_to_object(cam, T, g.cell_center(cell), 10.5);
  REQUIRE(p_c);
  const Eigen::VectorXd f_ref = Eigen::VectorXd::Ones(5);
  const auto r0 = bf::featuremetric_residual(f_ref, feat, g, cam, T, *p_c);
  REQUIRE(r0);
  CHECK((*r0 - (f_ref - feat.row(cell).transpose().cast<double>())).norm() < 1e-6);
  std::uniform_real_distribution<double> ux(265, 375), uy(190, 290);
  for (int trial = 0; trial < badet::test::num_cases(10); ++trial) {
    const double y = uy(rng);  // y before x (see test_util.hpp)
    const auto p = bf::lift_to_object(cam, T, Eigen::Vector2d(ux(rng), y), 10.0 + trial * 0.1);
    REQUIRE(p);
    Eigen::MatrixXd J_T, J_p;
    const auto r = bf::featuremetric_residual(f_ref, feat, g, cam, T, *p, &J_T, &J_p);
    REQUIRE(r);
    const double h = 1e-7;
    for (int k = 0; k < 6; ++k) {
      Eigen::Matrix<double, 6, 1> d = Eigen::Matrix<double, 6, 1>::Zero();
      d[k] = h;
      const auto rp = bf::featuremetric_residual(f_ref, feat, g, cam, T * SE3<double>::exp(d), *p);
      const auto rm = bf::featuremetric_residual(f_ref, feat, g, cam, T * SE3<double>::exp(-d), *p);
      REQUIRE((rp && rm));
      CHECK((J_T.col(k) - (*rp - *rm) / (2 * h)).norm() < 1e-4 * (1 + J_T.col(k).norm()));
    }
    for (int k = 0; k < 3; ++k) {
      Eigen::Vector3d d = Eigen::Vector3d::Zero();
      d[k] = h;
      const auto rp = bf::featuremetric_residual(f_ref, feat, g, cam, T, Eigen::Vector3d(*p + d));
      const auto rm = bf::featuremetric_residual(f_ref, feat, g, cam, T, Eigen::Vector3d(*p - d));
      REQUIRE((rp && rm));
      CHECK((J_p.col(k) - (*rp - *rm) / (2 * h)).norm() < 1e-4 * (1 + J_p.col(k).norm()));
    }
  }
  // Outside the RoI or behind the camera: no residual.
  CHECK_FALSE(bf::featuremetric_residual(f_ref, feat, g, cam, T, Eigen::Vector3d(*p_c + Eigen::Vector3d(-5, 0, 0))));
  CHECK_FALSE(bf::featuremetric_residual(f_ref, feat, g, cam, T, Eigen::Vector3d(0, 0, -100)));
  CHECK_THROWS_AS(bf::featuremetric_residual(Eigen::VectorXd::Ones(4), feat, g, cam, T, *p_c), std::invalid_argument);
}
