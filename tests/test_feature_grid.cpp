// The bilinear feature sampler of common/feature_grid.hpp: values at the cell centres, derivatives
// against finite differences, constants beyond the outermost centres; and QuadProducts, whose
// distance to a reference and pixel derivatives must equal the ones computed in double from the
// sampled channels (to the rounding of its float products), inside the grid, on its clamped border
// and beyond its corners, for references far from the cells and near them.
#include <cmath>
#include <random>
#include <vector>

#include <doctest/doctest.h>

#include "badet/common/feature_grid.hpp"
#include "test_util.hpp"

namespace {

struct Grid {
  std::vector<float> data;
  badet::FeatureGridView view;
};

Grid random_grid(int rows, int cols, int channels, std::mt19937& rng) {
  std::normal_distribution<float> g;
  Grid out;
  out.data.resize(static_cast<std::size_t>(rows * cols * channels));
  for (auto& v : out.data) v = g(rng);
  out.view = badet::FeatureGridView{out.data, rows, cols, channels, 100.0, 50.0, 8.0, 6.0};
  return out;
}

}  // namespace

TEST_CASE("bilinear sampler: cell centres, derivatives against finite differences, constant beyond the centres") {
  std::mt19937 rng(3);
  const Grid grid = random_grid(5, 7, 6, rng);
  const auto& g = grid.view;
  std::vector<double> f(6), J(12), fp(6), fm(6);
  // At a cell centre the sample is that cell.
  REQUIRE(badet::sample_features(g, 100.0 + 3.5 * 8.0, 50.0 + 2.5 * 6.0, f.data()));
  for (int k = 0; k < 6; ++k) CHECK(f[static_cast<std::size_t>(k)] == doctest::Approx(g.cell(2, 3)[k]).epsilon(1e-12));
  std::uniform_real_distribution<double> ux(90, 166), uy(40, 90);
  for (int trial = 0; trial < badet::test::num_cases(20); ++trial) {
    const double v = uy(rng), u = ux(rng);
    REQUIRE(badet::sample_features(g, u, v, f.data(), J.data()));
    const double h = 1e-6;
    for (int axis = 0; axis < 2; ++axis) {
      REQUIRE(badet::sample_features(g, u + (axis == 0 ? h : 0), v + (axis == 1 ? h : 0), fp.data()));
      REQUIRE(badet::sample_features(g, u - (axis == 0 ? h : 0), v - (axis == 1 ? h : 0), fm.data()));
      for (int k = 0; k < 6; ++k) {
        const auto uk = static_cast<std::size_t>(k);
        CHECK(J[static_cast<std::size_t>(6 * axis + k)] == doctest::Approx((fp[uk] - fm[uk]) / (2 * h)).epsilon(1e-5));
      }
    }
  }
  // Left of the first centres and above the first row: the corner cell, with zero derivatives.
  REQUIRE(badet::sample_features(g, 60.0, 20.0, f.data(), J.data()));
  for (int k = 0; k < 6; ++k) {
    CHECK(f[static_cast<std::size_t>(k)] == doctest::Approx(g.cell(0, 0)[k]).epsilon(1e-12));
    CHECK(J[static_cast<std::size_t>(k)] == 0.0);
    CHECK(J[static_cast<std::size_t>(6 + k)] == 0.0);
  }
  CHECK_FALSE(badet::sample_features(g, std::nan(""), 60.0, f.data()));
  CHECK_FALSE(badet::sample_features(g, 120.0, HUGE_VAL, f.data()));
}

TEST_CASE("QuadProducts: the distance to a reference and its pixel derivatives equal the sampled channels'") {
  std::mt19937 rng(11);
  const int C = 136;  // the dense descriptor's channel count: float products over as many terms
  const Grid grid = random_grid(4, 6, C, rng);
  const auto& g = grid.view;
  std::normal_distribution<float> gd;
  std::vector<float> ref(C), differences(4 * C);
  std::vector<double> f(C), J(2 * C);
  // Interior pixels, pixels on the clamped border rows and columns, and beyond every corner;
  // references drawn like the cells (far from them) and ones near the sample (the regime of a
  // converged solve, where a distance of the cells' own products would cancel).
  std::uniform_real_distribution<double> ux(80, 170), uy(30, 90);
  for (int trial = 0; trial < badet::test::num_cases(200); ++trial) {
    const double v = uy(rng), u = ux(rng);
    badet::BilinearWeights b;
    REQUIRE(badet::bilinear_weights(g, u, v, b));
    badet::sample_features(b, C, f.data(), J.data());
    const bool near = trial % 2 == 1;
    for (std::size_t k = 0; k < static_cast<std::size_t>(C); ++k) {
      ref[k] = near ? static_cast<float>(f[k]) + 0.1f * gd(rng) : gd(rng);
    }
    badet::QuadProducts products;
    CHECK_FALSE(products.holds(b));
    products.compute(ref.data(), b, C, differences);
    REQUIRE(products.holds(b));
    const auto d = products.distance(b);
    double s = 0, G_uu = 0, G_uv = 0, G_vv = 0, g_u = 0, g_v = 0;
    for (std::size_t k = 0; k < static_cast<std::size_t>(C); ++k) {
      const double e = static_cast<double>(ref[k]) - f[k], fu = J[k], fv = J[C + k];
      s += e * e, G_uu += fu * fu, G_uv += fu * fv, G_vv += fv * fv, g_u += fu * e, g_v += fv * e;
    }
    double scale = 0;  // max_a |cell_a - f|^2
    for (int a = 0; a < 4; ++a) {
      double d2 = 0;
      for (std::size_t k = 0; k < static_cast<std::size_t>(C); ++k) {
        const double x = static_cast<double>(b.cell[a][k]) - static_cast<double>(ref[k]);
        d2 += x * x;
      }
      scale = std::max(scale, d2);
    }
    // The pixel derivatives carry the weights' 1 / cell size.
    const double tol = 1e-6 * scale, iu = 1 / g.cell_width, iv = 1 / g.cell_height;
    CHECK(std::abs(d.s - s) < tol);
    CHECK(std::abs(d.G_uu - G_uu) < tol * iu * iu);
    CHECK(std::abs(d.G_uv - G_uv) < tol * iu * iv);
    CHECK(std::abs(d.G_vv - G_vv) < tol * iv * iv);
    CHECK(std::abs(d.g_u - g_u) < tol * iu);
    CHECK(std::abs(d.g_v - g_v) < tol * iv);
  }
  // The products of one quad serve every pixel inside it, and no pixel of the next quad.
  badet::BilinearWeights a, same, next;
  REQUIRE(badet::bilinear_weights(g, 100.0 + 1.6 * 8.0, 50.0 + 1.7 * 6.0, a));
  REQUIRE(badet::bilinear_weights(g, 100.0 + 2.4 * 8.0, 50.0 + 2.3 * 6.0, same));
  REQUIRE(badet::bilinear_weights(g, 100.0 + 2.6 * 8.0, 50.0 + 2.3 * 6.0, next));
  badet::QuadProducts products;
  products.compute(ref.data(), a, C, differences);
  CHECK(products.holds(same));
  CHECK_FALSE(products.holds(next));
  // A reference equal to a cell, sampled at that cell's centre, is at distance 0 (not below).
  badet::BilinearWeights centre;
  REQUIRE(badet::bilinear_weights(g, 100.0 + 3.5 * 8.0, 50.0 + 1.5 * 6.0, centre));
  const std::vector<float> cell_ref(g.cell(1, 3), g.cell(1, 3) + C);
  products.compute(cell_ref.data(), centre, C, differences);
  CHECK(products.distance(centre).s >= 0.0);
  CHECK(products.distance(centre).s < 1e-12);
}
