// Simulated driving video and the simulated monocular detector: determinism, scene geometry
// (poses, boxes on the ground, camera and world boxes agree), rendering against independent
// geometry (silhouette corners, ray-box and ray-ground depth), visibility under occlusion, and
// the detector's error model and bad options.
#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <numbers>
#include <stdexcept>
#include <string>
#include <vector>

#include <doctest/doctest.h>

#include "badet/sim/detector.hpp"
#include "badet/sim/render.hpp"
#include "test_util.hpp"

using namespace badet::sim;

namespace {

SequenceOptions small_options() {
  SequenceOptions o;
  o.num_frames = 12;
  o.width = 160;
  o.height = 64;
  o.fx = o.fy = 100;
  o.cx = 80;
  o.cy = 26;
  return o;
}

// An otherwise empty scene with parked cars at (s, d offset from the ego lane, yaw offset).
Scene parked_scene(const std::vector<std::array<double, 3>>& cars, const SequenceOptions& o = small_options()) {
  SequenceOptions e = o;
  e.traffic_density = 0;
  e.parked_density = 0;
  Scene sc = make_scene(7, e);
  int id = 1;
  for (const auto& c : cars) {
    Vehicle v;
    v.id = id++;
    v.l = 4.0;
    v.w = 1.7;
    v.h = 1.5;
    v.s0 = c[0];
    v.d = sc.ego_d + c[1];
    v.yaw_offset = c[2];
    v.texture_seed = 99 + static_cast<std::uint64_t>(id);
    sc.vehicles.push_back(v);
  }
  return sc;
}

// Nearest hit parameter of the ray t * dir with the box, by intersecting the six face planes
// (independent of the renderer's slab test); +inf when it misses.
double ray_box_by_faces(const badet::Box3D<double>& box, const Eigen::Vector3d& dir) {
  const Eigen::Matrix3d R = box.rotation();
  const Eigen::Vector3d half(box.l / 2, box.h / 2, box.w / 2);
  double best = std::numeric_limits<double>::infinity();
  for (int axis = 0; axis < 3; ++axis) {
    for (const double sign : {-1.0, 1.0}) {
      const Eigen::Vector3d n = sign * R.col(axis);
      const Eigen::Vector3d p0 = box.center + half[axis] * n;
      const double den = n.dot(dir);
      if (std::abs(den) < 1e-12) continue;
      const double t = n.dot(p0) / den;
      if (!(t > 0)) continue;
      const Eigen::Vector3d q = R.transpose() * (t * dir - box.center);
      bool inside = true;
      for (int k = 0; k < 3; ++k) inside = inside && (k == axis || std::abs(q[k]) <= half[k] + 1e-9);
      if (inside) best = std::min(best, t);
    }
  }
  return best;
}

}  // namespace

TEST_CASE("the same seed gives identical frames; another seed a different scene") {
  const auto o = small_options();
  const Scene a = make_scene(3, o);
  const Scene b = make_scene(3, o);
  const Scene c = make_scene(4, o);
  REQUIRE(a.vehicles.size() == b.vehicles.size());
  const Frame fa = render_frame(a, 5);
  const Frame fb = render_frame(b, 5);
  CHECK(fa.image == fb.image);
  CHECK((fa.depth.array() == fb.depth.array()).all());
  REQUIRE(fa.objects.size() == fb.objects.size());
  for (std::size_t i = 0; i < fa.objects.size(); ++i) {
    CHECK(fa.objects[i].id == fb.objects[i].id);
    CHECK(fa.objects[i].box_cam.to_vector() == fb.objects[i].box_cam.to_vector());
    CHECK(fa.objects[i].visibility == fb.objects[i].visibility);
  }
  const Frame fc = render_frame(c, 5);
  CHECK(fa.image != fc.image);
  // generate_sequence renders the same frames.
  auto o2 = o;
  o2.num_frames = 6;
  const Sequence s = generate_sequence(3, o2);
  REQUIRE(s.frames.size() == 6);
  const Frame a5 = render_frame(make_scene(3, o2), 5);
  CHECK(s.frames[5].image == a5.image);
  CHECK_THROWS_AS(render_frame(a, o.num_frames), std::invalid_argument);
}

TEST_CASE("scene geometry: identity first pose, boxes on the ground, camera and world boxes agree") {
  auto o = small_options();
  o.render = false;  // ground truth and visibility come from the same ray cast
  for (std::uint64_t seed = 0; seed < 3; ++seed) {
    const Scene sc = make_scene(seed, o);
    CHECK((sc.T_world_cam(0).matrix() - Eigen::Matrix4d::Identity()).norm() < 1e-9);
    for (int k : {0, 11}) {
      const Frame f = render_frame(sc, k);
      CHECK(std::abs(f.T_world_cam.translation().y()) < 1e-12);
      for (const auto& g : f.objects) {
        CHECK(g.box_world.center.y() + g.box_world.h / 2 == doctest::Approx(o.camera_height));
        const Eigen::Matrix<double, 3, 8> cw = g.box_world.corners();
        const Eigen::Matrix<double, 3, 8> cc = g.box_cam.corners();
        for (int j = 0; j < 8; ++j) CHECK((f.T_world_cam * Eigen::Vector3d(cc.col(j)) - cw.col(j)).norm() < 1e-9);
        CHECK(g.visibility >= 0.0);
        CHECK(g.visibility <= 1.0);
        CHECK(g.visible_pixels <= g.silhouette_pixels);
        CHECK(g.box2d.is_valid());
        CHECK(g.box2d.x2 <= o.width);
      }
    }
  }
  // The ego moves forward by speed / frame_rate per frame (along the gently curving road).
  const Scene sc = make_scene(1, o);
  const double step = (sc.T_world_cam(1.0).translation() - sc.T_world_cam(0.9).translation()).norm();
  CHECK(step == doctest::Approx(sc.ego_speed * 0.1).epsilon(1e-3));
}

TEST_CASE("the rendered silhouette matches the projected box and the depth the ray-box distance") {
  const Scene with_car = parked_scene({{{14.0, 2.0, 0.4}}});
  const Scene empty = parked_scene({});
  const Frame f = render_frame(with_car, 0);
  const Frame e = render_frame(empty, 0);
  REQUIRE(f.objects.size() == 1);
  const auto& box = f.objects[0].box_cam;
  const auto& cam = with_car.camera;
  int umin = 100000, umax = -1, vmin = 100000, vmax = -1;
  int checked = 0;
  int mismatches = 0;
  double max_rel = 0;
  for (int v = 0; v < f.depth.rows(); ++v) {
    for (int u = 0; u < f.depth.cols(); ++u) {
      const Eigen::Vector3d dir((u + 0.5 - cam.cx) / cam.fx, (v + 0.5 - cam.cy) / cam.fy, 1.0);
      const double t = ray_box_by_faces(box, dir);
      const bool on_car = f.depth(v, u) != e.depth(v, u);
      mismatches += on_car == std::isfinite(t) ? 0 : 1;
      if (!on_car) continue;
      umin = std::min(umin, u);
      umax = std::max(umax, u);
      vmin = std::min(vmin, v);
      vmax = std::max(vmax, v);
      max_rel = std::max(max_rel, std::abs(f.depth(v, u) - t) / t);
      ++checked;
    }
  }
  CHECK(mismatches == 0);
  CHECK(max_rel < 1e-6);  // depth is stored as float
  CHECK(checked > 200);
  CHECK(checked == f.objects[0].silhouette_pixels);
  CHECK(f.objects[0].visibility == 1.0);
  // Extreme projected corners against the silhouette's pixel extent (pixel centres inside).
  const auto C = box.corners();
  double pu0 = 1e9, pu1 = -1e9, pv0 = 1e9, pv1 = -1e9;
  for (int j = 0; j < 8; ++j) {
    const auto px = cam.project(Eigen::Vector3d(C.col(j)));
    REQUIRE(px);
    pu0 = std::min(pu0, px->x());
    pu1 = std::max(pu1, px->x());
    pv0 = std::min(pv0, px->y());
    pv1 = std::max(pv1, px->y());
  }
  CHECK(std::abs(umin + 0.5 - pu0) <= 1.0);
  CHECK(std::abs(umax + 0.5 - pu1) <= 1.0);
  CHECK(std::abs(vmin + 0.5 - pv0) <= 1.0);
  CHECK(std::abs(vmax + 0.5 - pv1) <= 1.0);
  CHECK(f.objects[0].box2d.x1 == doctest::Approx(pu0));
  CHECK(f.objects[0].box2d.y2 == doctest::Approx(pv1));
  // Ground and sky depth without the car.
  for (int v = 0; v < e.depth.rows(); v += 3) {
    const double dy = (v + 0.5 - cam.cy) / cam.fy;
    for (int u = 0; u < e.depth.cols(); u += 7) {
      if (dy > 0) {
        CHECK(e.depth(v, u) == doctest::Approx(with_car.options.camera_height / dy).epsilon(1e-6));
      } else {
        CHECK(std::isinf(e.depth(v, u)));
      }
      CHECK(e.image(v, u) >= 0.0f);
      CHECK(e.image(v, u) <= 1.0f);
    }
  }
}

TEST_CASE("occlusion: a car behind another is partly visible; textures stay on the surface") {
  const Scene sc = parked_scene({{{12.0, 0.0, 0.0}}, {{22.0, 1.3, 0.0}}});
  const Frame f = render_frame(sc, 0);
  REQUIRE(f.objects.size() == 2);
  CHECK(f.objects[0].visibility == 1.0);
  CHECK(f.objects[1].visibility > 0.0);
  CHECK(f.objects[1].visibility < 0.9);
  CHECK(f.objects[1].visible_pixels < f.objects[1].silhouette_pixels);
  // The back face centre of the near car is the same surface point in frames 0 and 1 (the car is
  // parked), so the image there agrees closely, while the ego moved about a metre.
  const Frame g = render_frame(sc, 1);
  const auto& b0 = f.objects[0].box_world;
  Eigen::Vector3d back_world = b0.center - b0.rotation().col(0) * (b0.l / 2 + 1e-3) + Eigen::Vector3d(0.3, 0.2, 0);
  double diff = 0;
  int n = 0;
  for (int dv = -1; dv <= 1; ++dv) {
    for (int du = -1; du <= 1; ++du) {
      const Eigen::Vector3d p = back_world + Eigen::Vector3d(0.05 * du, 0.05 * dv, 0);
      const auto pa = sc.camera.project(f.T_world_cam.inverse() * p);
      const auto pb = sc.camera.project(g.T_world_cam.inverse() * p);
      REQUIRE(pa);
      REQUIRE(pb);
      const auto ia = f.image(static_cast<int>(pa->y()), static_cast<int>(pa->x()));
      const auto ib = g.image(static_cast<int>(pb->y()), static_cast<int>(pb->x()));
      diff += std::abs(ia - ib);
      ++n;
    }
  }
  CHECK(diff / n < 0.08);
}

TEST_CASE("sequence options are validated") {
  SequenceOptions o;
  o.num_frames = 0;
  CHECK_THROWS_AS(make_scene(0, o), std::invalid_argument);
  o = SequenceOptions{};
  o.fx = std::numeric_limits<double>::quiet_NaN();
  CHECK_THROWS_AS(make_scene(0, o), std::invalid_argument);
  o = SequenceOptions{};
  o.turning_fraction = 2;
  std::string why;
  CHECK_FALSE(o.is_valid(&why));
  CHECK(why.find("turning_fraction") != std::string::npos);
}

TEST_CASE("portable random numbers: uniform and normal moments") {
  Rng rng(123);
  double s = 0, s2 = 0, u = 0;
  const int n = 20000;
  for (int i = 0; i < n; ++i) {
    const double x = rng.normal();
    s += x;
    s2 += x * x;
    u += rng.uniform();
  }
  CHECK(std::abs(s / n) < 0.03);
  CHECK(std::abs(s2 / n - 1) < 0.04);
  CHECK(std::abs(u / n - 0.5) < 0.01);
  CHECK(derive_seed({1, 2}) != derive_seed({2, 1}));
  // std::mt19937_64's 10000th output is fixed by the standard; so is everything derived here.
  std::mt19937_64 e;
  e.discard(9999);
  CHECK(e() == 9981545732273789042ULL);
}

TEST_CASE("detector: deterministic, exact without errors, and error scale as modelled") {
  SequenceOptions o = small_options();
  o.width = 310;  // a quarter of KITTI's image: the same field of view
  o.height = 94;
  o.fx = o.fy = 180.4;
  o.cx = 152.4;
  o.cy = 43.2;
  o.render = false;
  o.num_frames = 16;
  const Scene sc = make_scene(2, o);
  const SimulatedMonocularDetector det({}, 5);
  const Frame f = render_frame(sc, 3);
  const auto a = det.detect(sc, f);
  const auto b = det.detect(sc, f);
  REQUIRE(a.size() == b.size());
  for (std::size_t i = 0; i < a.size(); ++i) {
    CHECK(a[i].gt_id == b[i].gt_id);
    CHECK(a[i].det.box3d.to_vector() == b[i].det.box3d.to_vector());
    CHECK(a[i].det.score == b[i].det.score);
    CHECK(a[i].det.sigma.has_value());
    CHECK(a[i].det.score > 0.0);
    CHECK(a[i].det.score < 1.0);
  }

  DetectorOptions exact;
  exact.depth_sigma0 = exact.depth_sigma_rel = exact.depth_sigma_quad = 0;
  exact.lateral_sigma_px = exact.vertical_sigma_px = exact.size_sigma_rel = exact.shape_sigma_rel = 0;
  exact.yaw_sigma0 = exact.yaw_sigma_rel = exact.flip_probability0 = exact.flip_probability_rel = 0;
  exact.detect_probability = 1;
  exact.miss_range = 1e6;
  exact.min_visibility = 0;
  exact.full_visibility = 1e-9;
  exact.max_truncation = 1;
  exact.min_box_height_px = 0;
  exact.false_positives_per_frame = 0;
  exact.box2d_sigma_px = 0;
  const auto ex = SimulatedMonocularDetector(exact, 1).detect(sc, f);
  int visible = 0;
  for (const auto& g : f.objects) visible += g.visibility > 0 && g.box_cam.center.z() > 0 ? 1 : 0;
  CHECK(static_cast<int>(ex.size()) == visible);
  for (const auto& d : ex) {
    const auto it = std::find_if(f.objects.begin(), f.objects.end(), [&](const auto& g) { return g.id == d.gt_id; });
    REQUIRE(it != f.objects.end());
    CHECK((d.det.box3d.to_vector() - it->box_cam.to_vector()).norm() < 1e-9);
    CHECK(badet::iou_3d(d.det.box3d, it->box_cam) == doctest::Approx(1.0));
  }

  // Depth error along the ray: over many objects and frames its sd is sigma_r(r) (mixture of
  // inliers and depth outliers), and the reported sigma follows it.
  DetectorOptions eo = exact;
  eo.depth_sigma0 = 0.5;
  const SimulatedMonocularDetector d2(eo, 3);
  double s2 = 0;
  int n = 0;
  for (int k = 0; k < o.num_frames; ++k) {
    const Frame fk = render_frame(sc, k);
    for (const auto& d : d2.detect(sc, fk)) {
      const auto it = std::find_if(fk.objects.begin(), fk.objects.end(), [&](const auto& g) { return g.id == d.gt_id; });
      REQUIRE(it != fk.objects.end());
      const double e = d.det.box3d.center.norm() - it->box_cam.center.norm();
      s2 += e * e;
      ++n;
    }
  }
  REQUIRE(n > 40);
  const double expected = 0.5 * std::sqrt(1 - eo.depth_outlier_probability + eo.depth_outlier_probability *
                                                                                  eo.depth_outlier_scale * eo.depth_outlier_scale);
  CHECK(std::sqrt(s2 / n) == doctest::Approx(expected).epsilon(0.35));

  DetectorOptions bad;
  bad.persistent_share = 1.5;
  CHECK_THROWS_AS(SimulatedMonocularDetector(bad, 0), std::invalid_argument);
  bad = DetectorOptions{};
  bad.full_visibility = 0.05;
  CHECK_THROWS_AS(SimulatedMonocularDetector(bad, 0), std::invalid_argument);
}
