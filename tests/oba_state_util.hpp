// OBA states moved along tangent vectors, for the derivative tests of the OBA solvers.
#pragma once

#include <cstdlib>

#include <Eigen/Core>

#include "badet/geometry/se3.hpp"
#include "badet/geometry/so3.hpp"
#include "badet/geometry/yaw_pose.hpp"
#include "badet/oba/solver.hpp"

namespace badet::oba {

/// The state moved by the tangent vector d (poses: (x, y, z, yaw) added, or SE3 right
/// perturbations; the size; the points).
inline ObaState moved(const ObaState& s, const Eigen::VectorXd& d, PoseModel model) {
  ObaState out = s;
  const int D = model == PoseModel::yaw_only ? 4 : 6;
  const auto T = s.T_cam_obj.size();
  for (std::size_t t = 0; t < T; ++t) {
    const auto& X = s.T_cam_obj[t];
    const auto k = static_cast<Eigen::Index>(D * t);
    if (D == 4) {
      const double yaw = YawPose<double>::from_se3(X).yaw + d[k + 3];
      out.T_cam_obj[t] = SE3<double>(SO3<double>::rot_y(yaw), X.translation() + d.segment<3>(k));
    } else {
      out.T_cam_obj[t] = X * SE3<double>::exp(d.segment<6>(k));
    }
  }
  const auto na = static_cast<Eigen::Index>(D * T);
  out.size = s.size + d.segment<3>(na);
  for (std::size_t i = 0; i < s.points.size(); ++i) out.points[i] += d.segment<3>(na + 3 + 3 * static_cast<Eigen::Index>(i));
  return out;
}

/// `s` moved by a uniform random tangent vector in [-scale, scale] (std::rand: seed with srand).
inline ObaState perturbed(const ObaState& s, double scale, PoseModel model) {
  const int D = model == PoseModel::yaw_only ? 4 : 6;
  const auto n = static_cast<Eigen::Index>(D * s.T_cam_obj.size() + 3 + 3 * s.points.size());
  return moved(s, scale * Eigen::VectorXd::Random(n), model);
}

}  // namespace badet::oba
