// Object-centric bundle adjustment: derivatives against finite differences, exact recovery
// without noise, the accuracy gain with noisy priors, the gauge, pass-through, input errors, no
// allocation in the iteration loop, the covariance against a dense inverse Hessian, and the
// keypoint initialisation measurement reported in docs/oba.md.
#include <cmath>
#include <numbers>
#include <stdexcept>
#include <utility>
#include <vector>

#include <doctest/doctest.h>

#include "badet/autodiff/jet.hpp"
#include "badet/oba/motion_test.hpp"
#include "badet/oba/solver.hpp"
#include "oba_synthetic.hpp"
#include "oba_state_util.hpp"
#include "alloc_counter.hpp"
#include "test_util.hpp"

namespace {

using namespace badet::oba;
using badet::SE3d;
using badet::solver::LinearSolverType;

SyntheticTracklet small_tracklet(unsigned seed, int T = 10, int m = 12, double noise = 1.0) {
  SyntheticOptions so;
  so.num_frames = T;
  so.num_keypoints = m;
  so.seed = seed;
  so.noise_scale = noise;
  return make_synthetic_tracklet(so);
}

// A state away from the start (so that every Jacobian term is non-trivial).
ObaState perturbed_start(ObaSolver& solver, unsigned seed, PoseModel model) {
  std::srand(seed);
  return perturbed(solver.start(), 0.05, model);
}

void check_derivatives(ObaOptions options, unsigned seed) {
  const auto tr = small_tracklet(seed);
  ObaSolver solver(options);
  solver.prepare(tr.frames, tr.observations, tr.camera);
  const ObaState s = perturbed_start(solver, seed, options.pose_model);
  Eigen::VectorXd g;
  Eigen::MatrixXd H;
  REQUIRE(solver.linearize(s, g, H));
  const auto n = g.size();
  Eigen::VectorXd r0;
  double c0 = 0;
  REQUIRE(solver.evaluate(s, c0, &r0));
  Eigen::MatrixXd J(r0.size(), n);
  Eigen::VectorXd g_num(n);
  const double h = 1e-6;
  for (Eigen::Index k = 0; k < n; ++k) {
    Eigen::VectorXd d = Eigen::VectorXd::Zero(n);
    d[k] = h;
    Eigen::VectorXd rp, rm;
    double cp = 0, cm = 0;
    REQUIRE(solver.evaluate(moved(s, d, options.pose_model), cp, &rp));
    REQUIRE(solver.evaluate(moved(s, -d, options.pose_model), cm, &rm));
    J.col(k) = (rp - rm) / (2 * h);
    g_num[k] = (cp - cm) / (2 * h);
  }
  const double g_scale = 1.0 + g_num.cwiseAbs().maxCoeff();
  CHECK((g - g_num).cwiseAbs().maxCoeff() / g_scale < 1e-5);
  if (options.loss.kind == badet::solver::LossKind::trivial) {
    const Eigen::MatrixXd H_num = J.transpose() * J;
    CHECK((H - H_num).cwiseAbs().maxCoeff() / (1.0 + H_num.cwiseAbs().maxCoeff()) < 1e-5);
    CHECK((g - J.transpose() * r0).cwiseAbs().maxCoeff() / g_scale < 1e-5);
  }
}

// A parked car's tracklet options (the static-object tests).
SyntheticOptions parked_car(unsigned seed, int frames, int keypoints) {
  SyntheticOptions so;
  so.num_frames = frames;
  so.num_keypoints = keypoints;
  so.seed = seed;
  so.max_speed = 0;
  return so;
}

double mean_center_error(const std::vector<badet::Box3D<double>>& boxes, const SyntheticTracklet& tr) {
  double e = 0;
  for (std::size_t t = 0; t < boxes.size(); ++t) e += (boxes[t].center - tr.truth[t].center).norm();
  return e / static_cast<double>(boxes.size());
}

}  // namespace

TEST_CASE("OBA gradient and Gauss-Newton Hessian match finite differences") {
  ObaOptions o;
  SUBCASE("yaw-only") { check_derivatives(o, 3); }
  SUBCASE("yaw-only, no velocity prior, keypoints inside the box") {
    o.constant_velocity = false;
    o.keypoints_inside_box = true;
    o.inside_box_sigma = 0.02;
    check_derivatives(o, 4);
  }
  SUBCASE("se3") {
    o.pose_model = PoseModel::se3;
    check_derivatives(o, 5);
  }
  SUBCASE("yaw-only, Huber loss (gradient)") {
    o.loss = badet::solver::Loss::huber(0.5);
    check_derivatives(o, 6);
  }
  SUBCASE("yaw-only, static object prior") {
    o.motion = MotionModel::static_object;
    check_derivatives(o, 7);
  }
}

TEST_CASE("a parked car: the static prior reduces the depth error of a shared detection bias") {
  // The detector puts every frame of the car 6 % too far along its ray (a per-object bias no
  // temporal average removes). With constant velocity the scaled trajectory explains the
  // keypoints as well as the true one (docs/oba.md, "Gauge") and the bias stays; standing still,
  // the scaled trajectory moves with the ego, against the static prior, and the keypoints
  // triangulate the true scale. The box's centre still follows the biased depth priors in part
  // (the object frame may move against its keypoints), so the bias is reduced, not removed, and
  // reduced more the tighter the static prior holds (velocity_sigma 5 cm per frame, 5 mm).
  const int cases = badet::test::num_cases(6);
  double e_cv = 0, e_static = 0, e_tight = 0;
  int better = 0;
  for (int c = 0; c < cases; ++c) {
    SyntheticOptions so = parked_car(static_cast<unsigned>(300 + c), 30, 40);
    so.min_ego_speed = 8;  // 8-10 m/s: a baseline of 23-29 m over the 30 frames
    so.min_depth = 40;     // and the car stays ahead of the camera
    so.max_depth = 60;
    so.noise_scale = 0.3;
    so.pixel_noise = 0.3;
    auto tr = make_synthetic_tracklet(so);
    for (auto& f : tr.frames) f.detection.center *= 1.06;
    const ObaOptions cv;
    ObaOptions still = cv;
    still.motion = MotionModel::static_object;
    ObaOptions tight = still;
    tight.velocity_sigma = 0.005;
    tight.yaw_rate_sigma = 0.001;
    const auto r_cv = ObaSolver(cv).solve(tr.frames, tr.observations, tr.camera);
    const auto r_static = ObaSolver(still).solve(tr.frames, tr.observations, tr.camera);
    const auto r_tight = ObaSolver(tight).solve(tr.frames, tr.observations, tr.camera);
    REQUIRE(r_cv.refined);
    REQUIRE(r_static.refined);
    REQUIRE(r_tight.refined);
    const double a = mean_center_error(r_cv.boxes, tr), b = mean_center_error(r_static.boxes, tr),
                 d = mean_center_error(r_tight.boxes, tr);
    MESSAGE("case " << c << ": centre error constant velocity " << a << " m, static " << b << " m, tight " << d << " m");
    e_cv += a;
    e_static += b;
    e_tight += d;
    better += b < a ? 1 : 0;
  }
  CHECK(better >= cases - 1);
  CHECK(e_static < 0.9 * e_cv);
  CHECK(e_tight < 0.8 * e_cv);
}

TEST_CASE("the static-object test: small for a parked car, large for a moving one") {
  int parked_static = 0, moving_static = 0;
  const int cases = 10;
  for (int c = 0; c < cases; ++c) {
    SyntheticOptions so = parked_car(static_cast<unsigned>(400 + c), 15, 10);
    const auto parked = make_synthetic_tracklet(so);
    const auto s_parked = static_object_statistic(parked.frames, ObaOptions{});
    REQUIRE(s_parked.has_value());
    parked_static += *s_parked <= kStaticObjectChi2 ? 1 : 0;
    so.max_speed = 8;
    so.seed = static_cast<unsigned>(500 + c);
    auto moving = make_synthetic_tracklet(so);
    // At least 3 m/s: slower cars over 1.5 s at these noise levels need not be told apart.
    const Eigen::Vector3d d = *moving.frames.back().T_world_cam * moving.truth.back().center -
                              *moving.frames.front().T_world_cam * moving.truth.front().center;
    if (d.norm() < 3.0 * 1.4) continue;
    const auto s_moving = static_object_statistic(moving.frames, ObaOptions{});
    REQUIRE(s_moving.has_value());
    moving_static += *s_moving <= kStaticObjectChi2 ? 1 : 0;
  }
  // The 99 % quantile: a parked car is taken as moving in about 1 case of 100.
  CHECK(parked_static >= cases - 1);
  CHECK(moving_static == 0);
  // Without ego poses or with two frames there is nothing to test.
  SyntheticOptions so;
  so.with_ego_poses = false;
  CHECK_FALSE(static_object_statistic(make_synthetic_tracklet(so).frames, ObaOptions{}).has_value());
  so.with_ego_poses = true;
  so.num_frames = 2;
  CHECK_FALSE(static_object_statistic(make_synthetic_tracklet(so).frames, ObaOptions{}).has_value());
}

TEST_CASE("OBA recovers a noise-free tracklet exactly") {
  for (const auto model : {PoseModel::yaw_only, PoseModel::se3}) {
    for (const auto init : {KeypointInit::ray_cast, KeypointInit::origin}) {
      SyntheticOptions so;
      so.num_frames = 15;
      so.num_keypoints = 30;
      so.seed = 21;
      so.noise_scale = 0;
      so.pixel_noise = 0;
      auto tr = make_synthetic_tracklet(so);
      // The start (detections, keypoints on the box) is away from the truth; the priors are exact.
      ObaOptions o;
      o.pose_model = model;
      o.keypoint_init = init;
      o.keypoint_prior = false;  // the one residual the truth does not zero
      o.solver.function_tolerance = 1e-14;
      o.solver.parameter_tolerance = 1e-14;
      ObaSolver solver(o);
      const auto res = solver.solve(tr.frames, tr.observations, tr.camera);
      CAPTURE(static_cast<int>(model));
      CAPTURE(static_cast<int>(init));
      REQUIRE(res.refined);
      CHECK(res.summary.final_cost < 1e-12);
      for (std::size_t t = 0; t < res.boxes.size(); ++t) {
        CHECK((res.boxes[t].center - tr.truth[t].center).norm() < 1e-5);
        CHECK(std::abs(badet::heading_difference(res.boxes[t].yaw, tr.truth[t].yaw)) < 1e-6);
        CHECK(std::abs(res.boxes[t].l - tr.truth[t].l) < 1e-5);
      }
      for (std::size_t i = 0; i < tr.keypoints.size(); ++i) {
        CHECK((res.keypoints_obj[i] - tr.keypoints[i]).norm() < 1e-4);
      }
    }
  }
}

TEST_CASE("the keypoint prior centred on the start leaves the box centre unbiased") {
  // Keypoints on the faces turned to the camera only, as a camera sees a car; exact detections
  // and pixels. The ray-cast start of such a keypoint is its true position, so the truth zeroes
  // every residual of the start-centred problem and stays its solution; the prior about the box
  // centre pulls the keypoints, and with them the poses, off the truth (docs/oba.md).
  SyntheticOptions so;
  so.num_frames = 15;
  so.num_keypoints = 60;
  so.seed = 5;
  so.noise_scale = 0;
  so.pixel_noise = 0;
  auto tr = make_synthetic_tracklet(so);
  std::vector<bool> first_seen(tr.keypoints.size(), false), facing(tr.keypoints.size(), false);
  for (const auto& ob : tr.observations) {  // ordered by keypoint, then frame
    const auto i = static_cast<std::size_t>(ob.keypoint);
    if (first_seen[i]) continue;
    first_seen[i] = true;
    const auto& b = tr.truth[static_cast<std::size_t>(ob.frame)];
    const Eigen::Vector3d& P = tr.keypoints[i];
    const Eigen::Vector3d half(b.l / 2, b.h / 2, b.w / 2);
    Eigen::Vector3d n_obj = Eigen::Vector3d::Zero();
    for (int k = 0; k < 3; ++k) {
      if (std::abs(std::abs(P[k]) - half[k]) < 1e-12) n_obj[k] = P[k] > 0 ? 1 : -1;
    }
    const Eigen::Vector3d p_cam = b.rotation() * P + b.center;
    facing[i] = (b.rotation() * n_obj).dot(p_cam) < 0;
  }
  std::erase_if(tr.observations, [&](const Observation& ob) { return !facing[static_cast<std::size_t>(ob.keypoint)]; });
  REQUIRE(tr.observations.size() > 100);
  double range_error[2] = {0, 0}, center_error[2] = {0, 0};
  for (const auto centre : {KeypointPriorCentre::start, KeypointPriorCentre::box_centre}) {
    ObaOptions o;
    o.keypoint_prior_centre = centre;
    o.solver.function_tolerance = 1e-14;
    o.solver.parameter_tolerance = 1e-14;
    ObaSolver solver(o);
    const auto res = solver.solve(tr.frames, tr.observations, tr.camera);
    REQUIRE(res.refined);
    double e = 0;
    for (std::size_t t = 0; t < res.boxes.size(); ++t) e += res.boxes[t].center.norm() - tr.truth[t].center.norm();
    const std::size_t k = centre == KeypointPriorCentre::start ? 0 : 1;
    range_error[k] = e / static_cast<double>(res.boxes.size());
    center_error[k] = mean_center_error(res.boxes, tr);
    if (centre == KeypointPriorCentre::start) {
      CHECK(res.summary.final_cost < 1e-12);
    }
  }
  CAPTURE(range_error[1]);
  CHECK(center_error[0] < 1e-5);
  CHECK(center_error[1] > 0.03);
  CHECK(std::abs(range_error[1]) > 0.03);  // mostly in range (seed 5: 9 cm away from the camera)
}

TEST_CASE("missed frames: the velocity prior follows the frame times") {
  SyntheticOptions so;
  so.num_frames = 20;
  so.num_keypoints = 30;
  so.seed = 5;
  so.noise_scale = 0;
  so.pixel_noise = 0;
  so.miss_probability = 0.35;
  auto tr = make_synthetic_tracklet(so);
  REQUIRE(tr.frames.size() < 18);  // frames were dropped
  ObaOptions o;
  o.keypoint_prior = false;
  o.solver.function_tolerance = 1e-14;
  o.solver.parameter_tolerance = 1e-14;
  ObaSolver solver(o);
  auto max_centre_error = [&](const ObaResult& r) {
    double e = 0;
    for (std::size_t t = 0; t < r.boxes.size(); ++t) e = std::max(e, (r.boxes[t].center - tr.truth[t].center).norm());
    return e;
  };
  // With time stamps the truth zeroes every residual, as without missed frames.
  const auto timed = solver.solve(tr.frames, tr.observations, tr.camera);
  REQUIRE(timed.refined);
  CHECK(timed.summary.final_cost < 1e-12);
  CHECK(max_centre_error(timed) < 1e-5);
  // Taken as equally spaced, the moving car's gaps bend the velocity prior away from the truth.
  for (auto& f : tr.frames) f.time.reset();
  const auto untimed = solver.solve(tr.frames, tr.observations, tr.camera);
  REQUIRE(untimed.refined);
  CHECK(untimed.summary.final_cost > 1e-6);
  CHECK(max_centre_error(untimed) > 1e-3);
}

TEST_CASE("with noisy priors OBA reduces the centre error of the detections") {
  const int cases = badet::test::num_cases(16);
  double e_det = 0, e_oba = 0;
  int better = 0;
  ObaSolver solver;
  for (int c = 0; c < cases; ++c) {
    SyntheticOptions so;
    so.num_frames = 20;
    so.num_keypoints = 40;
    so.seed = static_cast<unsigned>(100 + c);
    const auto tr = make_synthetic_tracklet(so);
    const auto res = solver.solve(tr.frames, tr.observations, tr.camera);
    REQUIRE(res.refined);
    std::vector<badet::Box3D<double>> det;
    for (const auto& f : tr.frames) det.push_back(f.detection);
    const double a = mean_center_error(det, tr), b = mean_center_error(res.boxes, tr);
    e_det += a;
    e_oba += b;
    better += b < a ? 1 : 0;
  }
  MESSAGE("mean centre error: detections " << e_det / cases << " m, OBA " << e_oba / cases << " m");
  CHECK(e_oba < 0.7 * e_det);
  CHECK(better >= 0.8 * cases);
}

TEST_CASE("the constant-yaw-rate prior pools the noisy detected headings of a tracklet") {
  const int cases = badet::test::num_cases(16);
  double e_det = 0, e_with = 0, e_without = 0;
  ObaOptions without;
  without.constant_yaw_rate = false;
  ObaSolver with_prior, without_prior(without);
  auto yaw_error = [](const std::vector<badet::Box3D<double>>& boxes, const SyntheticTracklet& tr) {
    double e = 0;
    for (std::size_t t = 0; t < boxes.size(); ++t) e += std::abs(badet::heading_difference(boxes[t].yaw, tr.truth[t].yaw));
    return e / static_cast<double>(boxes.size());
  };
  for (int c = 0; c < cases; ++c) {
    SyntheticOptions so;
    so.num_frames = 20;
    so.num_keypoints = 20;
    so.seed = static_cast<unsigned>(300 + c);
    so.yaw_a = 0.15;  // a monocular detector's heading noise
    const auto tr = make_synthetic_tracklet(so);
    const auto a = with_prior.solve(tr.frames, tr.observations, tr.camera);
    const auto b = without_prior.solve(tr.frames, tr.observations, tr.camera);
    REQUIRE(a.refined);
    REQUIRE(b.refined);
    std::vector<badet::Box3D<double>> det;
    for (const auto& f : tr.frames) det.push_back(f.detection);
    e_det += yaw_error(det, tr);
    e_with += yaw_error(a.boxes, tr);
    e_without += yaw_error(b.boxes, tr);
  }
  MESSAGE("mean |yaw error|: detections " << e_det / cases << ", OBA without the yaw-rate prior " << e_without / cases
                                          << ", with it " << e_with / cases << " rad");
  CHECK(e_with < 0.8 * e_without);
  CHECK(e_with < 0.5 * e_det);
}

TEST_CASE("the priors fix the gauge: scaling the whole solution raises the cost") {
  auto tr = small_tracklet(8, 12, 20, 0.0);
  for (auto& o : tr.observations) o.px = tr.camera.project(tr.truth[static_cast<std::size_t>(o.frame)].rotation() *
                                                                 tr.keypoints[static_cast<std::size_t>(o.keypoint)] +
                                                             tr.truth[static_cast<std::size_t>(o.frame)].center)
                                             .value();
  ObaOptions o;
  o.keypoint_prior = false;  // the one residual the truth does not zero
  ObaSolver solver(o);
  solver.prepare(tr.frames, tr.observations, tr.camera);
  ObaState truth = solver.start();
  for (std::size_t t = 0; t < truth.T_cam_obj.size(); ++t) {
    truth.T_cam_obj[t] = SE3d(badet::SO3d::rot_y(tr.truth[t].yaw), tr.truth[t].center);
  }
  truth.size = Eigen::Vector3d(tr.truth[0].l, tr.truth[0].w, tr.truth[0].h);
  for (int i = 0; i < solver.problem().num_points(); ++i) {
    truth.points[static_cast<std::size_t>(i)] = tr.keypoints[static_cast<std::size_t>(solver.problem().point_id[static_cast<std::size_t>(i)])];
  }
  double c_truth = 0;
  Eigen::VectorXd r;
  REQUIRE(solver.evaluate(truth, c_truth, &r));
  const auto n_reproj = static_cast<Eigen::Index>(2 * solver.problem().num_observations());
  CHECK(r.head(n_reproj).norm() < 1e-8);
  CHECK(c_truth < 1e-12);
  for (const double k : {0.9, 1.1}) {
    ObaState scaled = truth;
    for (auto& X : scaled.T_cam_obj) X = SE3d(X.so3(), k * X.translation());
    scaled.size *= k;
    for (auto& P : scaled.points) P *= k;
    double c = 0;
    REQUIRE(solver.evaluate(scaled, c, &r));
    CHECK(r.head(n_reproj).norm() < 1e-8);  // reprojection alone cannot see the scale
    CHECK(c > 1.0);                         // the priors can
  }
}

TEST_CASE("short or sparse tracklets are passed through unchanged") {
  ObaSolver solver;
  const auto short_tr = small_tracklet(9, 9, 20);
  auto res = solver.solve(short_tr.frames, short_tr.observations, short_tr.camera);
  CHECK(res.status == ObaStatus::too_few_frames);
  CHECK_FALSE(res.refined);
  REQUIRE(res.boxes.size() == 9);
  for (std::size_t t = 0; t < 9; ++t) CHECK(res.boxes[t].to_vector() == short_tr.frames[t].detection.to_vector());
  CHECK(res.boxes_world.size() == 9);

  auto sparse = small_tracklet(10, 12, 20);
  sparse.observations.resize(static_cast<std::size_t>(5 * 12 - 1));
  res = solver.solve(sparse.frames, sparse.observations, sparse.camera);
  CHECK(res.status == ObaStatus::too_few_keypoints);
  CHECK(res.boxes[3].to_vector() == sparse.frames[3].detection.to_vector());

  ObaOptions o;
  o.min_frames = 5;
  ObaSolver loose(o);
  res = loose.solve(short_tr.frames, short_tr.observations, short_tr.camera);
  CHECK(res.status == ObaStatus::refined);
}

TEST_CASE("bad input throws std::invalid_argument") {
  ObaSolver solver;
  auto tr = small_tracklet(11);
  auto expect_throw = [&](auto frames, auto obs) {
    CHECK_THROWS_AS(solver.solve(frames, obs, tr.camera), std::invalid_argument);
  };
  expect_throw(std::vector<FrameInput>{}, tr.observations);
  {
    auto f = tr.frames;
    f[2].detection.center.x() = std::nan("");
    expect_throw(f, tr.observations);
    f = tr.frames;
    f[1].detection.l = 0;
    expect_throw(f, tr.observations);
    f = tr.frames;
    f[1].detection.center.z() = -3;
    expect_throw(f, tr.observations);
    f = tr.frames;
    (*f[0].sigma)[2] = 0;
    expect_throw(f, tr.observations);
    f = tr.frames;
    f[4].T_world_cam.reset();
    expect_throw(f, tr.observations);
    f = tr.frames;
    f[3].time.reset();  // time stamps for some frames only
    expect_throw(f, tr.observations);
    f = tr.frames;
    f[3].time = *f[2].time;  // not increasing
    expect_throw(f, tr.observations);
    f = tr.frames;
    f[3].time = std::nan("");
    expect_throw(f, tr.observations);
  }
  {
    auto o = tr.observations;
    o[0].frame = 10;
    expect_throw(tr.frames, o);
    o = tr.observations;
    o[0].keypoint = -1;
    expect_throw(tr.frames, o);
    o = tr.observations;
    o[1].px.y() = std::numeric_limits<double>::infinity();
    expect_throw(tr.frames, o);
    o = tr.observations;
    o.push_back(o[0]);
    expect_throw(tr.frames, o);
    o = tr.observations;
    o[0].weight = -1;
    expect_throw(tr.frames, o);
  }
  {
    ObaOptions o;
    o.pixel_sigma = 0;
    CHECK_THROWS_AS(ObaSolver{o}, std::invalid_argument);
    std::string why;
    CHECK_FALSE(o.is_valid(&why));
    CHECK(why.find("pixel_sigma") != std::string::npos);
    o = ObaOptions{};
    o.solver.linear_solver = LinearSolverType::dense_qr;
    CHECK_FALSE(o.is_valid(&why));
    CHECK(why.find("linear_solver") != std::string::npos);
    o = ObaOptions{};
    o.solver.linear_model_tolerance = -0.1;
    CHECK_THROWS_AS(ObaSolver{o}, std::invalid_argument);
    o.solver.linear_model_tolerance = 1;
    CHECK_FALSE(o.is_valid(&why));
    CHECK(why.find("solver.linear_model_tolerance") != std::string::npos);
    o = ObaOptions{};
    o.solver.geodesic_acceleration = true;  // the generic solver's, not OBA's
    CHECK_FALSE(o.is_valid(&why));
    CHECK(why.find("geodesic_acceleration") != std::string::npos);
    o = ObaOptions{};
    o.solver.num_threads = 2;
    CHECK_THROWS_AS(ObaSolver{o}, std::invalid_argument);
    o = ObaOptions{};
    o.iterative_min_size = -1;
    CHECK_THROWS_AS(ObaSolver{o}, std::invalid_argument);
  }
  // A ray-cast keypoint that starts behind the camera in a later frame.
  {
    auto f = tr.frames;
    auto o = tr.observations;
    f[5].detection.center = Eigen::Vector3d(0, 0, 1.0);
    f[5].detection.l = f[5].detection.w = 4.0;
    for (auto& ob : o) {
      if (ob.frame == 5) ob.frame = 5;
    }
    ObaOptions opt;
    opt.keypoint_init = KeypointInit::ray_cast;
    ObaSolver s2(opt);
    bool threw = false;
    try {
      (void)s2.solve(f, o, tr.camera);
    } catch (const std::invalid_argument&) {
      threw = true;
    }
    CHECK(threw);
  }
}

TEST_CASE("points behind the camera during the solve are rejected steps, never NaN") {
  // A far car with a tiny baseline and poor priors: large steps hit the camera plane.
  SyntheticOptions so;
  so.num_frames = 12;
  so.num_keypoints = 20;
  so.seed = 12;
  so.min_depth = so.max_depth = 6;
  so.noise_scale = 3;
  const auto tr = make_synthetic_tracklet(so);
  ObaOptions o;
  o.min_depth = 2.0;
  o.solver.initial_trust_region_radius = 1e8;
  ObaSolver solver(o);
  const auto res = solver.solve(tr.frames, tr.observations, tr.camera);
  CHECK(std::isfinite(res.summary.final_cost));
  for (const auto& b : res.boxes) CHECK(b.is_valid());
}

TEST_CASE("no allocation inside the OBA iterations") {
  // {linear solver, order of elimination}: CG on every step, and exact steps in both orders.
  for (const auto model : {PoseModel::yaw_only, PoseModel::se3}) {
    for (const auto& c : {std::pair{LinearSolverType::schur_dense, Elimination::keypoints},
                          std::pair{LinearSolverType::schur_dense, Elimination::poses},
                          std::pair{LinearSolverType::schur_pcg, Elimination::keypoints}}) {
      const LinearSolverType linear = c.first;  // not a structured binding: CAPTURE's lambda takes it
      const Elimination elimination = c.second;
      const auto tr = small_tracklet(13, 15, 25);
      ObaOptions o;
      o.pose_model = model;
      o.solver.linear_solver = linear;
      o.iterative_min_size = 0;
      o.elimination = elimination;
      o.loss = badet::solver::Loss::cauchy(2.0);
      o.keypoints_inside_box = true;
      o.solver.function_tolerance = 1e-15;
      o.solver.parameter_tolerance = 1e-15;
      o.solver.gradient_tolerance = 0;
      o.solver.max_iterations = 12;
      badet::test::IterationAllocations allocs;
      o.solver.callback = allocs.callback();
      ObaSolver solver(o);
      const auto res = solver.solve(tr.frames, tr.observations, tr.camera);
      CAPTURE(static_cast<int>(model));
      CAPTURE(static_cast<int>(linear));
      CAPTURE(static_cast<int>(elimination));
      CHECK(res.refined);
      CHECK(res.elimination == elimination);
      CHECK(res.summary.linear_solver == linear);
      CHECK(allocs.calls() >= 3);
      CHECK(allocs.between_first_and_last() == 0);
    }
  }
}

TEST_CASE("schur_pcg (implicit Schur complement, CG) reaches the dense solver's minimum") {
  // Loss, hinge, velocity and yaw-rate priors on: every term of the reduced product is used.
  for (const auto model : {PoseModel::yaw_only, PoseModel::se3}) {
    for (unsigned seed = 0; seed < 4; ++seed) {
      const auto tr = small_tracklet(40 + seed, 25, 30);
      ObaOptions o;
      o.pose_model = model;
      o.loss = badet::solver::Loss::cauchy(2.0);
      o.keypoints_inside_box = true;
      o.solver.function_tolerance = 1e-13;
      o.solver.parameter_tolerance = 1e-13;
      const auto dense = ObaSolver(o).solve(tr.frames, tr.observations, tr.camera);
      o.solver.linear_solver = LinearSolverType::schur_pcg;
      o.iterative_min_size = 0;
      o.elimination = Elimination::keypoints;  // CG on every step
      o.solver.linear_model_tolerance = 1e-6;
      const auto tight = ObaSolver(o).solve(tr.frames, tr.observations, tr.camera);
      o.solver.linear_model_tolerance = 0.1;  // the default: inexact steps, the same minimum
      const auto loose = ObaSolver(o).solve(tr.frames, tr.observations, tr.camera);
      CAPTURE(static_cast<int>(model));
      CAPTURE(seed);
      REQUIRE(dense.refined);
      REQUIRE(tight.refined);
      REQUIRE(loose.refined);
      CHECK(dense.summary.linear_iterations == 0);
      CHECK(tight.summary.linear_solver == LinearSolverType::schur_pcg);
      CHECK(dense.summary.linear_solver == LinearSolverType::schur_dense);
      CHECK(tight.summary.linear_iterations > tight.summary.iterations);
      CHECK(loose.summary.linear_iterations < tight.summary.linear_iterations);
      for (const auto* r : {&tight, &loose}) {
        CHECK(std::abs(r->summary.final_cost - dense.summary.final_cost) <= 1e-8 * dense.summary.final_cost);
        for (std::size_t t = 0; t < dense.boxes.size(); ++t) {
          CHECK((r->boxes[t].center - dense.boxes[t].center).norm() < 1e-5);
          CHECK(std::abs(badet::heading_difference(r->boxes[t].yaw, dense.boxes[t].yaw)) < 1e-6);
        }
      }
    }
  }
}

TEST_CASE("eliminating the poses first takes the keypoints-first steps") {
  // 30 frames, 8 keypoints: the order automatic picks the poses' band first here, and the
  // keypoints first on a short tracklet with more keypoints. Loss and hinge on in half of the
  // cases (the hinge ties the size to the keypoints); both pose models.
  for (const auto model : {PoseModel::yaw_only, PoseModel::se3}) {
    for (unsigned seed = 0; seed < 4; ++seed) {
      const auto tr = small_tracklet(70 + seed, 30, 8);
      ObaOptions o;
      o.pose_model = model;
      o.min_mean_keypoints_per_frame = 1;
      if (seed % 2 == 1) {
        o.loss = badet::solver::Loss::cauchy(2.0);
        o.keypoints_inside_box = true;
      }
      o.solver.function_tolerance = 1e-13;
      o.solver.parameter_tolerance = 1e-13;
      std::vector<double> costs[2];
      ObaResult res[2];
      for (int k = 0; k < 2; ++k) {
        o.elimination = k == 0 ? Elimination::keypoints : Elimination::poses;
        o.solver.callback = [&costs, k](const badet::solver::IterationSummary& it) {
          costs[k].push_back(it.cost);
          return true;
        };
        res[k] = ObaSolver(o).solve(tr.frames, tr.observations, tr.camera);
      }
      o.solver.callback = nullptr;
      o.elimination = Elimination::automatic;
      const auto automatic = ObaSolver(o).solve(tr.frames, tr.observations, tr.camera);
      CAPTURE(static_cast<int>(model));
      CAPTURE(seed);
      REQUIRE(res[0].refined);
      REQUIRE(res[1].refined);
      CHECK(res[0].elimination == Elimination::keypoints);
      CHECK(res[1].elimination == Elimination::poses);
      CHECK(automatic.elimination == Elimination::poses);
      CHECK(res[1].summary.iterations == res[0].summary.iterations);
      REQUIRE(costs[1].size() == costs[0].size());
      for (std::size_t i = 0; i < costs[0].size(); ++i) CHECK(std::abs(costs[1][i] - costs[0][i]) <= 1e-9 * costs[0][i]);
      for (std::size_t t = 0; t < res[0].boxes.size(); ++t) {
        CHECK((res[1].boxes[t].center - res[0].boxes[t].center).norm() < 1e-8);
        CHECK(std::abs(badet::heading_difference(res[1].boxes[t].yaw, res[0].boxes[t].yaw)) < 1e-9);
      }
      CHECK((res[1].size - res[0].size).norm() < 1e-8);
    }
  }
  const auto tr = small_tracklet(80, 10, 12);
  const auto res = ObaSolver(ObaOptions{}).solve(tr.frames, tr.observations, tr.camera);
  REQUIRE(res.refined);
  CHECK(res.elimination == Elimination::keypoints);
}

TEST_CASE("schur_pcg takes exact steps where eliminating the poses first costs less") {
  const auto tr = small_tracklet(90, 40, 8);
  ObaOptions o;
  o.solver.linear_solver = LinearSolverType::schur_pcg;
  o.min_mean_keypoints_per_frame = 1;
  const auto automatic = ObaSolver(o).solve(tr.frames, tr.observations, tr.camera);
  o.elimination = Elimination::keypoints;
  const auto pcg = ObaSolver(o).solve(tr.frames, tr.observations, tr.camera);
  REQUIRE(automatic.refined);
  REQUIRE(pcg.refined);
  CHECK(automatic.summary.linear_solver == LinearSolverType::schur_dense);
  CHECK(automatic.summary.linear_iterations == 0);
  CHECK(automatic.elimination == Elimination::poses);
  CHECK(pcg.summary.linear_solver == LinearSolverType::schur_pcg);
  CHECK(pcg.summary.linear_iterations > 0);
  CHECK(pcg.elimination == Elimination::keypoints);
  CHECK(std::abs(pcg.summary.final_cost - automatic.summary.final_cost) <= 1e-4 * automatic.summary.final_cost);
}

TEST_CASE("schur_pcg on keypoints seen in every other frame reaches the dense solver's minimum") {
  // Every keypoint seen in frames t, t + 2, t + 4, ... only: the preconditioner's band (frames at
  // most two apart) drops every pair four or more frames apart. Should the band come out
  // indefinite, the diagonal blocks precondition that step instead (preconditioner_fallbacks).
  for (const auto model : {PoseModel::yaw_only, PoseModel::se3}) {
    for (unsigned seed = 0; seed < 3; ++seed) {
      const auto tr = small_tracklet(60 + seed, 30, 40);
      std::vector<badet::oba::Observation> alternate;
      for (const auto& ob : tr.observations) {
        if (ob.frame % 2 == ob.keypoint % 2) alternate.push_back(ob);
      }
      ObaOptions o;
      o.pose_model = model;
      o.solver.function_tolerance = 1e-13;
      o.solver.parameter_tolerance = 1e-13;
      o.min_mean_keypoints_per_frame = 1;
      const auto dense = ObaSolver(o).solve(tr.frames, alternate, tr.camera);
      o.solver.linear_solver = LinearSolverType::schur_pcg;
      o.iterative_min_size = 0;
      o.elimination = Elimination::keypoints;  // CG on every step
      o.solver.linear_model_tolerance = 1e-6;
      const auto pcg = ObaSolver(o).solve(tr.frames, alternate, tr.camera);
      CAPTURE(static_cast<int>(model));
      CAPTURE(seed);
      REQUIRE(dense.refined);
      REQUIRE(pcg.refined);
      CHECK(dense.preconditioner_fallbacks == 0);
      CHECK(pcg.preconditioner_fallbacks <= pcg.summary.iterations);
      CHECK(std::abs(pcg.summary.final_cost - dense.summary.final_cost) <= 1e-8 * dense.summary.final_cost);
      for (std::size_t t = 0; t < dense.boxes.size(); ++t) {
        CHECK((pcg.boxes[t].center - dense.boxes[t].center).norm() < 1e-5);
      }
    }
  }
}

TEST_CASE("the pose covariance is the pose block of the dense inverse Hessian") {
  for (const auto model : {PoseModel::yaw_only, PoseModel::se3}) {
    const auto tr = small_tracklet(14, 10, 12);
    ObaOptions o;
    o.pose_model = model;
    o.compute_covariance = true;
    o.solver.function_tolerance = 1e-12;
    ObaSolver solver(o);
    const auto res = solver.solve(tr.frames, tr.observations, tr.camera);
    REQUIRE(res.refined);
    ObaState s;
    s.T_cam_obj = res.T_cam_obj;
    s.size = res.size;
    for (int i = 0; i < solver.problem().num_points(); ++i) {
      s.points.push_back(res.keypoints_obj[static_cast<std::size_t>(solver.problem().point_id[static_cast<std::size_t>(i)])]);
    }
    Eigen::VectorXd g;
    Eigen::MatrixXd H;
    REQUIRE(solver.linearize(s, g, H));
    const Eigen::MatrixXd Hinv = H.inverse();
    const int D = model == PoseModel::yaw_only ? 4 : 6;
    for (int t = 0; t < 10; ++t) {
      const Eigen::MatrixXd block = Hinv.block(D * t, D * t, D, D);
      const Eigen::MatrixXd ours = D == 4 ? Eigen::MatrixXd(res.pose_covariance[static_cast<std::size_t>(t)])
                                          : Eigen::MatrixXd(res.pose_covariance_se3[static_cast<std::size_t>(t)]);
      CHECK((ours - block).norm() <= 1e-8 * block.norm());
    }
  }
}

TEST_CASE("keypoint initialisation: ray cast against the object origin (docs/oba.md)") {
  const int cases = badet::test::num_cases(20);  // BADET_STRESS: the 200 of docs/oba.md
  struct Stat {
    double iterations = 0, cost = 0;
    int worse = 0, failed = 0;
  } stat[2];
  for (int c = 0; c < cases; ++c) {
    SyntheticOptions so;
    so.num_frames = c % 2 == 0 ? 10 : 20;
    so.num_keypoints = c % 2 == 0 ? 20 : 50;
    so.seed = static_cast<unsigned>(1000 + c);
    const auto tr = make_synthetic_tracklet(so);
    double cost[2] = {0, 0};
    for (int k = 0; k < 2; ++k) {
      ObaOptions o;
      o.keypoint_init = k == 0 ? KeypointInit::origin : KeypointInit::ray_cast;
      // One objective for both starts: a start-centred prior would differ between them.
      o.keypoint_prior_centre = KeypointPriorCentre::box_centre;
      ObaSolver solver(o);
      const auto res = solver.solve(tr.frames, tr.observations, tr.camera);
      stat[k].iterations += res.summary.iterations;
      cost[k] = res.summary.final_cost;
      stat[k].cost += cost[k];
      stat[k].failed += res.summary.converged() ? 0 : 1;
    }
    // A local minimum: the final cost exceeds the other start's by more than 1 %.
    stat[0].worse += cost[0] > 1.01 * cost[1] ? 1 : 0;
    stat[1].worse += cost[1] > 1.01 * cost[0] ? 1 : 0;
  }
  for (int k = 0; k < 2; ++k) {
    MESSAGE((k == 0 ? "origin  " : "ray_cast") << ": mean iterations " << stat[k].iterations / cases << ", mean final cost "
                                                << stat[k].cost / cases << ", worse minimum " << stat[k].worse << "/" << cases
                                                << ", not converged " << stat[k].failed << "/" << cases);
  }
  CHECK(stat[1].iterations <= 1.05 * stat[0].iterations);
  CHECK(stat[1].worse <= stat[0].worse + 1);
  CHECK(ObaOptions{}.keypoint_init == KeypointInit::ray_cast);
}

TEST_CASE("FramePrior's residuals are the whitened differences, on doubles and on Jets alike") {
  FramePrior p;
  p.center = Eigen::Vector3d(1, 2, 30);
  p.w_center = Eigen::Vector3d(2, 4, 0.5);
  p.yaw = 3.0;
  p.w_yaw = 10;
  p.size = Eigen::Vector3d(4, 1.8, 1.5);
  p.w_size = Eigen::Vector3d(5, 6, 7);
  const Eigen::Vector3d c(1.5, 1.0, 32);
  const Eigen::Vector3d rc = p.center_residual(c);
  CHECK(rc.x() == 2 * 0.5);
  CHECK(rc.y() == 4 * -1.0);
  CHECK(rc.z() == 0.5 * 2.0);
  // Across the +-pi seam the yaw residual is the short way round.
  CHECK(p.yaw_residual(-3.0) == doctest::Approx(10 * (2 * std::numbers::pi - 6.0)));
  const Eigen::Vector3d rs = p.size_residual(Eigen::Vector3d(4.5, 1.8, 1.0));
  CHECK(rs.x() == 5 * 0.5);
  CHECK(rs.y() == 0.0);
  CHECK(rs.z() == 7 * -0.5);
  using J = badet::Jet<double, 1>;
  const J yaw_jet(-3.0, 0);
  const J r = p.yaw_residual(yaw_jet);
  CHECK(r.a == p.yaw_residual(-3.0));
  CHECK(r.v[0] == doctest::Approx(10.0));  // the wrap's shift is a constant
}
