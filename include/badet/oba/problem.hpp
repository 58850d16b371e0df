// One tracklet's OBA problem after validation: whitened priors, observations grouped by keypoint,
// and the starting point. Shared by the native solver (oba/solver.hpp) and the Ceres version
// (ceres/oba.hpp), so that both minimise exactly the same function from the same start.
#pragma once

#include <algorithm>
#include <cmath>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "badet/common/error.hpp"
#include "badet/common/feature_grid.hpp"
#include "badet/geometry/box3d.hpp"
#include "badet/geometry/camera.hpp"
#include "badet/geometry/ray_box.hpp"
#include "badet/geometry/se3.hpp"
#include "badet/geometry/so3.hpp"
#include "badet/geometry/yaw_pose.hpp"
#include "badet/oba/options.hpp"

namespace badet::oba {

/// Whether a camera-frame point is finite and in front of the camera (z > min_depth): the test of
/// every residual through the projection and of the keypoints' starts. Three scalar tests:
/// Eigen's allFinite (x - x == x - x) is not inlined in the residuals' loops, where this runs once
/// per observation and evaluation.
inline bool in_front_of_camera(const Eigen::Vector3d& p_cam, double min_depth) {
  return p_cam.z() > min_depth && std::isfinite(p_cam.x()) && std::isfinite(p_cam.y()) && std::isfinite(p_cam.z());
}

/// The whitened first-stage prior of one frame: residuals w .* (value - detected). The paper's
/// Eq. 7 has no such term; it anchors OBA's gauge and scale to the detections
/// (../shared/docs/oba-design-notes.md). Its residuals are written here once, templated on the
/// scalar, for the solver, the Ceres backend and the pipeline's acceptance test.
struct FramePrior {
  Eigen::Vector3d center{Eigen::Vector3d::Zero()};
  Eigen::Vector3d w_center{Eigen::Vector3d::Ones()};
  double yaw{0};
  double w_yaw{1};
  Eigen::Vector3d size{Eigen::Vector3d::Ones()};  ///< (l, w, h)
  Eigen::Vector3d w_size{Eigen::Vector3d::Ones()};

  /// w_center .* (c - center) of a box centre c (camera frame).
  template <class T>
  Eigen::Matrix<T, 3, 1> center_residual(const Eigen::Matrix<T, 3, 1>& c) const {
    return whitened(w_center, c, center);
  }
  /// w_yaw times the heading difference (a wrapped angle) of `heading` from the detected yaw.
  template <class T>
  T yaw_residual(const T& heading) const {
    return T(w_yaw) * heading_difference(heading, T(yaw));
  }
  /// w_size .* (s - size) of a size s = (l, w, h).
  template <class T>
  Eigen::Matrix<T, 3, 1> size_residual(const Eigen::Matrix<T, 3, 1>& s) const {
    return whitened(w_size, s, size);
  }

 private:
  // w .* (v - detected), component by component so that Jets of any kind (badet's, Ceres's) mix
  // with the double weights.
  template <class T>
  static Eigen::Matrix<T, 3, 1> whitened(const Eigen::Vector3d& w, const Eigen::Matrix<T, 3, 1>& v,
                                         const Eigen::Vector3d& detected) {
    return Eigen::Matrix<T, 3, 1>(T(w[0]) * (v[0] - T(detected[0])), T(w[1]) * (v[1] - T(detected[1])),
                                  T(w[2]) * (v[2] - T(detected[2])));
  }
};

/// An observation of point `point` (an index into the problem's points, not the keypoint id).
struct PointObservation {
  int frame{0};
  int point{0};
  Eigen::Vector2d px{Eigen::Vector2d::Zero()};
  double w{1};  ///< sqrt(weight) / pixel_sigma
};

/// Keypoints seen in at least two frames are the problem's points; a keypoint seen once can sit
/// anywhere on its ray and carries no information about the poses, so it is left out.
struct ObaProblem {
  int num_frames{0};
  PinholeCamera<double> camera;
  std::vector<FramePrior> priors;
  std::vector<PointObservation> obs;  ///< grouped by point, each group sorted by frame
  std::vector<int> point_begin;       ///< observations of point i: [point_begin[i], point_begin[i + 1])
  std::vector<int> point_id;          ///< the keypoint id of each point
  int num_keypoint_ids{0};            ///< max keypoint id + 1
  std::vector<SE3<double>> T_world_cam;  ///< empty without ego poses
  bool velocity_prior{false};
  double w_velocity{1};
  /// Per motion residual j, the frame triple (f, f + 1, f + 2), f = velocity_first[j], and its
  /// coefficients: the whitened second divided difference, (1, -2, 1) for equal spacing, for
  /// constant velocity (f = 0 .. T - 3); a first difference, (-1, 1, 0) and for the last pair
  /// (0, -1, 1), for a static object (T - 1 residuals). See velocity_coefficients.
  std::vector<Eigen::Vector3d> velocity_coeffs;
  std::vector<int> velocity_first;
  /// Constant yaw rate (yaw_only): w_yaw_rate times the second divided difference (the
  /// velocity_coeffs) of yaw_t + world_yaw[t], world_yaw[t] the yaw of T_world_cam[t]
  /// (YawPose::from_se3; 0 without ego poses).
  bool yaw_rate_prior{false};
  double w_yaw_rate{1};
  std::vector<double> world_yaw;
  bool inside_box{false};
  double w_inside{1};
  double w_point{0};  ///< keypoint prior weight 1 / sigma_P (0: none)
  /// The keypoint prior's centre per point: points0, or zero (KeypointPriorCentre::box_centre).
  std::vector<Eigen::Vector3d> point_prior;
  double w_tilt{1};
  double min_depth{0};
  solver::Loss loss{};
  PoseModel pose_model{PoseModel::yaw_only};
  /// Starting point.
  std::vector<SE3<double>> T_cam_obj0;
  Eigen::Vector3d size0{Eigen::Vector3d::Ones()};
  std::vector<Eigen::Vector3d> points0;     ///< per point
  std::vector<Eigen::Vector3d> keypoints0;  ///< per keypoint id (zero for ids never observed)
  std::vector<int> order;                   ///< scratch
  /// The featuremetric refinement (ObaOptions::featuremetric): each frame's RoI features (empty
  /// when the frames have none), each point's reference feature f_i (`channels` values per point:
  /// the features of one of its observations' cells, see compute_references), the whitening w_f
  /// and the loss.
  /// `featuremetric` switches the observations' residuals from reprojection to featuremetric
  /// (set by the solver once w_f and the loss are calibrated).
  std::vector<FeatureGridView> feature_grids;
  int channels{0};
  std::vector<float> references;
  bool featuremetric{false};
  double w_feature{1};
  solver::Loss feature_loss{};

  int num_points() const { return static_cast<int>(point_id.size()); }

  /// The constant-velocity residual of frames (a, b, c) at times with gaps h1 = t_b - t_a and
  /// h2 = t_c - t_b is h0^2 times the second divided difference,
  ///   2 h0^2 / (h1 + h2) ((c_c - c_b) / h2 - (c_b - c_a) / h1),
  /// with h0 the median gap (the frame period). Equal gaps give c_a - 2 c_b + c_c; a tracklet with
  /// missed frames keeps a prior that is right for motion at constant velocity.
  /// A static object's residual is the first difference whatever the gap: it does not move.
  void velocity_coefficients(std::span<const FrameInput> frames, bool timed, MotionModel motion) {
    const std::size_t n = frames.size();
    velocity_coeffs.assign(n > 2 ? n - 2 : 0, Eigen::Vector3d(1, -2, 1));
    velocity_first.resize(velocity_coeffs.size());
    for (std::size_t j = 0; j < velocity_first.size(); ++j) velocity_first[j] = static_cast<int>(j);
    if (n < 3) return;
    if (motion == MotionModel::static_object) {
      velocity_coeffs.assign(n - 2, Eigen::Vector3d(-1, 1, 0));
      velocity_coeffs.emplace_back(0, -1, 1);
      velocity_first.push_back(static_cast<int>(n) - 3);
      return;
    }
    if (!timed) return;
    std::vector<double> gaps;
    for (std::size_t t = 1; t < frames.size(); ++t) gaps.push_back(*frames[t].time - *frames[t - 1].time);
    std::vector<double> sorted = gaps;
    std::nth_element(sorted.begin(), sorted.begin() + static_cast<std::ptrdiff_t>(sorted.size() / 2), sorted.end());
    const double h0 = sorted[sorted.size() / 2];
    for (std::size_t t = 1; t + 1 < frames.size(); ++t) {
      const double h1 = gaps[t - 1], h2 = gaps[t];
      const double a = 2 * h0 * h0 / (h1 * (h1 + h2)), c = 2 * h0 * h0 / (h2 * (h1 + h2));
      velocity_coeffs[t - 1] = Eigen::Vector3d(a, -(a + c), c);
    }
  }
  int num_observations() const { return static_cast<int>(obs.size()); }

  /// Validates the inputs and fills the problem, reusing this object's storage. Throws
  /// std::invalid_argument naming the bad argument.
  void assign(std::span<const FrameInput> frames, std::span<const Observation> observations,
              const PinholeCamera<double>& cam, const ObaOptions& options, std::string_view where = "ObaSolver::solve") {
    options.validate(where);
    cam.validate(where);
    detail::require(!frames.empty(), where, "frames must not be empty");
    camera = cam;
    featuremetric = false;
    feature_grids.clear();
    detail::require(!options.featuremetric.enabled || frames[0].features.has_value(), where,
                    "options.featuremetric needs the RoI features of every frame (frames[0].features is not set)");
    pose_model = options.pose_model;
    min_depth = options.min_depth;
    loss = options.loss;
    num_frames = static_cast<int>(frames.size());
    const bool first_has_pose = frames[0].T_world_cam.has_value();
    const bool first_has_time = frames[0].time.has_value();
    priors.clear();
    T_world_cam.clear();
    T_cam_obj0.clear();
    Eigen::Vector3d size_sum = Eigen::Vector3d::Zero();
    Eigen::Vector3d size_w = Eigen::Vector3d::Zero();
    for (std::size_t t = 0; t < frames.size(); ++t) {
      const auto& f = frames[t];
      const Eigen::Matrix<double, 7, 1> sigma = f.sigma ? *f.sigma : options.default_sigma(f.detection.center.z());
      // Each check once; its message (with the frame's name) is built only when it fails.
      const auto name = [t] { return "frames[" + std::to_string(t) + "]"; };
      const auto fail = [&](const std::string& what) { detail::require(false, where, what); };
      if (!f.detection.is_valid()) f.detection.validate(where, name() + ".detection.");
      if (!(f.detection.center.z() > options.min_depth)) {
        fail(name() + ".detection.center.z must be > min_depth (in front of the camera)");
      }
      for (int k = 0; k < 7; ++k) {
        if (!(std::isfinite(sigma[k]) && sigma[k] > 0)) {
          detail::require_positive(sigma[k], where, name() + ".sigma[" + std::to_string(k) + "]");
        }
      }
      if (f.T_world_cam.has_value() != first_has_pose) {
        fail("T_world_cam must be given for every frame or for none (" + name() + ")");
      }
      if (f.T_world_cam) {
        if (!(f.T_world_cam->translation().allFinite() && f.T_world_cam->rotation_matrix().allFinite())) {
          fail(name() + ".T_world_cam must be finite");
        }
        T_world_cam.push_back(*f.T_world_cam);
      }
      if (f.time.has_value() != first_has_time) fail("time must be given for every frame or for none (" + name() + ")");
      if (f.time) {
        if (!std::isfinite(*f.time)) detail::require_finite(*f.time, where, name() + ".time");
        if (t > 0 && !(*f.time > *frames[t - 1].time)) fail("frame times must increase strictly (" + name() + ")");
      }
      if (f.features.has_value() != frames[0].features.has_value()) {
        fail("features must be given for every frame or for none (" + name() + ")");
      }
      if (f.features) validate_features(*f.features, where, name(), frames[0].features->channels);
      FramePrior p;
      p.center = f.detection.center;
      p.w_center = sigma.head<3>().cwiseInverse();
      p.yaw = f.detection.yaw;
      p.w_yaw = 1.0 / sigma[6];
      p.size << f.detection.l, f.detection.w, f.detection.h;
      p.w_size = sigma.segment<3>(3).cwiseInverse();
      size_sum += p.w_size.cwiseAbs2().cwiseProduct(p.size);
      size_w += p.w_size.cwiseAbs2();
      priors.push_back(p);
      if (f.features) feature_grids.push_back(*f.features);
      T_cam_obj0.emplace_back(SO3<double>::rot_y(p.yaw), p.center);
    }
    // The shared size starts at the prior-weighted mean of the detected sizes.
    size0 = size_sum.cwiseQuotient(size_w);
    velocity_prior = options.constant_velocity && first_has_pose && num_frames >= 3;
    w_velocity = 1.0 / options.velocity_sigma;
    velocity_coefficients(frames, first_has_time, options.motion);
    yaw_rate_prior = options.constant_yaw_rate && options.pose_model == PoseModel::yaw_only && num_frames >= 3;
    w_yaw_rate = 1.0 / options.yaw_rate_sigma;
    world_yaw.assign(static_cast<std::size_t>(num_frames), 0.0);
    for (std::size_t t = 0; t < T_world_cam.size(); ++t) world_yaw[t] = YawPose<double>::from_se3(T_world_cam[t]).yaw;
    inside_box = options.keypoints_inside_box;
    w_inside = 1.0 / options.inside_box_sigma;
    w_point = options.keypoint_prior ? 1.0 / (options.keypoint_prior_scale * 0.5 * size0.norm()) : 0.0;
    w_tilt = 1.0 / options.tilt_sigma;

    // Observations: validated, then grouped by keypoint id and frame.
    int max_id = -1;
    for (std::size_t j = 0; j < observations.size(); ++j) {
      const auto& o = observations[j];
      const bool ok = o.frame >= 0 && o.frame < num_frames && o.keypoint >= 0 && o.keypoint < kMaxKeypointId &&
                      std::isfinite(o.px.x()) && std::isfinite(o.px.y()) && std::isfinite(o.weight) && o.weight > 0;
      if (!ok) {  // build the message only on failure: this loop runs once per observation
        const std::string name = "observations[" + std::to_string(j) + "]";
        detail::require(o.frame >= 0 && o.frame < num_frames, where,
                        name + ".frame must be in [0, " + std::to_string(num_frames) + "), got " + std::to_string(o.frame));
        detail::require(o.keypoint >= 0 && o.keypoint < kMaxKeypointId, where,
                        name + ".keypoint must be in [0, 2^24), got " + std::to_string(o.keypoint));
        detail::require_finite(o.px.x(), where, name + ".px.x");
        detail::require_finite(o.px.y(), where, name + ".px.y");
        detail::require_positive(o.weight, where, name + ".weight");
      }
      max_id = std::max(max_id, o.keypoint);
    }
    num_keypoint_ids = max_id + 1;
    order.resize(observations.size());
    for (std::size_t j = 0; j < order.size(); ++j) order[j] = static_cast<int>(j);
    std::sort(order.begin(), order.end(), [&](int a, int b) {
      const auto& oa = observations[static_cast<std::size_t>(a)];
      const auto& ob = observations[static_cast<std::size_t>(b)];
      return oa.keypoint != ob.keypoint ? oa.keypoint < ob.keypoint : oa.frame < ob.frame;
    });
    obs.clear();
    point_begin.clear();
    point_id.clear();
    points0.clear();
    point_prior.clear();
    keypoints0.assign(static_cast<std::size_t>(num_keypoint_ids), Eigen::Vector3d::Zero());
    std::size_t j = 0;
    while (j < order.size()) {
      std::size_t e = j;
      const int id = observations[static_cast<std::size_t>(order[j])].keypoint;
      while (e < order.size() && observations[static_cast<std::size_t>(order[e])].keypoint == id) {
        if (e > j) {
          detail::require(observations[static_cast<std::size_t>(order[e])].frame !=
                              observations[static_cast<std::size_t>(order[e - 1])].frame,
                          where, "observations: keypoint " + std::to_string(id) + " is observed twice in frame " +
                                     std::to_string(observations[static_cast<std::size_t>(order[e])].frame));
        }
        ++e;
      }
      const auto& first = observations[static_cast<std::size_t>(order[j])];
      const Eigen::Vector3d P = initial_point(first, options.keypoint_init, where, static_cast<std::size_t>(order[j]));
      keypoints0[static_cast<std::size_t>(id)] = P;
      if (e - j >= 2) {
        const int point = static_cast<int>(point_id.size());
        point_id.push_back(id);
        point_begin.push_back(static_cast<int>(obs.size()));
        points0.push_back(P);
        point_prior.push_back(options.keypoint_prior_centre == KeypointPriorCentre::start ? P : Eigen::Vector3d::Zero());
        for (std::size_t k = j; k < e; ++k) {
          const auto& o = observations[static_cast<std::size_t>(order[k])];
          const Eigen::Vector3d p_cam = T_cam_obj0[static_cast<std::size_t>(o.frame)] * P;
          if (!in_front_of_camera(p_cam, min_depth)) {
            detail::require(false, where,
                            "observations[" + std::to_string(order[k]) + "]: its keypoint starts behind the camera in frame " +
                                std::to_string(o.frame) + " and cannot be initialised");
          }
          obs.push_back({o.frame, point, o.px, std::sqrt(o.weight) / options.pixel_sigma});
        }
      }
      j = e;
    }
    point_begin.push_back(static_cast<int>(obs.size()));
    compute_references();
  }

  static constexpr int kMaxKeypointId = 1 << 24;

 private:
  static void validate_features(const FeatureGridView& g, std::string_view where, const std::string& name, int channels) {
    detail::require(g.is_valid(), where,
                    name + ".features: need rows, cols, channels >= 1, rows * cols * channels values and a box with "
                           "positive, finite cells");
    detail::require(g.channels == channels, where,
                    name + ".features: every frame's features must have the same channels (" + std::to_string(channels) +
                        " in frames[0], " + std::to_string(g.channels) + " here)");
    // x * 0 is 0 for a finite x and NaN for an infinity or a NaN: one vectorised sum tests them all.
    const Eigen::Map<const Eigen::ArrayXf> values(g.data.data(), static_cast<Eigen::Index>(g.data.size()));
    detail::require((values * 0.0f).sum() == 0.0f, where, name + ".features must be finite (a NaN or infinite feature)");
  }

  // f_i = the features of the cell of one of the point's observations, the cell whose features
  // are closest to the mean over its observations' cells (a medoid, as PixSfM's reference
  // descriptor): a feature computed for one surface point, not a blend of the several points
  // the cells of different frames stand for, so that the other frames' observations can align
  // to it below the cell size. Non-finite pixels were refused by assign().
  void compute_references() {
    channels = feature_grids.empty() ? 0 : feature_grids[0].channels;
    const auto C = static_cast<std::size_t>(channels);
    references.assign(C * static_cast<std::size_t>(num_points()), 0.0f);
    if (C == 0) return;
    // In float, as the features are: the medoid is an argmin, and float keeps it vectorised.
    Eigen::ArrayXf mean(channels);
    const auto cell_of = [&](const PointObservation& o) {
      return Eigen::Map<const Eigen::ArrayXf>(
          feature_grids[static_cast<std::size_t>(o.frame)].cell_at(o.px.x(), o.px.y()), channels);
    };
    for (int i = 0; i < num_points(); ++i) {
      const int b = point_begin[static_cast<std::size_t>(i)], e = point_begin[static_cast<std::size_t>(i) + 1];
      mean.setZero();
      for (int j = b; j < e; ++j) mean += cell_of(obs[static_cast<std::size_t>(j)]);
      mean /= static_cast<float>(e - b);
      int best = b;
      float best_d2 = 0;
      for (int j = b; j < e; ++j) {
        const float d2 = (cell_of(obs[static_cast<std::size_t>(j)]) - mean).matrix().squaredNorm();
        if (j == b || d2 < best_d2) best = j, best_d2 = d2;
      }
      Eigen::Map<Eigen::ArrayXf>(references.data() + C * static_cast<std::size_t>(i), channels) =
          cell_of(obs[static_cast<std::size_t>(best)]);
    }
  }

  // The starting position of a keypoint from its first observation (paper: the origin).
  Eigen::Vector3d initial_point(const Observation& o, KeypointInit init, std::string_view where, std::size_t index) const {
    if (init == KeypointInit::origin) return Eigen::Vector3d::Zero();
    const auto& T = T_cam_obj0[static_cast<std::size_t>(o.frame)];
    const Eigen::Matrix3d Rt = T.rotation_matrix().transpose();
    const Eigen::Vector3d dir_cam = camera.ray(o.px);
    const Eigen::Vector3d origin = -(Rt * T.translation());
    const Eigen::Vector3d dir = Rt * dir_cam;
    const Eigen::Vector3d half = 0.5 * Eigen::Vector3d(size0[0], size0[2], size0[1]);  // object x, y, z
    const std::optional<RaySpan> span = ray_box_span(origin, dir, half);
    if (span && span->t_near <= 0 && span->t_far >= 0) {
      detail::require(false, where,
                      "observations[" + std::to_string(index) + "]: the camera is inside the initial box of frame " +
                          std::to_string(o.frame) + "; the keypoint cannot be initialised");
    }
    if (span && span->t_near > 0) return origin + span->t_near * dir;
    // The ray misses the box: the point of the ray closest to the box centre.
    const double s = -origin.dot(dir) / dir.squaredNorm();
    if (!(s > 0)) {
      detail::require(false, where,
                      "observations[" + std::to_string(index) + "]: the box is behind the ray; the keypoint cannot be initialised");
    }
    return origin + s * dir;
  }
};

}  // namespace badet::oba
