// Ray-cast rendering of a simulated driving scene (scene.hpp) and its per-frame ground truth.
//
// One ray per pixel centre (u + 0.5, v + 0.5), direction d = ((u + 0.5 - cx) / fx, (v + 0.5 - cy) /
// fy, 1) in the camera frame, so a hit at parameter t has z-depth t. Each vehicle box is tested
// only on the pixels of its projected 2D rectangle (the corners after clipping the box at z =
// near_plane), with a slab test in the box's object frame and a z-buffer. Pixels that hit no box
// hit the ground plane y = camera_height (rays pointing down) or the sky.
//
// Textures are functions of surface coordinates, so a surface point looks alike in every frame:
// each vehicle face has value noise at 0.6, 0.15 and 0.05 m scales seeded by the vehicle and the
// face, bright decals, dark windows and wheels; the ground has asphalt noise with lane markings in
// road coordinates (s, d), pavement and grass beside the road. An octave is faded out where a
// pixel's footprint exceeds its scale (as a lens would blur it), so far surfaces do not alias.
// Shading is Lambertian per face with a fixed sun direction in the world frame.
//
// Outputs: grey image in [0, 1]; depth = z-depth in metres, +infinity on sky pixels; optional
// colour planes. Ground truth per frame: every vehicle with at least one pixel of its silhouette
// (ray hits, occluded or not) inside the image.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <optional>
#include <vector>

#include <Eigen/Core>

#include "badet/common/image.hpp"
#include "badet/geometry/box3d.hpp"
#include "badet/geometry/ray_box.hpp"
#include "badet/sim/scene.hpp"

namespace badet::sim {

/// One vehicle's ground truth in one frame.
struct GroundTruthObject {
  int id{0};
  ObjectClass cls{ObjectClass::car};
  VehicleMotion motion{VehicleMotion::parked};
  Box3D<double> box_cam;    ///< camera frame of this frame
  Box3D<double> box_world;  ///< world frame (the first camera frame)
  /// The full projection of the box (its 8 corners, clipped at the near plane z = 0.1 m), clipped
  /// to the image [0, width] x [0, height]: amodal, as KITTI's 2D boxes.
  Box2D<double> box2d;
  /// Visible share of the silhouette: pixels where this box is the nearest surface over pixels
  /// whose ray hits the box at all (both counted inside the image, from the ray cast).
  double visibility{0};
  /// Share of the projected rectangle outside the image: 1 - area(rect & image) / area(rect).
  double truncation{0};
  int visible_pixels{0};     ///< pixels where this box is the nearest surface
  int silhouette_pixels{0};  ///< pixels whose ray hits the box

  /// Distance from the camera in the bird's-eye view, sqrt(x^2 + z^2) of box_cam's centre.
  double distance() const { return std::hypot(box_cam.center.x(), box_cam.center.z()); }
};

/// One rendered frame.
struct Frame {
  int index{0};
  double time{0};  ///< seconds since the first frame
  SE3<double> T_world_cam;
  ImageF image;  ///< grey, height x width, in [0, 1]; empty when options.render is false
  ImageF depth;  ///< z-depth in metres, +infinity where the ray hits the sky; empty when not rendering
  std::array<ImageF, 3> rgb;  ///< red, green, blue planes when options.rgb (and render), else empty
  std::vector<GroundTruthObject> objects;  ///< in increasing id order
};

/// A rendered sequence.
struct Sequence {
  std::uint64_t seed{0};
  SequenceOptions options;
  PinholeCamera<double> camera;
  bool highway{false};
  double ego_speed{0};
  std::vector<Frame> frames;
};

namespace detail {

inline constexpr double near_plane = 0.1;

/// Weight of a texture octave of spatial period `scale` at a pixel footprint: 1 while the footprint
/// is under half the period, fading to 0 at one period.
inline double octave_weight(double scale, double footprint) {
  return std::clamp(2.0 - 2.0 * footprint / scale, 0.0, 1.0);
}

/// amplitude * (noise - 1/2), skipping the noise where the amplitude is 0.
inline double octave(double x, double y, std::uint64_t seed, double amplitude) {
  return amplitude > 0 ? amplitude * (value_noise(x, y, seed) - 0.5) : 0.0;
}

/// Grey value of a vehicle surface point q (object frame) on face `face` (0 +x front, 1 -x back,
/// 2 +y bottom, 3 -y top, 4 +z, 5 -z sides).
inline double vehicle_texture(const Vehicle& v, int face, const Eigen::Vector3d& q, double footprint) {
  double a = 0, b = 0;
  if (face <= 1) {
    a = q.z();
    b = q.y();
  } else if (face <= 3) {
    a = q.x();
    b = q.z();
  } else {
    a = q.x();
    b = q.y();
  }
  const std::uint64_t fs = splitmix64(v.texture_seed + static_cast<std::uint64_t>(face));
  double g = v.albedo * (0.7 + 0.6 * value_noise(a / 0.6, b / 0.6, fs));
  g += octave(a / 0.15, b / 0.15, fs + 1, 0.30 * octave_weight(0.15, footprint));
  g += octave(a / 0.05, b / 0.05, fs + 2, 0.20 * octave_weight(0.05, footprint));
  if (value_noise(a / 0.35, b / 0.35, fs + 3) > 0.78) g = 0.5 * g + 0.45;  // decals
  const double hh = v.h / 2;
  const double rel_y = (q.y() + hh) / v.h;  // 0 at the roof, 1 at the bottom
  if (face != 2 && face != 3) {
    const double along = face <= 1 ? q.z() / (v.w / 2) : q.x() / (v.l / 2);
    const double window_bottom = v.cls == ObjectClass::truck ? 0.3 : 0.45;
    if (rel_y > 0.06 && rel_y < window_bottom && std::abs(along) < 0.8) g = 0.35 * g + 0.04;
    if (face >= 4 && rel_y > 0.78) {
      const double wheel_x = v.l / 2 - std::min(0.9, 0.2 * v.l);
      if (std::abs(std::abs(q.x()) - wheel_x) < 0.33) g = 0.08 + 0.1 * g;
    }
  }
  return g;
}

/// Grey value and colour factors of the ground at road coordinates (s, d).
inline double ground_texture(const Scene& sc, double s, double d, const Eigen::Vector2d& xz, double footprint,
                             Eigen::Vector3d& tint) {
  const double lw = sc.options.lane_width;
  const double edge = 2 * lw;
  const double ad = std::abs(d);
  const std::uint64_t gs = splitmix64(sc.seed ^ 0x6772D0ULL);
  tint = Eigen::Vector3d(1, 1, 1);
  if (ad <= edge + 0.3) {
    double g = 0.30 + 0.10 * (value_noise(xz.x() / 3.0, xz.y() / 3.0, gs) - 0.5);
    g += octave(xz.x() / 0.4, xz.y() / 0.4, gs + 1, 0.12 * octave_weight(0.4, footprint));
    g += octave(xz.x() / 0.08, xz.y() / 0.08, gs + 2, 0.12 * octave_weight(0.08, footprint));
    const double mw = 0.075;  // half width of a marking
    const bool centre = std::abs(ad - 0.12) < mw;
    const bool side_edge = std::abs(ad - (edge - 0.15)) < mw;
    const double phase = s / 9.0 - std::floor(s / 9.0);
    const bool divider = std::abs(ad - lw) < mw && phase < 0.35;
    if (centre || side_edge || divider) g = 0.75 + 0.1 * value_noise(s / 0.5, d / 0.5, gs + 3);
    return g;
  }
  if (ad <= edge + 3.0) {  // pavement with a tile grid
    double g = 0.52 + 0.08 * (value_noise(xz.x() / 0.7, xz.y() / 0.7, gs + 4) - 0.5);
    g += octave(xz.x() / 0.1, xz.y() / 0.1, gs + 5, 0.1 * octave_weight(0.1, footprint));
    const double fs = s / 0.8 - std::floor(s / 0.8);
    if (fs < 0.05 && octave_weight(0.8, footprint) > 0) g -= 0.12 * octave_weight(0.8, footprint);
    tint = Eigen::Vector3d(1.05, 1.0, 0.95);
    return g;
  }
  double g = 0.36 + 0.16 * (value_noise(xz.x() / 1.5, xz.y() / 1.5, gs + 6) - 0.5);
  g += octave(xz.x() / 0.2, xz.y() / 0.2, gs + 7, 0.14 * octave_weight(0.2, footprint));
  tint = Eigen::Vector3d(0.8, 1.15, 0.6);
  return g;
}

/// Per-frame data of one box for the ray cast.
struct CastBox {
  std::size_t vehicle{0};
  Box3D<double> box_cam, box_world;
  Eigen::Matrix3d R_obj_cam;  ///< rotation from camera to object coordinates
  Eigen::Vector3d o_obj;      ///< camera centre in object coordinates
  Eigen::Vector3d half;       ///< half extents (l, h, w) / 2 along object x, y, z
  double u0{0}, v0{0}, u1{0}, v1{0};  ///< projected rectangle of the near-clipped box
  int visible{0}, silhouette{0};
};

/// Projected rectangle of a camera-frame box clipped at the near plane; false when the box is
/// entirely behind it.
inline bool projected_rect(const Box3D<double>& box, const PinholeCamera<double>& cam, double& u0, double& v0,
                           double& u1, double& v1) {
  const auto C = box.corners();
  u0 = v0 = std::numeric_limits<double>::infinity();
  u1 = v1 = -std::numeric_limits<double>::infinity();
  bool any = false;
  const auto add = [&](const Eigen::Vector3d& p) {
    const double iz = 1.0 / p.z();
    const double u = cam.fx * p.x() * iz + cam.cx;
    const double v = cam.fy * p.y() * iz + cam.cy;
    u0 = std::min(u0, u);
    u1 = std::max(u1, u);
    v0 = std::min(v0, v);
    v1 = std::max(v1, v);
    any = true;
  };
  for (int k = 0; k < 8; ++k) {
    if (C(2, k) >= near_plane) add(C.col(k));
  }
  static constexpr std::array<std::array<int, 2>, 12> edges{{{0, 1}, {1, 2}, {2, 3}, {3, 0}, {4, 5}, {5, 6},
                                                             {6, 7}, {7, 4}, {0, 4}, {1, 5}, {2, 6}, {3, 7}}};
  for (const auto& e : edges) {
    const Eigen::Vector3d a = C.col(e[0]);
    const Eigen::Vector3d b = C.col(e[1]);
    if ((a.z() - near_plane) * (b.z() - near_plane) < 0) {
      const double f = (near_plane - a.z()) / (b.z() - a.z());
      Eigen::Vector3d p = a + f * (b - a);
      p.z() = near_plane;
      add(p);
    }
  }
  return any;
}

}  // namespace detail

/// Renders frame `index` of the scene: ego pose, image and depth (when options.render), and the
/// ground truth of every vehicle whose silhouette reaches into the image. Throws
/// std::invalid_argument for an index outside [0, num_frames).
inline Frame render_frame(const Scene& sc, int index) {
  const auto& o = sc.options;
  badet::detail::require(index >= 0 && index < o.num_frames, "render_frame", "index must be in [0, num_frames)");
  Frame fr;
  fr.index = index;
  fr.time = sc.time(index);
  fr.T_world_cam = sc.T_world_cam(fr.time);
  const SE3<double> T_cam_world = fr.T_world_cam.inverse();
  const auto& cam = sc.camera;
  const int W = o.width;
  const int H = o.height;

  std::vector<detail::CastBox> boxes;
  const double cull_range = o.max_range + 60;
  for (std::size_t i = 0; i < sc.vehicles.size(); ++i) {
    const auto& v = sc.vehicles[i];
    detail::CastBox cb;
    cb.vehicle = i;
    cb.box_world = sc.box_world(v, fr.time);
    const Eigen::Vector3d c = T_cam_world * cb.box_world.center;
    const double radius = 0.5 * std::sqrt(v.l * v.l + v.w * v.w + v.h * v.h);
    if (c.z() < -radius || std::hypot(c.x(), c.z()) > cull_range + radius) continue;
    cb.box_cam = box_in_camera(cb.box_world, fr.T_world_cam);
    if (!detail::projected_rect(cb.box_cam, cam, cb.u0, cb.v0, cb.u1, cb.v1)) continue;
    if (cb.u1 <= 0 || cb.u0 >= W || cb.v1 <= 0 || cb.v0 >= H) continue;
    cb.R_obj_cam = cb.box_cam.rotation().transpose();
    cb.o_obj = -(cb.R_obj_cam * cb.box_cam.center);
    cb.half = Eigen::Vector3d(v.l / 2, v.h / 2, v.w / 2);
    if ((cb.o_obj.array().abs() <= cb.half.array()).all()) continue;  // camera inside the box
    boxes.push_back(cb);
  }

  // Box pass: z-buffer of the nearest box per pixel.
  const auto npx = static_cast<std::size_t>(W) * static_cast<std::size_t>(H);
  std::vector<float> zbuf(npx, std::numeric_limits<float>::infinity());
  std::vector<int> idbuf(npx, -1);
  for (std::size_t b = 0; b < boxes.size(); ++b) {
    auto& cb = boxes[b];
    const int ua = std::max(0, static_cast<int>(std::ceil(cb.u0 - 0.5)));
    const int ub = std::min(W - 1, static_cast<int>(std::floor(cb.u1 - 0.5)));
    const int va = std::max(0, static_cast<int>(std::ceil(cb.v0 - 0.5)));
    const int vb = std::min(H - 1, static_cast<int>(std::floor(cb.v1 - 0.5)));
    for (int v = va; v <= vb; ++v) {
      for (int u = ua; u <= ub; ++u) {
        const Eigen::Vector3d d_cam = cam.ray(Eigen::Vector2d(u + 0.5, v + 0.5));
        const std::optional<RaySpan> span = ray_box_span(cb.o_obj, cb.R_obj_cam * d_cam, cb.half);
        if (!span || span->t_near < detail::near_plane) continue;  // missed, or entered behind the near plane
        const double t = span->t_near;
        ++cb.silhouette;
        const auto k = static_cast<std::size_t>(v) * static_cast<std::size_t>(W) + static_cast<std::size_t>(u);
        const auto tf = static_cast<float>(t);
        if (tf < zbuf[k]) {
          zbuf[k] = tf;
          idbuf[k] = static_cast<int>(b);
        }
      }
    }
  }
  for (const int id : idbuf) {
    if (id >= 0) ++boxes[static_cast<std::size_t>(id)].visible;
  }

  for (const auto& cb : boxes) {
    if (cb.silhouette == 0) continue;
    const auto& v = sc.vehicles[cb.vehicle];
    GroundTruthObject g;
    g.id = v.id;
    g.cls = v.cls;
    g.motion = v.motion;
    g.box_cam = cb.box_cam;
    g.box_world = cb.box_world;
    g.box2d = Box2D<double>{std::clamp(cb.u0, 0.0, double(W)), std::clamp(cb.v0, 0.0, double(H)),
                            std::clamp(cb.u1, 0.0, double(W)), std::clamp(cb.v1, 0.0, double(H))};
    const double full = (cb.u1 - cb.u0) * (cb.v1 - cb.v0);
    g.truncation = full > 0 ? std::clamp(1.0 - g.box2d.area() / full, 0.0, 1.0) : 0.0;
    g.visible_pixels = cb.visible;
    g.silhouette_pixels = cb.silhouette;
    g.visibility = static_cast<double>(cb.visible) / cb.silhouette;
    fr.objects.push_back(g);
  }
  std::sort(fr.objects.begin(), fr.objects.end(), [](const auto& a, const auto& b) { return a.id < b.id; });
  if (!o.render) return fr;

  // Shading pass.
  fr.image.resize(H, W);
  fr.depth.resize(H, W);
  if (o.rgb) {
    for (auto& p : fr.rgb) p.resize(H, W);
  }
  const Eigen::Vector3d sun_world = Eigen::Vector3d(0.4, -1.0, 0.3).normalized();
  const Eigen::Matrix3d R_world_cam = fr.T_world_cam.rotation_matrix();
  const Eigen::Vector3d cam_world = fr.T_world_cam.translation();
  std::vector<std::array<double, 6>> face_shade(boxes.size());
  for (std::size_t b = 0; b < boxes.size(); ++b) {
    const Eigen::Matrix3d R_world_obj = boxes[b].box_world.rotation();
    for (int f = 0; f < 6; ++f) {
      Eigen::Vector3d n = Eigen::Vector3d::Zero();
      n[f / 2] = f % 2 == 0 ? 1.0 : -1.0;
      face_shade[b][static_cast<std::size_t>(f)] = 0.45 + 0.55 * std::max(0.0, (R_world_obj * n).dot(sun_world));
    }
  }
  const double ground_shade = 0.45 + 0.55 * std::max(0.0, -sun_world.y());
  const double s_ego = sc.ego_s(fr.time);
  const double h_cam = o.camera_height;
  // Road coordinates along a row of ground pixels: the row's ground points lie on a straight
  // world line (constant depth), so (s, d) is computed exactly every `anchor` pixels and
  // interpolated linearly between (error below 1 cm at the roads' curvatures).
  constexpr int anchor = 16;
  std::vector<Eigen::Vector2d> row_sd(static_cast<std::size_t>(W / anchor + 2));
  for (int v = 0; v < H; ++v) {
    const double dy = (v + 0.5 - cam.cy) / cam.fy;
    if (dy > 0) {
      const double z = h_cam / dy;
      double s_guess = s_ego + z;
      for (std::size_t j = 0; j < row_sd.size(); ++j) {
        const double uc = static_cast<double>(j) * anchor;
        const Eigen::Vector3d p = R_world_cam * Eigen::Vector3d((uc - cam.cx) / cam.fx * z, h_cam, z) + cam_world;
        row_sd[j] = sc.road.coordinates(Eigen::Vector2d(p.x(), p.z()), s_guess, j == 0 ? 3 : 2);
        s_guess = row_sd[j].x();
      }
    }
    for (int u = 0; u < W; ++u) {
      const auto k = static_cast<std::size_t>(v) * static_cast<std::size_t>(W) + static_cast<std::size_t>(u);
      const Eigen::Vector3d d_cam = cam.ray(Eigen::Vector2d(u + 0.5, v + 0.5));
      double grey = 0;
      double depth = std::numeric_limits<double>::infinity();
      Eigen::Vector3d tint(1, 1, 1);
      if (idbuf[k] >= 0) {
        const auto b = static_cast<std::size_t>(idbuf[k]);
        const auto& cb = boxes[b];
        const auto& veh = sc.vehicles[cb.vehicle];
        depth = zbuf[k];
        const Eigen::Vector3d q = cb.o_obj + depth * (cb.R_obj_cam * d_cam);
        int face = 0;
        double best = -1;
        for (int i = 0; i < 3; ++i) {
          const double r = std::abs(q[i]) / cb.half[i];
          if (r > best) {
            best = r;
            face = 2 * i + (q[i] >= 0 ? 0 : 1);
          }
        }
        const double footprint = depth / cam.fx;
        grey = detail::vehicle_texture(veh, face, q, footprint) * face_shade[b][static_cast<std::size_t>(face)];
        tint = veh.tint;
      } else if (dy > 0) {
        depth = h_cam / dy;
        const Eigen::Vector3d p_world = R_world_cam * (depth * d_cam) + cam_world;
        const Eigen::Vector2d xz(p_world.x(), p_world.z());
        const double uc = (u + 0.5) / anchor;
        const auto j = static_cast<std::size_t>(uc);
        const double f = uc - static_cast<double>(j);
        const Eigen::Vector2d sd = row_sd[j] + f * (row_sd[j + 1] - row_sd[j]);
        // Footprint along the viewing direction grows as depth^2 / (f h); average with across.
        const double across = depth / cam.fx;
        const double footprint = std::sqrt(across * across * std::max(1.0, depth / h_cam));
        grey = detail::ground_texture(sc, sd.x(), sd.y(), xz, footprint, tint) * ground_shade;
      } else {
        grey = 0.88 - 0.2 * (v + 0.5) / std::max(1.0, cam.cy);
        tint = Eigen::Vector3d(0.8, 0.9, 1.1);
      }
      grey = std::clamp(grey, 0.0, 1.0);
      fr.image(v, u) = static_cast<float>(grey);
      fr.depth(v, u) = static_cast<float>(depth);
      if (o.rgb) {
        for (int c = 0; c < 3; ++c) fr.rgb[static_cast<std::size_t>(c)](v, u) = static_cast<float>(std::clamp(grey * tint[c], 0.0, 1.0));
      }
    }
  }
  return fr;
}

/// Builds the scene of `seed` and renders all its frames. With the default 1242 x 375 images a
/// frame holds 3.7 MB (image and depth); use make_scene and render_frame to stream long runs.
inline Sequence generate_sequence(std::uint64_t seed, const SequenceOptions& options) {
  const Scene sc = make_scene(seed, options);
  Sequence seq;
  seq.seed = seed;
  seq.options = options;
  seq.camera = sc.camera;
  seq.highway = sc.highway;
  seq.ego_speed = sc.ego_speed;
  seq.frames.reserve(static_cast<std::size_t>(options.num_frames));
  for (int k = 0; k < options.num_frames; ++k) seq.frames.push_back(render_frame(sc, k));
  return seq;
}

}  // namespace badet::sim
