// Ray casting against oriented boxes: the slab test (Kay and Kajiya 1986).
#pragma once

#include <algorithm>
#include <cmath>
#include <limits>
#include <optional>
#include <utility>

#include <Eigen/Core>

#include "badet/geometry/box3d.hpp"

namespace badet {

/// Where a ray o + t d (t real) crosses an axis-aligned box [-half, half]: the parameters at which
/// it enters and leaves, t_near <= t_far (t_near < 0 when o is inside).
struct RaySpan {
  double t_near{0};
  double t_far{0};
};

/// The slab test. nullopt when the line misses the box (a direction component that is exactly
/// zero keeps that slab only if o lies within it).
inline std::optional<RaySpan> ray_box_span(const Eigen::Vector3d& o, const Eigen::Vector3d& d, const Eigen::Vector3d& half) {
  double t0 = -std::numeric_limits<double>::infinity();
  double t1 = std::numeric_limits<double>::infinity();
  for (int i = 0; i < 3; ++i) {
    if (d[i] == 0) {
      if (std::abs(o[i]) > half[i]) return std::nullopt;
      continue;
    }
    double a = (-half[i] - o[i]) / d[i];
    double b = (half[i] - o[i]) / d[i];
    if (a > b) std::swap(a, b);
    t0 = std::max(t0, a);
    t1 = std::min(t1, b);
  }
  if (t0 > t1) return std::nullopt;
  return RaySpan{t0, t1};
}

/// A Box3D prepared for many rays from one origin: its rotation (a sine and a cosine) and the
/// origin in box coordinates computed once. span(d) equals ray_box_span(box, o_cam, d) exactly.
struct PreparedRayBox {
  Eigen::Matrix3d Rt;    ///< camera to box axes
  Eigen::Vector3d o;     ///< the rays' origin in box coordinates
  Eigen::Vector3d half;  ///< half extents along the object x, y, z axes: (l, h, w) / 2

  PreparedRayBox(const Box3D<double>& box, const Eigen::Vector3d& o_cam)
      : Rt(box.rotation().transpose()), o(Rt * (o_cam - box.center)), half(0.5 * Eigen::Vector3d(box.l, box.h, box.w)) {}

  std::optional<RaySpan> span(const Eigen::Vector3d& d_cam) const { return ray_box_span(o, Rt * d_cam, half); }
};

/// The same for a camera-frame ray and a Box3D; the span is in units of |d_cam|.
inline std::optional<RaySpan> ray_box_span(const Box3D<double>& box, const Eigen::Vector3d& o_cam,
                                           const Eigen::Vector3d& d_cam) {
  return PreparedRayBox(box, o_cam).span(d_cam);
}

}  // namespace badet
