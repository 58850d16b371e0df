// The RANSAC loop allocates nothing: every global allocation in this executable is counted, and a
// second run on data of the same size (buffers sized by the first) must leave the count
// unchanged, for each estimator, with and without PROSAC, with both scorings.
#include <random>
#include <vector>

#include <doctest/doctest.h>

#include "badet/ransac/essential.hpp"
#include "badet/ransac/fundamental.hpp"
#include "badet/ransac/homography.hpp"
#include "badet/ransac/upright_essential.hpp"
#include "alloc_counter.hpp"
#include "test_util.hpp"

namespace {

using Vec2 = Eigen::Vector2d;
using namespace badet::ransac;

// Two calibrated views of random points, half of the matches replaced by outliers; normalised
// image coordinates (the homography and fundamental estimators take them as well).
void make_pair(std::vector<Vec2>& x1, std::vector<Vec2>& x2, std::vector<int>& order) {
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> u(-1, 1);
  std::normal_distribution<double> n(0, 1e-3);
  const Eigen::Matrix3d R = badet::SO3<double>::exp(Eigen::Vector3d(0.05, -0.1, 0.02)).matrix();
  const Eigen::Vector3d t = Eigen::Vector3d(1, 0.1, 0.05).normalized();
  for (int i = 0; i < 300; ++i) {
    const double Pz = 8 + 4 * u(rng), Py = 3 * u(rng);  // z, y, x (see test_util.hpp)
    const Eigen::Vector3d P(4 * u(rng), Py, Pz);
    x1.push_back(P.hnormalized() + badet::test::draw<2>([&] { return n(rng); }));
    x2.push_back(i % 2 == 0 ? Vec2((R * P + t).hnormalized() + badet::test::draw<2>([&] { return n(rng); }))
                            : Vec2(badet::test::draw<2>([&] { return u(rng); })));
    order.push_back((i * 7) % 300);  // a permutation (7 and 300 are coprime)
  }
}

template <class E>
long allocations_of_second_run(const E& est, RansacOptions o, const std::vector<int>& order, bool& ok) {
  Ransac<E> ransac(o);
  ransac.run(est, order);  // sizes the buffers
  const badet::test::AllocationScope allocs;
  const auto r = ransac.run(est, order);
  const long n = allocs.count();
  ok = r.ok();
  return n;
}

}  // namespace

TEST_CASE("RANSAC runs (sampling, scoring, local optimisation, refinement) do not allocate") {
  std::vector<Vec2> x1, x2;
  std::vector<int> order;
  make_pair(x1, x2, order);
  const HomographyEstimator h(x1, x2);
  const FundamentalEstimator f(x1, x2);
  const EssentialEstimator e(x1, x2);
  const UprightEssentialEstimator u(x1, x2);
  for (const auto scoring : {Scoring::msac, Scoring::magsac}) {
    for (const bool prosac : {false, true}) {
      CAPTURE(prosac);
      RansacOptions o;
      o.scoring = scoring;
      o.max_iterations = 300;
      o.threshold = 3e-3;
      const std::vector<int> none;
      const auto& ord = prosac ? order : none;
      bool ok = false;
      CHECK(allocations_of_second_run(h, o, ord, ok) == 0);
      CHECK(allocations_of_second_run(f, o, ord, ok) == 0);
      CHECK(ok);
      CHECK(allocations_of_second_run(e, o, ord, ok) == 0);
      CHECK(ok);
      CHECK(allocations_of_second_run(u, o, ord, ok) == 0);
    }
  }
}
