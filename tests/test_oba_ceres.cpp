// The native OBA solver and the same problem built in Ceres (badet/ceres/oba.hpp) reach the same
// final cost and the same poses, with and without a robust loss and the optional priors.
#include <cmath>

#include <doctest/doctest.h>

#include "badet/ceres/oba.hpp"
#include "badet/oba/solver.hpp"
#include "oba_synthetic.hpp"
#include "test_util.hpp"

using namespace badet::oba;

namespace {

void compare(const ObaOptions& options, const SyntheticOptions& so) {
  const auto tr = make_synthetic_tracklet(so);
  ObaSolver native(options);
  const auto res = native.solve(tr.frames, tr.observations, tr.camera);
  REQUIRE(res.refined);
  badet::ceres_backend::CeresOba ceres_oba(native.problem(), options);
  const auto summary = ceres_oba.solve();
  REQUIRE(summary.IsSolutionUsable());
  CAPTURE(so.seed);
  CAPTURE(res.summary.iterations);
  CAPTURE(summary.iterations.size());
  CHECK(std::abs(summary.initial_cost - res.summary.initial_cost) <= 1e-9 * res.summary.initial_cost);
  CHECK(std::abs(summary.final_cost - res.summary.final_cost) <= 1e-6 * res.summary.final_cost);
  // The same trust-region logic: Ceres lists iteration 0 as well.
  CHECK(std::abs(static_cast<int>(summary.iterations.size()) - 1 - res.summary.iterations) <= 3);
  for (std::size_t t = 0; t < res.boxes.size(); ++t) {
    CHECK((ceres_oba.poses()[t].head<3>() - res.boxes[t].center).norm() < 1e-3);
  }
}

}  // namespace

TEST_CASE("native OBA and Ceres reach the same final cost") {
  ObaOptions o;
  o.solver.function_tolerance = 1e-12;
  o.solver.parameter_tolerance = 1e-12;
  o.solver.gradient_tolerance = 1e-12;
  const int cases = badet::test::num_cases(4);
  for (int c = 0; c < cases; ++c) {
    SyntheticOptions so;
    so.num_frames = 10 + 5 * (c % 3);
    so.num_keypoints = 20 + 10 * (c % 2);
    so.seed = static_cast<unsigned>(200 + c);
    compare(o, so);
    ObaOptions robust = o;  // Huber loss, inside-box hinge, no velocity prior
    robust.loss = badet::solver::Loss::huber(1.0);
    robust.keypoints_inside_box = true;
    robust.inside_box_sigma = 0.2;
    robust.constant_velocity = false;
    compare(robust, so);
    SyntheticOptions missed = so;  // frames missed: unequal time steps in the velocity prior
    missed.miss_probability = 0.3;
    missed.num_frames = 24;  // leaves >= min_frames (10) frames
    compare(o, missed);
    ObaOptions still = o;  // a static object: first differences in the motion priors
    still.motion = MotionModel::static_object;
    compare(still, missed);
    ObaOptions paper = o;  // origin start, no keypoint prior
    paper.keypoint_init = KeypointInit::origin;
    paper.keypoint_prior = false;
    so.min_depth = 10;
    so.max_depth = 30;
    compare(paper, so);
  }
}

TEST_CASE("schur_pcg: Ceres's ITERATIVE_SCHUR with the same eta reaches the native cost") {
  ObaOptions o;
  o.solver.function_tolerance = 1e-12;
  o.solver.parameter_tolerance = 1e-12;
  o.solver.gradient_tolerance = 1e-12;
  o.solver.linear_solver = badet::solver::LinearSolverType::schur_pcg;
  o.solver.linear_model_tolerance = 1e-6;
  o.elimination = badet::oba::Elimination::keypoints;  // CG on every step
  for (int c = 0; c < 2; ++c) {
    SyntheticOptions so;
    so.num_frames = 40;  // 163 reduced unknowns: above iterative_min_size, so CG runs
    so.num_keypoints = 30;
    so.seed = static_cast<unsigned>(300 + c);
    const auto tr = make_synthetic_tracklet(so);
    ObaSolver native(o);
    const auto res = native.solve(tr.frames, tr.observations, tr.camera);
    REQUIRE(res.refined);
    CHECK(res.summary.linear_solver == badet::solver::LinearSolverType::schur_pcg);
    CHECK(res.summary.linear_iterations > 0);
    badet::ceres_backend::CeresOba ceres_oba(native.problem(), o);
    CHECK(ceres_oba.options().linear_solver_type == ceres::ITERATIVE_SCHUR);
    CHECK(ceres_oba.options().eta == o.solver.linear_model_tolerance);
    const auto summary = ceres_oba.solve();
    REQUIRE(summary.IsSolutionUsable());
    CAPTURE(so.seed);
    CHECK(std::abs(summary.final_cost - res.summary.final_cost) <= 1e-6 * res.summary.final_cost);
    for (std::size_t t = 0; t < res.boxes.size(); ++t) {
      CHECK((ceres_oba.poses()[t].head<3>() - res.boxes[t].center).norm() < 1e-3);
    }
  }
}
