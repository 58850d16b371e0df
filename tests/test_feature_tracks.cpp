// Feature tracks: a hand-worked graph, a brute-force oracle of the greedy partition on random small
// graphs (one feature per frame, descending-weight order), a 5 10^4-edge graph (10^6 with BADET_STRESS), bad input, and the
// tracklet helper on a synthetic moving object.
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <map>
#include <numeric>
#include <random>
#include <set>
#include <span>
#include <vector>

#include <Eigen/QR>
#include <doctest/doctest.h>

#include "badet/features/tracklet_tracks.hpp"
#include "badet/features/tracks.hpp"
#include "test_util.hpp"

namespace bf = badet::features;

namespace {

struct E {
  int fa, ca, fb, cb;
  double w;
};

/// `n` random unit feature rows of `C` channels.
bf::FeatureMatrix random_unit_rows(int n, int C, std::mt19937& rng, std::normal_distribution<float>& g) {
  bf::FeatureMatrix f(n, C);
  for (int i = 0; i < n; ++i) {
    for (int j = 0; j < C; ++j) f(i, j) = g(rng);
    f.row(i).normalize();
  }
  return f;
}

// The greedy partition done the slow way: components as explicit vertex sets.
std::vector<std::vector<bf::TrackNode>> oracle(const std::vector<int>& cells, std::vector<E> edges, int min_length) {
  std::vector<std::set<std::pair<int, int>>> comps;
  std::map<std::pair<int, int>, int> comp_of;
  for (int f = 0; f < static_cast<int>(cells.size()); ++f) {
    for (int c = 0; c < cells[static_cast<std::size_t>(f)]; ++c) {
      comp_of[{f, c}] = static_cast<int>(comps.size());
      comps.push_back({{f, c}});
    }
  }
  std::stable_sort(edges.begin(), edges.end(), [](const E& x, const E& y) { return x.w > y.w; });
  for (const E& e : edges) {
    const int a = comp_of[{e.fa, e.ca}], b = comp_of[{e.fb, e.cb}];
    if (a == b) continue;
    bool clash = false;
    for (const auto& [f, c] : comps[static_cast<std::size_t>(a)]) {
      for (const auto& [g, d] : comps[static_cast<std::size_t>(b)]) clash = clash || f == g;
    }
    if (clash) continue;
    for (const auto& v : comps[static_cast<std::size_t>(b)]) {
      comps[static_cast<std::size_t>(a)].insert(v);
      comp_of[v] = a;
    }
    comps[static_cast<std::size_t>(b)].clear();
  }
  std::vector<std::vector<bf::TrackNode>> out;
  for (const auto& s : comps) {
    if (static_cast<int>(s.size()) < min_length || s.empty()) continue;
    auto& t = out.emplace_back();
    for (const auto& [f, c] : s) t.push_back({f, c});
  }
  std::sort(out.begin(), out.end(), [](const auto& x, const auto& y) {
    return x.front().frame < y.front().frame || (x.front().frame == y.front().frame && x.front().cell < y.front().cell);
  });
  return out;
}

}  // namespace

TEST_CASE("tracks: a hand-worked graph keeps the strongest edges and never two features of a frame") {
  bf::FeatureTrackBuilder b;
  for (int f = 0; f < 3; ++f) b.add_frame(2);
  b.add_edge(0, 0, 1, 0, 0.9);
  b.add_edge(1, 0, 2, 0, 0.8);
  b.add_edge(0, 1, 2, 0, 0.7);  // (2, 0) is taken by the track of (0, 0): frame 0 would repeat
  b.add_edge(0, 1, 1, 1, 0.6);
  b.add_edge(2, 0, 0, 0, 0.5);  // inside the first track already
  const auto t = b.build(2);
  REQUIRE(t.tracks.size() == 2);
  CHECK(t.tracks[0] == std::vector<bf::TrackNode>{{0, 0}, {1, 0}, {2, 0}});
  CHECK(t.tracks[1] == std::vector<bf::TrackNode>{{0, 1}, {1, 1}});
  CHECK(t.stats.edges_conflicting == 1);
  CHECK(t.stats.edges_redundant == 1);
  CHECK(t.stats.edges_merged == 3);
  CHECK(t.stats.mean_length == doctest::Approx(2.5));
  CHECK(t.stats.max_length == 3);
  CHECK(b.build(3).tracks.size() == 1);
  CHECK_THROWS_AS(b.add_edge(0, 0, 0, 1, 1.0), std::invalid_argument);
  CHECK_THROWS_AS(b.add_edge(0, 2, 1, 0, 1.0), std::invalid_argument);
  CHECK_THROWS_AS(b.add_edge(0, 0, 3, 0, 1.0), std::invalid_argument);
  CHECK_THROWS_AS(b.add_edge(0, 0, 1, 0, std::nan("")), std::invalid_argument);
  CHECK_THROWS_AS(b.build(0), std::invalid_argument);
}

TEST_CASE("tracks equal the brute-force greedy partition on random small graphs") {
  std::mt19937 rng(5);
  for (int trial = 0; trial < badet::test::num_cases(200); ++trial) {
    const int F = 2 + static_cast<int>(rng() % 5);
    std::vector<int> cells;
    bf::FeatureTrackBuilder b;
    for (int f = 0; f < F; ++f) {
      cells.push_back(1 + static_cast<int>(rng() % 4));
      CHECK(b.add_frame(cells.back()) == f);
    }
    std::vector<E> edges;
    const int ne = static_cast<int>(rng() % 25);
    for (int k = 0; k < ne; ++k) {
      const int fa = static_cast<int>(rng() % F);
      int fb = static_cast<int>(rng() % F);
      if (fb == fa) fb = (fa + 1) % F;
      const E e{fa, static_cast<int>(rng() % cells[static_cast<std::size_t>(fa)]), fb,
                static_cast<int>(rng() % cells[static_cast<std::size_t>(fb)]), static_cast<double>(rng() % 7) / 7.0};
      edges.push_back(e);
      b.add_edge(e.fa, e.ca, e.fb, e.cb, e.w);
    }
    const int min_len = 1 + static_cast<int>(rng() % 3);
    const auto got = b.build(min_len);
    const auto want = oracle(cells, edges, min_len);
    REQUIRE(got.tracks == want);
    for (const auto& t : got.tracks) {
      for (std::size_t i = 1; i < t.size(); ++i) CHECK(t[i - 1].frame < t[i].frame);
    }
  }
}

TEST_CASE("tracks at scale: 5 10^4 edges (10^6 with BADET_STRESS) over 100 frames of 2000 cells") {
  const int F = 100, N = 2000, ne = badet::test::num_cases(1) > 1 ? 1000000 : 50000;
  bf::FeatureTrackBuilder b;
  for (int f = 0; f < F; ++f) b.add_frame(N);
  std::mt19937 rng(9);
  std::uniform_real_distribution<double> uw(0, 1);
  // Mostly true chains (cell c of frame f to cell c of f + 1..3) with a share of random edges.
  for (int k = 0; k < ne; ++k) {
    const int f = static_cast<int>(rng() % (F - 3));
    const int c = static_cast<int>(rng() % N);
    // The draws in separate statements, last argument first (see test_util.hpp).
    if (k % 4 == 0) {
      const double w = 0.5 * uw(rng);
      const int cb = static_cast<int>(rng() % N);
      b.add_edge(f, c, f + 1 + static_cast<int>(rng() % 3), cb, w);
    } else {
      const double w = 0.5 + 0.5 * uw(rng);
      b.add_edge(f, c, f + 1 + static_cast<int>(rng() % 3), c, w);
    }
  }
  const auto t = b.build(2);
  CHECK(t.stats.num_edges == ne);
  CHECK(t.stats.edges_merged + t.stats.edges_conflicting + t.stats.edges_redundant == ne);
  CHECK(t.stats.mean_length >= (ne >= 1000000 ? 5 : 2));
  long long total = 0;
  bool one_per_frame = true;
  for (const auto& tr : t.tracks) {
    total += static_cast<long long>(tr.size());
    for (std::size_t i = 1; i < tr.size(); ++i) one_per_frame = one_per_frame && tr[i - 1].frame < tr[i].frame;
  }
  CHECK(one_per_frame);
  CHECK(total <= static_cast<long long>(F) * N);
}

TEST_CASE("track offsets: the minimum-norm least-squares fit of the offsets of the edges inside each track") {
  // Random small graphs with random edge offsets: each track's node offsets must equal the
  // minimum-norm solution (sum zero) of the stacked equations o_b - o_a = offset over the edges
  // whose two ends ended in that track, solved independently by a complete orthogonal
  // decomposition.
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> uw(0, 1);
  for (int trial = 0; trial < 30; ++trial) {
    const int F = 3 + static_cast<int>(rng() % 4), N = 2 + static_cast<int>(rng() % 3);
    bf::FeatureTrackBuilder b;
    for (int f = 0; f < F; ++f) b.add_frame(N);
    struct OE {
      int fa, ca, fb, cb;
      Eigen::Vector2f d;
    };
    std::vector<OE> edges;
    const int E = 2 + static_cast<int>(rng() % 12);
    for (int e = 0; e < E; ++e) {
      const int fa = static_cast<int>(rng() % static_cast<unsigned>(F));
      const int fb = (fa + 1 + static_cast<int>(rng() % static_cast<unsigned>(F - 1))) % F;
      const int ca = static_cast<int>(rng() % static_cast<unsigned>(N));
      const int cb = static_cast<int>(rng() % static_cast<unsigned>(N));
      const auto dy = static_cast<float>(uw(rng) - 0.5);  // y before x (see test_util.hpp)
      const OE oe{fa, ca, fb, cb, Eigen::Vector2f(static_cast<float>(uw(rng) - 0.5), dy)};
      edges.push_back(oe);
      b.add_edge(oe.fa, oe.ca, oe.fb, oe.cb, uw(rng), oe.d);
    }
    const auto ft = b.build(1);
    for (const auto& t : ft.tracks) {
      auto pos = [&](int f, int c) {
        for (std::size_t i = 0; i < t.size(); ++i) {
          if (t[i].frame == f && t[i].cell == c) return static_cast<int>(i);
        }
        return -1;
      };
      std::vector<std::array<int, 2>> rows;
      std::vector<Eigen::Vector2d> rhs;
      for (const auto& e : edges) {
        const int u = pos(e.fa, e.ca), v = pos(e.fb, e.cb);
        if (u < 0 || v < 0) continue;
        rows.push_back({u, v});
        rhs.push_back(e.d.cast<double>());
      }
      const auto m = static_cast<Eigen::Index>(t.size());
      Eigen::MatrixXd A = Eigen::MatrixXd::Zero(static_cast<Eigen::Index>(rows.size()), m);
      Eigen::MatrixX2d B(static_cast<Eigen::Index>(rows.size()), 2);
      for (std::size_t k = 0; k < rows.size(); ++k) {
        A(static_cast<Eigen::Index>(k), rows[k][0]) -= 1;
        A(static_cast<Eigen::Index>(k), rows[k][1]) += 1;
        B.row(static_cast<Eigen::Index>(k)) = rhs[k].transpose();
      }
      Eigen::MatrixX2d o = Eigen::MatrixX2d::Zero(m, 2);
      if (!rows.empty()) o = A.completeOrthogonalDecomposition().solve(B);
      for (Eigen::Index i = 0; i < m; ++i) CHECK((t[static_cast<std::size_t>(i)].offset - o.row(i).transpose()).norm() < 1e-9);
    }
  }
  // Consistent offsets along a chain are reproduced exactly.
  bf::FeatureTrackBuilder b;
  for (int f = 0; f < 3; ++f) b.add_frame(1);
  b.add_edge(0, 0, 1, 0, 0.9, Eigen::Vector2f(0.2f, 0.0f));
  b.add_edge(1, 0, 2, 0, 0.8, Eigen::Vector2f(0.1f, 0.1f));
  b.add_edge(0, 0, 2, 0, 0.7, Eigen::Vector2f(0.3f, 0.1f));
  const auto t = b.build().tracks.at(0);
  CHECK((t[1].offset - t[0].offset - Eigen::Vector2d(0.2, 0)).norm() < 1e-6);
  CHECK((t[2].offset - t[1].offset - Eigen::Vector2d(0.1, 0.1)).norm() < 1e-6);
  CHECK((t[0].offset + t[1].offset + t[2].offset).norm() < 1e-9);
  CHECK_THROWS_AS(b.add_edge(0, 0, 1, 0, 0.5, Eigen::Vector2f(std::nanf(""), 0.0f)), std::invalid_argument);
}

TEST_CASE("tracklet tracks: the top k continues the tracks it has (continue_tracks)") {
  // The translating object of the test below over 5 frames, each frame's features the object's
  // plus its own noise, so that which cells are the k most similar changes from pair to pair.
  // Ranking the matches that continue a track first keeps following the first pair's k cells:
  // k tracks through every frame. By similarity alone the kept cells change, and so do the tracks.
  const badet::PinholeCamera<double> cam(700, 700, 320, 240);
  const int rows = 4, cols = 6, C = 16, n = 5, k = 8;
  std::mt19937 rng(5);
  std::normal_distribution<float> g;
  const bf::FeatureMatrix feat = random_unit_rows(rows * cols, C, rng, g);
  std::vector<bf::FeatureMatrix> feats(n, feat);
  std::vector<bf::RoiFrame> frames(n);
  for (int t = 0; t < n; ++t) {
    auto& f = feats[static_cast<std::size_t>(t)];
    for (int i = 0; i < f.rows(); ++i) {
      for (int j = 0; j < C; ++j) f(i, j) += 0.05f * g(rng);
      f.row(i).normalize();
    }
    const auto image_of = [&](double u, double v) {
      const double X = (u - cam.cx) * 10 / cam.fx, Y = (v - cam.cy) * 10 / cam.fy, Z = 10 - 0.5 * t;
      return Eigen::Vector2d(cam.cx + cam.fx * (X + 0.2 * t) / Z, cam.cy + cam.fy * Y / Z);
    };
    const Eigen::Vector2d lo = image_of(200, 150), hi = image_of(260, 190);
    frames[static_cast<std::size_t>(t)] = {t, bf::RoiGrid(badet::Box2D<double>{lo.x(), lo.y(), hi.x(), hi.y()}, rows, cols), &f};
  }
  bf::TrackletTrackOptions opt;
  opt.tau = 1;
  opt.match.k = k;
  bf::TrackletTrackBuilder continuing(opt);
  const auto r = continuing.run(frames, cam);
  REQUIRE(r.stats.pairs == n - 1);
  for (const auto& p : r.stats.per_pair) REQUIRE(p.ransac_inliers == rows * cols);  // every cell a true match
  CHECK(r.stats.num_tracks == k);
  CHECK(r.stats.mean_length == doctest::Approx(n));
  for (const auto& tr : r.tracks) {
    REQUIRE(tr.size() == static_cast<std::size_t>(n));
    for (const auto& o : tr) CHECK(o.cell == tr.front().cell);
  }
  opt.continue_tracks = false;
  const auto s = bf::TrackletTrackBuilder(opt).run(frames, cam);
  CHECK(s.stats.inliers == r.stats.inliers);
  CHECK(s.stats.num_tracks > k);
  CHECK(s.stats.mean_length < n - 0.5);

  // match_frames reads and sets the caller's flags: cell c of the first frame flagged, the match
  // (c, c) is kept among k = 1 though it is not the most similar; both its cells are flagged after.
  opt.continue_tracks = true;
  opt.match.k = 1;
  bf::TrackletTrackBuilder one(opt);
  std::vector<bf::FeatureMatch> accepted;
  one.match_frames(frames[0], frames[1], cam, accepted);
  REQUIRE(accepted.size() == 1);
  const int best = accepted[0].cell_a, other = (best + 1) % (rows * cols);
  std::vector<std::uint8_t> on_a(rows * cols, 0), on_b(rows * cols, 0);
  on_a[static_cast<std::size_t>(other)] = 1;
  one.match_frames(frames[0], frames[1], cam, accepted, {}, {}, on_a, on_b);
  REQUIRE(accepted.size() == 1);
  CHECK(accepted[0].cell_a == other);
  CHECK(on_b[static_cast<std::size_t>(accepted[0].cell_b)] == 1);
  CHECK(std::count(on_b.begin(), on_b.end(), 1) == 1);
  CHECK_THROWS_AS(one.match_frames(frames[0], frames[1], cam, accepted, {}, {}, on_a, std::span(on_b).first(3)),
                  std::invalid_argument);
}

TEST_CASE("tracklet tracks of a translating object: every cell tracked through all frames") {
  // A fronto-parallel object 10 m ahead moving right by 0.2 m and closer by 0.5 m per frame: its
  // image is scaled about the principal point and shifted, so the RoI grid maps cell centres onto
  // cell centres exactly, with the essential matrix of t = (0.2, 0, -0.5), R = I.
  const badet::PinholeCamera<double> cam(700, 700, 320, 240);
  const int rows = 4, cols = 6, C = 16;
  std::mt19937 rng(2);
  std::normal_distribution<float> g;
  const bf::FeatureMatrix feat = random_unit_rows(rows * cols, C, rng, g);
  std::vector<bf::FeatureMatrix> feats(3, feat);
  std::vector<bf::RoiFrame> frames(3);
  auto image_of = [&](double u, double v, int t) {
    const double X = (u - cam.cx) * 10 / cam.fx, Y = (v - cam.cy) * 10 / cam.fy, Z = 10 - 0.5 * t;
    return Eigen::Vector2d(cam.cx + cam.fx * (X + 0.2 * t) / Z, cam.cy + cam.fy * Y / Z);
  };
  for (int t = 0; t < 3; ++t) {
    const Eigen::Vector2d lo = image_of(200, 150, t), hi = image_of(260, 190, t);
    frames[static_cast<std::size_t>(t)] = {10 + t, bf::RoiGrid(badet::Box2D<double>{lo.x(), lo.y(), hi.x(), hi.y()}, rows, cols),
                                           &feats[static_cast<std::size_t>(t)]};
  }
  bf::TrackletTrackOptions opt;
  opt.tau = 2;
  opt.keep_matches = true;
  bf::TrackletTrackBuilder builder(opt);
  const auto r = builder.run(frames, cam);
  CHECK(r.stats.pairs == 3);
  CHECK(r.stats.num_tracks == rows * cols);
  CHECK(r.stats.mean_length == doctest::Approx(3));
  for (const auto& tr : r.tracks) {
    REQUIRE(tr.size() == 3);
    for (const auto& o : tr) {
      CHECK(o.cell == tr.front().cell);
      CHECK(o.px.isApprox(frames[static_cast<std::size_t>(o.frame)].grid.cell_center(o.cell)));
    }
  }
  for (const auto& p : r.stats.per_pair) CHECK(p.accepted.size() == static_cast<std::size_t>(rows * cols));
  // A second run reuses the buffers and gives the same answer.
  CHECK(builder.run(frames, cam).stats.num_tracks == rows * cols);
  {
    // Cells flagged off the object take no part in matching: row 0 of the first RoI and row 1 of
    // the second are masked, and masked cell 7 of the second carries a copy of cell 13's
    // feature. Over all cells cell 13's first nearest neighbour would be that copy (a tie broken
    // by the lower index), so matching before masking would lose it; among the valid cells it is
    // matched to its true partner.
    std::vector<std::uint8_t> valid_a(rows * cols, 1), valid_b(rows * cols, 1);
    for (int c = 0; c < cols; ++c) valid_a[static_cast<std::size_t>(c)] = valid_b[static_cast<std::size_t>(cols + c)] = 0;
    bf::FeatureMatrix fb = feats[1];
    fb.row(7) = fb.row(13);
    bf::RoiFrame b = frames[1];
    b.features = &fb;
    std::vector<bf::FeatureMatch> accepted;
    builder.match_frames(frames[0], b, cam, accepted, valid_a, valid_b);
    std::vector<int> true_pairs;
    for (const auto& m : accepted) {
      CHECK(valid_a[static_cast<std::size_t>(m.cell_a)] == 1);
      CHECK(valid_b[static_cast<std::size_t>(m.cell_b)] == 1);
      if (m.cell_a == m.cell_b) true_pairs.push_back(m.cell_a);
    }
    std::sort(true_pairs.begin(), true_pairs.end());
    std::vector<int> expect(static_cast<std::size_t>(rows * cols - 2 * cols));
    std::iota(expect.begin(), expect.end(), 2 * cols);
    CHECK(true_pairs == expect);
    CHECK_THROWS_AS(builder.match_frames(frames[0], b, cam, accepted, std::vector<std::uint8_t>(3, 1), valid_b),
                    std::invalid_argument);
  }
  frames[1].features = nullptr;
  CHECK_THROWS_AS(builder.run(frames, cam), std::invalid_argument);
}
