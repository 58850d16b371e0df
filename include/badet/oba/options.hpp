// Inputs, options and results of object-centric bundle adjustment (OBA, paper Eq. 7; see
// docs/oba.md for the formulation, the gauge and the measured choices).
#pragma once

#include <cmath>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <Eigen/Core>

#include "badet/common/error.hpp"
#include "badet/common/feature_grid.hpp"
#include "badet/geometry/box3d.hpp"
#include "badet/geometry/se3.hpp"
#include "badet/solver/loss.hpp"
#include "badet/solver/options.hpp"

namespace badet::oba {

/// One frame of a tracklet: the first-stage detection and what is known about it.
struct FrameInput {
  Box3D<double> detection;                           ///< camera frame of this frame
  std::optional<Eigen::Matrix<double, 7, 1>> sigma;  ///< std dev of (x, y, z, l, w, h, yaw); default prior otherwise
  std::optional<SE3<double>> T_world_cam;            ///< ego pose; all frames or none
  /// Time stamp (any unit, strictly increasing over the frames; all frames or none). The
  /// constant-velocity prior needs it when frames are missing from a tracklet; without time
  /// stamps the frames are taken as equally spaced.
  std::optional<double> time;
  /// The frame's dense RoI features (a view: the data must outlive the solve), for the
  /// featuremetric refinement (ObaOptions::featuremetric); every frame or none.
  std::optional<FeatureGridView> features;
};

/// One feature-track observation: keypoint `keypoint` seen at pixel `px` in frame `frame`
/// (an index into the frames). At most one observation per (frame, keypoint).
struct Observation {
  int frame{0};
  int keypoint{0};
  Eigen::Vector2d px{Eigen::Vector2d::Zero()};
  double weight{1};  ///< multiplies the squared reprojection residual
};

/// How the object pose of each frame is parameterised.
enum class PoseModel {
  yaw_only,  ///< (x, y, z, yaw), R = R_y(yaw): flat ground, as in the paper
  se3,       ///< full SE3 (right perturbation), with a weak prior on roll and pitch
};

/// The motion prior on the world-frame box (ObaOptions::motion; needs T_world_cam in every frame).
enum class MotionModel {
  constant_velocity,  ///< second differences of centre and yaw: any motion at constant velocity
  static_object,      ///< first differences: the object stands still in the world
};

/// Where the keypoints start.
enum class KeypointInit {
  origin,    ///< at the object origin, as in the paper
  ray_cast,  ///< where the ray of the first observation meets the initial box (closest point of
             ///< the ray to the box centre when it misses)
};

/// Where the keypoint prior (ObaOptions::keypoint_prior) is centred.
enum class KeypointPriorCentre {
  start,       ///< each keypoint's starting point: no pull on the box centre (docs/oba.md)
  box_centre,  ///< the object origin: pulls the centre towards the visible keypoints
};

/// Which unknowns an exact (direct) LM step eliminates first (docs/oba.md, "Eliminating the
/// poses first"). Both give the same step up to rounding.
enum class Elimination {
  automatic,  ///< the order with fewer multiply-adds per step, estimated from the problem's sizes
  keypoints,  ///< the keypoints (3 x 3 blocks): a dense Cholesky of the D T + 3 pose and size unknowns
  poses,      ///< the poses and size (a band Cholesky): a dense Cholesky of the 3 m keypoint unknowns
};

/// Why a tracklet was or was not refined.
enum class ObaStatus {
  refined,              ///< the solver ran and gave a usable result
  too_few_frames,       ///< fewer than min_frames frames: passed through
  too_few_keypoints,    ///< fewer than min_mean_keypoints_per_frame observations per frame: passed through
  solver_failed,        ///< the solver could not run or failed (see summary.message): passed through
};

inline const char* to_string(ObaStatus s) {
  switch (s) {
    case ObaStatus::refined: return "refined";
    case ObaStatus::too_few_frames: return "too_few_frames";
    case ObaStatus::too_few_keypoints: return "too_few_keypoints";
    case ObaStatus::solver_failed: return "solver_failed";
  }
  return "unknown";
}

/// OBA's defaults of the generic solver options: the paper's 200 iterations, the Schur step
/// (dense), schur_pcg's CG stopped by Nash and Sofer's test at 0.1 alone, as Ceres's
/// LEVENBERG_MARQUARDT strategy stops ITERATIVE_SCHUR, and Ceres's plain function test, so that
/// OBA and its Ceres version (ceres/oba.hpp) stop at the same iterations.
inline solver::Options oba_solver_defaults() {
  solver::Options o;
  o.max_iterations = 200;
  o.linear_solver = solver::LinearSolverType::schur_dense;
  o.linear_model_tolerance = 0.1;
  o.linear_residual_tolerance = 0;
  o.restart_on_vanished_column = false;
  o.min_gauss_newton_share = 0;
  return o;
}

/// The featuremetric refinement after the reprojection OBA (paper Eq. 8-9, used as PixSfM uses
/// its featuremetric bundle adjustment; docs/oba.md, "Featuremetric refinement"). Each point's
/// reprojection residual is replaced by w_f (f_i - F_t(project(T_cam_obj[t] P_i))), F_t frame t's
/// RoI features interpolated bilinearly between the cell centres (common/feature_grid.hpp), f_i
/// the reference of point i: the features of the cell of one of its observations, the one closest
/// to the mean over its observations' cells (a medoid, as PixSfM's reference descriptor). The
/// priors stay as they are.
///   w_f   = sqrt(sum_j 2 w_j^2 / sum_j |dF_t/dpx|_F^2) at the reprojection solution: the feature
///           term carries the pixel information the reprojection term had (w_j its whitening),
///           whatever the number of channels, and the priors keep their weight;
///   loss  = `loss` with scale loss_scale * the median whitened residual norm at that solution.
struct FeaturemetricOptions {
  bool enabled{false};
  solver::LossKind loss{solver::LossKind::cauchy};
  double loss_scale{1.0};

  bool is_valid(std::string* why) const {
    if (!(std::isfinite(loss_scale) && loss_scale > 0)) {
      if (why != nullptr) *why = "featuremetric.loss_scale must be positive";
      return false;
    }
    return true;
  }
};

/// Options of ObaSolver. Default prior standard deviations, used for a detection without sigma,
/// grow linearly with the detected depth z (metres, radians):
///   sigma_x = sigma_y = lateral_sigma_a + lateral_sigma_b z
///   sigma_z           = depth_sigma_a + depth_sigma_b z
///   sigma_l,w,h       = size_sigma_a + size_sigma_b z
///   sigma_yaw         = yaw_sigma_a + yaw_sigma_b z
/// The solver's own settings (iterations, tolerances, trust region, linear solver, callback) are
/// solver::Options in `solver`, with the defaults of oba_solver_defaults().
struct ObaOptions {
  PoseModel pose_model{PoseModel::yaw_only};
  KeypointInit keypoint_init{KeypointInit::ray_cast};  ///< a start on the box surface (docs/oba.md)
  double pixel_sigma{1.0};                             ///< reprojection std dev, pixels
  solver::Loss loss{};                                 ///< on the whitened reprojection residual
  double lateral_sigma_a{0.1}, lateral_sigma_b{0.01};
  double depth_sigma_a{0.2}, depth_sigma_b{0.05};
  double size_sigma_a{0.1}, size_sigma_b{0.005};
  double yaw_sigma_a{0.1}, yaw_sigma_b{0.002};
  double tilt_sigma{0.02};           ///< roll / pitch prior (se3 only), radians
  bool constant_velocity{true};      ///< used when every frame has T_world_cam
  /// Which motion the velocity and yaw-rate priors describe. `static_object` replaces the second
  /// differences by the first, c[t+1] - c[t] (velocity_sigma) and yaw[t+1] - yaw[t]
  /// (yaw_rate_sigma), for an object that stands still in the world (a parked car): its scale is
  /// then fixed by the ego motion, which reprojection with constant velocity leaves free
  /// (docs/oba.md, "Gauge"). The pipeline picks it per tracklet (PipelineOptions::static_test).
  MotionModel motion{MotionModel::constant_velocity};
  /// Std dev of the second difference c[t-1] - 2 c[t] + c[t+1] of the world centre at the
  /// tracklet's typical frame spacing, metres; unequal spacings use divided differences (solver.hpp).
  double velocity_sigma{0.05};
  /// A constant-yaw-rate prior (yaw_only): the second difference of the yaw (in the world frame
  /// when every frame has T_world_cam, else in the camera frame) at the tracklet's typical frame
  /// spacing, with std dev yaw_rate_sigma radians (0.01: a yaw acceleration of 1 rad/s^2 at
  /// 10 Hz). Headings of a rigid vehicle change smoothly; per-frame detections and sparse
  /// observations do not tie a frame's yaw to its neighbours otherwise.
  bool constant_yaw_rate{true};
  double yaw_rate_sigma{0.01};
  /// A weak Gaussian prior P_i ~ N(P_i0, sigma_P^2 I) on every keypoint, sigma_P =
  /// keypoint_prior_scale times the half diagonal of the starting box: without it a keypoint
  /// seen with little parallax can drift far along its ray. P_i0 is the keypoint's starting
  /// point by default (on the initial box with ray_cast); centred on the object origin (0), it
  /// pulls the origin towards the visible keypoints, which biases the box centre (docs/oba.md).
  bool keypoint_prior{true};
  double keypoint_prior_scale{1.0};
  KeypointPriorCentre keypoint_prior_centre{KeypointPriorCentre::start};
  bool keypoints_inside_box{false};  ///< hinge on |P_k| beyond the half extents
  double inside_box_sigma{0.05};     ///< metres
  double min_depth{0.1};             ///< points closer than this to the camera plane fail the evaluation
  int min_frames{10};
  double min_mean_keypoints_per_frame{5};
  bool compute_covariance{false};
  /// Iterations, tolerances, trust region, damping and the callback, as the generic solver has
  /// them. linear_solver is schur_dense (the reduced system formed and factorised by a dense
  /// Cholesky) or schur_pcg (never formed: conjugate gradients on its products, an implicit
  /// Schur complement as Ceres's ITERATIVE_SCHUR, preconditioned by its band of frames at most two
  /// apart); max_linear_iterations, linear_model_tolerance and linear_residual_tolerance are
  /// schur_pcg's. OBA has no geodesic acceleration, no restart, and one thread per solver (the
  /// pipeline runs tracklets in parallel); it always keeps a trial point's projections for the
  /// linearisation that follows, so jacobians_at_trial_points changes nothing.
  solver::Options solver{oba_solver_defaults()};
  /// schur_pcg still factorises reduced systems of fewer unknowns (D T + 3) than this densely:
  /// a small reduced system's Cholesky costs less than the CG steps that replace it (about 30
  /// frames for yaw_only; docs/benchmarks.md).
  int iterative_min_size{120};
  /// The order of elimination of the exact steps. With few keypoints seen over many frames the
  /// poses' band goes first; automatic then also takes that exact step instead of schur_pcg's
  /// where it is estimated to cost less (keypoints or poses: CG on every step of schur_pcg).
  Elimination elimination{Elimination::automatic};
  /// The featuremetric refinement after the reprojection solve (off by default); it needs every
  /// frame's FrameInput::features.
  FeaturemetricOptions featuremetric{};

  /// True when every option is in range; otherwise `why` says which is not.
  bool is_valid(std::string* why = nullptr) const {
    auto fail = [&](const char* msg) {
      if (why != nullptr) *why = msg;
      return false;
    };
    auto pos = [](double v) { return std::isfinite(v) && v > 0; };
    auto nonneg = [](double v) { return std::isfinite(v) && v >= 0; };
    if (std::string solver_why; !solver.is_valid(&solver_why)) {
      if (why != nullptr) *why = "solver." + solver_why;
      return false;
    }
    if (!pos(pixel_sigma)) return fail("pixel_sigma must be positive");
    if (!pos(lateral_sigma_a) || !nonneg(lateral_sigma_b)) return fail("need lateral_sigma_a > 0, lateral_sigma_b >= 0");
    if (!pos(depth_sigma_a) || !nonneg(depth_sigma_b)) return fail("need depth_sigma_a > 0, depth_sigma_b >= 0");
    if (!pos(size_sigma_a) || !nonneg(size_sigma_b)) return fail("need size_sigma_a > 0, size_sigma_b >= 0");
    if (!pos(yaw_sigma_a) || !nonneg(yaw_sigma_b)) return fail("need yaw_sigma_a > 0, yaw_sigma_b >= 0");
    if (!pos(tilt_sigma)) return fail("tilt_sigma must be positive");
    if (!pos(velocity_sigma)) return fail("velocity_sigma must be positive");
    if (!pos(yaw_rate_sigma)) return fail("yaw_rate_sigma must be positive");
    if (!pos(inside_box_sigma)) return fail("inside_box_sigma must be positive");
    if (!pos(keypoint_prior_scale)) return fail("keypoint_prior_scale must be positive");
    if (!nonneg(min_depth)) return fail("min_depth must be >= 0");
    if (min_frames < 1) return fail("min_frames must be >= 1");
    if (!nonneg(min_mean_keypoints_per_frame)) return fail("min_mean_keypoints_per_frame must be >= 0");
    if (solver.linear_solver != solver::LinearSolverType::schur_dense &&
        solver.linear_solver != solver::LinearSolverType::schur_pcg) {
      return fail("solver.linear_solver must be schur_dense or schur_pcg");
    }
    if (solver.geodesic_acceleration || solver.restart_on_vanished_column) {
      return fail("solver.geodesic_acceleration and solver.restart_on_vanished_column are not available in OBA");
    }
    if (solver.num_threads != 1) return fail("solver.num_threads must be 1 (run tracklets in parallel instead)");
    if (iterative_min_size < 0) return fail("iterative_min_size must be >= 0");
    if (!featuremetric.is_valid(why)) return false;
    return true;
  }

  /// Throws std::invalid_argument("<where>: options: ...") unless is_valid().
  void validate(std::string_view where) const {
    std::string why;
    detail::require(is_valid(&why), where, "options: " + why);
  }

  /// The default prior std dev of (x, y, z, l, w, h, yaw) for a detection at depth z.
  Eigen::Matrix<double, 7, 1> default_sigma(double z) const {
    const double lat = lateral_sigma_a + lateral_sigma_b * z;
    const double sz = size_sigma_a + size_sigma_b * z;
    Eigen::Matrix<double, 7, 1> s;
    s << lat, lat, depth_sigma_a + depth_sigma_b * z, sz, sz, sz, yaw_sigma_a + yaw_sigma_b * z;
    return s;
  }
};

/// What ObaSolver::solve returns. Boxes are per frame, in the order of the inputs.
struct ObaResult {
  ObaStatus status{ObaStatus::solver_failed};
  bool refined{false};
  std::vector<Box3D<double>> boxes;        ///< camera frame of each frame
  std::vector<Box3D<double>> boxes_world;  ///< when every frame has T_world_cam
  /// Marginal covariance of (x, y, z, yaw) per frame (yaw_only, compute_covariance).
  std::vector<Eigen::Matrix4d> pose_covariance;
  /// Marginal covariance of the SE3 tangent [rho; theta] per frame (se3, compute_covariance).
  std::vector<Eigen::Matrix<double, 6, 6>> pose_covariance_se3;
  std::vector<SE3<double>> T_cam_obj;         ///< refined object poses
  std::vector<Eigen::Vector3d> keypoints_obj;  ///< indexed by keypoint id; unobserved or single-view ids keep their start
  Eigen::Vector3d size{Eigen::Vector3d::Zero()};  ///< shared (l, w, h)
  solver::Summary summary;
  /// schur_pcg: LM steps whose band preconditioner was not positive definite, so preconditioned
  /// by the reduced system's diagonal blocks instead (block Jacobi).
  int preconditioner_fallbacks{0};
  /// The order of elimination of the exact steps (ObaOptions::elimination once resolved;
  /// keypoints when every step was schur_pcg's).
  Elimination elimination{Elimination::keypoints};
  /// Whether the featuremetric refinement ran and its result was kept (the boxes, poses, size,
  /// keypoints and covariance are then its own); its solver summary.
  bool featuremetric{false};
  solver::Summary featuremetric_summary;
};

}  // namespace badet::oba
