// RoI grids and RoIAlign (exact on linear maps), the dense descriptor (unit rows, translation
// equivariance, matching a shifted image), the matcher (hand-worked softmax, mutual check, top-k),
// the RANSAC filter on synthetic two-view matches, and bad input.
#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <random>
#include <utility>
#include <vector>

#include <doctest/doctest.h>

#include "badet/features/descriptor.hpp"
#include "badet/features/matching.hpp"
#include "badet/features/roi.hpp"
#include "test_util.hpp"

namespace bf = badet::features;
using badet::Box2D;

namespace {

// A smooth random texture: a sum of Gaussian blobs of random sign and size, values in [0, 1].
badet::ImageF texture(int h, int w, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> ux(0, w), uy(0, h), us(1.5, 5), ua(-1, 1);
  Eigen::MatrixXd acc = Eigen::MatrixXd::Zero(h, w);
  for (int k = 0; k < h * w / 40; ++k) {
    const double cx = ux(rng), cy = uy(rng), s = us(rng), a = ua(rng);
    const int r = static_cast<int>(3 * s);
    for (int v = std::max(0, static_cast<int>(cy) - r); v < std::min(h, static_cast<int>(cy) + r + 1); ++v) {
      for (int u = std::max(0, static_cast<int>(cx) - r); u < std::min(w, static_cast<int>(cx) + r + 1); ++u) {
        const double d2 = (u + 0.5 - cx) * (u + 0.5 - cx) + (v + 0.5 - cy) * (v + 0.5 - cy);
        acc(v, u) += a * std::exp(-0.5 * d2 / (s * s));
      }
    }
  }
  const double lo = acc.minCoeff(), hi = acc.maxCoeff();
  return ((acc.array() - lo) / (hi - lo)).cast<float>().matrix();
}

bf::FeatureMatrix random_unit_rows(int n, int c, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<float> g;
  bf::FeatureMatrix f(n, c);
  for (int i = 0; i < n; ++i) {
    for (int j = 0; j < c; ++j) f(i, j) = g(rng);
    f.row(i).normalize();
  }
  return f;
}

}  // namespace

TEST_CASE("RoiGrid: cell centres lie in their own cells, pixels outside the box have none") {
  const bf::RoiGrid g(Box2D<double>{10, 20, 74, 68}, 6, 8);  // cells 8 x 8 px
  CHECK(g.cell_width() == doctest::Approx(8));
  CHECK(g.cell_center(0).isApprox(Eigen::Vector2d(14, 24)));
  CHECK(g.cell_center(6 * 8 - 1).isApprox(Eigen::Vector2d(70, 64)));
  for (int i = 0; i < g.size(); ++i) {
    REQUIRE(g.cell_of(g.cell_center(i)));
    CHECK(*g.cell_of(g.cell_center(i)) == i);
  }
  CHECK(*g.cell_of({10.0, 20.0}) == 0);
  CHECK_FALSE(g.cell_of({9.99, 30.0}));
  CHECK_FALSE(g.cell_of({74.0, 30.0}));
  CHECK_FALSE(g.cell_of({std::nan(""), 30.0}));
  CHECK(g.cell_coordinates(g.cell_center(13)).isApprox(Eigen::Vector2d(5, 1)));
  CHECK_THROWS_AS(bf::RoiGrid(Box2D<double>{10, 20, 10, 68}, 6, 8), std::invalid_argument);
  CHECK_THROWS_AS(bf::RoiGrid(Box2D<double>{10, 20, 74, 68}, 0, 8), std::invalid_argument);
}

TEST_CASE("normalise_rows: unit rows whatever their scale; zero and non-finite rows left as they are and reported") {
  badet::features::FeatureMatrix f(5, 3);
  f << 3, 4, 0,                  // norm 5
      1e-30f, 0, -1e-30f,        // tiny
      2e30f, 2e30f, 1e30f,       // squares overflow float
      0, 0, 0,                   //
      1, std::numeric_limits<float>::quiet_NaN(), 0;
  const badet::features::FeatureMatrix before = f;
  CHECK_FALSE(badet::features::normalise_rows(f));  // the NaN row
  for (int i = 0; i < 3; ++i) CHECK(f.row(i).cast<double>().norm() == doctest::Approx(1.0).epsilon(1e-6));
  CHECK(f(0, 0) == doctest::Approx(0.6f));
  CHECK(f(2, 2) == doctest::Approx(1.0 / 3.0).epsilon(1e-6));
  CHECK(f.row(3).isZero());
  CHECK(f(4, 0) == before(4, 0));
  CHECK(std::isnan(f(4, 1)));
  // Idempotent: unit rows are left bit for bit.
  const badet::features::FeatureMatrix unit = f.topRows(3);
  badet::features::FeatureMatrix again = unit;
  CHECK(badet::features::normalise_rows(again));
  CHECK((again.array() == unit.array()).all());
  // An infinity anywhere is reported too.
  badet::features::FeatureMatrix inf = unit;
  inf(1, 2) = std::numeric_limits<float>::infinity();
  CHECK_FALSE(badet::features::normalise_rows(inf));
}

TEST_CASE("roi_align reproduces a linear feature map at the cell centres (aligned sampling)") {
  // f_c(i, j) = c + 0.5 j - 0.25 i in feature-map pixels (centre of pixel (i, j) at index (i, j));
  // bilinear samples of a linear map are exact, and their mean over a cell is the value at the
  // cell centre, x_fm = x_px / stride - 0.5.
  const int C = 3, Hf = 20, Wf = 30;
  const double stride = 4;
  std::vector<float> data(static_cast<std::size_t>(C * Hf * Wf));
  for (int c = 0; c < C; ++c)
    for (int i = 0; i < Hf; ++i)
      for (int j = 0; j < Wf; ++j) data[static_cast<std::size_t>((c * Hf + i) * Wf + j)] = static_cast<float>(c + 0.5 * j - 0.25 * i);
  const bf::FeatureMapView map{data, C, Hf, Wf, stride};
  const Box2D<double> box{13.0, 9.0, 77.0, 57.0};
  for (int sr : {0, 1, 2}) {
    const auto out = bf::roi_align(map, box, 4, 6, sr);
    const bf::RoiGrid g(box, 4, 6);
    for (int cell = 0; cell < g.size(); ++cell) {
      const Eigen::Vector2d p = g.cell_center(cell) / stride - Eigen::Vector2d(0.5, 0.5);
      for (int c = 0; c < C; ++c) CHECK(out(cell, c) == doctest::Approx(c + 0.5 * p.x() - 0.25 * p.y()).epsilon(1e-5));
    }
  }
  CHECK_THROWS_AS(bf::roi_align(bf::FeatureMapView{data, C, Hf, Wf + 1, stride}, box, 4, 6), std::invalid_argument);
}

TEST_CASE("dense descriptor: unit rows, equivariant to integer translations, matches a shifted image") {
  const badet::ImageF img = texture(96, 128, 7);
  const int du = 5, dv = 3;
  badet::ImageF shifted = badet::ImageF::Zero(96, 128);
  shifted.block(dv, du, 96 - dv, 128 - du) = img.block(0, 0, 96 - dv, 128 - du);
  const Box2D<double> box{30, 20, 94, 68};
  const Box2D<double> box_s{box.x1 + du, box.y1 + dv, box.x2 + du, box.y2 + dv};
  const bf::RoiGrid g(box, 12, 16), gs(box_s, 12, 16);
  bf::DenseDescriptorOptions opt;
  opt.radius_px = 8;  // not tied to the cell size, so the shift changes nothing
  const bf::GradientPyramid pyr(img), pyr_s(shifted);
  // Integer shifts by multiples of 2^levels are exact on every octave; here only check level-0
  // equivariance through a small radius on unit-shift multiples of 1 (octave 0 and 1 blend).
  bf::FeatureMatrix a, b;
  bf::dense_descriptor(pyr, g, opt, a);
  bf::dense_descriptor(pyr_s, gs, opt, b);
  REQUIRE(a.rows() == g.size());
  REQUIRE(a.cols() == opt.dimension());
  for (int i = 0; i < a.rows(); ++i) CHECK(a.row(i).norm() == doctest::Approx(1).epsilon(1e-5));
  // Octave sampling is not exactly shift-equivariant for odd shifts; the descriptors stay close.
  CHECK((a - b).rowwise().norm().maxCoeff() < 0.35f);
  const auto matches = bf::match_features(a, b, bf::MatchOptions{.k = 0});
  int correct = 0;
  for (const auto& m : matches) correct += m.cell_a == m.cell_b ? 1 : 0;
  CHECK(matches.size() >= static_cast<std::size_t>(0.8 * g.size()));
  CHECK(correct >= static_cast<int>(0.95 * static_cast<double>(matches.size())));
  // Default options (radius in cells) through the one-shot overload give the same rows.
  const auto d1 = bf::dense_descriptor(img, g);
  bf::FeatureMatrix d2;
  bf::dense_descriptor(pyr, g, bf::DenseDescriptorOptions{}, d2);
  CHECK((d1 - d2).cwiseAbs().maxCoeff() == doctest::Approx(0));
  // Bad input.
  bf::DenseDescriptorOptions bad;
  bad.orientations = 6;
  CHECK_THROWS_AS(bf::dense_descriptor(pyr, g, bad, a), std::invalid_argument);
  badet::ImageF nan_img = img;
  nan_img(3, 3) = std::nanf("");
  CHECK_THROWS_AS(bf::GradientPyramid{nan_img}, std::invalid_argument);
}

TEST_CASE("matcher: mutual nearest neighbours, top-k, and the softmax of paper Eq. 6 by hand") {
  // a0 and a1 both prefer b0; b0 prefers a0, so (a1, b0) is not mutual.
  bf::FeatureMatrix a(3, 2), b(3, 2);
  a << 1, 0, 0.9f, 0.43589f, 0, 1;
  b << 1, 0, -1, 0, 0, 1;
  bf::MatchOptions opt;
  opt.k = 0;
  opt.temperature = 0.5f;
  auto m = bf::match_features(a, b, opt);
  REQUIRE(m.size() == 2);
  CHECK(m[0].cell_a == 0);
  CHECK(m[0].cell_b == 0);
  CHECK(m[1].cell_a == 2);
  CHECK(m[1].cell_b == 2);
  // Row 0 of C = (1, -1, 0): softmax at 0 with T = 0.5 is e^2 / (e^2 + e^-2 + 1).
  const double p = std::exp(2.0) / (std::exp(2.0) + std::exp(-2.0) + 1.0);
  CHECK(m[0].probability == doctest::Approx(p).epsilon(1e-5));
  CHECK(m[0].similarity == doctest::Approx(1));
  opt.mutual = false;
  CHECK(bf::match_features(a, b, opt).size() == 3);
  opt.k = 1;
  CHECK(bf::match_features(a, b, opt).size() == 1);
  // Random features with a known permutation: every match is found, most similar first.
  const auto fa = random_unit_rows(200, 32, 1);
  std::vector<int> perm(200);
  std::iota(perm.begin(), perm.end(), 0);
  std::shuffle(perm.begin(), perm.end(), std::mt19937(3));
  bf::FeatureMatrix fb(200, 32);
  for (int i = 0; i < 200; ++i) fb.row(perm[static_cast<std::size_t>(i)]) = fa.row(i);
  bf::Matcher matcher(bf::MatchOptions{.k = 50});
  std::vector<bf::FeatureMatch> out;
  matcher.match(fa, fb, out);
  REQUIRE(out.size() == 50);
  for (const auto& x : out) CHECK(x.cell_b == perm[static_cast<std::size_t>(x.cell_a)]);
  CHECK(matcher.similarity().rows() == 200);
  CHECK_THROWS_AS(matcher.match(fa, random_unit_rows(5, 31, 2), out), std::invalid_argument);
  CHECK_THROWS_AS(bf::Matcher(bf::MatchOptions{.k = -1}), std::invalid_argument);
  // Non-finite features anywhere, and finite ones whose inner products overflow, are errors.
  for (const float bad : {std::numeric_limits<float>::quiet_NaN(), std::numeric_limits<float>::infinity(),
                          -std::numeric_limits<float>::infinity()}) {
    for (const int cell : {0, 117, 199}) {
      auto ba = fa, bb = fb;
      ba(cell, 31) = bad;
      bb(cell, 5) = bad;
      CHECK_THROWS_WITH_AS(matcher.match(ba, fb, out), doctest::Contains("a must be finite"), std::invalid_argument);
      CHECK_THROWS_WITH_AS(matcher.match(fa, bb, out), doctest::Contains("b must be finite"), std::invalid_argument);
    }
  }
  auto huge = fa;
  huge.row(7) *= 1e30f;
  CHECK_THROWS_WITH_AS(matcher.match(huge, huge, out), doctest::Contains("overflow"), std::invalid_argument);
  // Without the softmax the matches are the same, their probabilities left 0.
  bf::Matcher plain(bf::MatchOptions{.k = 50, .probabilities = false});
  std::vector<bf::FeatureMatch> out_plain;
  matcher.match(fa, fb, out);
  plain.match(fa, fb, out_plain);
  REQUIRE(out_plain.size() == out.size());
  for (std::size_t i = 0; i < out.size(); ++i) {
    CHECK(out_plain[i].cell_a == out[i].cell_a);
    CHECK(out_plain[i].cell_b == out[i].cell_b);
    CHECK(out_plain[i].similarity == out[i].similarity);
    CHECK(out[i].probability > 0);
    CHECK(out_plain[i].probability == 0);
  }
}

TEST_CASE("matcher: mutual nearest neighbours and the ratio test against a brute-force oracle, ties included") {
  // Small-integer features make exact ties in C common; the oracle takes the first maximum of a
  // row (column) as its nearest neighbour, as the matcher documents.
  std::mt19937 rng(11);
  std::uniform_int_distribution<int> value(-2, 2);
  for (int trial = 0; trial < 40; ++trial) {
    const int na = 1 + trial % 9, nb = 1 + (trial * 7) % 11, c = 1 + trial % 3;
    bf::FeatureMatrix a(na, c), b(nb, c);
    for (int i = 0; i < na * c; ++i) a.data()[i] = static_cast<float>(value(rng));
    for (int i = 0; i < nb * c; ++i) b.data()[i] = static_cast<float>(value(rng));
    const bf::FeatureMatrix C = a * b.transpose();
    auto first_max_in_row = [&](int i) {
      int best = 0;
      for (int j = 1; j < nb; ++j)
        if (C(i, j) > C(i, best)) best = j;
      return best;
    };
    auto first_max_in_col = [&](int j) {
      int best = 0;
      for (int i = 1; i < na; ++i)
        if (C(i, j) > C(best, j)) best = i;
      return best;
    };
    for (const bool mutual : {true, false}) {
      for (const float ratio : {1.0f, 0.8f}) {
        bf::MatchOptions opt;
        opt.k = 0;
        opt.mutual = mutual;
        opt.max_ratio = ratio;
        opt.min_similarity = -1;
        std::vector<std::pair<int, int>> expect;
        for (int i = 0; i < na; ++i) {
          const int j = first_max_in_row(i);
          if (mutual && first_max_in_col(j) != i) continue;
          if (C(i, j) < opt.min_similarity) continue;
          if (ratio < 1 && nb > 1) {
            float second = -1e30f;
            for (int k = 0; k < nb; ++k)
              if (k != j) second = std::max(second, C(i, k));
            const float d1 = std::max(0.0f, 2 - 2 * C(i, j)), d2 = std::max(0.0f, 2 - 2 * second);
            if (d1 > ratio * ratio * d2) continue;
          }
          expect.emplace_back(i, j);
        }
        auto got = bf::match_features(a, b, opt);
        std::vector<std::pair<int, int>> pairs;
        for (const auto& m : got) {
          pairs.emplace_back(m.cell_a, m.cell_b);
          CHECK(m.similarity == C(m.cell_a, m.cell_b));
        }
        std::sort(pairs.begin(), pairs.end());
        CHECK(pairs == expect);
      }
    }
  }
}

TEST_CASE("sub-cell offsets: the similarity peak of smooth features recovers a sub-cell shift") {
  // Features of a continuous position p (cells): Gaussian bumps on a lattice of spacing 0.5
  // cells, L2-normalised, so that similarity falls off smoothly with the distance of two cells'
  // contents. Grid a's cell (r, c) sees p = (c, r), grid b's sees p = (c, r) + shift: the point
  // at a's centre lies -shift off the centre of the same cell in b, the point at b's centre
  // +shift off it in a, so every interior match estimates o_b - o_a = -shift.
  const int rows = 8, cols = 10;
  auto features = [&](const Eigen::Vector2d& shift) {
    std::vector<Eigen::Vector2d> centres;
    for (double y = -2; y <= rows + 1; y += 0.5) {
      for (double x = -2; x <= cols + 1; x += 0.5) centres.emplace_back(x, y);
    }
    bf::FeatureMatrix f(rows * cols, static_cast<Eigen::Index>(centres.size()));
    for (int r = 0; r < rows; ++r) {
      for (int c = 0; c < cols; ++c) {
        const Eigen::Vector2d p = Eigen::Vector2d(c, r) + shift;
        for (std::size_t k = 0; k < centres.size(); ++k) {
          f(r * cols + c, static_cast<Eigen::Index>(k)) = static_cast<float>(std::exp(-(p - centres[k]).squaredNorm() / (2 * 0.8 * 0.8)));
        }
        f.row(r * cols + c).normalize();
      }
    }
    return f;
  };
  const bf::RoiGrid ga(badet::Box2D<double>{100, 100, 200, 180}, rows, cols);
  const bf::RoiGrid gb(badet::Box2D<double>{110, 105, 210, 185}, rows, cols);
  bf::Matcher matcher(bf::MatchOptions{.k = 0});
  std::vector<bf::FeatureMatch> m;
  for (const Eigen::Vector2d& shift : {Eigen::Vector2d(0.3, -0.2), Eigen::Vector2d(-0.15, 0.4), Eigen::Vector2d(0, 0)}) {
    CAPTURE(shift.transpose());
    const bf::FeatureMatrix fa = features(Eigen::Vector2d::Zero()), fb = features(shift);
    matcher.match(fa, fb, m);
    REQUIRE(m.size() >= static_cast<std::size_t>((rows - 2) * (cols - 2)));
    bf::subcell_offsets(matcher.similarity(), ga, gb, m);
    // The same offsets from the features themselves (similarities by dot products on demand).
    std::vector<bf::FeatureMatch> from_features = m;
    bf::subcell_offsets(fa, fb, ga, gb, from_features);
    for (std::size_t k = 0; k < m.size(); ++k) CHECK((from_features[k].offset - m[k].offset).norm() < 1e-4f);
    CHECK_THROWS_AS(bf::subcell_offsets(fa, fb, gb, bf::RoiGrid(gb.box, rows, cols + 1), from_features),
                    std::invalid_argument);
    double err_subcell = 0, err_centres = 0;
    int interior = 0;
    for (const auto& x : m) {
      const int ra = x.cell_a / cols, ca = x.cell_a % cols, rb = x.cell_b / cols, cb = x.cell_b % cols;
      if (ra == 0 || ra == rows - 1 || ca == 0 || ca == cols - 1 || rb == 0 || rb == rows - 1 || cb == 0 || cb == cols - 1) continue;
      REQUIRE(x.cell_a == x.cell_b);  // |shift| < 1/2: the same cell is nearest
      const Eigen::Vector2d truth = -shift;
      err_subcell = std::max(err_subcell, (x.offset.cast<double>() - truth).norm());
      err_centres = std::max(err_centres, truth.norm());
      ++interior;
    }
    REQUIRE(interior >= (rows - 2) * (cols - 2) / 2);
    // The parabola through three samples of a smooth peak is within a few hundredths of a cell.
    CHECK(err_subcell < 0.05);
    if (shift.norm() > 0) CHECK(err_subcell < 0.2 * err_centres);
  }
  CHECK_THROWS_AS(bf::subcell_offsets(matcher.similarity(), ga, bf::RoiGrid(gb.box, rows, cols + 1), m), std::invalid_argument);
  m.front().cell_b = rows * cols;
  CHECK_THROWS_AS(bf::subcell_offsets(matcher.similarity(), ga, gb, m), std::invalid_argument);
}

TEST_CASE("filter_matches_essential keeps the true matches of a rigid motion and rejects outliers") {
  const badet::PinholeCamera<double> cam(700, 700, 320, 240);
  // An object 10 m ahead moving right and turning: p_b = R p_a + t.
  const badet::SE3<double> T_b_a(badet::SO3<double>::rot_y(0.05), Eigen::Vector3d(0.8, 0.0, -0.5));
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> ux(-1.5, 1.5), uy(-0.8, 0.8), uz(9, 11), upx(0, 600);
  std::vector<Eigen::Vector2d> px_a, px_b;
  std::vector<bf::FeatureMatch> matches;
  const int n = 120, outliers = 40;
  for (int i = 0; i < n; ++i) {
    const double z = uz(rng), y = uy(rng);  // z, y, x (see test_util.hpp)
    const Eigen::Vector3d p(ux(rng), y, z);
    px_a.push_back(*cam.project(p));
    px_b.push_back(*cam.project(T_b_a * p));
  }
  for (int i = 0; i < n; ++i) matches.push_back({i, i, 0.9f, 0.5f});
  for (int i = 0; i < outliers; ++i) {
    const double y = upx(rng) * 0.8;  // y before x (see test_util.hpp)
    px_b.push_back(Eigen::Vector2d(upx(rng), y));
    matches.push_back({i, n + i, 0.8f, 0.5f});
  }
  const auto r = bf::filter_matches_essential(matches, px_a, px_b, cam);
  REQUIRE(r.ok());
  CHECK(r.model == bf::MatchModel::essential);
  int true_kept = 0, false_kept = 0;
  for (std::size_t i = 0; i < matches.size(); ++i) (i < static_cast<std::size_t>(n) ? true_kept : false_kept) += r.inlier_mask[i];
  CHECK(true_kept == n);
  CHECK(false_kept <= 3);
  CHECK(r.inliers.size() == static_cast<std::size_t>(true_kept + false_kept));
  CHECK(r.pose.t.isApprox(T_b_a.translation().normalized(), 1e-3));
  for (int i = 0; i < n; ++i) CHECK(bf::epipolar_distance(r.F, px_a[static_cast<std::size_t>(i)], px_b[static_cast<std::size_t>(i)]) < 1e-3);
  // Too few matches: no model, nothing accepted; bad cell index: an error.
  const auto few = bf::filter_matches_essential(std::span(matches).first(4), px_a, px_b, cam);
  CHECK_FALSE(few.ok());
  CHECK(few.inliers.empty());
  std::vector<bf::FeatureMatch> bad{{0, 10000, 1, 1}};
  CHECK_THROWS_AS(bf::filter_matches_essential(bad, px_a, px_b, cam), std::invalid_argument);
}
