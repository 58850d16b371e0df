// Feature maps rendered for a known scene, for the featuremetric OBA's tests and benchmark: a
// synthetic tracklet (oba_synthetic.hpp) whose car carries a smooth feature field on its surface,
// f_k(P) = sin(2 pi a_k . P / wavelength + phi_k) at object point P (random unit directions a_k and
// phases phi_k), and a RoI grid over the car's projected box in every frame whose cells hold the
// field at the surface point their centre's ray meets first (a field of the ray direction where
// it misses the car). Keypoints are observed where they are visible (the first surface point on
// their ray) and their bilinear neighbourhood lies on the car, so that every observation's
// features come from the surface the keypoint is on.
#pragma once

#include <algorithm>
#include <cmath>
#include <numbers>
#include <random>
#include <vector>

#include <Eigen/Core>

#include "badet/common/feature_grid.hpp"
#include "badet/geometry/ray_box.hpp"
#include "oba_synthetic.hpp"

namespace badet::oba {

struct FeaturemetricSceneOptions {
  SyntheticOptions tracklet{};
  int rows{12}, cols{16}, channels{16};
  double wavelength{2.0};  ///< metres
};

/// A tracklet with rendered RoI features. Move it, never copy it: the frames' feature views
/// point into `features`.
struct FeaturemetricScene {
  SyntheticTracklet tracklet;                // frames[t].features set
  std::vector<std::vector<float>> features;  // per frame, rows * cols * channels
  std::vector<Observation> quantised;        // the visible keypoints, each at the centre of the cell of its true projection
  std::vector<double> cell_size;             // per frame: sqrt(cell width * cell height), pixels

  FeaturemetricScene() = default;
  FeaturemetricScene(FeaturemetricScene&&) = default;
  FeaturemetricScene& operator=(FeaturemetricScene&&) = default;
  FeaturemetricScene(const FeaturemetricScene&) = delete;
  FeaturemetricScene& operator=(const FeaturemetricScene&) = delete;
};

inline FeaturemetricScene make_featuremetric_scene(const FeaturemetricSceneOptions& o) {
  FeaturemetricScene out;
  out.tracklet = make_synthetic_tracklet(o.tracklet);
  SyntheticTracklet& tr = out.tracklet;
  std::mt19937_64 rng(o.tracklet.seed + 7919);
  std::normal_distribution<double> N(0.0, 1.0);
  std::uniform_real_distribution<double> U(0.0, 2 * std::numbers::pi);
  std::vector<Eigen::Vector3d> dirs(static_cast<std::size_t>(o.channels));
  std::vector<double> phase(static_cast<std::size_t>(o.channels));
  for (int k = 0; k < o.channels; ++k) {
    dirs[static_cast<std::size_t>(k)] = Eigen::Vector3d(N(rng), N(rng), N(rng)).normalized();
    phase[static_cast<std::size_t>(k)] = U(rng);
  }
  const auto field = [&](const Eigen::Vector3d& P, float* f, double wavelength) {
    for (int k = 0; k < o.channels; ++k) {
      const auto uk = static_cast<std::size_t>(k);
      f[k] = static_cast<float>(std::sin(2 * std::numbers::pi * dirs[uk].dot(P) / wavelength + phase[uk]));
    }
  };
  const auto T = tr.frames.size();
  out.features.resize(T);
  std::vector<std::vector<char>> on_car(T);
  for (std::size_t t = 0; t < T; ++t) {
    const Box3D<double>& b = tr.truth[t];
    double x1 = 1e300, y1 = 1e300, x2 = -1e300, y2 = -1e300;
    const auto corners = b.corners();
    for (int k = 0; k < 8; ++k) {
      const auto px = tr.camera.project(Eigen::Vector3d(corners.col(k)));
      if (!px) continue;
      x1 = std::min(x1, px->x()), y1 = std::min(y1, px->y());
      x2 = std::max(x2, px->x()), y2 = std::max(y2, px->y());
    }
    FeatureGridView g;
    g.rows = o.rows, g.cols = o.cols, g.channels = o.channels;
    g.x1 = x1, g.y1 = y1;
    g.cell_width = (x2 - x1) / o.cols, g.cell_height = (y2 - y1) / o.rows;
    auto& data = out.features[t];
    data.assign(static_cast<std::size_t>(o.rows * o.cols * o.channels), 0.0f);
    on_car[t].assign(static_cast<std::size_t>(o.rows * o.cols), 0);
    const PreparedRayBox ray(b, Eigen::Vector3d::Zero());
    for (int r = 0; r < o.rows; ++r) {
      for (int c = 0; c < o.cols; ++c) {
        const Eigen::Vector2d centre(x1 + (c + 0.5) * g.cell_width, y1 + (r + 0.5) * g.cell_height);
        const Eigen::Vector3d d = tr.camera.ray(centre);
        float* f = data.data() + static_cast<std::size_t>((r * o.cols + c) * o.channels);
        const auto span = ray.span(d);
        if (span && span->t_near > 0) {
          field(ray.o + span->t_near * (ray.Rt * d), f, o.wavelength);
          on_car[t][static_cast<std::size_t>(r * o.cols + c)] = 1;
        } else {
          field(10.0 * d.normalized(), f, 0.5 * o.wavelength);
        }
      }
    }
    g.data = std::span<const float>(data);
    tr.frames[t].features = g;
    out.cell_size.push_back(std::sqrt(g.cell_width * g.cell_height));
  }
  for (const auto& ob : tr.observations) {
    const auto t = static_cast<std::size_t>(ob.frame);
    const Box3D<double>& b = tr.truth[t];
    const Eigen::Vector3d& P = tr.keypoints[static_cast<std::size_t>(ob.keypoint)];
    const Eigen::Vector3d p_cam = b.rotation() * P + b.center;
    const auto px = tr.camera.project(p_cam);
    if (!px) continue;
    // Visible: the ray to the keypoint meets the car first at the keypoint.
    const auto span = PreparedRayBox(b, Eigen::Vector3d::Zero()).span(p_cam);
    if (!span || std::abs(span->t_near - 1.0) > 1e-9) continue;
    const FeatureGridView& g = *tr.frames[t].features;
    const double xr = (px->x() - g.x1) / g.cell_width - 0.5, yr = (px->y() - g.y1) / g.cell_height - 0.5;
    const int c0 = static_cast<int>(std::floor(xr)), r0 = static_cast<int>(std::floor(yr));
    if (c0 < 0 || r0 < 0 || c0 + 1 >= g.cols || r0 + 1 >= g.rows) continue;
    bool all = true;
    for (int dr = 0; dr < 2; ++dr) {
      for (int dc = 0; dc < 2; ++dc) all = all && on_car[t][static_cast<std::size_t>((r0 + dr) * g.cols + c0 + dc)] != 0;
    }
    if (!all) continue;
    Observation q = ob;
    const double cc = std::floor((px->x() - g.x1) / g.cell_width), rr = std::floor((px->y() - g.y1) / g.cell_height);
    q.px = Eigen::Vector2d(g.x1 + (cc + 0.5) * g.cell_width, g.y1 + (rr + 0.5) * g.cell_height);
    out.quantised.push_back(q);
  }
  return out;
}

}  // namespace badet::oba
