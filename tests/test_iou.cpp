#include <doctest/doctest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <numbers>
#include <random>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

#include "badet/geometry/iou.hpp"
#include "test_util.hpp"

namespace {

using badet::Box2D;
using badet::Box3D;
using Vec2 = Eigen::Vector2d;
using Vec3 = Eigen::Vector3d;
constexpr double pi = std::numbers::pi;

using badet::test::invalid_argument_message;

double uniform(std::mt19937_64& rng, double lo, double hi) {
  return std::uniform_real_distribution<double>(lo, hi)(rng);
}

Box3D<double> random_box(std::mt19937_64& rng) {
  const double z = uniform(rng, 5, 60), y = uniform(rng, 0, 2.5);  // z, y, x (see test_util.hpp)
  return Box3D<double>{Vec3(uniform(rng, -20, 20), y, z),
                       uniform(rng, 0.5, 6), uniform(rng, 0.4, 3), uniform(rng, 0.5, 3),
                       uniform(rng, -pi, pi)};
}

/// Random pair of one of the kinds the oracle tests cover; kind = index % 10.
std::pair<Box3D<double>, Box3D<double>> random_pair(std::mt19937_64& rng, int index) {
  const Box3D<double> a = random_box(rng);
  Box3D<double> b = random_box(rng);
  const double c = std::cos(a.yaw);
  const double s = std::sin(a.yaw);
  const Vec3 ax(c, 0, -s);  // object x axis of a in the camera frame
  const Vec3 az(s, 0, c);   // object z axis
  switch (index % 10) {
    case 0:  // identical
      b = a;
      break;
    case 1: {  // disjoint: apart in BEV, or stacked with a vertical gap
      if (index % 20 < 10) {
        const double ra = std::hypot(a.l, a.w) / 2;
        const double rb = std::hypot(b.l, b.w) / 2;
        const double phi = uniform(rng, -pi, pi);
        const double d = ra + rb + uniform(rng, 0.01, 3);
        b.center = a.center + Vec3(d * std::cos(phi), uniform(rng, -1, 1), d * std::sin(phi));
      } else {
        const double dz = uniform(rng, -0.5, 0.5);  // z before x (see test_util.hpp)
        b.center = a.center + Vec3(uniform(rng, -0.5, 0.5), 0, dz);
        b.center.y() = a.center.y() - (a.h + b.h) / 2 - uniform(rng, 0.01, 1);
      }
      break;
    }
    case 2:  // touching: sharing (part of) a side face, or stacked with no gap
      if (index % 20 < 10) {
        b.yaw = a.yaw;
        b.center = a.center + (a.l + b.l) / 2 * ax + uniform(rng, -0.3, 0.3) * a.w * az;
        b.center.y() = a.center.y() + uniform(rng, -0.3, 0.3) * a.h;
      } else {
        const double dz = uniform(rng, -0.5, 0.5);  // z before x (see test_util.hpp)
        b.center = a.center + Vec3(uniform(rng, -0.5, 0.5), 0, dz);
        b.center.y() = a.center.y() + (a.h + b.h) / 2;
      }
      break;
    case 3:  // rotated by 90 degrees: same box, or same centre with other dimensions
      if (index % 20 < 10) {
        b = a;
      } else {
        const double dy = uniform(rng, -0.3, 0.3);  // y before x (see test_util.hpp)
        b.center = a.center + Vec3(uniform(rng, -0.3, 0.3), dy, 0);
      }
      b.yaw = badet::wrap_angle(a.yaw + pi / 2);
      break;
    case 4:  // vertically contained: b's vertical extent inside a's (half the time as (b, a))
      b.h = a.h * uniform(rng, 0.2, 0.9);
      b.center = a.center + uniform(rng, -0.4, 0.4) * a.l * ax + uniform(rng, -0.4, 0.4) * a.w * az;
      b.center.y() = a.center.y() + uniform(rng, -0.5, 0.5) * (a.h - b.h);
      break;
    default:  // random overlapping: b near a, with its own size and yaw
      b.l = a.l * uniform(rng, 0.5, 1.5);
      b.w = a.w * uniform(rng, 0.5, 1.5);
      b.h = a.h * uniform(rng, 0.5, 1.5);
      b.center = a.center + uniform(rng, -0.5, 0.5) * a.l * ax +
                 uniform(rng, -0.5, 0.5) * a.w * az + Vec3(0, uniform(rng, -0.4, 0.4) * a.h, 0);
      break;
  }
  if (index % 20 >= 10 && index % 10 == 4) return {b, a};
  return {a, b};
}

/// The affine map u -> M u + t from the unit cube [0, 1)^3 onto the box `from`, written in the
/// object frame of the box `to` (axes x, y, z = length, height, width): the sample of `from` at u
/// is inside `to` iff |M u + t| <= half componentwise. Built from Box3D::rotation only.
struct UnitCubeInBox {
  Eigen::Matrix3d M;
  Vec3 t;
  Vec3 half;
  UnitCubeInBox(const Box3D<double>& from, const Box3D<double>& to) {
    const Eigen::Matrix3d R = to.rotation().transpose() * from.rotation();
    const Vec3 size(from.l, from.h, from.w);
    M = R * size.asDiagonal();
    t = to.rotation().transpose() * (from.center - to.center) - R * (size / 2);
    half = Vec3(to.l, to.h, to.w) / 2;
  }
  /// The camera-frame point of `from` at u, for checking the map against Box3D::contains.
  static Vec3 sample_point(const Box3D<double>& from, const Vec3& u) {
    const Vec3 size(from.l, from.h, from.w);
    return from.rotation() * (size.cwiseProduct(u) - size / 2) + from.center;
  }
};

/// SplitMix64: a small, fast generator for the oracle's sample stream (seeded per pair from an
/// mt19937_64), cheap enough for the 2e8 samples of one run.
struct SplitMix64 {
  std::uint64_t state;
  std::uint64_t operator()() {
    std::uint64_t z = (state += 0x9e3779b97f4a7c15ULL);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
    return z ^ (z >> 31);
  }
};

/// Uniform in (0, 1) from a `bits`-bit integer: the centre of its cell.
double unit(std::uint64_t k, int bits) {
  const auto cells = static_cast<double>(1ULL << bits);
  return (static_cast<double>(static_cast<std::int64_t>(k)) + 0.5) / cells;
}

/// Monte-Carlo 3D IoU: sample uniformly inside the smaller-volume box, count the fraction f
/// inside the other; I = f V_small. Each sample takes three 21-bit uniforms from one draw.
double mc_iou_3d(const Box3D<double>& a, const Box3D<double>& b, int samples, std::uint64_t seed) {
  SplitMix64 rng{seed};
  const bool a_small = a.volume() <= b.volume();
  const UnitCubeInBox map(a_small ? a : b, a_small ? b : a);
  const double m00 = map.M(0, 0), m01 = map.M(0, 1), m02 = map.M(0, 2);
  const double m10 = map.M(1, 0), m11 = map.M(1, 1), m12 = map.M(1, 2);
  const double m20 = map.M(2, 0), m21 = map.M(2, 1), m22 = map.M(2, 2);
  const double t0 = map.t[0], t1 = map.t[1], t2 = map.t[2];
  const double h0 = map.half[0], h1 = map.half[1], h2 = map.half[2];
  constexpr std::uint64_t mask = (1ULL << 21) - 1;
  int inside = 0;
  for (int i = 0; i < samples; ++i) {
    const std::uint64_t x = rng();
    const double u0 = unit(x >> 43, 21);
    const double u1 = unit((x >> 22) & mask, 21);
    const double u2 = unit((x >> 1) & mask, 21);
    const double q0 = m00 * u0 + m01 * u1 + m02 * u2 + t0;
    const double q1 = m10 * u0 + m11 * u1 + m12 * u2 + t1;
    const double q2 = m20 * u0 + m21 * u1 + m22 * u2 + t2;
    inside += static_cast<int>(std::abs(q0) <= h0) & static_cast<int>(std::abs(q1) <= h1) &
              static_cast<int>(std::abs(q2) <= h2);
  }
  const double vs = std::min(a.volume(), b.volume());
  const double inter = vs * inside / samples;
  return inter / (a.volume() + b.volume() - inter);
}

/// Monte-Carlo BEV IoU, sampling inside the smaller footprint (the x and z rows of the map,
/// which do not depend on u1). Each sample takes two 32-bit uniforms from one draw.
double mc_iou_bev(const Box3D<double>& a, const Box3D<double>& b, int samples, std::uint64_t seed) {
  SplitMix64 rng{seed};
  const double area_a = a.l * a.w;
  const double area_b = b.l * b.w;
  const bool a_small = area_a <= area_b;
  const UnitCubeInBox map(a_small ? a : b, a_small ? b : a);
  const double m00 = map.M(0, 0), m02 = map.M(0, 2), m20 = map.M(2, 0), m22 = map.M(2, 2);
  const double t0 = map.t[0] + map.M(0, 1) / 2, t2 = map.t[2] + map.M(2, 1) / 2;
  const double h0 = map.half[0], h2 = map.half[2];
  int inside = 0;
  for (int i = 0; i < samples; ++i) {
    const std::uint64_t x = rng();
    const double u0 = unit(x >> 32, 32);
    const double u2 = unit(x & 0xffffffffULL, 32);
    const double q0 = m00 * u0 + m02 * u2 + t0;
    const double q2 = m20 * u0 + m22 * u2 + t2;
    inside += static_cast<int>(std::abs(q0) <= h0) & static_cast<int>(std::abs(q2) <= h2);
  }
  const double inter = std::min(area_a, area_b) * inside / samples;
  return inter / (area_a + area_b - inter);
}

/// The bottom corners of a box as BEV (x, z) points, from Box3D::corners (not bev_footprint).
std::array<Vec2, 4> bottom_corners_bev(const Box3D<double>& b) {
  const auto c = b.corners();
  std::array<Vec2, 4> out;
  for (int i = 0; i < 4; ++i) out[static_cast<std::size_t>(i)] = Vec2(c(0, i), c(2, i));
  return out;
}

/// Convex hull area by brute force: the directed segment (i, j) is a counter-clockwise hull edge
/// iff every other point is on its left or on the segment itself; the area is the sum over hull
/// edges of the triangles with the centroid of the points.
double brute_force_hull_area(const std::vector<Vec2>& input) {
  std::vector<Vec2> pts;
  double scale = 0;
  for (const Vec2& p : input) scale = std::max(scale, p.cwiseAbs().maxCoeff());
  const double dup_tol = 1e-12 * std::max(scale, 1.0);
  for (const Vec2& p : input) {
    const bool dup = std::any_of(pts.begin(), pts.end(),
                                 [&](const Vec2& q) { return (p - q).norm() <= dup_tol; });
    if (!dup) pts.push_back(p);
  }
  Vec2 lo = pts[0], hi = pts[0];
  Vec2 centroid = Vec2::Zero();
  for (const Vec2& p : pts) {
    lo = lo.cwiseMin(p);
    hi = hi.cwiseMax(p);
    centroid += p;
  }
  centroid /= static_cast<double>(pts.size());
  const double extent = (hi - lo).maxCoeff();
  const double side_tol = 1e-12 * extent * extent;
  const auto cross = [](const Vec2& u, const Vec2& v) { return u.x() * v.y() - u.y() * v.x(); };
  double area = 0;
  for (std::size_t i = 0; i < pts.size(); ++i) {
    for (std::size_t j = 0; j < pts.size(); ++j) {
      if (i == j) continue;
      const Vec2 e = pts[j] - pts[i];
      bool edge = true;
      for (std::size_t k = 0; k < pts.size() && edge; ++k) {
        if (k == i || k == j) continue;
        const Vec2 r = pts[k] - pts[i];
        const double side = cross(e, r);
        if (side < -side_tol) {
          edge = false;
        } else if (side <= side_tol) {
          const double t = e.dot(r) / e.squaredNorm();  // collinear: must lie on the segment
          if (t < 0 || t > 1) edge = false;
        }
      }
      if (edge) area += std::abs(cross(pts[i] - centroid, pts[j] - centroid)) / 2;
    }
  }
  return area;
}

double hull_area_oracle(const Box3D<double>& a, const Box3D<double>& b) {
  std::vector<Vec2> pts;
  for (const Vec2& p : bottom_corners_bev(a)) pts.push_back(p);
  for (const Vec2& p : bottom_corners_bev(b)) pts.push_back(p);
  return brute_force_hull_area(pts);
}

/// GIoU from an IoU, the oracle hull and the vertical extent of the union.
double giou_from(const Box3D<double>& a, const Box3D<double>& b, double iou, double hull_area) {
  const double va = a.volume();
  const double vb = b.volume();
  const double inter = iou * (va + vb) / (1 + iou);
  const double uni = va + vb - inter;
  const double height = std::max(a.center.y() + a.h / 2, b.center.y() + b.h / 2) -
                        std::min(a.center.y() - a.h / 2, b.center.y() - b.h / 2);
  const double enclosing = hull_area * height;
  return iou - (enclosing - uni) / enclosing;
}

Box3D<double> axis_box(double x, double y, double z, double l, double w, double h, double yaw = 0) {
  return Box3D<double>{Vec3(x, y, z), l, w, h, yaw};
}

}  // namespace

TEST_CASE("the oracle's point test agrees with Box3D::contains") {
  std::mt19937_64 rng(7);
  for (int n = 0; n < 40; ++n) {
    const auto [from, to] = random_pair(rng, 5 + n % 5);
    const UnitCubeInBox map(from, to);
    for (int i = 0; i < 500; ++i) {
      const Vec3 u = badet::test::draw<3>([&] { return uniform(rng, 0, 1); });
      const Vec3 p = UnitCubeInBox::sample_point(from, u);
      CHECK(from.contains(p));
      const Vec3 q = map.M * u + map.t;
      const bool inside = (q.cwiseAbs().array() <= map.half.array()).all();
      const double margin = ((q.cwiseAbs() - map.half).cwiseAbs()).minCoeff();
      if (margin > 1e-9) CHECK(inside == to.contains(p));
    }
    // The unit cube's corner (1, 1, 1) is corner 0 of `from` (+l/2, +h/2, +w/2).
    CHECK((UnitCubeInBox::sample_point(from, Vec3::Ones()) - from.corners().col(0)).norm() < 1e-12);
  }
}

TEST_CASE("bev_footprint is the counter-clockwise bottom face") {
  std::mt19937_64 rng(11);
  for (int n = 0; n < 50; ++n) {
    const Box3D<double> box = random_box(rng);
    const auto f = badet::bev_footprint(box);
    const auto c = bottom_corners_bev(box);
    CHECK((f[0] - c[1]).norm() < 1e-12);
    CHECK((f[1] - c[0]).norm() < 1e-12);
    CHECK((f[2] - c[3]).norm() < 1e-12);
    CHECK((f[3] - c[2]).norm() < 1e-12);
    double twice = 0;
    for (std::size_t i = 0; i < 4; ++i) {
      const Vec2& p = f[i];
      const Vec2& q = f[(i + 1) % 4];
      twice += p.x() * q.y() - p.y() * q.x();
    }
    CHECK(twice / 2 == doctest::Approx(box.l * box.w).epsilon(1e-9));
  }
}

TEST_CASE("iou_3d and iou_bev against a Monte-Carlo oracle") {
  const int pairs = badet::test::num_cases(1000);
  constexpr int samples = 100000;
  std::mt19937_64 rng(0x5eed1234ULL);
  std::mt19937_64 mc_rng(0xabcdef99ULL);
  int overlapping = 0;
  double max_err_3d = 0;
  double max_err_bev = 0;
  for (int i = 0; i < pairs; ++i) {
    const auto [a, b] = random_pair(rng, i);
    const double iou = badet::iou_3d(a, b);
    const double bev = badet::iou_bev(a, b);
    const double mc = mc_iou_3d(a, b, samples, mc_rng());
    const double mc_bev = mc_iou_bev(a, b, samples, mc_rng());
    INFO("pair ", i, " kind ", i % 10, ": iou_3d ", iou, " mc ", mc, ", iou_bev ", bev, " mc ",
         mc_bev);
    CHECK(std::abs(iou - mc) < 0.01);
    CHECK(std::abs(bev - mc_bev) < 0.01);
    CHECK(iou >= 0.0);
    CHECK(iou <= 1.0);
    CHECK(bev >= 0.0);
    CHECK(bev <= 1.0);
    // Symmetry.
    CHECK(badet::iou_3d(b, a) == doctest::Approx(iou).epsilon(1e-12));
    CHECK(badet::iou_bev(b, a) == doctest::Approx(bev).epsilon(1e-12));
    switch (i % 10) {
      case 0:
        CHECK(iou == doctest::Approx(1.0).epsilon(1e-12));
        CHECK(bev == doctest::Approx(1.0).epsilon(1e-12));
        break;
      case 1:
        CHECK(iou == 0.0);
        break;
      case 2:
        CHECK(std::abs(iou) < 1e-9);
        break;
      case 4:
        // Vertically contained: the 3D overlap is the BEV overlap times the smaller height.
        {
          const double inter = bev * (a.l * a.w + b.l * b.w) / (1 + bev) * std::min(a.h, b.h);
          CHECK(iou == doctest::Approx(inter / (a.volume() + b.volume() - inter)).epsilon(1e-9));
        }
        break;
      default:
        break;
    }
    if (mc > 0.05) ++overlapping;
    max_err_3d = std::max(max_err_3d, std::abs(iou - mc));
    max_err_bev = std::max(max_err_bev, std::abs(bev - mc_bev));
  }
  MESSAGE("max |iou_3d - mc| = ", max_err_3d, ", max |iou_bev - mc| = ", max_err_bev, " over ",
          pairs, " pairs; ", overlapping, " with IoU > 0.05");
  CHECK(overlapping > pairs / 2);
}

TEST_CASE("giou_3d against a brute-force hull") {
  const int pairs = badet::test::num_cases(1000);
  std::mt19937_64 rng(0x5eed1234ULL);  // the same pairs as the Monte-Carlo test
  for (int i = 0; i < pairs; ++i) {
    const auto [a, b] = random_pair(rng, i);
    const double iou = badet::iou_3d(a, b);
    const double giou = badet::giou_3d(a, b);
    const double hull = hull_area_oracle(a, b);
    std::array<Vec2, 8> pts;
    const auto fa = bottom_corners_bev(a);
    const auto fb = bottom_corners_bev(b);
    std::copy(fa.begin(), fa.end(), pts.begin());
    std::copy(fb.begin(), fb.end(), pts.begin() + 4);
    INFO("pair ", i, " kind ", i % 10, ": giou ", giou, " iou ", iou, " hull ", hull);
    CHECK(badet::detail::convex_hull_area(pts) == doctest::Approx(hull).epsilon(1e-9));
    CHECK(std::abs(giou - giou_from(a, b, iou, hull)) <= 1e-9);
    CHECK(giou <= iou + 1e-12);
    CHECK(giou > -1.0);
    CHECK(giou <= 1.0);
    CHECK(badet::giou_3d(b, a) == doctest::Approx(giou).epsilon(1e-12));
    if (i % 10 == 0) CHECK(giou == doctest::Approx(1.0).epsilon(1e-12));
  }
}

TEST_CASE("giou_3d properties") {
  const Box3D<double> a = axis_box(0, 1, 20, 4, 2, 1.5, 0.4);
  CHECK(badet::giou_3d(a, a) == doctest::Approx(1.0).epsilon(1e-12));

  // Far apart: the enclosing prism dwarfs the union.
  const Box3D<double> far = axis_box(1000, 1, 1020, 4, 2, 1.5, -1.0);
  const double g = badet::giou_3d(a, far);
  CHECK(badet::iou_3d(a, far) == 0.0);
  CHECK(g < -0.99);
  CHECK(g > -1.0);

  // Disjoint vertically only: IoU 0, GIoU < 0 from the vertical gap.
  Box3D<double> above = a;
  above.center.y() -= 3;
  CHECK(badet::iou_3d(a, above) == 0.0);
  CHECK(badet::giou_3d(a, above) < 0.0);
  CHECK(badet::giou_3d(a, above) == doctest::Approx(-1.5 / 4.5).epsilon(1e-12));

  // Vertically contained: the enclosing height is the larger height.
  std::mt19937_64 rng(3);
  for (int n = 0; n < 200; ++n) {
    Box3D<double> big = random_box(rng);
    Box3D<double> small = random_box(rng);
    small.h = big.h * uniform(rng, 0.1, 0.95);
    const double dz = uniform(rng, -3, 3);  // z before x (see test_util.hpp)
    small.center = big.center + Vec3(uniform(rng, -3, 3), 0, dz);
    small.center.y() = big.center.y() + uniform(rng, -0.5, 0.5) * (big.h - small.h);
    const double iou = badet::iou_3d(big, small);
    const double inter = iou * (big.volume() + small.volume()) / (1 + iou);
    const double uni = big.volume() + small.volume() - inter;
    const double enclosing = hull_area_oracle(big, small) * big.h;
    const double expected = iou - (enclosing - uni) / enclosing;
    CHECK(badet::giou_3d(big, small) == doctest::Approx(expected).epsilon(1e-9));
    CHECK(badet::giou_3d(small, big) == doctest::Approx(expected).epsilon(1e-9));
  }
}

TEST_CASE_TEMPLATE("giou_3d_upper_bound is an upper bound of giou_3d, informative for far pairs", T, float, double) {
  // The tracker skips a pair whose bound is below its GIoU threshold, so the bound must never
  // fall below the GIoU it stands for: random pairs at every distance (random_box spreads them
  // over 40 x 55 m), shapes from flat to tall, both orders.
  std::mt19937_64 rng(41);
  int bounded = 0, far_below = 0;
  for (int n = 0; n < badet::test::num_cases(20000); ++n) {
    const Box3D<double> a = random_box(rng);
    Box3D<double> b = random_box(rng);
    if (n % 2 == 0) {
      const double dz = uniform(rng, -12, 12), dy = uniform(rng, -2, 2);  // z, y, x (see test_util.hpp)
      b.center = a.center + Vec3(uniform(rng, -12, 12), dy, dz);
    }
    const badet::detail::PreparedBox<T> pa(a.template cast<T>()), pb(b.template cast<T>());
    const T bound = badet::detail::giou_3d_upper_bound(pa, pb);
    CHECK(bound == badet::detail::giou_3d_upper_bound(pb, pa));
    const double g = badet::giou_3d(a, b);
    CAPTURE(n);
    CAPTURE(g);
    CHECK(static_cast<double>(bound) >= g - (std::is_same_v<T, float> ? 1e-4 : 1e-12));
    if (bound < T(1)) {
      ++bounded;
      CHECK(badet::iou_3d(a, b) == 0.0);
      if (bound < T(-0.5)) ++far_below;
    }
  }
  // Most random pairs are disjoint and far: the bound rules out a GIoU of -0.5 for most of them.
  MESSAGE("pairs with a bound: " << bounded << ", below -0.5: " << far_below);
  CHECK(far_below > bounded / 2);
}

TEST_CASE_TEMPLATE("hand-computed IoUs", T, float, double) {
  using B = Box3D<T>;
  using V = typename B::Vector3;
  const T tol = std::is_same_v<T, float> ? T(1e-5) : T(1e-12);
  const B unit{V(T(0), T(0), T(0)), T(1), T(1), T(1), T(0)};

  // Unit cubes offset by half along x: 0.5 / 1.5.
  B shifted = unit;
  shifted.center.x() = T(0.5);
  CHECK(badet::iou_3d(unit, shifted) == doctest::Approx(T(1) / T(3)).epsilon(tol));
  CHECK(badet::iou_bev(unit, shifted) == doctest::Approx(T(1) / T(3)).epsilon(tol));
  // Offset along y (vertical) only: BEV identical, 3D 1/3.
  B lifted = unit;
  lifted.center.y() = T(-0.5);
  CHECK(badet::iou_bev(unit, lifted) == doctest::Approx(T(1)).epsilon(tol));
  CHECK(badet::iou_3d(unit, lifted) == doctest::Approx(T(1) / T(3)).epsilon(tol));

  // A square and itself rotated by 45 degrees: a regular octagon, IoU 1/sqrt(2).
  B turned = unit;
  turned.yaw = std::numbers::pi_v<T> / T(4);
  CHECK(badet::iou_bev(unit, turned) == doctest::Approx(std::sqrt(T(0.5))).epsilon(tol));
  CHECK(badet::iou_3d(unit, turned) == doctest::Approx(std::sqrt(T(0.5))).epsilon(tol));

  // Rotated by 90 degrees: a 4 x 2 box against itself turned is a 2 x 2 overlap, 4 / 12.
  const B rect{V(T(3), T(1), T(30)), T(4), T(2), T(1.5), T(0.3)};
  B rect90 = rect;
  rect90.yaw = rect.yaw + std::numbers::pi_v<T> / T(2);
  CHECK(badet::iou_bev(rect, rect90) == doctest::Approx(T(1) / T(3)).epsilon(tol));
  // Turned by a half turn: the same box.
  B rect180 = rect;
  rect180.yaw = rect.yaw + std::numbers::pi_v<T>;
  CHECK(badet::iou_3d(rect, rect180) == doctest::Approx(T(1)).epsilon(tol));

  // Identical, sharing a face, sharing an edge, contained.
  CHECK(badet::iou_3d(rect, rect) == doctest::Approx(T(1)).epsilon(tol));
  B next = rect;
  next.center += T(4) * V(std::cos(rect.yaw), T(0), -std::sin(rect.yaw));
  CHECK(std::abs(badet::iou_3d(rect, next)) < tol);
  CHECK(std::abs(badet::iou_bev(rect, next)) < tol);
  B diagonal = unit;
  diagonal.center = V(T(1), T(0), T(1));
  CHECK(badet::iou_bev(unit, diagonal) == T(0));
  B inner = unit;
  inner.l = inner.w = inner.h = T(0.5);
  CHECK(badet::iou_3d(unit, inner) == doctest::Approx(T(0.125)).epsilon(tol));
  CHECK(badet::iou_bev(unit, inner) == doctest::Approx(T(0.25)).epsilon(tol));
  CHECK(badet::giou_3d(unit, inner) == doctest::Approx(T(0.125)).epsilon(tol));
  // Far apart in z: disjoint.
  B away = unit;
  away.center.z() = T(5);
  CHECK(badet::iou_3d(unit, away) == T(0));
  // Enclosing box of two unit cubes at distance 2 along x is 3 x 1 x 1: GIoU = 0 - (3 - 2) / 3.
  B apart = unit;
  apart.center.x() = T(2);
  CHECK(badet::giou_3d(unit, apart) == doctest::Approx(T(-1) / T(3)).epsilon(tol));
}

TEST_CASE("float and double agree on random pairs") {
  std::mt19937_64 rng(99);
  for (int i = 0; i < 200; ++i) {
    const auto [a, b] = random_pair(rng, i);
    const auto af = a.cast<float>();
    const auto bf = b.cast<float>();
    CHECK(std::abs(badet::iou_3d(af, bf) - static_cast<float>(badet::iou_3d(a, b))) < 2e-4f);
    CHECK(std::abs(badet::iou_bev(af, bf) - static_cast<float>(badet::iou_bev(a, b))) < 2e-4f);
    CHECK(std::abs(badet::giou_3d(af, bf) - static_cast<float>(badet::giou_3d(a, b))) < 2e-4f);
  }
}

TEST_CASE_TEMPLATE("iou_2d", T, float, double) {
  using B = Box2D<T>;
  const B a{T(0), T(0), T(2), T(2)};
  CHECK(badet::iou_2d(a, a) == T(1));
  CHECK(badet::iou_2d(a, B{T(1), T(0), T(3), T(2)}) == doctest::Approx(T(1) / T(3)));
  CHECK(badet::iou_2d(a, B{T(1), T(1), T(3), T(3)}) == doctest::Approx(T(1) / T(7)));
  CHECK(badet::iou_2d(B{T(0), T(0), T(4), T(4)}, B{T(1), T(1), T(3), T(3)}) ==
        doctest::Approx(T(0.25)));
  CHECK(badet::iou_2d(a, B{T(2), T(0), T(4), T(2)}) == T(0));  // sharing an edge
  CHECK(badet::iou_2d(a, B{T(5), T(5), T(6), T(6)}) == T(0));
  CHECK(badet::iou_2d(B{T(1), T(1), T(1), T(1)}, B{T(1), T(1), T(1), T(1)}) == T(0));  // empty
  CHECK(badet::iou_2d(a, B{T(1), T(1), T(1), T(1)}) == T(0));
  CHECK(invalid_argument_message([&] { badet::iou_2d(a, B{T(3), T(0), T(1), T(2)}); }) ==
        "iou_2d: b.x2 must be >= b.x1");
  const T nan = std::numeric_limits<T>::quiet_NaN();
  CHECK(invalid_argument_message([&] { badet::iou_2d(B{nan, T(0), T(1), T(2)}, a); })
            .starts_with("iou_2d: a.x1 must be finite"));
}

TEST_CASE("pairwise_iou matches the single-pair functions") {
  std::mt19937_64 rng(5);
  std::vector<Box3D<double>> a, b;
  for (int i = 0; i < 7; ++i) {
    Box3D<double> box = random_box(rng);
    const double z = uniform(rng, 10, 16), y = uniform(rng, 0.5, 1.5);  // z, y, x (see test_util.hpp)
    box.center = Vec3(uniform(rng, -3, 3), y, z);
    a.push_back(box);
  }
  for (int i = 0; i < 5; ++i) {
    Box3D<double> box = random_box(rng);
    const double z = uniform(rng, 10, 16), y = uniform(rng, 0.5, 1.5);  // z, y, x (see test_util.hpp)
    box.center = Vec3(uniform(rng, -3, 3), y, z);
    b.push_back(box);
  }
  b.push_back(a[2]);
  using badet::IouMetric;
  for (const IouMetric m : {IouMetric::bev, IouMetric::iou_3d, IouMetric::giou_3d}) {
    const Eigen::MatrixXd M = badet::pairwise_iou<double>(a, b, m);
    REQUIRE(M.rows() == 7);
    REQUIRE(M.cols() == 6);
    int nonzero = 0;
    for (std::size_t i = 0; i < a.size(); ++i) {
      for (std::size_t j = 0; j < b.size(); ++j) {
        const double single = m == IouMetric::bev      ? badet::iou_bev(a[i], b[j])
                              : m == IouMetric::iou_3d ? badet::iou_3d(a[i], b[j])
                                                       : badet::giou_3d(a[i], b[j]);
        CHECK(M(static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(j)) ==
              doctest::Approx(single).epsilon(1e-14));
        if (badet::iou_3d(a[i], b[j]) > 0) ++nonzero;
      }
    }
    CHECK(nonzero > 6);
    CHECK(M(2, 5) == doctest::Approx(1.0).epsilon(1e-12));

    // Into a caller-owned block of a larger matrix.
    Eigen::MatrixXd big = Eigen::MatrixXd::Constant(9, 8, -7.0);
    badet::pairwise_iou<double>(a, b, m, big.block(1, 2, 7, 6));
    CHECK((big.block(1, 2, 7, 6) - M).cwiseAbs().maxCoeff() == 0.0);
    CHECK(big(0, 0) == -7.0);
    CHECK(big(8, 7) == -7.0);

    Eigen::MatrixXd wrong(6, 7);
    CHECK(invalid_argument_message([&] { badet::pairwise_iou<double>(a, b, m, wrong); }) ==
          "pairwise_iou: out must be 7 x 6, got 6 x 7");
  }

  // Empty inputs give empty matrices.
  const std::vector<Box3D<double>> none;
  CHECK(badet::pairwise_iou<double>(none, b, IouMetric::iou_3d).rows() == 0);
  CHECK(badet::pairwise_iou<double>(none, b, IouMetric::iou_3d).cols() == 6);
  CHECK(badet::pairwise_iou<double>(a, none, IouMetric::bev).cols() == 0);

  // Spans and float.
  std::vector<Box3D<float>> af;
  for (const auto& box : a) af.push_back(box.cast<float>());
  const std::span<const Box3D<float>> span_f(af);
  const Eigen::MatrixXf Mf = badet::pairwise_iou(span_f, span_f, IouMetric::iou_3d);
  CHECK(Mf.rows() == 7);
  CHECK(Mf.diagonal().minCoeff() == doctest::Approx(1.0f));

  // Invalid boxes anywhere are reported by index, before any output is written.
  std::vector<Box3D<double>> bad = b;
  bad[3].w = -1;
  Eigen::MatrixXd out = Eigen::MatrixXd::Constant(7, 6, -7.0);
  CHECK(invalid_argument_message(
            [&] { badet::pairwise_iou<double>(a, bad, IouMetric::bev, out); }) ==
        "pairwise_iou: b[3].w must be positive, got -1");
  CHECK(out.maxCoeff() == -7.0);
  bad = a;
  bad[6].yaw = std::numeric_limits<double>::infinity();
  CHECK(invalid_argument_message(
            [&] { badet::pairwise_iou<double>(bad, b, IouMetric::giou_3d); }) ==
        "pairwise_iou: a[6].yaw must be finite, got inf");
}

TEST_CASE("parse_iou_metric") {
  using badet::IouMetric;
  CHECK(badet::parse_iou_metric("iou_bev") == IouMetric::bev);
  CHECK(badet::parse_iou_metric("iou_3d") == IouMetric::iou_3d);
  CHECK(badet::parse_iou_metric("giou_3d") == IouMetric::giou_3d);
  for (const IouMetric m : {IouMetric::bev, IouMetric::iou_3d, IouMetric::giou_3d}) {
    CHECK(badet::parse_iou_metric(badet::iou_metric_name(m)) == m);
  }
  for (const char* name :
       {"", "bev", "iou", "3d", "IOU_3D", "iou_3d ", " giou_3d", "giou", "iou3d"}) {
    CHECK_FALSE(badet::parse_iou_metric(name).has_value());
  }
}

TEST_CASE("bad boxes throw std::invalid_argument naming the argument") {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  const Box3D<double> good = axis_box(0, 1, 10, 4, 2, 1.5, 0.2);

  Box3D<double> bad = good;
  bad.l = -1;
  CHECK(invalid_argument_message([&] { badet::iou_3d(bad, good); }) ==
        "iou_3d: a.l must be positive, got -1");
  CHECK(invalid_argument_message([&] { badet::iou_bev(good, bad); }) ==
        "iou_bev: b.l must be positive, got -1");
  CHECK(invalid_argument_message([&] { badet::giou_3d(good, bad); }) ==
        "giou_3d: b.l must be positive, got -1");

  const auto throws_everywhere = [&](const Box3D<double>& box) {
    CHECK_THROWS_AS(badet::iou_bev(box, good), std::invalid_argument);
    CHECK_THROWS_AS(badet::iou_3d(good, box), std::invalid_argument);
    CHECK_THROWS_AS(badet::giou_3d(box, good), std::invalid_argument);
    const std::vector<Box3D<double>> v{good, box};
    CHECK_THROWS_AS(badet::pairwise_iou<double>(v, v, badet::IouMetric::iou_3d),
                    std::invalid_argument);
  };
  bad = good;
  bad.w = 0;
  throws_everywhere(bad);
  bad = good;
  bad.h = nan;
  throws_everywhere(bad);
  bad = good;
  bad.l = inf;
  throws_everywhere(bad);
  bad = good;
  bad.center.x() = nan;
  throws_everywhere(bad);
  bad = good;
  bad.center.z() = -inf;
  throws_everywhere(bad);
  bad = good;
  bad.yaw = nan;
  throws_everywhere(bad);
  CHECK(invalid_argument_message([&] { badet::iou_3d(good, bad); })
            .starts_with("iou_3d: b.yaw must be finite"));
}

TEST_CASE("degenerate configurations stay in range and accurate") {
  std::mt19937_64 rng(21);
  for (int n = 0; n < 200; ++n) {
    Box3D<double> a = random_box(rng);
    const Vec3 ax(std::cos(a.yaw), 0, -std::sin(a.yaw));
    const Vec3 az(std::sin(a.yaw), 0, std::cos(a.yaw));
    INFO("case ", n, " box yaw ", a.yaw, " l ", a.l, " w ", a.w);

    // A square footprint turned by quarter turns, and any box turned by a half turn, is itself.
    Box3D<double> sq = a;
    sq.w = sq.l;
    for (const double k : {1.0, 2.0, 3.0, -1.0}) {
      Box3D<double> t = sq;
      t.yaw = sq.yaw + k * pi / 2;
      CHECK(badet::iou_bev(sq, t) == doctest::Approx(1.0).epsilon(1e-9));
      CHECK(badet::iou_3d(sq, t) == doctest::Approx(1.0).epsilon(1e-9));
      CHECK(badet::giou_3d(sq, t) == doctest::Approx(1.0).epsilon(1e-9));
    }
    Box3D<double> half_turn = a;
    half_turn.yaw += pi;
    CHECK(badet::iou_3d(a, half_turn) == doctest::Approx(1.0).epsilon(1e-9));

    // Tiny yaw differences.
    for (const double d : {1e-15, 1e-12, 1e-9}) {
      Box3D<double> t = a;
      t.yaw += d;
      const double iou = badet::iou_3d(a, t);
      CHECK(iou <= 1.0);
      CHECK(iou == doctest::Approx(1.0).epsilon(1e-6));
    }

    // Exactly flush along the length (shared side face) and just overlapping.
    Box3D<double> next = a;
    next.center = a.center + a.l * ax;
    CHECK(std::abs(badet::iou_bev(a, next)) < 1e-9);
    CHECK(std::abs(badet::iou_3d(a, next)) < 1e-9);
    CHECK(badet::giou_3d(a, next) == doctest::Approx(0.0).epsilon(1e-9).scale(1.0));
    next.center = a.center + a.l * (1 - 1e-6) * ax;
    CHECK(badet::iou_bev(a, next) == doctest::Approx(1e-6 / (2 - 1e-6)).epsilon(1e-4));

    // Corner to corner along the diagonal: BEV overlap 0.
    Box3D<double> diag = a;
    diag.center = a.center + a.l * ax + a.w * az;
    CHECK(std::abs(badet::iou_bev(a, diag)) < 1e-9);

    // Contained and flush against a side face and the top: IoU = ratio of volumes.
    Box3D<double> inner = a;
    inner.l = a.l / 2;
    inner.w = a.w / 3;
    inner.h = a.h / 2;
    inner.center = a.center + (a.l - inner.l) / 2 * ax + Vec3(0, -(a.h - inner.h) / 2, 0);
    CHECK(badet::iou_3d(a, inner) == doctest::Approx(1.0 / 12).epsilon(1e-9));
    CHECK(badet::iou_bev(inner, a) == doctest::Approx(1.0 / 6).epsilon(1e-9));
    CHECK(badet::giou_3d(a, inner) == doctest::Approx(1.0 / 12).epsilon(1e-9));

    // Cross shape: the same box turned by 90 degrees about its centre.
    Box3D<double> cross = a;
    cross.yaw = a.yaw + pi / 2;
    const double m = std::min(a.l, a.w);
    const double overlap = m * m;
    CHECK(badet::iou_bev(a, cross) ==
          doctest::Approx(overlap / (2 * a.l * a.w - overlap)).epsilon(1e-9));
  }
}

TEST_CASE_TEMPLATE("boxes at the ends of the valid range give exact overlaps; beyond it they are rejected", T, float, double) {
  using B = Box3D<T>;
  // Fuzzing found finite boxes of sizes near 1e-110 and 1e110 (double) whose IoU came out NaN,
  // or 0 for clearly overlapping boxes: their areas and volumes overflowed or underflowed.
  for (const T s : {B::kMinSize, T(1), B::kMaxMagnitude / T(4)}) {
    CAPTURE(s);
    for (const T c : {T(0), s, T(-2) * s}) {
      B a;
      a.center = typename B::Vector3(c, c, c);
      a.l = s;
      a.w = s;
      a.h = s;
      a.yaw = T(0.3);
      B b = a;
      b.center.x() += s / T(2);  // overlap: half the length
      const T bev = badet::iou_bev(a, b);
      const T iou = badet::iou_3d(a, b);
      const T giou = badet::giou_3d(a, b);
      CAPTURE(c);
      CHECK(badet::iou_3d(a, a) == doctest::Approx(1.0).epsilon(1e-5));
      CHECK(badet::giou_3d(a, a) == doctest::Approx(1.0).epsilon(1e-5));
      // Shifted by half a side along camera x, turned 0.3 rad: overlap computed at unit scale.
      B a1 = a, b1 = b;
      a1.center.setZero();
      a1.l = a1.w = a1.h = T(1);
      b1 = a1;
      b1.center.x() = T(0.5);
      CHECK(bev == doctest::Approx(badet::iou_bev(a1, b1)).epsilon(1e-4));
      CHECK(iou == doctest::Approx(badet::iou_3d(a1, b1)).epsilon(1e-4));
      CHECK(giou == doctest::Approx(badet::giou_3d(a1, b1)).epsilon(1e-4));
      CHECK(iou > T(0.25));
    }
  }
  // Far apart at the largest coordinates: no overlap, GIoU near -1.
  B a;
  a.l = a.w = a.h = T(1);
  B b = a;
  a.center.x() = -B::kMaxMagnitude;
  b.center.x() = B::kMaxMagnitude;
  CHECK(badet::iou_3d(a, b) == T(0));
  CHECK(badet::giou_3d(a, b) >= T(-1));
  CHECK(badet::giou_3d(a, b) < T(-0.99));
  B bad = a;
  bad.l = B::kMinSize / T(2);
  CHECK(invalid_argument_message([&] { badet::iou_3d(bad, a); }).starts_with("iou_3d: a.l must be in ["));
  bad = a;
  bad.w = B::kMaxMagnitude * T(2);
  CHECK_THROWS_AS(badet::giou_3d(a, bad), std::invalid_argument);
  bad = a;
  bad.center.z() = -B::kMaxMagnitude * T(2);
  CHECK(invalid_argument_message([&] { badet::iou_bev(a, bad); }).starts_with("iou_bev: b.center.z must be in ["));
  if constexpr (std::is_same_v<T, double>) {
    bad = a;
    bad.h = 1e-110;
    CHECK_THROWS_AS(badet::iou_3d(bad, a), std::invalid_argument);
    bad.h = 1e110;
    CHECK_THROWS_AS(badet::iou_3d(bad, a), std::invalid_argument);
  }
}

TEST_CASE("a box whose height is below the resolution of its centre overlaps itself") {
  // Fuzzing found iou_3d(a, a) = 0 for h = 5e-17 at centre y = 1.376: the box's top and bottom
  // (y -+ h / 2) rounded to the same number. Vertical extents are now compared relative to one box.
  Box3D<double> a;
  a.center = Vec3(23.528, 1.3764705882352848, 62.67);
  a.l = 9.098;
  a.w = 3.639;
  a.h = 5.0306980803327406e-17;
  a.yaw = 5.737;
  CHECK(badet::iou_3d(a, a) == doctest::Approx(1.0).epsilon(1e-12));
  CHECK(badet::giou_3d(a, a) == doctest::Approx(1.0).epsilon(1e-12));
  // At a centre where half the height is representable, a shift by it leaves a third.
  Box3D<double> c = a, d = a;
  c.center.y() = 0;
  d.center.y() = a.h / 2;
  CHECK(badet::iou_3d(c, d) == doctest::Approx(1.0 / 3).epsilon(1e-9));
  CHECK(badet::iou_3d(d, c) == badet::iou_3d(c, d));
}
