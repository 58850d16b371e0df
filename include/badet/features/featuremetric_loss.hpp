// The featuremetric object bundle adjustment loss (paper Eq. 9-12) and the featuremetric
// residual used for refinement at inference.
//
// Training (paper Eq. 12): for a frame pair (t, t') of one object with ground-truth poses
// T_cam_obj(t), T_cam_obj(t'), the ground-truth partner of RoI cell i of frame t is found by
// lifting its centre with its depth z_i (paper Eq. 10, Pi^-1), moving the point through the
// object frame, projecting it into frame t' (paper Eq. 1) and taking the cell of the t' RoI grid
// it falls in: i* = cell_t'(Pi(T_cam_obj(t') T_cam_obj(t)^-1 Pi^-1(p_i, z_i))). Cells without
// depth, behind the camera or outside the other RoI are invalid. The loss of one pair is
// L = -sum_{i valid} log softmax(C[i, :])[i*] (C the HW x HW' correspondence logits, paper Eq. 5-6)
// with gradient dL/dC[i, j] = softmax(C[i, :])[j] - [j = i*] on valid rows, zero elsewhere.
//
// Inference (paper Eq. 9): the residual f_t[p] - f_t'[Pi(T_cam_obj(t'), P)] of an object point P,
// with the features f_t' interpolated bilinearly between the cell centres of the t' RoI grid, and
// its Jacobians with respect to T_cam_obj(t') (right perturbation) and P.
#pragma once

#include <algorithm>
#include <cmath>
#include <limits>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "badet/common/error.hpp"
#include "badet/features/roi.hpp"
#include "badet/geometry/camera.hpp"
#include "badet/geometry/se3.hpp"

namespace badet::features {

/// The object-frame point of pixel `px` at camera depth `depth` (paper Eq. 10's Pi^-1):
/// T_cam_obj^-1 unproject(px, depth). Nullopt for a non-positive or non-finite depth.
inline std::optional<Eigen::Vector3d> lift_to_object(const PinholeCamera<double>& camera, const SE3<double>& T_cam_obj,
                                                     const Eigen::Vector2d& px, double depth) {
  const auto p_cam = camera.unproject(px, depth);
  if (!p_cam) return std::nullopt;
  return T_cam_obj.inverse() * *p_cam;
}

/// The ground-truth partner cell in `grid_b` of every cell of `grid_a` (-1: invalid), given the
/// depth of each cell of grid_a (grid_a.size() values; NaN, zero or negative: no depth). Throws
/// std::invalid_argument on a bad grid or a depth vector of the wrong size.
inline std::vector<int> ground_truth_correspondences(const RoiGrid& grid_a, const RoiGrid& grid_b,
                                                     const PinholeCamera<double>& camera,
                                                     const SE3<double>& T_cam_obj_a, const SE3<double>& T_cam_obj_b,
                                                     std::span<const double> depth_a) {
  constexpr std::string_view where = "ground_truth_correspondences";
  grid_a.validate(where);
  grid_b.validate(where);
  camera.validate(where);
  badet::detail::require(depth_a.size() == static_cast<std::size_t>(grid_a.size()), where,
                         "depth_a must have grid_a.rows * grid_a.cols entries, got " + std::to_string(depth_a.size()));
  const SE3<double> T_b_a = T_cam_obj_b * T_cam_obj_a.inverse();
  std::vector<int> out(static_cast<std::size_t>(grid_a.size()), -1);
  for (int i = 0; i < grid_a.size(); ++i) {
    const double z = depth_a[static_cast<std::size_t>(i)];
    const auto p_a = camera.unproject(grid_a.cell_center(i), z);
    if (!p_a) continue;
    const auto px_b = camera.project(Eigen::Vector3d(T_b_a * *p_a));
    if (!px_b) continue;
    if (const auto c = grid_b.cell_of(*px_b)) out[static_cast<std::size_t>(i)] = *c;
  }
  return out;
}

/// The correspondence loss of one pair (paper Eq. 12): -sum over valid rows i of
/// log softmax(C[i, :])[target[i]], rows with target -1 ignored. Writes dL/dC into `grad` when it
/// is not null (resized to C's shape). Returns the loss; `num_valid` receives the number of
/// valid rows when not null. Throws std::invalid_argument on a target of the wrong size, a target
/// outside [-1, C.cols()) or non-finite logits in a valid row.
template <class Derived>
double correspondence_loss(const Eigen::MatrixBase<Derived>& C, std::span<const int> target,
                           Eigen::MatrixXd* grad = nullptr, int* num_valid = nullptr) {
  constexpr std::string_view where = "correspondence_loss";
  badet::detail::require(target.size() == static_cast<std::size_t>(C.rows()), where,
                         "target must have one entry per row of C");
  badet::detail::require(C.cols() > 0, where, "C must have at least one column");
  if (grad != nullptr) grad->setZero(C.rows(), C.cols());
  double loss = 0;
  int valid = 0;
  for (Eigen::Index i = 0; i < C.rows(); ++i) {
    const int t = target[static_cast<std::size_t>(i)];
    if (t < -1 || t >= C.cols()) badet::detail::require(false, where, "target[" + std::to_string(i) + "] must be in [-1, C.cols())");
    if (t < 0) continue;
    const Eigen::VectorXd row = C.row(i).transpose().template cast<double>();
    if (!row.allFinite()) badet::detail::require(false, where, "C row " + std::to_string(i) + " must be finite");
    const double mx = row.maxCoeff();
    const double lse = mx + std::log((row.array() - mx).exp().sum());
    loss += lse - row[t];
    ++valid;
    if (grad != nullptr) {
      grad->row(i) = (row.array() - lse).exp().matrix().transpose();
      (*grad)(i, t) -= 1;
    }
  }
  if (num_valid != nullptr) *num_valid = valid;
  return loss;
}

/// One frame pair of a tracklet for the batched loss: logits C (HW_a x HW_b, not owned) and the
/// ground-truth partner of each row.
struct CorrespondencePair {
  const Eigen::MatrixXd* logits = nullptr;
  std::vector<int> target;
};

/// The summed loss of several pairs and the gradient with respect to each pair's logits.
struct CorrespondenceLoss {
  double loss = 0;
  int num_valid = 0;
  std::vector<Eigen::MatrixXd> grad;  ///< one per pair, its logits' shape
};

/// Paper Eq. 12 summed over pairs (t, t') of a tracklet. Throws std::invalid_argument on a null
/// logits pointer or a bad pair (see correspondence_loss).
inline CorrespondenceLoss featuremetric_oba_loss(std::span<const CorrespondencePair> pairs, bool want_grad = true) {
  CorrespondenceLoss out;
  out.grad.resize(want_grad ? pairs.size() : 0);
  for (std::size_t k = 0; k < pairs.size(); ++k) {
    badet::detail::require(pairs[k].logits != nullptr, "featuremetric_oba_loss",
                           "pairs[" + std::to_string(k) + "].logits must not be null");
    int valid = 0;
    out.loss += correspondence_loss(*pairs[k].logits, pairs[k].target, want_grad ? &out.grad[k] : nullptr, &valid);
    out.num_valid += valid;
  }
  return out;
}

/// Bilinear interpolation of RoI features (grid.size() x C) at pixel `px` between the cell
/// centres (constant beyond the outermost centres; common/feature_grid.hpp's sample_features).
/// Writes f (C) and, when not null, J_f_px (C x 2). False when px is outside the box or not finite.
inline bool interpolate_features(const FeatureMatrix& features, const RoiGrid& grid, const Eigen::Vector2d& px,
                                 Eigen::VectorXd& f, Eigen::MatrixXd* J_f_px = nullptr) {
  if (!px.allFinite() || !grid.cell_of(px)) return false;
  const FeatureGridView view = grid_view(features, grid);
  f.resize(features.cols());
  if (J_f_px != nullptr) J_f_px->resize(features.cols(), 2);  // column-major: d/du, then d/dv
  return sample_features(view, px.x(), px.y(), f.data(), J_f_px != nullptr ? J_f_px->data() : nullptr);
}

/// The featuremetric residual (paper Eq. 9) r = f_ref - f_b[Pi(T_cam_obj_b, p_obj)] of an object
/// point, with J_r_T (C x 6, right perturbation of T_cam_obj_b) and J_r_p (C x 3, object point)
/// when not null. Nullopt when the point is behind the camera or projects outside the RoI.
/// Throws std::invalid_argument when f_ref's size differs from the feature channels.
inline std::optional<Eigen::VectorXd> featuremetric_residual(const Eigen::VectorXd& f_ref, const FeatureMatrix& features_b,
                                                             const RoiGrid& grid_b, const PinholeCamera<double>& camera,
                                                             const SE3<double>& T_cam_obj_b, const Eigen::Vector3d& p_obj,
                                                             Eigen::MatrixXd* J_r_T = nullptr,
                                                             Eigen::MatrixXd* J_r_p = nullptr) {
  badet::detail::require(f_ref.size() == features_b.cols(), "featuremetric_residual",
                         "f_ref must have as many entries as features_b has columns");
  badet::detail::require(features_b.rows() == grid_b.size(), "featuremetric_residual",
                         "features_b must have grid_b.rows * grid_b.cols rows");
  Eigen::Matrix<double, 2, 6> J_px_T;
  Eigen::Matrix<double, 2, 3> J_px_p;
  const bool want = J_r_T != nullptr || J_r_p != nullptr;
  const auto px = camera.project(T_cam_obj_b, p_obj, want ? &J_px_T : nullptr, want ? &J_px_p : nullptr);
  if (!px) return std::nullopt;
  Eigen::VectorXd f;
  Eigen::MatrixXd J_f_px;
  if (!interpolate_features(features_b, grid_b, *px, f, want ? &J_f_px : nullptr)) return std::nullopt;
  if (J_r_T != nullptr) *J_r_T = -J_f_px * J_px_T;
  if (J_r_p != nullptr) *J_r_p = -J_f_px * J_px_p;
  return Eigen::VectorXd(f_ref - f);
}

}  // namespace badet::features
