// Intersection over union of image boxes and of oriented 3D boxes (bird's-eye view, 3D, and
// generalised 3D IoU), with a pairwise matrix form for matching detections.
//
// Bird's-eye view (BEV) is the camera x-z plane; points there are (x, z). A box's vertical
// extent is [center.y - h/2, center.y + h/2]. Footprint intersection uses Sutherland-Hodgman
// clipping on fixed-size buffers: the single-pair functions allocate only to build the message
// of an exception.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <type_traits>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "badet/common/error.hpp"
#include "badet/geometry/box3d.hpp"

namespace badet {

/// IoU of two image boxes; 0 when both have zero area. Validates both boxes.
template <class Scalar>
Scalar iou_2d(const Box2D<Scalar>& a, const Box2D<Scalar>& b) {
  using std::max;
  using std::min;
  a.validate("iou_2d", "a.");
  b.validate("iou_2d", "b.");
  const Scalar zero(0);
  const Scalar iw = max(zero, Scalar(min(a.x2, b.x2) - max(a.x1, b.x1)));
  const Scalar ih = max(zero, Scalar(min(a.y2, b.y2) - max(a.y1, b.y1)));
  const Scalar inter = iw * ih;
  const Scalar uni = a.area() + b.area() - inter;
  return uni > zero ? inter / uni : zero;
}

/// The box's footprint in the BEV plane as (x, z) points, counter-clockwise (positive shoelace
/// area with x as the first axis): the bottom corners 1, 0, 3, 2 of Box3D::corners().
template <class Scalar>
std::array<Eigen::Matrix<Scalar, 2, 1>, 4> bev_footprint(const Box3D<Scalar>& box) {
  using std::cos;
  using std::sin;
  using Vec2 = Eigen::Matrix<Scalar, 2, 1>;
  const Scalar c = cos(box.yaw);
  const Scalar s = sin(box.yaw);
  const Scalar hl = box.l / Scalar(2);
  const Scalar hw = box.w / Scalar(2);
  const std::array<Vec2, 4> local = {Vec2(hl, -hw), Vec2(hl, hw), Vec2(-hl, hw), Vec2(-hl, -hw)};
  std::array<Vec2, 4> out;
  for (std::size_t k = 0; k < 4; ++k) {
    const Scalar ox = local[k].x();
    const Scalar oz = local[k].y();
    out[k] = Vec2(c * ox + s * oz + box.center.x(), -s * ox + c * oz + box.center.z());
  }
  return out;
}

namespace detail {

template <class Scalar>
using Vec2 = Eigen::Matrix<Scalar, 2, 1>;

/// z component of the 2D cross product a x b.
template <class Scalar>
Scalar cross2(const Vec2<Scalar>& a, const Vec2<Scalar>& b) {
  return a.x() * b.y() - a.y() * b.x();
}

/// Signed shoelace area of the first n points of a polygon (positive when counter-clockwise).
template <class Scalar, std::size_t N>
Scalar polygon_area(const std::array<Vec2<Scalar>, N>& p, std::size_t n) {
  Scalar twice(0);
  if (n == 0) return twice;
  for (std::size_t i = 0, prev = n - 1; i < n; prev = i++) twice += cross2(p[prev], p[i]);
  return twice / Scalar(2);
}

/// Area of the intersection of two convex counter-clockwise polygons, by clipping `subject`
/// against each edge of `clip`. The exact intersection has at most N + M vertices; the buffers
/// hold twice that, so round-off near collinear vertices cannot overflow them.
template <class Scalar, std::size_t N, std::size_t M>
Scalar convex_intersection_area(const std::array<Vec2<Scalar>, N>& subject,
                                const std::array<Vec2<Scalar>, M>& clip) {
  constexpr std::size_t capacity = 2 * (N + M);
  std::array<Vec2<Scalar>, capacity> buf_a;
  std::array<Vec2<Scalar>, capacity> buf_b;
  std::copy(subject.begin(), subject.end(), buf_a.begin());
  std::array<Vec2<Scalar>, capacity>* in = &buf_a;
  std::array<Vec2<Scalar>, capacity>* out = &buf_b;
  std::size_t n = N;
  const Scalar zero(0);
  for (std::size_t e = 0; e < M && n > 0; ++e) {
    const Vec2<Scalar>& p0 = clip[e];
    const Vec2<Scalar> edge = clip[(e + 1) % M] - p0;
    std::size_t m = 0;
    const auto push = [&](const Vec2<Scalar>& q) {
      if (m < capacity) (*out)[m++] = q;
    };
    Vec2<Scalar> prev = (*in)[n - 1];
    Scalar d_prev = cross2<Scalar>(edge, prev - p0);
    for (std::size_t i = 0; i < n; ++i) {
      const Vec2<Scalar> cur = (*in)[i];
      const Scalar d_cur = cross2<Scalar>(edge, cur - p0);
      const bool cur_in = d_cur >= zero;
      const bool prev_in = d_prev >= zero;
      if (cur_in != prev_in) {
        const Scalar t = d_prev / (d_prev - d_cur);
        push(Vec2<Scalar>(prev + t * (cur - prev)));
      }
      if (cur_in) push(cur);
      prev = cur;
      d_prev = d_cur;
    }
    n = m;
    std::swap(in, out);
  }
  if (n < 3) return zero;
  const Scalar area = polygon_area(*in, n);
  return area > zero ? area : zero;
}

/// Area of the convex hull of the points (Andrew's monotone chain).
template <class Scalar, std::size_t N>
Scalar convex_hull_area(std::array<Vec2<Scalar>, N> pts) {
  // Insertion sort by (x, z): for a handful of points it beats std::sort's memmove calls.
  for (std::size_t i = 1; i < N; ++i) {
    const Vec2<Scalar> p = pts[i];
    std::size_t j = i;
    for (; j > 0 && (p.x() < pts[j - 1].x() || (p.x() == pts[j - 1].x() && p.y() < pts[j - 1].y()));
         --j) {
      pts[j] = pts[j - 1];
    }
    pts[j] = p;
  }
  std::array<Vec2<Scalar>, 2 * N> hull;
  std::size_t k = 0;
  const Scalar zero(0);
  const auto turn = [&](const Vec2<Scalar>& p) {
    return cross2<Scalar>(hull[k - 1] - hull[k - 2], p - hull[k - 2]);
  };
  for (std::size_t i = 0; i < N; ++i) {
    while (k >= 2 && turn(pts[i]) <= zero) --k;
    hull[k++] = pts[i];
  }
  const std::size_t lower = k + 1;
  for (std::size_t i = N - 1; i-- > 0;) {
    while (k >= lower && turn(pts[i]) <= zero) --k;
    hull[k++] = pts[i];
  }
  if (k < 4) return zero;
  return polygon_area(hull, k - 1);
}

/// Per-box quantities reused by every pair: BEV centre, footprint offsets from it (CCW),
/// vertical centre and half height, area, volume, and the circumradius and inradius of the
/// footprint. Vertical extents are compared relative to one box's centre (vertical_extents), so a
/// height far below the resolution of its centre's coordinate still overlaps its own box.
template <class Scalar>
struct PreparedBox {
  Vec2<Scalar> center;
  std::array<Vec2<Scalar>, 4> offsets;
  Scalar center_y, half_height, height, area, volume, radius, inradius;

  explicit PreparedBox(const Box3D<Scalar>& b) {
    using std::sqrt;
    center = Vec2<Scalar>(b.center.x(), b.center.z());
    Box3D<Scalar> at_origin = b;
    at_origin.center.setZero();
    offsets = bev_footprint(at_origin);
    center_y = b.center.y();
    half_height = b.h / Scalar(2);
    height = b.h;
    area = b.l * b.w;
    volume = area * b.h;
    radius = sqrt(b.l * b.l + b.w * b.w) / Scalar(2);
    inradius = (b.l < b.w ? b.l : b.w) / Scalar(2);
  }

  /// The footprint relative to `origin`, which keeps the clipping arithmetic near zero.
  std::array<Vec2<Scalar>, 4> footprint(const Vec2<Scalar>& origin) const {
    const Vec2<Scalar> c = center - origin;
    std::array<Vec2<Scalar>, 4> out;
    for (std::size_t k = 0; k < 4; ++k) out[k] = c + offsets[k];
    return out;
  }
};

/// False when the footprints' circumscribed circles are disjoint (then the BEV overlap is 0).
template <class Scalar>
bool bev_circles_overlap(const PreparedBox<Scalar>& a, const PreparedBox<Scalar>& b) {
  const Scalar r = a.radius + b.radius;
  return (a.center - b.center).squaredNorm() < r * r;
}

/// BEV intersection area, clamped to the smaller footprint.
template <class Scalar>
Scalar bev_intersection(const PreparedBox<Scalar>& a, const PreparedBox<Scalar>& b) {
  using std::min;
  if (!bev_circles_overlap(a, b)) return Scalar(0);
  const Vec2<Scalar> origin = (a.center + b.center) / Scalar(2);
  const Scalar inter = convex_intersection_area(a.footprint(origin), b.footprint(origin));
  return min(inter, min(a.area, b.area));
}

/// The overlap and the enclosing extent of the vertical extents, in coordinates centred on one box.
/// The pair is taken in a fixed order (by centre, then half height), so that the result does not
/// depend on the order of the arguments, to the bit.
template <class Scalar>
std::pair<Scalar, Scalar> vertical_extents(const PreparedBox<Scalar>& first, const PreparedBox<Scalar>& second) {
  using std::max;
  using std::min;
  const bool swap = second.center_y < first.center_y ||
                    (second.center_y == first.center_y && second.half_height < first.half_height);
  const PreparedBox<Scalar>& a = swap ? second : first;
  const PreparedBox<Scalar>& b = swap ? first : second;
  const Scalar dy = b.center_y - a.center_y;
  const Scalar overlap = min(a.half_height, Scalar(dy + b.half_height)) - max(Scalar(-a.half_height), Scalar(dy - b.half_height));
  const Scalar enclosing = max(a.half_height, Scalar(dy + b.half_height)) - min(Scalar(-a.half_height), Scalar(dy - b.half_height));
  return {overlap, enclosing};
}

/// Length of the overlap of the vertical extents, clamped to the smaller height.
template <class Scalar>
Scalar vertical_overlap(const PreparedBox<Scalar>& a, const PreparedBox<Scalar>& b) {
  using std::max;
  using std::min;
  return max(Scalar(0), min(vertical_extents(a, b).first, min(a.height, b.height)));
}

template <class Scalar>
Scalar iou_bev_prepared(const PreparedBox<Scalar>& a, const PreparedBox<Scalar>& b) {
  const Scalar inter = bev_intersection(a, b);
  return inter / (a.area + b.area - inter);
}

/// Intersection volume of two prepared boxes, clamped to the smaller volume.
template <class Scalar>
Scalar intersection_volume(const PreparedBox<Scalar>& a, const PreparedBox<Scalar>& b) {
  using std::min;
  const Scalar dh = vertical_overlap(a, b);
  if (!(dh > Scalar(0))) return Scalar(0);
  return min(Scalar(bev_intersection(a, b) * dh), min(a.volume, b.volume));
}

template <class Scalar>
Scalar iou_3d_prepared(const PreparedBox<Scalar>& a, const PreparedBox<Scalar>& b) {
  const Scalar inter = intersection_volume(a, b);
  return inter / (a.volume + b.volume - inter);
}

template <class Scalar>
Scalar giou_3d_prepared(const PreparedBox<Scalar>& a, const PreparedBox<Scalar>& b) {
  using std::max;
  using std::min;
  const Scalar inter = intersection_volume(a, b);
  const Scalar uni = a.volume + b.volume - inter;
  const Vec2<Scalar> origin = (a.center + b.center) / Scalar(2);
  const auto fa = a.footprint(origin);
  const auto fb = b.footprint(origin);
  std::array<Vec2<Scalar>, 8> pts;
  std::copy(fa.begin(), fa.end(), pts.begin());
  std::copy(fb.begin(), fb.end(), pts.begin() + 4);
  const Scalar height = vertical_extents(a, b).second;
  const Scalar enclosing = max(Scalar(convex_hull_area(pts) * height), uni);
  return inter / uni - (enclosing - uni) / enclosing;
}

/// An upper bound of giou_3d_prepared(a, b) that costs a few operations: for footprints whose
/// circumscribed circles are disjoint (no intersection, U = V_a + V_b) the enclosing prism is at
/// least d (rho_a + rho_b) H, d the distance of the centres, rho the inradii, H the vertical
/// extent of the union: the convex hull holds both inscribed discs, hence the trapezoid on the
/// discs' diameters normal to the centre line (parallel sides 2 rho_a and 2 rho_b, height d). So
/// GIoU = U / C - 1 <= U / max(U, d (rho_a + rho_b) H) - 1. Returns 1 (no bound) otherwise.
template <class Scalar>
Scalar giou_3d_upper_bound(const PreparedBox<Scalar>& a, const PreparedBox<Scalar>& b) {
  using std::max;
  using std::min;
  using std::sqrt;
  if (bev_circles_overlap(a, b)) return Scalar(1);
  const Scalar d = sqrt((a.center - b.center).squaredNorm());
  const Scalar uni = a.volume + b.volume;
  const Scalar height = vertical_extents(a, b).second;
  return uni / max(uni, d * (a.inradius + b.inradius) * height) - Scalar(1);
}

}  // namespace detail

/// IoU of the BEV footprints. Validates both boxes.
template <class Scalar>
Scalar iou_bev(const Box3D<Scalar>& a, const Box3D<Scalar>& b) {
  a.validate("iou_bev", "a.");
  b.validate("iou_bev", "b.");
  return detail::iou_bev_prepared(detail::PreparedBox<Scalar>(a), detail::PreparedBox<Scalar>(b));
}

/// 3D IoU: BEV intersection area times vertical overlap, over the union volume. Validates both
/// boxes.
template <class Scalar>
Scalar iou_3d(const Box3D<Scalar>& a, const Box3D<Scalar>& b) {
  a.validate("iou_3d", "a.");
  b.validate("iou_3d", "b.");
  return detail::iou_3d_prepared(detail::PreparedBox<Scalar>(a), detail::PreparedBox<Scalar>(b));
}

/// Generalised 3D IoU, IoU - (C - U) / C, with U the union volume and C the volume of the
/// enclosing prism: convex hull of both footprints times the vertical extent of the union.
/// In (-1, 1]; validates both boxes.
template <class Scalar>
Scalar giou_3d(const Box3D<Scalar>& a, const Box3D<Scalar>& b) {
  a.validate("giou_3d", "a.");
  b.validate("giou_3d", "b.");
  return detail::giou_3d_prepared(detail::PreparedBox<Scalar>(a), detail::PreparedBox<Scalar>(b));
}

/// The overlap measure of pairwise_iou.
enum class IouMetric { bev, iou_3d, giou_3d };

/// The metric named "iou_bev", "iou_3d" or "giou_3d" (exact, case-sensitive); nullopt otherwise.
inline std::optional<IouMetric> parse_iou_metric(std::string_view name) {
  if (name == "iou_bev") return IouMetric::bev;
  if (name == "iou_3d") return IouMetric::iou_3d;
  if (name == "giou_3d") return IouMetric::giou_3d;
  return std::nullopt;
}

/// The name parse_iou_metric accepts for the metric.
constexpr std::string_view iou_metric_name(IouMetric m) {
  switch (m) {
    case IouMetric::bev: return "iou_bev";
    case IouMetric::iou_3d: return "iou_3d";
    case IouMetric::giou_3d: return "giou_3d";
  }
  return "unknown";
}

namespace detail {

template <class Scalar>
void validate_boxes(std::span<const Box3D<Scalar>> boxes, std::string_view where,
                    std::string_view name) {
  for (std::size_t i = 0; i < boxes.size(); ++i) {
    if (!boxes[i].is_valid()) {
      boxes[i].validate(where, std::string(name) + "[" + std::to_string(i) + "].");
    }
  }
}

template <class Scalar>
Scalar iou_prepared(const PreparedBox<Scalar>& a, const PreparedBox<Scalar>& b, IouMetric m) {
  switch (m) {
    case IouMetric::bev: return iou_bev_prepared(a, b);
    case IouMetric::iou_3d: return iou_3d_prepared(a, b);
    case IouMetric::giou_3d: return giou_3d_prepared(a, b);
  }
  return Scalar(0);
}

}  // namespace detail

/// Writes the metric for every pair into out(i, j), i over a, j over b. `out` must already be
/// a.size() x b.size(). Validates every box first (the message names e.g. "b[3].w").
/// With containers, name the scalar: pairwise_iou<double>(va, vb, metric, out).
template <class Scalar>
void pairwise_iou(
    std::span<const Box3D<Scalar>> a, std::span<const Box3D<Scalar>> b, IouMetric m,
    std::type_identity_t<Eigen::Ref<Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>>> out) {
  constexpr std::string_view where = "pairwise_iou";
  const auto rows = static_cast<Eigen::Index>(a.size());
  const auto cols = static_cast<Eigen::Index>(b.size());
  if (out.rows() != rows || out.cols() != cols) {
    detail::require(false, where,
                    "out must be " + std::to_string(rows) + " x " + std::to_string(cols) +
                        ", got " + std::to_string(out.rows()) + " x " +
                        std::to_string(out.cols()));
  }
  detail::validate_boxes(a, where, "a");
  detail::validate_boxes(b, where, "b");
  std::vector<detail::PreparedBox<Scalar>> pb;
  pb.reserve(b.size());
  for (const auto& box : b) pb.emplace_back(box);
  for (Eigen::Index i = 0; i < rows; ++i) {
    const detail::PreparedBox<Scalar> pa(a[static_cast<std::size_t>(i)]);
    for (Eigen::Index j = 0; j < cols; ++j) {
      out(i, j) = detail::iou_prepared(pa, pb[static_cast<std::size_t>(j)], m);
    }
  }
}

/// The a.size() x b.size() matrix of the metric over all pairs. Validates every box first.
/// With containers, name the scalar: pairwise_iou<double>(va, vb, metric).
template <class Scalar>
Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic> pairwise_iou(std::span<const Box3D<Scalar>> a,
                                                                   std::span<const Box3D<Scalar>> b,
                                                                   IouMetric m) {
  Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic> out(static_cast<Eigen::Index>(a.size()),
                                                            static_cast<Eigen::Index>(b.size()));
  pairwise_iou<Scalar>(a, b, m, out);
  return out;
}

}  // namespace badet
