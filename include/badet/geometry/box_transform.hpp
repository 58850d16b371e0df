// Moving a camera-frame box into another frame (camera to world with T_world_cam, and back).
#pragma once

#include <cmath>

#include "badet/geometry/box3d.hpp"
#include "badet/geometry/se3.hpp"

namespace badet {

/// The box in frame b, given in frame a: the centre moved by T_b_a, the heading rotated and
/// projected onto the x-z plane (yaw stays about the y axis, which assumes T_b_a rotates mainly
/// about the vertical, as ego motion on a road does). Sizes are unchanged.
template <class Scalar>
Box3D<Scalar> transform_box(const SE3<Scalar>& T_b_a, const Box3D<Scalar>& box_a) {
  using std::atan2;
  using std::cos;
  using std::sin;
  Box3D<Scalar> out = box_a;
  out.center = T_b_a * box_a.center;
  const typename Box3D<Scalar>::Vector3 heading(cos(box_a.yaw), Scalar(0), -sin(box_a.yaw));
  const typename Box3D<Scalar>::Vector3 d = T_b_a.so3() * heading;
  out.yaw = atan2(-d.z(), d.x());
  return out;
}

}  // namespace badet
