// A deterministic driving scene: a road with gentle turns on flat ground, an ego camera driving
// it at city or highway speed, and parked, same-direction, oncoming and turning vehicles with
// car, van and truck sizes. Everything follows from one 64-bit seed (see random.hpp).
//
// Frames. The world frame is the first camera frame (x right, y down, z forward, see
// docs/conventions.md), so the flat ground is the plane y = +camera_height and every rotation is
// about y. The road is a curve c(s) in the world x-z plane parametrised by arc length s, with
// heading theta(s) (tangent (sin theta, 0, cos theta)) and right normal n(s) = (cos theta, 0,
// -sin theta); a road point is (s, d) = c(s) + d n(s), d > 0 to the right. Traffic drives on the
// right: lanes of the ego's direction at d = +lane_width (k + 1/2), oncoming at d < 0.
// A vehicle's world heading psi is its direction of travel (sin psi, 0, cos psi); its box yaw (about
// y, KITTI's rotation_y) is psi - pi/2.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <numbers>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "badet/common/error.hpp"
#include "badet/geometry/box3d.hpp"
#include "badet/geometry/camera.hpp"
#include "badet/geometry/se3.hpp"
#include "badet/geometry/detection.hpp"
#include "badet/sim/random.hpp"

namespace badet::sim {

/// The kind of road a sequence drives on.
enum class RoadKind { from_seed, city, highway };

/// Settings of a simulated sequence. Defaults: KITTI-like camera and a 15 s sequence.
struct SequenceOptions {
  int num_frames = 150;
  int width = 1242;   ///< image width, pixels
  int height = 375;   ///< image height, pixels
  double fx = 721.5, fy = 721.5, cx = 609.6, cy = 172.9;  ///< intrinsics (KITTI's P2)
  double frame_rate = 10;      ///< frames per second
  double camera_height = 1.65; ///< camera above the ground, metres
  RoadKind road = RoadKind::from_seed;  ///< from_seed: city with probability 0.6, else highway
  double city_speed_min = 8, city_speed_max = 14;         ///< ego speed range, m/s
  double highway_speed_min = 20, highway_speed_max = 30;  ///< ego speed range, m/s
  double lane_width = 3.5;     ///< metres; two lanes per direction
  double max_range = 100;      ///< vehicles are placed out to this far ahead of the ego (metres)
  double traffic_density = 1;  ///< multiplies the number of moving vehicles (0: none)
  double parked_density = 1;   ///< multiplies the number of parked vehicles (0: none)
  double turning_fraction = 0.1;  ///< share of moving vehicles that turn off the road
  bool render = true;  ///< false: no image or depth, ground truth only (visibility still cast)
  bool rgb = false;    ///< also render three colour planes

  bool is_valid(std::string* why = nullptr) const {
    const auto fail = [why](const char* msg) {
      if (why != nullptr) *why = msg;
      return false;
    };
    if (num_frames < 1) return fail("num_frames must be >= 1");
    if (width < 8 || height < 8 || width > 16384 || height > 16384) return fail("width and height must be in [8, 16384]");
    if (!(fx > 0) || !(fy > 0) || !std::isfinite(fx) || !std::isfinite(fy)) return fail("fx, fy must be finite and positive");
    if (!std::isfinite(cx) || !std::isfinite(cy)) return fail("cx, cy must be finite");
    if (!(frame_rate > 0) || !std::isfinite(frame_rate)) return fail("frame_rate must be finite and positive");
    if (!(camera_height > 0.2) || !(camera_height < 10)) return fail("camera_height must be in (0.2, 10) m");
    if (!(city_speed_min >= 0) || !(city_speed_max >= city_speed_min) || !(city_speed_max < 80)) return fail("city speeds must satisfy 0 <= min <= max < 80");
    if (!(highway_speed_min >= 0) || !(highway_speed_max >= highway_speed_min) || !(highway_speed_max < 80)) return fail("highway speeds must satisfy 0 <= min <= max < 80");
    if (!(lane_width >= 2.5) || !(lane_width <= 6)) return fail("lane_width must be in [2.5, 6] m");
    if (!(max_range >= 10) || !(max_range <= 500)) return fail("max_range must be in [10, 500] m");
    if (!(traffic_density >= 0) || !(traffic_density <= 10)) return fail("traffic_density must be in [0, 10]");
    if (!(parked_density >= 0) || !(parked_density <= 10)) return fail("parked_density must be in [0, 10]");
    if (!(turning_fraction >= 0) || !(turning_fraction <= 1)) return fail("turning_fraction must be in [0, 1]");
    return true;
  }

  void validate(std::string_view where) const {
    std::string why;
    const bool ok = is_valid(&why);
    badet::detail::require(ok, where, "options: " + why);
  }
};

/// The road centre line, tabulated every `step` metres of arc length and interpolated linearly
/// (extended straight beyond the table).
class Road {
 public:
  Road() = default;

  /// Integrates the heading theta(s) = sum_k A_k (sin(2 pi s / L_k + phi_k) - sin(phi_k)) from s = 0,
  /// where c(0) = origin and theta(0) = 0, over [s_min, s_max].
  Road(double s_min, double s_max, const std::vector<double>& amplitude, const std::vector<double>& wavelength,
       const std::vector<double>& phase, const Eigen::Vector2d& origin)
      : s_min_(s_min), amplitude_(amplitude), wavelength_(wavelength), phase_(phase) {
    const auto n = static_cast<std::size_t>(std::ceil((s_max - s_min) / step_)) + 1;
    const auto i0 = static_cast<std::size_t>(std::llround(-s_min / step_));
    s_min_ = -static_cast<double>(i0) * step_;
    xz_.assign(n, origin);
    theta_.assign(n, 0.0);
    tangent_.assign(n, Eigen::Vector2d(0, 1));
    for (std::size_t i = 0; i < n; ++i) {
      theta_[i] = heading_formula(s_min_ + static_cast<double>(i) * step_);
      tangent_[i] = Eigen::Vector2d(std::sin(theta_[i]), std::cos(theta_[i]));
    }
    // Midpoint rule on each step, forward and backward from s = 0.
    for (std::size_t i = i0 + 1; i < n; ++i) {
      const double th = heading_formula(s_min_ + (static_cast<double>(i) - 0.5) * step_);
      xz_[i] = xz_[i - 1] + step_ * Eigen::Vector2d(std::sin(th), std::cos(th));
    }
    for (std::size_t i = i0; i-- > 0;) {
      const double th = heading_formula(s_min_ + (static_cast<double>(i) + 0.5) * step_);
      xz_[i] = xz_[i + 1] - step_ * Eigen::Vector2d(std::sin(th), std::cos(th));
    }
  }

  /// Heading theta(s), radians.
  double heading(double s) const {
    double f = 0;
    const std::size_t i = locate(s, f);
    return theta_[i] + f * (theta_[i + 1] - theta_[i]);
  }

  /// Centre-line point (x, z) at arc length s.
  Eigen::Vector2d point(double s) const {
    double f = 0;
    const std::size_t i = locate(s, f);
    if (s < s_min_) {
      const double th = theta_.front();
      return xz_.front() + (s - s_min_) * Eigen::Vector2d(std::sin(th), std::cos(th));
    }
    const double s_max = s_min_ + static_cast<double>(xz_.size() - 1) * step_;
    if (s > s_max) {
      const double th = theta_.back();
      return xz_.back() + (s - s_max) * Eigen::Vector2d(std::sin(th), std::cos(th));
    }
    return xz_[i] + f * (xz_[i + 1] - xz_[i]);
  }

  /// Unit tangent (sin theta, cos theta) at s (interpolated, renormalised).
  Eigen::Vector2d tangent(double s) const {
    double f = 0;
    const std::size_t i = locate(s, f);
    return (tangent_[i] + f * (tangent_[i + 1] - tangent_[i])).normalized();
  }

  /// The world (x, z) of road coordinates (s, d).
  Eigen::Vector2d at(double s, double d) const {
    const double th = heading(s);
    return point(s) + d * Eigen::Vector2d(std::cos(th), -std::sin(th));
  }

  /// Road coordinates (s, d) of a world point (x, z), by Newton steps on the foot point from the
  /// guess s_guess (good when the guess is within a few tens of metres on this gentle road).
  Eigen::Vector2d coordinates(const Eigen::Vector2d& xz, double s_guess, int iterations = 2) const {
    double s = s_guess;
    for (int k = 0; k < iterations; ++k) s += (xz - point(s)).dot(tangent(s));
    const Eigen::Vector2d t = tangent(s);
    return {s, (xz - point(s)).dot(Eigen::Vector2d(t.y(), -t.x()))};
  }

 private:
  double heading_formula(double s) const {
    double th = 0;
    for (std::size_t k = 0; k < amplitude_.size(); ++k) {
      th += amplitude_[k] * (std::sin(2 * std::numbers::pi * s / wavelength_[k] + phase_[k]) - std::sin(phase_[k]));
    }
    return th;
  }

  std::size_t locate(double s, double& f) const {
    const double u = (s - s_min_) / step_;
    const double last = static_cast<double>(theta_.size() - 2);
    const double c = std::clamp(u, 0.0, last);
    const double fl = std::min(std::floor(c), last);
    f = c - fl;
    return static_cast<std::size_t>(fl);
  }

  double step_ = 1.0;
  double s_min_ = 0;
  std::vector<double> amplitude_, wavelength_, phase_;
  std::vector<Eigen::Vector2d> xz_{Eigen::Vector2d::Zero(), Eigen::Vector2d(0, 1)};
  std::vector<double> theta_{0.0, 0.0};
  std::vector<Eigen::Vector2d> tangent_{Eigen::Vector2d(0, 1), Eigen::Vector2d(0, 1)};
};

/// How a vehicle moves.
enum class VehicleMotion { parked, lane, turning };

/// One vehicle of the scene and its trajectory model.
struct Vehicle {
  int id{0};
  ObjectClass cls{ObjectClass::car};
  double l{4}, w{1.6}, h{1.5};  ///< box size, metres
  VehicleMotion motion{VehicleMotion::parked};
  double s0{0};       ///< arc length at t = 0
  double speed{0};    ///< signed speed along s, m/s (negative: oncoming)
  double d{0};        ///< lateral offset, metres (right positive)
  bool backwards{false};  ///< parked facing against increasing s
  double yaw_offset{0};   ///< heading offset from the road direction (parked cars), radians
  double turn_time{std::numeric_limits<double>::infinity()};  ///< when a turning vehicle leaves its lane, s
  double yaw_rate{0};     ///< turning: rad/s (positive turns right)
  double turn_angle{0};   ///< turning: total heading change magnitude, radians
  std::uint64_t texture_seed{0};
  double albedo{0.5};              ///< mean grey value of its paint
  Eigen::Vector3d tint{1, 1, 1};   ///< colour factors for RGB rendering
};

/// A scene: road, ego trajectory and vehicles, with the camera.
struct Scene {
  std::uint64_t seed{0};
  SequenceOptions options;
  PinholeCamera<double> camera;
  bool highway{false};
  double ego_speed{10};  ///< m/s along the road
  double ego_d{1.75};    ///< ego lateral offset
  Road road;
  std::vector<Vehicle> vehicles;

  double time(int frame) const { return frame / options.frame_rate; }
  double ego_s(double t) const { return ego_speed * t; }

  /// Ego camera pose at time t: on the road at (ego_s(t), ego_d), y = 0, looking along the road.
  SE3<double> T_world_cam(double t) const {
    const double s = ego_s(t);
    const Eigen::Vector2d p = road.at(s, ego_d);
    return SE3<double>(SO3<double>::rot_y(road.heading(s)), Eigen::Vector3d(p.x(), 0.0, p.y()));
  }

  /// A vehicle's world (x, z) and heading psi (direction of its front) at time t.
  void vehicle_state(const Vehicle& v, double t, Eigen::Vector2d& xz, double& psi) const {
    const double t_lane = v.motion == VehicleMotion::turning ? std::min(t, v.turn_time) : t;
    const double s = v.s0 + v.speed * t_lane;
    xz = road.at(s, v.d);
    psi = road.heading(s) + v.yaw_offset;
    if (v.speed < 0 || (v.motion == VehicleMotion::parked && v.backwards)) psi += std::numbers::pi;
    if (v.motion != VehicleMotion::turning || t <= v.turn_time) return;
    const double speed = std::abs(v.speed);
    const double tau = t - v.turn_time;
    const double tau_end = v.turn_angle / std::abs(v.yaw_rate);
    const double tau_arc = std::min(tau, tau_end);
    const double psi0 = psi;
    psi = psi0 + v.yaw_rate * tau_arc;
    // Integral of (sin psi, cos psi) speed dt along the arc, then straight on.
    xz += speed / v.yaw_rate * Eigen::Vector2d(std::cos(psi0) - std::cos(psi), std::sin(psi) - std::sin(psi0));
    if (tau > tau_end) xz += speed * (tau - tau_end) * Eigen::Vector2d(std::sin(psi), std::cos(psi));
  }

  /// The vehicle's box in the world frame at time t (bottom on the ground y = camera_height).
  Box3D<double> box_world(const Vehicle& v, double t) const {
    Eigen::Vector2d xz;
    double psi = 0;
    vehicle_state(v, t, xz, psi);
    return Box3D<double>{Eigen::Vector3d(xz.x(), options.camera_height - v.h / 2, xz.y()), v.l, v.w, v.h,
                         wrap_angle(psi - std::numbers::pi / 2)};
  }
};

/// A world-frame box seen from a camera at T_world_cam (rotations about y only).
inline Box3D<double> box_in_camera(const Box3D<double>& box_world, const SE3<double>& T_world_cam) {
  const SE3<double> T_cam_world = T_world_cam.inverse();
  const Eigen::Matrix3d R = T_world_cam.rotation_matrix();
  const double cam_heading = std::atan2(R(0, 2), R(2, 2));  // R_y(a): R(0,2) = sin a, R(2,2) = cos a
  return Box3D<double>{T_cam_world * box_world.center, box_world.l, box_world.w, box_world.h,
                       wrap_angle(box_world.yaw - cam_heading)};
}

namespace detail {

/// Samples a vehicle class and size. Sizes (mean +- sd, metres, clamped to +-2.5 sd): car l 3.9 +-
/// 0.4, w 1.6 +- 0.1, h 1.5 +- 0.1; van 5.0 +- 0.4, 1.95 +- 0.1, 2.1 +- 0.2; truck 9 +- 2.5, 2.5 +-
/// 0.1, 3.2 +- 0.4 (KITTI's and Waymo's vehicle statistics, rounded).
inline void sample_vehicle_kind(Rng& rng, bool highway, Vehicle& v) {
  const double u = rng.uniform();
  const double p_car = highway ? 0.65 : 0.8;
  const double p_van = highway ? 0.15 : 0.12;
  struct Size {
    double lm, ls, wm, ws, hm, hs;
  };
  Size sz{3.9, 0.4, 1.6, 0.1, 1.5, 0.1};
  v.cls = ObjectClass::car;
  if (u >= p_car + p_van) {
    v.cls = ObjectClass::truck;
    sz = {9.0, 2.5, 2.5, 0.1, 3.2, 0.4};
  } else if (u >= p_car) {
    v.cls = ObjectClass::van;
    sz = {5.0, 0.4, 1.95, 0.1, 2.1, 0.2};
  }
  const auto draw = [&rng](double m, double s) { return m + s * std::clamp(rng.normal(), -2.5, 2.5); };
  v.l = draw(sz.lm, sz.ls);
  v.w = draw(sz.wm, sz.ws);
  v.h = draw(sz.hm, sz.hs);
  v.texture_seed = rng.bits();
  v.albedo = rng.uniform(0.15, 0.85);
  // One draw per statement: C++ leaves the order of function arguments unspecified (GCC
  // evaluates them right to left, Clang left to right). Blue first keeps the scenes GCC made.
  const double blue = rng.uniform(0.6, 1.2);
  const double green = rng.uniform(0.6, 1.2);
  v.tint = Eigen::Vector3d(rng.uniform(0.6, 1.2), green, blue);
}

}  // namespace detail

/// Builds the scene of `seed`: road kind and ego speed, road shape, and the vehicles.
///
/// Moving vehicles: each lane has one speed shared by its vehicles (so they never run into each
/// other): the ego lane the ego's speed (lead vehicles ahead), the other lane of the ego's
/// direction the ego's speed plus U(-4, 4) m/s in the city, U(-6, 6) on highways (overtaking and
/// being overtaken), oncoming lanes 0.8-1.1 times the ego's speed. Gaps are 8 m plus an
/// exponential (mean 25 m city, 40 m highway, over traffic_density), placed so that every vehicle
/// is within [-30, max_range + 20] m of the ego at some time of the sequence. A share
/// turning_fraction of the non-ego-lane vehicles turns off the road (constant yaw rate 0.25-0.5
/// rad/s by 60-90 degrees) at a random time. Parked vehicles (city; rarely on highways) stand
/// on both sides at d = +-(2 lane_width + 1.1) with gaps 1-7 m, facing either way with up to
/// 3 degrees of yaw offset.
inline Scene make_scene(std::uint64_t seed, const SequenceOptions& options) {
  options.validate("make_scene");
  Scene sc;
  sc.seed = seed;
  sc.options = options;
  sc.camera = PinholeCamera<double>(options.fx, options.fy, options.cx, options.cy);
  Rng rng(derive_seed({seed, 1}));
  sc.highway = options.road == RoadKind::highway || (options.road == RoadKind::from_seed && rng.uniform() >= 0.6);
  sc.ego_speed = sc.highway ? rng.uniform(options.highway_speed_min, options.highway_speed_max)
                            : rng.uniform(options.city_speed_min, options.city_speed_max);
  const double lw = options.lane_width;
  const int ego_lane = rng.index(2);
  sc.ego_d = lw * (ego_lane + 0.5);
  const double duration = (options.num_frames - 1) / options.frame_rate;
  const double travel = sc.ego_speed * duration;

  // Road shape: two sinusoids in heading; curvature up to about 1/300 m^-1 (city), 1/1000 (highway).
  std::vector<double> amp, wl, ph;
  for (int k = 0; k < 2; ++k) {
    const double L = sc.highway ? rng.uniform(800, 2000) : rng.uniform(250, 700);
    const double kappa = sc.highway ? rng.uniform(0.0, 1.0 / 2000) : rng.uniform(0.0, 1.0 / 600);
    amp.push_back(kappa * L / (2 * std::numbers::pi));
    wl.push_back(L);
    ph.push_back(rng.uniform(0, 2 * std::numbers::pi));
  }
  const double speed_max = std::max(options.city_speed_max, options.highway_speed_max) * 1.1 + 6;
  const double s_lo = -300 - speed_max * duration;
  const double s_hi = travel + options.max_range + 300 + 2 * speed_max * duration;
  sc.road = Road(s_lo, s_hi, amp, wl, ph, Eigen::Vector2d(-sc.ego_d, 0));

  int next_id = 1;
  const double near = -30;
  const double far = options.max_range + 20;
  // Moving lanes: index 0, 1 the ego's direction, 2, 3 oncoming.
  for (int lane = 0; lane < 4; ++lane) {
    Rng lr(derive_seed({seed, 2, static_cast<std::uint64_t>(lane)}));
    const bool oncoming = lane >= 2;
    const double d = oncoming ? -lw * (lane - 2 + 0.5) : lw * (lane + 0.5);
    double v_lane = sc.ego_speed;
    if (oncoming) {
      v_lane = -sc.ego_speed * lr.uniform(0.8, 1.1);
    } else if (lane != ego_lane) {
      const double dv = sc.highway ? 6.0 : 4.0;
      v_lane = std::max(0.5, sc.ego_speed + lr.uniform(-dv, dv));
    }
    const double rel = (v_lane - sc.ego_speed) * duration;  // relative displacement over the sequence
    double lo = near - std::max(0.0, rel);
    const double hi = far - std::min(0.0, rel);
    if (lane == ego_lane) lo = 10;  // lead vehicles only
    const double mean_gap = (sc.highway ? 40.0 : 25.0) / std::max(options.traffic_density, 1e-9);
    if (options.traffic_density <= 0) continue;
    double r = lo + lr.uniform(0, 8 + mean_gap);
    while (r < hi) {
      Vehicle v;
      detail::sample_vehicle_kind(lr, sc.highway, v);
      v.id = next_id++;
      v.motion = VehicleMotion::lane;
      v.speed = v_lane;
      v.d = d;
      v.s0 = r;
      if (lane != ego_lane && lr.uniform() < options.turning_fraction) {
        v.motion = VehicleMotion::turning;
        v.turn_time = lr.uniform(0, duration);
        v.yaw_rate = lr.uniform(0.25, 0.5) * (lr.bernoulli(0.5) ? 1.0 : -1.0);
        v.turn_angle = lr.uniform(std::numbers::pi / 3, std::numbers::pi / 2);
      }
      sc.vehicles.push_back(v);
      r += v.l + 8 + lr.exponential(mean_gap);
    }
  }
  // Parked vehicles on both sides.
  const double parked_scale = (sc.highway ? 0.05 : 1.0) * options.parked_density;
  for (int side = 0; side < 2 && parked_scale > 0; ++side) {
    Rng pr(derive_seed({seed, 3, static_cast<std::uint64_t>(side)}));
    const double d = (side == 0 ? 1.0 : -1.0) * (2 * lw + 1.1);
    double s = near + pr.uniform(0, 10);
    while (s < travel + far) {
      Vehicle v;
      detail::sample_vehicle_kind(pr, sc.highway, v);
      v.motion = VehicleMotion::parked;
      v.s0 = s + v.l / 2;
      v.d = d + pr.uniform(-0.2, 0.2);
      v.backwards = pr.bernoulli(0.5);
      v.yaw_offset = pr.uniform(-0.05, 0.05);
      // An empty stretch now and then (driveways, crossings); the density thins the row.
      const bool keep = pr.uniform() < std::min(1.0, 0.75 * parked_scale);
      if (keep) {
        v.id = next_id++;
        sc.vehicles.push_back(v);
      }
      const double gap = pr.uniform(1, 7);  // before the bernoulli draw: the operands of + are unsequenced
      s += v.l + gap + (pr.bernoulli(0.1) ? pr.uniform(10, 40) : 0.0);
    }
  }
  return sc;
}

}  // namespace badet::sim
