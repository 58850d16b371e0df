// The featuremetric OBA (ObaOptions::featuremetric) and the same problem built in Ceres
// (badet/ceres/oba.hpp, dynamic-size autodiff through the same sampler) reach the same cost from
// the same start, with and without a robust loss.
#include <cmath>
#include <cstdlib>

#include <doctest/doctest.h>

#include "badet/ceres/oba.hpp"
#include "badet/geometry/yaw_pose.hpp"
#include "badet/oba/solver.hpp"
#include "featuremetric_scene.hpp"
#include "oba_state_util.hpp"

using namespace badet::oba;

TEST_CASE("native featuremetric OBA and Ceres reach the same final cost") {
  for (const auto loss : {badet::solver::LossKind::trivial, badet::solver::LossKind::cauchy}) {
    for (unsigned seed = 21; seed <= 23; ++seed) {
      CAPTURE(seed);
      CAPTURE(static_cast<int>(loss));
      FeaturemetricSceneOptions so;
      so.tracklet.num_frames = 12;
      so.tracklet.num_keypoints = 150;
      so.tracklet.seed = seed;
      so.tracklet.min_depth = 10;
      so.tracklet.max_depth = 25;
      const auto sc = make_featuremetric_scene(so);
      ObaOptions o;
      o.featuremetric.loss = loss;
      o.solver.function_tolerance = 1e-12;
      o.solver.parameter_tolerance = 1e-12;
      o.solver.gradient_tolerance = 1e-12;
      ObaSolver native(o);
      native.prepare(sc.tracklet.frames, sc.quantised, sc.tracklet.camera);
      std::srand(seed);
      const ObaState start = perturbed(native.start(), 0.02, o.pose_model);
      const ObaResult res = native.refine_featuremetric(sc.tracklet.frames, sc.quantised, sc.tracklet.camera, start);
      REQUIRE(res.featuremetric);
      // The problem calibrated at the same start, in Ceres.
      ObaSolver other(o);
      other.prepare(sc.tracklet.frames, sc.quantised, sc.tracklet.camera);
      badet::ceres_backend::CeresOba ceres_oba(other.prepare_featuremetric(start), o);
      std::vector<Eigen::Vector4d> poses;
      for (const auto& X : start.T_cam_obj) poses.emplace_back(X.translation().x(), X.translation().y(), X.translation().z(),
                                                                badet::YawPose<double>::from_se3(X).yaw);
      ceres_oba.set_state(poses, start.size, start.points);
      const auto summary = ceres_oba.solve();
      REQUIRE(summary.IsSolutionUsable());
      const auto& s = res.featuremetric_summary;
      CAPTURE(s.iterations);
      CAPTURE(summary.iterations.size());
      // The native cost comes from float inner products of the channels' differences
      // (QuadProducts), Ceres's from the channels sampled in double: equal to the float rounding
      // of those products, which is relative to the differences' squared norms (of the order of
      // the initial cost), not to the small cost at a minimum where the samples nearly match.
      CHECK(std::abs(summary.initial_cost - s.initial_cost) <= 1e-6 * s.initial_cost);
      CHECK(std::abs(summary.final_cost - s.final_cost) <= 1e-6 * s.initial_cost);
      for (std::size_t t = 0; t < res.boxes.size(); ++t) {
        CHECK((ceres_oba.poses()[t].head<3>() - res.boxes[t].center).norm() < 1e-3);
      }
    }
  }
}
