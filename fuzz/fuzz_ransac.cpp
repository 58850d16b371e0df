// find_homography, find_fundamental and find_essential on arbitrary correspondences: a status,
// and with success a finite model and an inlier mask of one entry per correspondence; or
// std::invalid_argument for non-finite coordinates. The input is text in the layout of the shared
// pairs (rows "x1 y1 1 x2 y2 1 label", at most 48 read), after one byte that picks the estimator
// and the scoring, so the real pairs seed it. The row and iteration bounds keep a run short (about a
// millisecond under the sanitizers).
#include <cstdlib>
#include <stdexcept>
#include <string>
#include <vector>

#include "badet/ransac/essential.hpp"
#include "badet/ransac/fundamental.hpp"
#include "badet/ransac/homography.hpp"
#include "fuzz_common.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size == 0) return 0;
  const int which = data[0] % 3;
  badet::ransac::RansacOptions o;
  o.max_iterations = 60;
  o.scoring = (data[0] / 3) % 2 == 0 ? badet::ransac::Scoring::msac : badet::ransac::Scoring::magsac;
  const std::string text(reinterpret_cast<const char*>(data) + 1, size - 1);
  std::vector<double> v;
  for (const char* p = text.c_str(); *p != '\0' && v.size() < 7 * 48;) {
    char* end = nullptr;
    const double x = std::strtod(p, &end);
    if (end == p) {
      ++p;
      continue;
    }
    v.push_back(x);
    p = end;
  }
  std::vector<Eigen::Vector2d> x1, x2;
  for (std::size_t r = 0; r + 7 <= v.size(); r += 7) {
    x1.emplace_back(v[r], v[r + 1]);
    x2.emplace_back(v[r + 3], v[r + 4]);
  }
  const int n = static_cast<int>(x1.size());
  using badet::fuzz::expect;
  try {
    const auto check = [&](const auto& r, bool model_finite) {
      expect(r.inlier_mask.size() == x1.size(), "one mask entry per correspondence");
      if (r.ok()) {
        expect(model_finite, "a finite model");
        expect(r.stats.num_inliers >= 0 && r.stats.num_inliers <= n, "inlier count in range");
      }
      expect(r.stats.iterations <= o.max_iterations, "at most max_iterations samples");
    };
    if (which == 0) {
      const auto r = badet::ransac::find_homography(x1, x2, o);
      check(r, r.model.allFinite());
    } else if (which == 1) {
      const auto r = badet::ransac::find_fundamental(x1, x2, o);
      check(r, r.model.allFinite());
    } else {
      const badet::PinholeCamera<double> camera(700, 700, 500, 400);
      const auto r = badet::ransac::find_essential(x1, x2, camera, camera, o);
      check(r, r.model.E.allFinite() && r.model.R.allFinite() && r.model.t.allFinite());
    }
  } catch (const std::invalid_argument&) {
  }
  return 0;
}
