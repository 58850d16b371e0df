// The two-view estimators on the real image pairs of ../shared/data/ransac (skipped without
// them). The estimators see the putative matches (label 0) only; the hand-annotated
// correspondences (label 1) score the result. Bounds: a model is right when the annotated
// correspondences are inliers of it, i.e. their error is below the 3 px inlier threshold.
#include <doctest/doctest.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <optional>
#include <sstream>
#include <string>
#include <string_view>
#include <vector>

#include <Eigen/LU>

#include "badet/ransac/fundamental.hpp"
#include "badet/ransac/homography.hpp"
#include "test_util.hpp"

namespace {

namespace fs = std::filesystem;
using Vec2 = Eigen::Vector2d;

struct Pair {
  std::string name;
  std::vector<Vec2> a, b, gt_a, gt_b;
  Eigen::Matrix3d gt_model;
};

std::vector<Pair> read_pairs(const fs::path& dir, bool homography) {
  std::vector<fs::path> files;
  for (const auto& e : fs::directory_iterator(dir)) {
    if (e.path().filename().string().ends_with("_pts.txt")) files.push_back(e.path());
  }
  std::sort(files.begin(), files.end());
  std::vector<Pair> pairs;
  for (const auto& f : files) {
    Pair p;
    p.name = f.filename().string().substr(0, f.filename().string().size() - 8);
    std::ifstream in(f);
    std::string line;
    while (std::getline(in, line)) {
      std::istringstream ls(line);
      double v[7];
      if (!(ls >> v[0] >> v[1] >> v[2] >> v[3] >> v[4] >> v[5] >> v[6])) continue;
      (v[6] == 1 ? p.gt_a : p.a).emplace_back(v[0], v[1]);
      (v[6] == 1 ? p.gt_b : p.b).emplace_back(v[3], v[4]);
    }
    std::ifstream min(dir / (p.name + "_model.txt"));
    Eigen::Matrix3d M;
    for (int k = 0; k < 9; ++k) min >> M(k / 3, k % 3);
    p.gt_model = homography ? Eigen::Matrix3d(M.inverse()) : Eigen::Matrix3d(M.transpose());
    pairs.push_back(std::move(p));
  }
  return pairs;
}

double h_error(const Pair& p, const Eigen::Matrix3d& H) {
  double s = 0;
  for (std::size_t i = 0; i < p.gt_a.size(); ++i) s += ((H * p.gt_a[i].homogeneous()).hnormalized() - p.gt_b[i]).norm();
  return s / static_cast<double>(p.gt_a.size());
}

double f_error(const Pair& p, const Eigen::Matrix3d& F) {
  double s = 0;
  for (std::size_t i = 0; i < p.gt_a.size(); ++i) {
    const Eigen::Vector3d l2 = F * p.gt_a[i].homogeneous(), l1 = F.transpose() * p.gt_b[i].homogeneous();
    const double r = std::abs(p.gt_b[i].homogeneous().dot(l2));
    s += 0.5 * (r / l2.head<2>().norm() + r / l1.head<2>().norm());
  }
  return s / static_cast<double>(p.gt_a.size());
}

// The pairs of one kind, or nothing (with a message) when the data folder lacks them.
std::optional<std::vector<Pair>> pairs_or_skip(const char* kind) {
  const auto root = badet::test::data_dir();
  if (!root || !fs::is_directory(*root / "ransac" / kind)) {
    MESSAGE("skipped: no ransac/" << kind << " under the data folder (set BADET_DATA_DIR)");
    return std::nullopt;
  }
  auto pairs = read_pairs(*root / "ransac" / kind, std::string_view(kind) == "homography");
  REQUIRE(pairs.size() >= 1);
  return pairs;
}

}  // namespace

TEST_CASE("real homography pairs: the annotated correspondences are inliers of the estimate") {
  const auto found = pairs_or_skip("homography");
  if (!found) return;
  const auto& pairs = *found;
  double sum = 0;
  int below = 0;
  for (const auto& p : pairs) {
    CAPTURE(p.name);
    REQUIRE(!p.gt_a.empty());
    CHECK(h_error(p, p.gt_model) < 1.0);  // the ground truth, inverted, maps A to B
    const auto r = badet::ransac::find_homography(p.a, p.b);
    REQUIRE(r.ok());
    const double e = h_error(p, r.model);
    MESSAGE(p.name << ": " << e << " px, " << r.stats.num_inliers << " inliers");
    sum += e;
    below += e < 3.0 ? 1 : 0;
  }
  CHECK(sum / static_cast<double>(pairs.size()) < 3.0);
  CHECK(below >= static_cast<int>(pairs.size()) - 2);
}

TEST_CASE("real fundamental pairs: the annotated correspondences lie near their epipolar lines") {
  const auto found = pairs_or_skip("fundamental");
  if (!found) return;
  const auto& pairs = *found;
  double sum = 0;
  for (const auto& p : pairs) {
    CAPTURE(p.name);
    CHECK(f_error(p, p.gt_model) < 3.0);  // the ground truth, transposed, satisfies x_B^T F x_A = 0
    const auto r = badet::ransac::find_fundamental(p.a, p.b);
    REQUIRE(r.ok());
    const double e = f_error(p, r.model);
    MESSAGE(p.name << ": " << e << " px, " << r.stats.num_inliers << " inliers");
    CHECK(e < 5.0);
    sum += e;
  }
  CHECK(sum / static_cast<double>(pairs.size()) < 3.0);
}

TEST_CASE("real fundamental pairs, 10 seeds each: the default's mean error stays low whatever the seed") {
  // One seed's result on these pairs is a draw among near-equal optima; averaged over seeds, the
  // MSAC default of earlier versions (a local optimisation triggered only by models beating the
  // optimised best, no Sampson polish) was at 3.05 px here, its MAGSAC++ at 6.40 px.
  const auto found = pairs_or_skip("fundamental");
  if (!found) return;
  const auto& pairs = *found;
  double sum = 0;
  int runs = 0;
  for (const auto& p : pairs) {
    for (std::uint64_t seed = 0; seed < 10; ++seed) {
      CAPTURE(p.name);
      CAPTURE(seed);
      badet::ransac::RansacOptions o;
      o.seed = seed;
      const auto r = badet::ransac::find_fundamental(p.a, p.b, o);
      REQUIRE(r.ok());
      sum += f_error(p, r.model);
      ++runs;
    }
  }
  MESSAGE("mean over pairs and seeds: " << sum / runs << " px");
  CHECK(sum / runs < 2.0);
}
