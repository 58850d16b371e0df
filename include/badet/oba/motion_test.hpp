// Does a tracklet's object stand still? A likelihood-ratio test on its detected world-frame
// centres, before OBA, that picks the motion prior (MotionModel) OBA solves the tracklet with.
//
// With c_t the detected centre of frame t in the world frame and W_t the inverse of its
// covariance R_wc,t diag(sigma_x^2, sigma_y^2, sigma_z^2) R_wc,t^T (the detection's sigma, else
// ObaOptions::default_sigma), the weighted least-squares fits of a constant position m and of a
// constant velocity m + v (tau_t - tau_mean) leave
//   chi2_static = sum_t (c_t - m)^T W_t (c_t - m),   chi2_moving = sum_t r_t^T W_t r_t,
// and for a static object with independent Gaussian errors chi2_static - chi2_moving is
// chi-square with 3 degrees of freedom (the velocity the static model lacks). A per-object bias
// shared by the frames moves m alone and leaves the statistic unchanged.
#pragma once

#include <cmath>
#include <optional>
#include <span>

#include <Eigen/Cholesky>
#include <Eigen/Core>

#include "badet/oba/options.hpp"

namespace badet::oba {

/// The chi2(3) 99 % quantile: a tracklet whose statistic is at most this is taken as static.
inline constexpr double kStaticObjectChi2 = 11.345;

/// chi2_static - chi2_moving of the frames' detections (above), or nullopt when the frames have no
/// ego poses or fewer than 3 frames, or their normal equations are singular. Frames without time
/// stamps are taken as equally spaced.
inline std::optional<double> static_object_statistic(std::span<const FrameInput> frames, const ObaOptions& options) {
  const std::size_t n = frames.size();
  if (n < 3) return std::nullopt;
  // One pass for the 6 x 6 normal equations of (m, v) and the 3 x 3 ones of m; the residuals'
  // chi2 are then c^T W c summed minus the fitted part, so nothing is stored.
  Eigen::Matrix<double, 6, 6> N = Eigen::Matrix<double, 6, 6>::Zero();
  Eigen::Matrix<double, 6, 1> g = Eigen::Matrix<double, 6, 1>::Zero();
  double cwc = 0, tau_mean = 0;
  for (std::size_t t = 0; t < n; ++t) {
    if (!frames[t].T_world_cam) return std::nullopt;
    tau_mean += frames[t].time ? *frames[t].time : static_cast<double>(t);
  }
  tau_mean /= static_cast<double>(n);
  // Centres relative to the first one: world coordinates of hundreds of metres would cost the
  // differences of sums below their digits.
  const Eigen::Vector3d origin = *frames[0].T_world_cam * frames[0].detection.center;
  for (std::size_t t = 0; t < n; ++t) {
    const auto& f = frames[t];
    const Eigen::Matrix<double, 7, 1> sigma = f.sigma ? *f.sigma : options.default_sigma(f.detection.center.z());
    const Eigen::Matrix3d R = f.T_world_cam->rotation_matrix();
    const Eigen::Matrix3d W = R * sigma.head<3>().cwiseAbs2().cwiseInverse().asDiagonal() * R.transpose();
    const Eigen::Vector3d c = *f.T_world_cam * f.detection.center - origin;
    const double tau = (f.time ? *f.time : static_cast<double>(t)) - tau_mean;
    N.topLeftCorner<3, 3>() += W;
    N.topRightCorner<3, 3>() += tau * W;
    N.bottomRightCorner<3, 3>() += tau * tau * W;
    g.head<3>() += W * c;
    g.tail<3>() += tau * (W * c);
    cwc += c.dot(W * c);
  }
  N.bottomLeftCorner<3, 3>() = N.topRightCorner<3, 3>().transpose();
  // For a least-squares fit x = N^-1 g the residual sum is cwc - g^T x.
  const Eigen::LDLT<Eigen::Matrix3d> static_fit(N.topLeftCorner<3, 3>());
  const Eigen::LDLT<Eigen::Matrix<double, 6, 6>> moving_fit(N);
  if (static_fit.info() != Eigen::Success || moving_fit.info() != Eigen::Success || !static_fit.isPositive() ||
      !moving_fit.isPositive()) {
    return std::nullopt;
  }
  const double chi2_static = cwc - g.head<3>().dot(static_fit.solve(g.head<3>()));
  const double chi2_moving = cwc - g.dot(moving_fit.solve(g));
  const double d = chi2_static - chi2_moving;
  if (!std::isfinite(d)) return std::nullopt;
  return d > 0 ? d : 0.0;
}

}  // namespace badet::oba
