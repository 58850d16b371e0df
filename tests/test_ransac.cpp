// RANSAC framework and two-view estimators on synthetic problems with known models: minimal
// solvers against noise-free oracles, recovery at 0-90% outliers and several noise levels,
// brute force over all minimal samples, determinism, PROSAC, and degenerate or invalid input.
#include <doctest/doctest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <numbers>
#include <numeric>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

#include "badet/ransac/essential.hpp"
#include "badet/ransac/fundamental.hpp"
#include "badet/ransac/homography.hpp"
#include "badet/ransac/ransac.hpp"
#include "badet/ransac/upright_essential.hpp"
#include "test_util.hpp"

namespace {

using namespace badet::ransac;
using Vec2 = Eigen::Vector2d;
using Vec3 = Eigen::Vector3d;
using Mat3 = Eigen::Matrix3d;
using Points = std::vector<Vec2>;

double uniform(std::mt19937_64& rng, double lo, double hi) { return std::uniform_real_distribution<double>(lo, hi)(rng); }

Vec2 noisy(std::mt19937_64& rng, const Vec2& p, double sigma) {
  if (sigma == 0) return p;
  std::normal_distribution<double> n(0, sigma);
  return p + badet::test::draw<2>([&] { return n(rng); });
}

/// A random homography of a 640 x 480 image onto itself: corners moved by up to 80 px.
Mat3 random_homography(std::mt19937_64& rng) {
  const std::array<Vec2, 4> a = {Vec2(0, 0), Vec2(640, 0), Vec2(640, 480), Vec2(0, 480)};
  Eigen::Matrix<double, 8, 9> A;
  for (int k = 0; k < 4; ++k) {
    const Vec2 p = a[static_cast<std::size_t>(k)];
    const Vec2 q = p + badet::test::draw<2>([&] { return uniform(rng, -80, 80); });
    A.row(2 * k) << -p.x(), -p.y(), -1, 0, 0, 0, q.x() * p.x(), q.x() * p.y(), q.x();
    A.row(2 * k + 1) << 0, 0, 0, -p.x(), -p.y(), -1, q.y() * p.x(), q.y() * p.y(), q.y();
  }
  Eigen::JacobiSVD<Eigen::Matrix<double, 8, 9>> svd(A, Eigen::ComputeFullV);
  const Eigen::Matrix<double, 9, 1> h = svd.matrixV().col(8);
  Mat3 H;
  H << h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8];
  return H / H(2, 2);
}

Vec2 apply_h(const Mat3& H, const Vec2& p) { return (H * p.homogeneous()).hnormalized(); }

struct Problem {
  Points x1, x2;
  Points clean1, clean2;   // noise-free inlier positions (for scoring the estimate)
  std::vector<int> is_inlier;

  /// Adds the correspondence a -> b with noise of std dev sigma, or for an outlier a -> a
  /// random point of the 640 x 480 image.
  void add(std::mt19937_64& rng, const Vec2& a, const Vec2& b, bool inlier, double sigma) {
    x1.push_back(noisy(rng, a, sigma));
    if (inlier) {
      x2.push_back(noisy(rng, b, sigma));
    } else {
      const double y = uniform(rng, 0, 480);  // y before x (see test_util.hpp)
      x2.push_back(Vec2(uniform(rng, 0, 640), y));
    }
    if (inlier) {
      clean1.push_back(a);
      clean2.push_back(b);
    }
    is_inlier.push_back(inlier ? 1 : 0);
  }
};

Problem homography_problem(std::mt19937_64& rng, const Mat3& H, int n, double outlier_ratio, double sigma) {
  Problem p;
  const int outliers = static_cast<int>(std::lround(outlier_ratio * n));
  for (int i = 0; i < n; ++i) {
    const double ay = uniform(rng, 0, 480);  // y before x (see test_util.hpp)
    const Vec2 a(uniform(rng, 0, 640), ay);
    const Vec2 b = apply_h(H, a);
    const bool inlier = i >= outliers;
    p.add(rng, a, b, inlier, sigma);
  }
  return p;
}

double mean_transfer_error(const Mat3& H, const Points& a, const Points& b) {
  double s = 0;
  for (std::size_t i = 0; i < a.size(); ++i) s += (apply_h(H, a[i]) - b[i]).norm();
  return s / static_cast<double>(a.size());
}

/// Two calibrated views of random points 4-12 m in front of camera 1: p_2 = R p_1 + t, |t| = 1.
struct Scene {
  Mat3 R;
  Vec3 t;
  std::vector<Vec3> points;
};

// A point in [-4, 4] x [-3, 3] x [4, 12], drawn z, y, x (see test_util.hpp).
Vec3 point_in_view(std::mt19937_64& rng) {
  const double z = uniform(rng, 4, 12), y = uniform(rng, -3, 3);
  return Vec3(uniform(rng, -4, 4), y, z);
}

Scene random_scene(std::mt19937_64& rng, int n) {
  Scene s;
  const Vec3 w = badet::test::draw<3>([&] { return uniform(rng, -0.2, 0.2); });
  s.R = badet::SO3<double>::exp(w).matrix();
  const double tz = uniform(rng, -0.3, 0.3), ty = uniform(rng, -0.3, 0.3);  // z, y, x (see test_util.hpp)
  s.t = Vec3(uniform(rng, -1, 1), ty, tz).normalized();
  for (int i = 0; i < n; ++i) {
    Vec3 P;
    do {
      P = point_in_view(rng);
    } while ((s.R * P + s.t).z() < 1);
    s.points.push_back(P);
  }
  return s;
}

/// As random_scene with R = R_y(yaw): the upright case (yaw-only motion, a level camera).
Scene random_upright_scene(std::mt19937_64& rng, int n, double yaw) {
  Scene s = random_scene(rng, n);
  s.R = badet::SO3<double>::rot_y(yaw).matrix();
  for (auto& P : s.points) {
    while ((s.R * P + s.t).z() < 1) P = point_in_view(rng);
  }
  return s;
}

/// Noise-free normalised coordinates of a scene's points in both views.
void exact_views(const Scene& s, Points& x1, Points& x2) {
  for (const auto& P : s.points) {
    x1.push_back(P.hnormalized());
    x2.push_back((s.R * P + s.t).hnormalized());
  }
}

const badet::PinholeCamera<double> camera(700, 700, 320, 240);

Vec2 project(const badet::PinholeCamera<double>& cam, const Vec3& p) {
  return Vec2(cam.fx * p.x() / p.z() + cam.cx, cam.fy * p.y() / p.z() + cam.cy);
}

/// Pixel correspondences of a scene with noise and a share of outliers (the first ones).
Problem scene_problem(std::mt19937_64& rng, const Scene& s, double outlier_ratio, double sigma) {
  Problem p;
  const int outliers = static_cast<int>(std::lround(outlier_ratio * static_cast<double>(s.points.size())));
  for (std::size_t i = 0; i < s.points.size(); ++i) {
    const Vec2 a = project(camera, s.points[i]);
    const Vec2 b = project(camera, s.R * s.points[i] + s.t);
    const bool inlier = static_cast<int>(i) >= outliers;
    p.add(rng, a, b, inlier, sigma);
  }
  return p;
}

/// The problem's pixels in normalised coordinates of `camera`, and the indices of its inliers.
void normalised_views(const Problem& p, Points& n1, Points& n2, std::vector<int>& truth) {
  for (std::size_t i = 0; i < p.x1.size(); ++i) {
    n1.push_back(Vec2((p.x1[i].x() - camera.cx) / camera.fx, (p.x1[i].y() - camera.cy) / camera.fy));
    n2.push_back(Vec2((p.x2[i].x() - camera.cx) / camera.fx, (p.x2[i].y() - camera.cy) / camera.fy));
    if (p.is_inlier[i]) truth.push_back(static_cast<int>(i));
  }
}

Mat3 fundamental_of(const Scene& s) {
  const Mat3 K = camera.K();
  const Mat3 F = K.inverse().transpose() * badet::SO3<double>::hat(s.t) * s.R * K.inverse();
  return F / F.norm();
}

double mean_epipolar_distance(const Mat3& F, const Points& a, const Points& b) {
  double s = 0;
  for (std::size_t i = 0; i < a.size(); ++i) {
    const Vec3 l2 = F * a[i].homogeneous(), l1 = F.transpose() * b[i].homogeneous();
    const double r = std::abs(b[i].homogeneous().dot(l2));
    s += 0.5 * (r / l2.head<2>().norm() + r / l1.head<2>().norm());
  }
  return s / static_cast<double>(a.size());
}

double rotation_error_deg(const Mat3& A, const Mat3& B) {
  return Eigen::AngleAxisd(A.transpose() * B).angle() * 180 / std::numbers::pi;
}

double angle_deg(const Vec3& a, const Vec3& b) {
  return std::acos(std::clamp(a.normalized().dot(b.normalized()), -1.0, 1.0)) * 180 / std::numbers::pi;
}

/// Fraction of the true inliers in the mask, and of the mask's entries that are true inliers.
std::pair<double, double> recall_precision(const std::vector<std::uint8_t>& mask, const std::vector<int>& truth) {
  int tp = 0, pos = 0, truth_pos = 0;
  for (std::size_t i = 0; i < mask.size(); ++i) {
    tp += mask[i] && truth[i] ? 1 : 0;
    pos += mask[i] ? 1 : 0;
    truth_pos += truth[i] ? 1 : 0;
  }
  return {static_cast<double>(tp) / truth_pos, pos > 0 ? static_cast<double>(tp) / pos : 0.0};
}

using badet::test::invalid_argument_message;

}  // namespace

TEST_CASE("MAGSAC++ loss: continuous, non-decreasing, rho' = r w(r), zero weight beyond the threshold") {
  const double t = 3.0;
  const MagsacLoss L(t);
  double prev = -1;
  for (int k = 0; k <= 400; ++k) {
    const double r = t * 1.2 * k / 400;
    const double rho = L.loss(r * r);
    CHECK(rho >= prev - 1e-12);
    prev = rho;
    if (r > 0.05 && r < t - 0.05) {
      const double h = 1e-5;
      const double drho = (L.loss((r + h) * (r + h)) - L.loss((r - h) * (r - h))) / (2 * h);
      CHECK(drho == doctest::Approx(r * L.weight(r * r)).epsilon(1e-5));
    }
  }
  CHECK(L.loss(t * t * (1 - 1e-9)) == doctest::Approx(L.outlier_loss()).epsilon(1e-6));
  CHECK(L.loss(1e6) == L.outlier_loss());
  CHECK(L.weight(t * t) == 0.0);
  CHECK(L.weight(0) > L.weight(1.0));
  CHECK(L.loss(0) == doctest::Approx(0.0).epsilon(1e-12));
}

TEST_CASE("SplitMix64 draws are in range, reproducible and roughly uniform") {
  detail::SplitMix64 a{42}, b{42};
  std::array<int, 7> hist{};
  for (int k = 0; k < 7000; ++k) {
    const int x = a.below(7);
    REQUIRE(x == b.below(7));
    REQUIRE(x >= 0);
    REQUIRE(x < 7);
    ++hist[static_cast<std::size_t>(x)];
  }
  for (int h : hist) CHECK(std::abs(h - 1000) < 150);
}

TEST_CASE("null_space: A N = 0 for random systems, and rank deficiency is reported") {
  std::mt19937_64 rng(3);
  Eigen::Matrix<double, 5, 9> A;
  for (int i = 0; i < 5; ++i) {
    for (int j = 0; j < 9; ++j) A(i, j) = uniform(rng, -1, 1);
  }
  Eigen::Matrix<double, 9, 4> N;
  REQUIRE(detail::null_space<5>(A, N));
  CHECK((A * N).norm() < 1e-12);
  CHECK(Eigen::FullPivLU<Eigen::Matrix<double, 9, 4>>(N).rank() == 4);
  A.row(4) = 2 * A.row(1) - A.row(0);
  CHECK_FALSE(detail::null_space<5>(A, N));
}

TEST_CASE("real_cubic_roots finds the roots of cubics with one and three real roots") {
  std::array<double, 3> r{};
  // (a - 1)(a + 2)(a - 0.5) = a^3 + 0.5 a^2 - 2.5 a + 1
  REQUIRE(detail::real_cubic_roots(1, 0.5, -2.5, 1, r) == 3);
  std::sort(r.begin(), r.end());
  CHECK(r[0] == doctest::Approx(-2));
  CHECK(r[1] == doctest::Approx(0.5));
  CHECK(r[2] == doctest::Approx(1));
  // (a - 3)(a^2 + 1)
  REQUIRE(detail::real_cubic_roots(2, -6, 2, -6, r) == 1);
  CHECK(r[0] == doctest::Approx(3));
  // Degenerate leading coefficient: 2a^2 - 8 = 0.
  REQUIRE(detail::real_cubic_roots(0, 2, 0, -8, r) == 2);
  CHECK(std::abs(std::abs(r[0]) - 2) < 1e-12);
}

TEST_CASE("homography: the minimal solver reproduces H exactly from 4 noise-free points") {
  std::mt19937_64 rng(5);
  for (int c = 0; c < badet::test::num_cases(20); ++c) {
    const Mat3 H = random_homography(rng);
    const auto p = homography_problem(rng, H, 8, 0, 0);
    const HomographyEstimator est(p.x1, p.x2);
    const std::array<int, 4> s = {0, 1, 2, 3};
    if (est.sample_is_degenerate(s)) continue;
    Mat3 out;
    REQUIRE(est.minimal_solve(s, &out) == 1);
    for (int i = 0; i < 8; ++i) CHECK(std::sqrt(est.squared_residual(out, i)) < 1e-7);
  }
}

TEST_CASE("homography RANSAC at 0-90% outliers and 0-2 px noise recovers the model") {
  std::mt19937_64 rng(11);
  for (const double outliers : {0.0, 0.3, 0.6, 0.9}) {
    for (const double sigma : {0.0, 0.5, 2.0}) {
      CAPTURE(outliers);
      CAPTURE(sigma);
      const Mat3 H = random_homography(rng);
      const auto p = homography_problem(rng, H, outliers > 0.8 ? 1000 : 300, outliers, sigma);
      RansacOptions o;
      // The transfer error of an inlier is 2D with about sigma sqrt(2) per axis: 99% of the
      // inliers lie within sqrt(chi2_2(0.99)) sqrt(2) sigma = 4.3 sigma.
      o.threshold = std::max(1.0, 4.3 * sigma);
      o.confidence = 0.99;
      std::vector<double> quality;
      if (outliers > 0.8) {
        // Uniform sampling would need ~46000 samples at 90% outliers; as in BA-Det, match scores
        // (favouring inliers, with overlap) order the sampling (PROSAC) within a budget of 2000.
        std::normal_distribution<double> n(0, 1);
        for (int in : p.is_inlier) quality.push_back(n(rng) + (in ? 2.0 : 0.0));
        o.max_iterations = 2000;
      }
      const auto r = find_homography(p.x1, p.x2, o, quality);
      REQUIRE(r.ok());
      // The error of the estimate at the noise-free positions, against the accuracy of a least-
      // squares fit of 8 parameters to N inliers, about sigma sqrt(2 * 8 / N) (a factor 2 of slack).
      const double n_in = static_cast<double>(p.clean1.size());
      CHECK(mean_transfer_error(r.model, p.clean1, p.clean2) < (sigma == 0 ? 1e-6 : 2 * sigma * std::sqrt(16 / n_in)));
      const auto [recall, precision] = recall_precision(r.inlier_mask, p.is_inlier);
      CHECK(recall > 0.95);
      if (outliers <= 0.6) CHECK(precision > 0.9);
      CHECK(r.stats.iterations <= o.max_iterations);
    }
  }
}

TEST_CASE("homography: RANSAC without local optimisation reaches the brute-force best minimal sample") {
  std::mt19937_64 rng(13);
  for (int c = 0; c < badet::test::num_cases(2); ++c) {
    const auto p = homography_problem(rng, random_homography(rng), 12, 0.4, 1.0);
    const HomographyEstimator est(p.x1, p.x2);
    RansacOptions o;
    o.threshold = 2.0;
    o.local_optimization = false;
    o.final_refinement = false;
    o.min_iterations = o.max_iterations = 8000;  // 495 subsets: missing one has probability e^-16
    Ransac<HomographyEstimator> ransac(o);
    const auto r = ransac.run(est);
    REQUIRE(r.ok());
    double best = std::numeric_limits<double>::infinity();
    for (int a = 0; a < 12; ++a) {
      for (int b = a + 1; b < 12; ++b) {
        for (int d = b + 1; d < 12; ++d) {
          for (int e = d + 1; e < 12; ++e) {
            const std::array<int, 4> s = {a, b, d, e};
            Mat3 H;
            if (est.sample_is_degenerate(s) || est.minimal_solve(s, &H) != 1) continue;
            double cost = 0;
            for (int i = 0; i < 12; ++i) cost += std::min(est.squared_residual(H, i), o.threshold * o.threshold);
            best = std::min(best, cost);
          }
        }
      }
    }
    CHECK(r.stats.cost == doctest::Approx(best).epsilon(1e-9));
  }
}

// The symmetric transfer error in pixels, sum |x2 - pi(H x1)|^2 + |x1 - pi(H^-1 x2)|^2.
double symmetric_transfer_cost(const Mat3& H, const Points& a, const Points& b) {
  const Mat3 G = H.inverse();
  double s = 0;
  for (std::size_t i = 0; i < a.size(); ++i) s += (apply_h(H, a[i]) - b[i]).squaredNorm() + (apply_h(G, b[i]) - a[i]).squaredNorm();
  return s;
}

TEST_CASE("homography polish: a local minimum of the symmetric transfer error (no entry's nudge lowers it)") {
  std::mt19937_64 rng(17);
  for (int c = 0; c < badet::test::num_cases(5); ++c) {
    const Mat3 H = random_homography(rng);
    const auto p = homography_problem(rng, H, 80, 0.0, 1.0);
    const HomographyEstimator est(p.x1, p.x2);
    std::vector<int> idx(p.x1.size());
    std::iota(idx.begin(), idx.end(), 0);
    const std::vector<double> w(idx.size(), 1.0);
    Mat3 dlt = H;
    REQUIRE(est.refit(idx, w, dlt));
    Mat3 polished = dlt;
    REQUIRE(est.polish(idx, w, polished));
    const double cost = symmetric_transfer_cost(polished, p.x1, p.x2);
    CHECK(cost < symmetric_transfer_cost(dlt, p.x1, p.x2));
    // Nudges of each entry by 1e-6 of the largest entry of its row: a wrong gradient or normal
    // matrix in the polish stops it where some nudge still lowers the cost (weighting the
    // backward term's normal equations by 0.3 fails 17 of these checks).
    for (int r = 0; r < 3; ++r) {
      for (int col = 0; col < 3; ++col) {
        for (const double sign : {-1.0, 1.0}) {
          Mat3 n = polished;
          n(r, col) += sign * 1e-6 * polished.row(r).cwiseAbs().maxCoeff();
          CHECK(cost <= symmetric_transfer_cost(n, p.x1, p.x2) * (1 + 1e-9));
        }
      }
    }
  }
}

/// The homography estimator with a refit counter, claiming or not that its fits depend on the
/// data only.
template <bool kDataOnly>
struct CountingHomography : HomographyEstimator {
  using HomographyEstimator::HomographyEstimator;
  static constexpr bool fits_depend_only_on_inliers = kDataOnly;
  mutable int refits = 0;
  bool refit(std::span<const int> idx, std::span<const double> w, Model& H) const {
    ++refits;
    return HomographyEstimator::refit(idx, w, H);
  }
};

TEST_CASE("local optimisation stops refitting a set it already fitted, at the same model, when fits depend on the data only") {
  std::mt19937_64 rng(19);
  int fewer = 0;
  const int cases = badet::test::num_cases(6);
  for (int c = 0; c < cases; ++c) {
    const auto p = homography_problem(rng, random_homography(rng), 300, 0.3, 1.0);
    const CountingHomography<true> stop(p.x1, p.x2);
    const CountingHomography<false> go_on(p.x1, p.x2);
    RansacOptions o;
    o.threshold = 4.3;
    o.seed = static_cast<std::uint64_t>(c);
    Ransac<CountingHomography<true>> r_stop(o);
    Ransac<CountingHomography<false>> r_go_on(o);
    const auto a = r_stop.run(stop);
    const auto b = r_go_on.run(go_on);
    REQUIRE(a.ok());
    REQUIRE(b.ok());
    CHECK(stop.refits <= go_on.refits);
    fewer += stop.refits < go_on.refits ? 1 : 0;
    // Refitting a set again changes the model by rounding only: the same inliers and cost.
    CHECK(a.stats.num_inliers == b.stats.num_inliers);
    CHECK(a.stats.cost == doctest::Approx(b.stats.cost).epsilon(1e-6));
  }
  CHECK(fewer == cases);
}

TEST_CASE("fundamental: the 7-point solver has the true F among its solutions") {
  std::mt19937_64 rng(17);
  for (int c = 0; c < badet::test::num_cases(20); ++c) {
    const Scene s = random_scene(rng, 7);
    const auto p = scene_problem(rng, s, 0, 0);
    const FundamentalEstimator est(p.x1, p.x2);
    std::array<Mat3, 3> out;
    const std::array<int, 7> idx = {0, 1, 2, 3, 4, 5, 6};
    const int k = est.minimal_solve(idx, out.data());
    REQUIRE(k >= 1);
    const Mat3 F = fundamental_of(s);
    double best = 1e9;
    for (int j = 0; j < k; ++j) {
      const Mat3& G = out[static_cast<std::size_t>(j)];
      best = std::min({best, (G - F).norm(), (G + F).norm()});
      CHECK(std::abs(G.determinant()) < 1e-10);
    }
    CHECK(best < 1e-6);
  }
}

double sampson_cost(const Mat3& F, const Points& a, const Points& b) {
  double c = 0;
  for (std::size_t i = 0; i < a.size(); ++i) {
    const Vec3 l2 = F * a[i].homogeneous(), l1 = F.transpose() * b[i].homogeneous();
    const double e = b[i].homogeneous().dot(l2);
    c += e * e / (l2.head<2>().squaredNorm() + l1.head<2>().squaredNorm());
  }
  return c;
}

TEST_CASE("Sampson residual gradient against central differences, with and without point scales") {
  std::mt19937_64 rng(23);
  for (int c = 0; c < 20; ++c) {
    Mat3 M = Mat3::Random();
    const Vec3 x1(uniform(rng, -2, 2), uniform(rng, -2, 2), 1), x2(uniform(rng, -2, 2), uniform(rng, -2, 2), 1);
    const double s1_sq = c % 2 == 0 ? 1.0 : uniform(rng, 1e-4, 4), s2_sq = c % 2 == 0 ? 1.0 : uniform(rng, 1e-4, 4);
    double r = 0;
    Mat3 J;
    REQUIRE(detail::sampson_residual_gradient(M, x1, x2, s1_sq, s2_sq, r, J));
    const Vec3 a = M * x1, b = M.transpose() * x2;
    CHECK(r == doctest::Approx(x2.dot(a) / std::sqrt(s2_sq * a.head<2>().squaredNorm() + s1_sq * b.head<2>().squaredNorm())));
    for (int k = 0; k < 9; ++k) {
      const double h = 1e-6;
      Mat3 Mp = M, Mm = M;
      Mp(k / 3, k % 3) += h;
      Mm(k / 3, k % 3) -= h;
      double rp = 0, rm = 0;
      Mat3 unused;
      REQUIRE(detail::sampson_residual_gradient(Mp, x1, x2, s1_sq, s2_sq, rp, unused));
      REQUIRE(detail::sampson_residual_gradient(Mm, x1, x2, s1_sq, s2_sq, rm, unused));
      CHECK(J(k / 3, k % 3) == doctest::Approx((rp - rm) / (2 * h)).epsilon(1e-5).scale(1.0));
    }
  }
}

TEST_CASE("fundamental polish: rank 2, below the reweighted refits' cost, a local minimum over rank-2 matrices") {
  std::mt19937_64 rng(29);
  for (int c = 0; c < badet::test::num_cases(5); ++c) {
    const Scene s = random_scene(rng, 100);
    const auto p = scene_problem(rng, s, 0.0, 1.0);
    const FundamentalEstimator est(p.x1, p.x2);
    std::vector<int> idx(p.x1.size());
    std::iota(idx.begin(), idx.end(), 0);
    const std::vector<double> w(idx.size(), 1.0);
    // The reweighted 8-point refits alone, to their fixed point: the polish's start.
    Mat3 refits = fundamental_of(s);
    for (int it = 0; it < 50; ++it) REQUIRE(est.refit(idx, w, refits));
    Mat3 polished = fundamental_of(s);
    REQUIRE(est.polish(idx, w, polished));
    const Eigen::JacobiSVD<Mat3> svd(polished);
    CHECK(svd.singularValues()[2] < 1e-12 * svd.singularValues()[0]);
    const double cost = sampson_cost(polished, p.x1, p.x2);
    CHECK(cost < sampson_cost(refits, p.x1, p.x2));
    // Nudges along rank-2 directions (left and right rotations, and the singular value ratio):
    // none lowers the cost where the polish stopped.
    Mat3 U = svd.matrixU(), V = svd.matrixV();
    const Vec3 sv = svd.singularValues();
    for (int k = 0; k < 7; ++k) {
      for (const double sign : {-1.0, 1.0}) {
        Mat3 Un = U, Vn = V;
        Vec3 svn = sv;
        const double h = sign * 1e-5;
        if (k < 3) Un = U * badet::SO3<double>::exp(h * Vec3::Unit(k)).matrix();
        else if (k < 6) Vn = V * badet::SO3<double>::exp(h * Vec3::Unit(k - 3)).matrix();
        else svn[1] *= 1 + h;
        const Mat3 n = Un * svn.asDiagonal() * Vn.transpose();
        CHECK(cost <= sampson_cost(n, p.x1, p.x2) * (1 + 1e-9));
      }
    }
  }
}

TEST_CASE("Scoring::automatic is each estimator's default: MAGSAC++ for F, MSAC for H and E") {
  CHECK(RansacOptions{}.scoring == Scoring::automatic);
  CHECK(Ransac<FundamentalEstimator>().scoring() == Scoring::magsac);
  CHECK(Ransac<HomographyEstimator>().scoring() == Scoring::msac);
  CHECK(Ransac<EssentialEstimator>().scoring() == Scoring::msac);
  RansacOptions o;
  o.scoring = Scoring::msac;
  CHECK(Ransac<FundamentalEstimator>(o).scoring() == Scoring::msac);
  std::mt19937_64 rng(31);
  const Scene s = random_scene(rng, 100);
  const auto p = scene_problem(rng, s, 0.3, 0.5);
  const auto r = find_fundamental(p.x1, p.x2);
  REQUIRE(r.ok());
  CHECK(r.stats.scoring == Scoring::magsac);
  CHECK(find_fundamental(p.x1, p.x2, o).stats.scoring == Scoring::msac);
}

TEST_CASE("fundamental RANSAC at 0-60% outliers and 0-1 px noise, and 90% with PROSAC") {
  std::mt19937_64 rng(19);
  for (const double outliers : {0.0, 0.3, 0.6, 0.9}) {
    for (const double sigma : {0.0, 0.5, 1.0}) {
      CAPTURE(outliers);
      CAPTURE(sigma);
      // At 90% outliers the error has a heavy tail: over 120 seeded problems, 13-15% of them
      // (with either PROSAC sampler badet has had) are above the bound below, the worst at
      // 2.6x, and the recall is below 0.9 in up to 5%, the lowest 0.76. So that case checks the
      // medians of 9 problems (off with probability about 0.003 at those rates) and a 4x
      // ceiling and a 0.7 floor on each; the others check every problem.
      const int problems = outliers > 0.8 ? 9 : 1;
      std::vector<double> error_over_bound, recalls;
      for (int k = 0; k < problems; ++k) {
        const Scene s = random_scene(rng, outliers > 0.8 ? 1000 : 300);
        const auto p = scene_problem(rng, s, outliers, sigma);
        RansacOptions o;
        // The Sampson distance is 1D with about sigma sqrt(2): 99% of the inliers lie within
        // 2.58 sqrt(2) sigma = 3.6 sigma.
        o.threshold = std::max(1.0, 3.6 * sigma);
        std::vector<double> quality;
        if (outliers > 0.8) {
          o.max_iterations = 2000;  // uniform sampling would need ~10^7 samples
          // Match scores that favour inliers (as descriptor similarities do), with overlap.
          std::normal_distribution<double> n(0, 1);
          for (int in : p.is_inlier) quality.push_back(n(rng) + (in ? 2.0 : 0.0));
        }
        const auto r = find_fundamental(p.x1, p.x2, o, quality);
        REQUIRE(r.ok());
        // Against a least-squares fit of 7 parameters (factor 2 of slack). With outliers, about
        // 1% of them (uniform over the image) fall inside the epipolar band and count as
        // inliers, pulling the fit: at 60% outliers that is ~2% contamination, at 90% ~10%,
        // which the bound allows for with a factor 2 more.
        const double n_in = static_cast<double>(p.clean1.size());
        const double bound = sigma == 0 ? (outliers == 0 ? 1e-6 : 0.1)
                                        : (outliers >= 0.6 ? 4.0 : 2.0) * sigma * std::sqrt(14 / n_in);
        error_over_bound.push_back(mean_epipolar_distance(r.model, p.clean1, p.clean2) / bound);
        CHECK(std::abs(r.model.determinant()) < 1e-12);
        const auto [recall, precision] = recall_precision(r.inlier_mask, p.is_inlier);
        recalls.push_back(recall);
        if (outliers <= 0.6) CHECK(precision > 0.85);
      }
      std::sort(error_over_bound.begin(), error_over_bound.end());
      std::sort(recalls.begin(), recalls.end());
      CHECK(error_over_bound[error_over_bound.size() / 2] < 1);
      CHECK(error_over_bound.back() < (problems > 1 ? 4 : 1));
      CHECK(recalls[recalls.size() / 2] > 0.9);
      CHECK(recalls.front() > (problems > 1 ? 0.7 : 0.9));
    }
  }
}

TEST_CASE("essential: the 5-point solver has the true pose among its solutions") {
  std::mt19937_64 rng(23);
  for (int c = 0; c < badet::test::num_cases(30); ++c) {
    const Scene s = random_scene(rng, 5);
    Points x1, x2;
    exact_views(s, x1, x2);
    const EssentialEstimator est(x1, x2);
    std::array<RelativePose, 10> out;
    const std::array<int, 5> idx = {0, 1, 2, 3, 4};
    const int k = est.minimal_solve(idx, out.data());
    REQUIRE(k >= 1);
    double best_rot = 1e9, best_t = 1e9;
    for (int j = 0; j < k; ++j) {
      const auto& pose = out[static_cast<std::size_t>(j)];
      CHECK((pose.E - badet::SO3<double>::hat(pose.t) * pose.R).norm() < 1e-9);
      for (int i = 0; i < 5; ++i) CHECK(std::sqrt(est.squared_residual(pose, i)) < 1e-8);
      if (rotation_error_deg(pose.R, s.R) < best_rot) {
        best_rot = rotation_error_deg(pose.R, s.R);
        best_t = angle_deg(pose.t, s.t);
      }
    }
    CHECK(best_rot < 1e-5);
    CHECK(best_t < 1e-4);
  }
}

TEST_CASE("essential: decomposition gives four poses with E = [t]x R, and cheirality picks the true one") {
  std::mt19937_64 rng(29);
  const Scene s = random_scene(rng, 50);
  const Mat3 E = badet::SO3<double>::hat(s.t) * s.R;
  Points x1, x2;
  exact_views(s, x1, x2);
  const EssentialEstimator est(x1, x2);
  std::vector<int> all(50);
  for (int i = 0; i < 50; ++i) all[static_cast<std::size_t>(i)] = i;
  int in_front_of_true = 0;
  for (const auto& pose : EssentialEstimator::decompose(E)) {
    CHECK(std::min((pose.E - E).norm(), (pose.E + E).norm()) < 1e-9);
    CHECK((pose.R.transpose() * pose.R - Mat3::Identity()).norm() < 1e-12);
    CHECK(pose.R.determinant() == doctest::Approx(1.0));
    const int n = est.count_in_front(pose, all);
    if (rotation_error_deg(pose.R, s.R) < 1e-6 && angle_deg(pose.t, s.t) < 1e-6) in_front_of_true = n;
    else CHECK(n < 50);
  }
  CHECK(in_front_of_true == 50);
}

TEST_CASE("essential RANSAC: rotation error < 0.1 deg at 0.5 px noise and 50% outliers") {
  // The oracle: the same Sampson-error refinement started from the true pose on the true
  // inliers, i.e. the best fit this noise allows. RANSAC must come close (within 1.5 x + 0.03
  // degree: its inliers are thresholded, the oracle's are exact); the target is the
  // mean rotation error over the pairs (single pairs with a rotation-translation ambiguity exceed
  // 0.1 degree even for the oracle).
  std::mt19937_64 rng(31);
  double worst_rot = 0, sum_rot = 0, sum_oracle = 0;
  const int cases = badet::test::num_cases(5);
  for (int c = 0; c < cases; ++c) {
    const Scene s = random_scene(rng, 200);
    const auto p = scene_problem(rng, s, 0.5, 0.5);
    RansacOptions o;
    o.threshold = 1.5;
    const auto r = find_essential(p.x1, p.x2, camera, camera, o);
    REQUIRE(r.ok());
    Points n1, n2;
    std::vector<int> truth;
    normalised_views(p, n1, n2, truth);
    const EssentialEstimator est(n1, n2);
    RelativePose oracle{badet::SO3<double>::hat(s.t) * s.R, s.R, s.t};
    REQUIRE(est.polish(truth, std::vector<double>(truth.size(), 1.0), oracle));
    const double rot = rotation_error_deg(r.model.R, s.R);
    const double oracle_rot = rotation_error_deg(oracle.R, s.R);
    CAPTURE(oracle_rot);
    CHECK(rot < 1.5 * oracle_rot + 0.03);
    worst_rot = std::max(worst_rot, rot);
    sum_rot += rot;
    sum_oracle += oracle_rot;
    CHECK(angle_deg(r.model.t, s.t) < 2.0);
    CHECK(recall_precision(r.inlier_mask, p.is_inlier).first > 0.95);
  }
  MESSAGE("essential, 50% outliers, 0.5 px, " << cases << " pairs: mean rotation error " << sum_rot / cases
                                              << " deg (oracle " << sum_oracle / cases << "), worst " << worst_rot);
  CHECK(sum_rot / cases < 0.1);
}

TEST_CASE("upright essential: the 3-point solver has the true pose among its solutions (zero, tiny, random yaw)") {
  std::mt19937_64 rng(37);
  for (int c = 0; c < badet::test::num_cases(30); ++c) {
    const double yaw = c == 0 ? 0.0 : c == 1 ? 1e-7 : uniform(rng, -1.2, 1.2);
    CAPTURE(yaw);
    const Scene s = random_upright_scene(rng, 3, yaw);
    Points x1, x2;
    exact_views(s, x1, x2);
    const UprightEssentialEstimator est(x1, x2);
    std::array<RelativePose, UprightEssentialEstimator::max_models> out;
    const std::array<int, 3> idx = {0, 1, 2};
    const int k = est.minimal_solve(idx, out.data());
    REQUIRE(k >= 1);
    double best_rot = 1e9, best_t = 1e9;
    for (int j = 0; j < k; ++j) {
      const auto& pose = out[static_cast<std::size_t>(j)];
      CHECK((pose.E - badet::SO3<double>::hat(pose.t) * pose.R).norm() < 1e-9);
      CHECK((pose.R * Vec3::UnitY() - Vec3::UnitY()).norm() < 1e-12);  // a rotation about y
      CHECK((pose.R.transpose() * pose.R - Mat3::Identity()).norm() < 1e-12);
      CHECK(est.count_in_front(pose, idx) == 3);
      for (int i = 0; i < 3; ++i) CHECK(std::sqrt(est.squared_residual(pose, i)) < 1e-8);
      if (rotation_error_deg(pose.R, s.R) < best_rot) {
        best_rot = rotation_error_deg(pose.R, s.R);
        best_t = angle_deg(pose.t, s.t);
      }
    }
    CHECK(best_rot < 1e-6);
    CHECK(best_t < 1e-5);
  }
}

TEST_CASE("upright essential: the linear refit is exact on noise-free data from a wrong start, polish keeps it") {
  std::mt19937_64 rng(43);
  for (int c = 0; c < badet::test::num_cases(10); ++c) {
    const Scene s = random_upright_scene(rng, 40, uniform(rng, -0.8, 0.8));
    Points x1, x2;
    exact_views(s, x1, x2);
    const UprightEssentialEstimator est(x1, x2);
    std::vector<int> all(40);
    for (int i = 0; i < 40; ++i) all[static_cast<std::size_t>(i)] = i;
    const std::vector<double> w(40, 1.0);
    RelativePose start;
    start.R = badet::SO3<double>::rot_y(0.3).matrix() * s.R;
    start.t = (s.t + Vec3(0.2, -0.1, 0.1)).normalized();
    start.E = badet::SO3<double>::hat(start.t) * start.R;
    RelativePose m = start;
    REQUIRE(est.refit(all, w, m));
    CHECK(rotation_error_deg(m.R, s.R) < 1e-7);
    CHECK(angle_deg(m.t, s.t) < 1e-6);
    REQUIRE(est.polish(all, w, m));
    CHECK(rotation_error_deg(m.R, s.R) < 1e-7);
    CHECK(est.count_in_front(m, all) == 40);
    CHECK_FALSE(est.refit(std::span(all).first(4), w, m));
  }
}

TEST_CASE("upright essential RANSAC at 50% outliers and 0.5 px: near the oracle's cost, fewer samples than 5-point") {
  // The oracle: the upright Sampson refinement started from the true pose on the true inliers.
  // RANSAC's thresholded inliers include the few outliers that fall inside the threshold, so its
  // cost on the true inliers may exceed the oracle's a little (measured: at most 14% here).
  std::mt19937_64 rng(41);
  long upright_iterations = 0, general_iterations = 0;
  double sum_rot = 0, sum_general = 0, sum_oracle = 0;
  const int cases = badet::test::num_cases(8);
  for (int c = 0; c < cases; ++c) {
    const Scene s = random_upright_scene(rng, 200, uniform(rng, -0.3, 0.3));
    const auto p = scene_problem(rng, s, 0.5, 0.5);
    RansacOptions o;
    o.threshold = 1.5;
    const auto r = find_upright_essential(p.x1, p.x2, camera, camera, o);
    const auto g = find_essential(p.x1, p.x2, camera, camera, o);
    REQUIRE(r.ok());
    REQUIRE(g.ok());
    CHECK((r.model.R * Vec3::UnitY() - Vec3::UnitY()).norm() < 1e-12);
    Points n1, n2;
    std::vector<int> truth;
    normalised_views(p, n1, n2, truth);
    const UprightEssentialEstimator est(n1, n2);
    RelativePose oracle{badet::SO3<double>::hat(s.t) * s.R, s.R, s.t};
    REQUIRE(est.polish(truth, std::vector<double>(truth.size(), 1.0), oracle));
    auto cost_on_truth = [&](const RelativePose& m) {
      double sum = 0;
      for (int i : truth) sum += est.squared_residual(m, i);
      return sum;
    };
    CHECK(cost_on_truth(r.model) <= 1.25 * cost_on_truth(oracle));
    CHECK(angle_deg(r.model.t, s.t) < 2.0);
    CHECK(recall_precision(r.inlier_mask, p.is_inlier).first > 0.95);
    sum_rot += rotation_error_deg(r.model.R, s.R);
    sum_oracle += rotation_error_deg(oracle.R, s.R);
    sum_general += rotation_error_deg(g.model.R, s.R);
    upright_iterations += r.stats.iterations;
    general_iterations += g.stats.iterations;
  }
  MESSAGE("50% outliers, 0.5 px, " << cases << " upright pairs: mean rotation error upright " << sum_rot / cases
                                   << " deg (oracle " << sum_oracle / cases << "), 5-point " << sum_general / cases
                                   << "; RANSAC iterations " << upright_iterations << " vs " << general_iterations);
  CHECK(sum_rot / cases < 0.1);
  CHECK(2 * upright_iterations < general_iterations);
}

TEST_CASE("RANSAC is deterministic for a seed") {
  std::mt19937_64 rng(37);
  const auto p = homography_problem(rng, random_homography(rng), 200, 0.5, 1.0);
  RansacOptions o;
  o.seed = 7;
  const auto a = find_homography(p.x1, p.x2, o);
  const auto b = find_homography(p.x1, p.x2, o);
  CHECK(a.model == b.model);
  CHECK(a.inlier_mask == b.inlier_mask);
  CHECK(a.stats.iterations == b.stats.iterations);
  o.seed = 8;
  const auto c = find_homography(p.x1, p.x2, o);
  REQUIRE(c.ok());
  CHECK(mean_transfer_error(c.model, p.clean1, p.clean2) < 0.5);
}

/// A 1D location model (m = 3) that records every sample it is given and can refuse them all.
struct RecordingEstimator {
  using Model = double;
  static constexpr int sample_size = 3;
  static constexpr int max_models = 1;
  std::vector<double> x;
  bool degenerate = false;
  mutable std::vector<std::array<int, 3>> samples;
  int num_data() const { return static_cast<int>(x.size()); }
  int minimal_solve(std::span<const int> s, Model* out) const {
    samples.push_back({s[0], s[1], s[2]});
    if (degenerate) return 0;
    out[0] = (x[static_cast<std::size_t>(s[0])] + x[static_cast<std::size_t>(s[1])] + x[static_cast<std::size_t>(s[2])]) / 3;
    return 1;
  }
  double squared_residual(const Model& m, int i) const { return (x[static_cast<std::size_t>(i)] - m) * (x[static_cast<std::size_t>(i)] - m); }
};

TEST_CASE("few data: every distinct minimal sample is drawn once, in PROSAC order when a quality order is given") {
  for (int n : {3, 4, 7, 12}) {
    CAPTURE(n);
    RecordingEstimator est;
    est.x.assign(static_cast<std::size_t>(n), 0.0);
    est.degenerate = true;  // no model: the loop would otherwise run to max_iterations
    std::vector<int> order(static_cast<std::size_t>(n));
    for (int i = 0; i < n; ++i) order[static_cast<std::size_t>(i)] = n - 1 - i;  // best first: the last datum
    for (bool prosac : {false, true}) {
      CAPTURE(prosac);
      est.samples.clear();
      const auto r = ransac(est, RansacOptions{}, prosac ? std::span<const int>(order) : std::span<const int>());
      CHECK(r.stats.status == RansacStatus::no_model);
      CHECK(r.stats.exhaustive);
      const int combos = n * (n - 1) * (n - 2) / 6;
      CHECK(r.stats.iterations == combos);
      // The brute-force oracle: the recorded samples are exactly the 3-subsets, each once.
      std::vector<std::array<int, 3>> seen = est.samples;
      for (auto& smp : seen) std::sort(smp.begin(), smp.end());
      std::sort(seen.begin(), seen.end());
      CHECK(std::adjacent_find(seen.begin(), seen.end()) == seen.end());
      CHECK(static_cast<int>(seen.size()) == combos);
      if (prosac) {
        // PROSAC's order: the worst rank of a sample never decreases.
        std::vector<int> rank(static_cast<std::size_t>(n));
        for (int k = 0; k < n; ++k) rank[static_cast<std::size_t>(order[static_cast<std::size_t>(k)])] = k;
        int prev = -1;
        bool monotone = true;
        for (const auto& smp : est.samples) {
          int worst = 0;
          for (int i : smp) worst = std::max(worst, rank[static_cast<std::size_t>(i)]);
          monotone = monotone && worst >= prev;
          prev = worst;
        }
        CHECK(monotone);
      }
    }
  }
  // Above the bound the sampler is random: C(40, 3) = 9880 < 10000 <= C(41, 3) = 10660.
  RecordingEstimator est;
  est.degenerate = true;
  est.x.assign(41, 0.0);
  const auto r = ransac(est);
  CHECK_FALSE(r.stats.exhaustive);
  CHECK(r.stats.iterations == 10000);
  est.x.assign(40, 0.0);
  CHECK(ransac(est).stats.iterations == 9880);
}

TEST_CASE("few data: the only all-inlier sample among 8 points is found, for every seed") {
  // 4 inliers at 0 and 4 outliers far apart: 1 of the C(8, 3) = 56 samples is all inliers
  // (C(4, 3) = 4 of them, in fact), and enumeration finds one whatever the seed.
  RecordingEstimator est;
  est.x = {0.0, 100.0, 0.01, -250.0, -0.01, 400.0, 0.0, -600.0};
  RansacOptions o;
  o.threshold = 0.1;
  o.local_optimization = false;
  for (std::uint64_t seed = 0; seed < 20; ++seed) {
    o.seed = seed;
    std::vector<int> inl;
    const auto r = ransac(est, o, {}, &inl);
    REQUIRE(r.ok());
    CHECK(r.stats.exhaustive);
    CHECK(inl == std::vector<int>{0, 2, 4, 6});
    CHECK(std::abs(r.model) < 0.01);
  }
}

TEST_CASE("PROSAC's samples follow Chum and Matas's growth function: the n-th best datum and m - 1 better ones") {
  // The oracle, written from the paper (Sec. 2.2, Algorithm 1) apart from the sampler:
  // T_m = T_N prod_{i<m} (m - i) / (N - i), T_{n+1} = T_n (n + 1) / (n + 1 - m),
  // T'_m = 1, T'_{n+1} = T'_n + ceil(T_{n+1} - T_n); sample t uses the smallest n with T'_n >= t.
  const int N = 60, m = 3;  // C(60, 3) = 34220 > max_iterations: the random sampler, not enumeration
  RecordingEstimator est;
  est.x.assign(static_cast<std::size_t>(N), 0.0);
  est.degenerate = true;  // every sample is drawn: no model stops the loop early
  std::vector<int> order(static_cast<std::size_t>(N)), rank(static_cast<std::size_t>(N));
  std::mt19937 rng(3);
  std::iota(order.begin(), order.end(), 0);
  std::shuffle(order.begin(), order.end(), rng);
  for (int k = 0; k < N; ++k) rank[static_cast<std::size_t>(order[static_cast<std::size_t>(k)])] = k;
  RansacOptions o;
  o.max_iterations = 30000;
  o.prosac_max_samples = 20000;  // growth reaches all N data, then 10000 or so uniform samples
  const auto r = ransac(est, o, order);
  REQUIRE(r.stats.iterations == o.max_iterations);
  REQUIRE(static_cast<int>(est.samples.size()) == o.max_iterations);
  double Tn = o.prosac_max_samples, Tn_prime = 1;
  for (int i = 0; i < m; ++i) Tn *= static_cast<double>(m - i) / (N - i);
  int n = m, wrong = 0, reached_all = 0;
  for (int t = 1; t <= o.max_iterations; ++t) {
    while (Tn_prime < t && n < N) {
      const double next = Tn * (n + 1) / (n + 1 - m);
      Tn_prime += std::ceil(next - Tn);
      Tn = next;
      ++n;
    }
    std::array<int, 3> ranks{};
    for (int j = 0; j < m; ++j) ranks[static_cast<std::size_t>(j)] = rank[static_cast<std::size_t>(est.samples[static_cast<std::size_t>(t - 1)][static_cast<std::size_t>(j)])];
    std::sort(ranks.begin(), ranks.end());
    const bool distinct = ranks[0] < ranks[1] && ranks[1] < ranks[2];
    if (n == N && Tn_prime < t) {
      ++reached_all;  // uniform over all data
      wrong += distinct ? 0 : 1;
    } else {
      wrong += distinct && ranks[2] == n - 1 ? 0 : 1;  // the n-th best and m - 1 better ones
    }
  }
  CHECK(wrong == 0);
  CHECK(reached_all > 0);
  CHECK(n == N);
}

TEST_CASE("PROSAC with a good quality order finds the model within a budget that uniform sampling misses") {
  // 80% outliers: uniform sampling needs about 1 / 0.2^4 = 625 samples per all-inlier sample.
  // With 30 samples, uniform sampling almost surely fails (probability of success about 5%, so
  // over 5 seeds all five succeed with probability 3e-7), while PROSAC samples the best-ranked
  // points first, most of which are inliers.
  std::mt19937_64 rng(41);
  const auto p = homography_problem(rng, random_homography(rng), 500, 0.8, 0.5);
  std::vector<double> quality;
  std::normal_distribution<double> n(0, 1);
  for (int in : p.is_inlier) quality.push_back(n(rng) + (in ? 2.0 : 0.0));
  RansacOptions o;
  o.max_iterations = 30;
  int uniform_good = 0, prosac_good = 0;
  for (std::uint64_t seed = 0; seed < 5; ++seed) {
    o.seed = seed;
    const auto u = find_homography(p.x1, p.x2, o);
    const auto q = find_homography(p.x1, p.x2, o, quality);
    uniform_good += u.ok() && mean_transfer_error(u.model, p.clean1, p.clean2) < 0.3 ? 1 : 0;
    prosac_good += q.ok() && mean_transfer_error(q.model, p.clean1, p.clean2) < 0.3 ? 1 : 0;
  }
  CHECK(prosac_good == 5);
  CHECK(uniform_good < 5);
}

TEST_CASE("MAGSAC++ scoring recovers the model as well") {
  std::mt19937_64 rng(43);
  const Mat3 H = random_homography(rng);
  const auto p = homography_problem(rng, H, 300, 0.5, 1.0);
  RansacOptions o;
  o.scoring = Scoring::magsac;
  const auto r = find_homography(p.x1, p.x2, o);
  REQUIRE(r.ok());
  CHECK(mean_transfer_error(r.model, p.clean1, p.clean2) < 0.5);
}

TEST_CASE("degenerate input gives a status, not a crash") {
  std::mt19937_64 rng(47);
  // Fewer points than the minimal sample.
  Points few1 = {Vec2(0, 0), Vec2(1, 0), Vec2(0, 1)}, few2 = few1;
  CHECK(find_homography(few1, few2).stats.status == RansacStatus::too_few_data);
  CHECK(find_fundamental(few1, few2).stats.status == RansacStatus::too_few_data);
  CHECK(find_essential(few1, few2, camera, camera).stats.status == RansacStatus::too_few_data);
  CHECK(find_homography(Points{}, Points{}).stats.status == RansacStatus::too_few_data);
  // All points collinear in both images. Fuzzing found such input running all max_iterations
  // samples (about 50 ms a call for the fundamental matrix): it now ends before the first.
  Points line1, line2;
  for (int i = 0; i < 50; ++i) {
    line1.emplace_back(10.0 * i, 2.0 * i + 5);
    line2.emplace_back(8.0 * i + 3, 1.5 * i);
  }
  const auto expect_degenerate = [](const auto& r, const std::string& what) {
    CAPTURE(what);
    CHECK(r.stats.status == RansacStatus::degenerate_data);
    CHECK(r.stats.iterations == 0);
    CHECK(std::count(r.inlier_mask.begin(), r.inlier_mask.end(), 1) == 0);
  };
  expect_degenerate(find_homography(line1, line2), "find_homography line1, line2");
  expect_degenerate(find_fundamental(line1, line2), "find_fundamental line1, line2");
  // The calibrated estimators leave collinear points to their samples.
  RansacOptions few;
  few.max_iterations = 500;
  CHECK(find_essential(line1, line2, camera, camera, few).stats.status == RansacStatus::no_model);
  CHECK(find_upright_essential(line1, line2, camera, camera, few).stats.status != RansacStatus::degenerate_data);
  // Collinear in one image only, and far from the origin (rounding of the coordinates).
  Points spread2 = line2, far1;
  for (int i = 0; i < 50; ++i) {
    spread2[static_cast<std::size_t>(i)].y() += 7.0 * (i % 5);
    far1.emplace_back(1e6 + 0.1 * i, 2e6 + 0.3 * i);
  }
  expect_degenerate(find_fundamental(line1, spread2), "find_fundamental line1, spread2");
  expect_degenerate(find_homography(far1, spread2), "find_homography far1, spread2");
  // Every point the same.
  const Points same1(40, Vec2(3, 4)), same2(40, Vec2(5, 6));
  expect_degenerate(find_homography(same1, same2), "find_homography same1, same2");
  expect_degenerate(find_fundamental(same1, same2), "find_fundamental same1, same2");
  expect_degenerate(find_essential(same1, same2, camera, camera), "find_essential same1, same2");
  // Duplicated points: 5 distinct correspondences repeated; a homography needs 4 but no
  // fundamental matrix is determined by 5.
  const Scene s = random_scene(rng, 5);
  const auto base = scene_problem(rng, s, 0, 0);
  Problem dup;
  for (int r = 0; r < 10; ++r) {
    dup.x1.insert(dup.x1.end(), base.x1.begin(), base.x1.end());
    dup.x2.insert(dup.x2.end(), base.x2.begin(), base.x2.end());
  }
  expect_degenerate(find_fundamental(dup.x1, dup.x2), "find_fundamental dup.x1, dup.x2");
  CHECK(find_homography(dup.x1, dup.x2).stats.status != RansacStatus::degenerate_data);
  // Degenerate samples of non-degenerate data still give no_model: every sample rejected.
  Points bent1 = line1, bent2 = line2;
  bent1.emplace_back(0.0, 100.0);
  bent2.emplace_back(0.0, 100.0);
  RansacOptions o;
  o.max_iterations = 200;
  const auto hb = find_homography(bent1, bent2, o);
  CHECK(hb.stats.status == RansacStatus::no_model);
  CHECK(hb.stats.degenerate_samples == hb.stats.iterations);
}

TEST_CASE("invalid input throws std::invalid_argument naming the argument") {
  Points a(10, Vec2(1, 2)), b(9, Vec2(1, 2));
  CHECK(invalid_argument_message([&] { find_homography(a, b); }).find("x1 and x2") != std::string::npos);
  b.resize(10, Vec2(1, 2));
  a[3] = Vec2(std::numeric_limits<double>::quiet_NaN(), 0);
  CHECK(invalid_argument_message([&] { find_fundamental(a, b); }).find("x1[3]") != std::string::npos);
  a[3] = Vec2(1, 2);
  b[7] = Vec2(0, std::numeric_limits<double>::infinity());
  CHECK(invalid_argument_message([&] { find_essential(a, b, camera, camera); }).find("x2[7]") != std::string::npos);
  b[7] = Vec2(1, 2);
  RansacOptions o;
  o.threshold = -1;
  CHECK(invalid_argument_message([&] { find_homography(a, b, o); }).find("threshold") != std::string::npos);
  o = RansacOptions{};
  o.confidence = 1.0;
  CHECK(invalid_argument_message([&] { find_homography(a, b, o); }).find("confidence") != std::string::npos);
  o = RansacOptions{};
  o.min_iterations = 10;
  o.max_iterations = 5;
  std::string why;
  CHECK_FALSE(o.is_valid(&why));
  CHECK(why.find("min_iterations") != std::string::npos);
  const std::vector<double> quality(3, 1.0);
  CHECK(invalid_argument_message([&] { find_homography(a, b, {}, quality); }).find("quality") != std::string::npos);
  const HomographyEstimator est(a, b);
  Ransac<HomographyEstimator> r;
  const std::vector<int> not_a_permutation = {0, 1, 2, 3, 4, 5, 6, 7, 8, 8};
  CHECK(invalid_argument_message([&] { r.run(est, not_a_permutation); }).find("permutation") != std::string::npos);
  CHECK(invalid_argument_message([&] { find_essential(a, b, badet::PinholeCamera<double>{}, {-1.0, 1.0, 0.0, 0.0}); })
            .find("fx") != std::string::npos);
}
