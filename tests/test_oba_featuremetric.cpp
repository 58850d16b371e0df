// Featuremetric OBA (paper Eq. 9 at inference, ObaOptions::featuremetric): gradient and
// Gauss-Newton Hessian against finite differences, recovery of a known scene's projections from
// feature maps rendered for it to a tenth of a cell, the two-stage solve, no allocation in the
// iterations, and bad input.
#include <cmath>
#include <cstdlib>
#include <limits>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include <doctest/doctest.h>

#include "badet/oba/solver.hpp"
#include "alloc_counter.hpp"
#include "featuremetric_scene.hpp"
#include "oba_state_util.hpp"

namespace {

using namespace badet::oba;
using badet::solver::LossKind;

FeaturemetricScene scene(unsigned seed, int T = 12, int m = 200) {
  FeaturemetricSceneOptions o;
  o.tracklet.num_frames = T;
  o.tracklet.num_keypoints = m;
  o.tracklet.seed = seed;
  o.tracklet.min_depth = 10;
  o.tracklet.max_depth = 25;
  o.tracklet.pixel_noise = 0;
  return make_featuremetric_scene(o);
}

// The problem's points in `solver`'s prepared problem order, taken from a result's keypoints.
ObaState state_of(const ObaResult& r, const ObaProblem& pb) {
  ObaState s;
  s.T_cam_obj = r.T_cam_obj;
  s.size = r.size;
  for (const int id : pb.point_id) s.points.push_back(r.keypoints_obj[static_cast<std::size_t>(id)]);
  return s;
}

// How closely a solution's poses move one physical point, in cells of each frame's grid (gauge
// free: a common motion of the object frame moves poses and points together). Each point i is
// anchored in the frame a whose observed cell gave its reference (ObaProblem::references): its
// projection there under the solution, u_a = project(T_a P_i), is lifted onto the true car, Q;
// in every other frame t that sees it, the error is |project(T_t P_i) - project(T_t^true Q)|.
double transfer_error_cells(const ObaResult& r, const FeaturemetricScene& sc, const ObaProblem& pb) {
  const auto& cam = sc.tracklet.camera;
  const auto C = static_cast<std::size_t>(pb.channels);
  double sum = 0;
  int n = 0;
  for (int i = 0; i < pb.num_points(); ++i) {
    const int b = pb.point_begin[static_cast<std::size_t>(i)], e = pb.point_begin[static_cast<std::size_t>(i) + 1];
    const float* ref = pb.references.data() + C * static_cast<std::size_t>(i);
    int anchor = -1;
    for (int j = b; j < e && anchor < 0; ++j) {
      const auto& o = pb.obs[static_cast<std::size_t>(j)];
      const float* f = pb.feature_grids[static_cast<std::size_t>(o.frame)].cell_at(o.px.x(), o.px.y());
      bool same = true;
      for (std::size_t k = 0; k < C; ++k) same = same && f[k] == ref[k];
      if (same) anchor = o.frame;
    }
    REQUIRE(anchor >= 0);
    const Eigen::Vector3d& P = r.keypoints_obj[static_cast<std::size_t>(pb.point_id[static_cast<std::size_t>(i)])];
    const auto ua = cam.project(Eigen::Vector3d(r.T_cam_obj[static_cast<std::size_t>(anchor)] * P));
    REQUIRE(ua.has_value());
    const auto& box_a = sc.tracklet.truth[static_cast<std::size_t>(anchor)];
    const Eigen::Vector3d d = cam.ray(*ua);
    const auto span = badet::PreparedRayBox(box_a, Eigen::Vector3d::Zero()).span(d);
    if (!span || !(span->t_near > 0)) continue;  // lifted off the car
    const Eigen::Vector3d Q = box_a.rotation().transpose() * (span->t_near * d - box_a.center);
    for (int j = b; j < e; ++j) {
      const auto t = static_cast<std::size_t>(pb.obs[static_cast<std::size_t>(j)].frame);
      if (static_cast<int>(t) == anchor) continue;
      const auto& box_t = sc.tracklet.truth[t];
      const auto u_sol = cam.project(Eigen::Vector3d(r.T_cam_obj[t] * P));
      const auto u_true = cam.project(Eigen::Vector3d(box_t.rotation() * Q + box_t.center));
      REQUIRE((u_sol && u_true));
      sum += (*u_sol - *u_true).norm() / sc.cell_size[t];
      ++n;
    }
  }
  REQUIRE(n > 0);
  return sum / n;
}

}  // namespace

TEST_CASE("featuremetric OBA: gradient and Gauss-Newton Hessian match finite differences") {
  for (const LossKind loss : {LossKind::trivial, LossKind::cauchy}) {
    for (const PoseModel model : {PoseModel::yaw_only, PoseModel::se3}) {
      CAPTURE(static_cast<int>(loss));
      CAPTURE(static_cast<int>(model));
      const auto sc = scene(3, 10, 80);
      ObaOptions o;
      o.pose_model = model;
      o.featuremetric.loss = loss;
      ObaSolver solver(o);
      solver.prepare(sc.tracklet.frames, sc.quantised, sc.tracklet.camera);
      std::srand(3);
      const ObaState s = perturbed(solver.start(), 0.02, model);
      const ObaProblem& pb = solver.prepare_featuremetric(s);
      REQUIRE(pb.featuremetric);
      Eigen::VectorXd g, r0;
      Eigen::MatrixXd H;
      double c0 = 0;
      REQUIRE(solver.linearize(s, g, H));
      REQUIRE(solver.evaluate(s, c0, &r0));
      CHECK(r0.size() > pb.channels * pb.num_observations());
      const auto n = g.size();
      Eigen::MatrixXd J(r0.size(), n);
      Eigen::VectorXd g_num(n);
      const double h = 1e-6;
      for (Eigen::Index k = 0; k < n; ++k) {
        Eigen::VectorXd d = Eigen::VectorXd::Zero(n);
        d[k] = h;
        Eigen::VectorXd rp, rm;
        double cp = 0, cm = 0;
        REQUIRE(solver.evaluate(moved(s, d, model), cp, &rp));
        REQUIRE(solver.evaluate(moved(s, -d, model), cm, &rm));
        J.col(k) = (rp - rm) / (2 * h);
        g_num[k] = (cp - cm) / (2 * h);
      }
      const double g_scale = 1.0 + g_num.cwiseAbs().maxCoeff();
      CHECK((g - g_num).cwiseAbs().maxCoeff() / g_scale < 1e-5);
      if (loss == LossKind::trivial) {
        const Eigen::MatrixXd H_num = J.transpose() * J;
        CHECK((H - H_num).cwiseAbs().maxCoeff() / (1.0 + H_num.cwiseAbs().maxCoeff()) < 1e-5);
      }
    }
  }
}

TEST_CASE("featuremetric OBA follows a known scene's surface points in feature maps rendered for it to a tenth of a cell") {
  // Observations quantised to their cells' centres (what the pipeline's matches give); the start
  // is their reprojection OBA. The references are cells' features, each computed for the surface
  // point its cell's centre sees: the refinement aligns the other frames to them.
  for (unsigned seed = 1; seed <= 4; ++seed) {
    CAPTURE(seed);
    const auto sc = scene(seed);
    ObaSolver solver;
    const ObaResult r0 = solver.solve(sc.tracklet.frames, sc.quantised, sc.tracklet.camera);
    CAPTURE(sc.quantised.size());
    CAPTURE(std::string(to_string(r0.status)));
    REQUIRE(r0.refined);
    solver.prepare(sc.tracklet.frames, sc.quantised, sc.tracklet.camera);
    const ObaState start = state_of(r0, solver.problem());
    const ObaResult r1 = solver.refine_featuremetric(sc.tracklet.frames, sc.quantised, sc.tracklet.camera, start);
    REQUIRE(r1.refined);
    CHECK(r1.featuremetric);
    const double before = transfer_error_cells(r0, sc, solver.problem());
    const double after = transfer_error_cells(r1, sc, solver.problem());
    MESSAGE("seed " << seed << ": transfer error " << before << " cells after the reprojection OBA, " << after
                    << " after the featuremetric refinement");
    CHECK(after < 0.1);
    CHECK(after < before);
  }
}

TEST_CASE("the two-stage solve runs the featuremetric refinement after the reprojection OBA") {
  const auto sc = scene(11);
  ObaOptions o;
  o.compute_covariance = true;
  ObaSolver plain(o);
  const ObaResult r0 = plain.solve(sc.tracklet.frames, sc.quantised, sc.tracklet.camera);
  o.featuremetric.enabled = true;
  ObaSolver solver(o);
  const ObaResult r = solver.solve(sc.tracklet.frames, sc.quantised, sc.tracklet.camera);
  REQUIRE(r.refined);
  CHECK(r.featuremetric);
  CHECK(r.summary.final_cost == doctest::Approx(r0.summary.final_cost));  // the first stage is unchanged
  CHECK(r.featuremetric_summary.final_cost < r.featuremetric_summary.initial_cost);
  CHECK(r.featuremetric_summary.num_residuals > 16 * static_cast<int>(sc.quantised.size()) - 1);
  CHECK(r.pose_covariance.size() == sc.tracklet.frames.size());
  CHECK(transfer_error_cells(r, sc, solver.problem()) < transfer_error_cells(r0, sc, solver.problem()));
  // Switched off, the solve is the reprojection OBA alone.
  CHECK_FALSE(r0.featuremetric);
  CHECK(r0.featuremetric_summary.status == badet::solver::Status::not_run);
}

TEST_CASE("no allocation inside the featuremetric iterations") {
  for (const auto linear : {badet::solver::LinearSolverType::schur_dense, badet::solver::LinearSolverType::schur_pcg}) {
    const auto sc = scene(5, 15, 150);
    ObaOptions o;
    o.solver.linear_solver = linear;
    o.iterative_min_size = 0;
    o.solver.function_tolerance = 1e-15;
    o.solver.parameter_tolerance = 1e-15;
    o.solver.gradient_tolerance = 0;
    o.solver.max_iterations = 10;
    badet::test::IterationAllocations allocs;
    o.solver.callback = allocs.callback();
    ObaSolver solver(o);
    solver.prepare(sc.tracklet.frames, sc.quantised, sc.tracklet.camera);
    std::srand(5);
    const ObaState start = perturbed(solver.start(), 0.02, o.pose_model);
    const ObaResult r = solver.refine_featuremetric(sc.tracklet.frames, sc.quantised, sc.tracklet.camera, start);
    CAPTURE(static_cast<int>(linear));
    CHECK(r.featuremetric);
    CHECK(allocs.calls() >= 3);
    CHECK(allocs.between_first_and_last() == 0);
  }
}

TEST_CASE("featuremetric OBA: bad input gives a clear error") {
  const auto sc = scene(7, 10, 120);
  const auto& cam = sc.tracklet.camera;
  ObaOptions o;
  o.featuremetric.enabled = true;
  ObaSolver solver(o);
  const auto throws_with = [&](std::vector<FrameInput> frames, const std::vector<Observation>& obs, const std::string& what) {
    try {
      solver.solve(frames, obs, cam);
      FAIL("no exception, expected: " << what);
    } catch (const std::invalid_argument& e) {
      CHECK_MESSAGE(std::string(e.what()).find(what) != std::string::npos, e.what());
    }
  };
  {
    std::vector<float> nan_data = sc.features[2];
    nan_data[17] = std::numeric_limits<float>::quiet_NaN();
    auto frames = sc.tracklet.frames;
    frames[2].features->data = std::span<const float>(nan_data);
    throws_with(frames, sc.quantised, "frames[2].features must be finite");
  }
  {
    auto frames = sc.tracklet.frames;
    frames[3].features.reset();
    throws_with(frames, sc.quantised, "features must be given for every frame or for none (frames[3])");
  }
  {
    auto frames = sc.tracklet.frames;
    frames[1].features->channels = 8;
    frames[1].features->data = frames[1].features->data.first(frames[1].features->data.size() / 2);
    throws_with(frames, sc.quantised, "same channels");
  }
  {
    auto frames = sc.tracklet.frames;
    frames[4].features->data = frames[4].features->data.first(10);
    throws_with(frames, sc.quantised, "frames[4].features: need rows, cols, channels >= 1");
  }
  {
    auto frames = sc.tracklet.frames;
    for (auto& f : frames) f.features.reset();
    throws_with(frames, sc.quantised, "options.featuremetric needs the RoI features");
  }
  CHECK_THROWS_AS(ObaSolver([] {
                    ObaOptions b;
                    b.featuremetric.loss_scale = 0;
                    return b;
                  }()),
                  std::invalid_argument);
  // A state of the wrong shape.
  ObaState wrong;
  wrong.T_cam_obj.resize(2);
  CHECK_THROWS_AS(solver.refine_featuremetric(sc.tracklet.frames, sc.quantised, cam, wrong), std::invalid_argument);
  // Empty tracks: the solve passes the tracklet through, the refinement has nothing to calibrate.
  const ObaResult passed = solver.solve(sc.tracklet.frames, {}, cam);
  CHECK(passed.status == ObaStatus::too_few_keypoints);
  CHECK_FALSE(passed.featuremetric);
  solver.prepare(sc.tracklet.frames, {}, cam);
  const ObaResult none = solver.refine_featuremetric(sc.tracklet.frames, {}, cam, solver.start());
  CHECK_FALSE(none.refined);
  CHECK_FALSE(none.featuremetric);
  CHECK(none.featuremetric_summary.status == badet::solver::Status::invalid_problem);
  CHECK_THROWS_AS(solver.prepare_featuremetric(solver.start()), std::invalid_argument);
}
