// SimulatedMonocularDetector: the stand-in for a trained monocular 3D detector (MonoFlex, the
// first stage BA-Det refines), named as what it is: ground truth perturbed by a documented
// monocular error model. It is deterministic in (detector seed, sequence seed, object id, frame).
//
// Error model, for a ground-truth box at 3D distance r from the camera (all sigmas are 1 sd):
//   depth along the viewing ray   sigma_r = depth_sigma0 + depth_sigma_rel r + depth_sigma_quad r^2,
//                                 times depth_outlier_scale for a share depth_outlier_probability of
//                                 the objects (drawn once per object: heavy-tailed, as a network's
//                                 depth errors are: most objects close, some far off)
//   lateral (horizontal, across)  sigma_x = lateral_sigma_px r / fx
//   vertical                      sigma_y = vertical_sigma_px r / fx
//   length, width, height         log-normal, sd size_sigma_rel (l) and shape_sigma_rel (w, h)
//   yaw                           sigma_yaw = yaw_sigma0 + yaw_sigma_rel r, plus a flip by pi with
//                                 probability flip_probability0 + flip_probability_rel r per frame
// Every error e = sigma (sqrt(persistent_share) p(t) + sqrt(1 - persistent_share) n) splits into
// a per-object persistent part p(t) (unit variance: sqrt(1 - drift^2) z0 + drift sqrt(2) sin(2 pi t
// / T + phi), z0 ~ N(0, 1), period T ~ U(bias_period_min, bias_period_max) s, all drawn once per
// object) and per-frame jitter n ~ N(0, 1). The split matters for a video method: averaging over
// frames removes the jitter but not the bias, which a network makes from how an object looks
// (its appearance changes slowly), so a multi-frame optimiser must correct it with geometry.
// Sizes are mostly persistent (size_persistent_share), like a network's appearance-based sizes.
//
// Misses: P(detect) = detect_probability exp(-(r / miss_range)^2) clamp((visibility -
// min_visibility) / (full_visibility - min_visibility), 0, 1), and 0 when truncation >
// max_truncation or the 2D box is lower than min_box_height_px. False positives: Poisson with
// mean false_positives_per_frame, car-sized boxes on the ground at a uniform pixel column and
// depth U(5, 70) m that overlap no ground truth in the bird's-eye view.
// Score: sigmoid(score_bias + score_iou_gain IoU3D(det, gt) + score_visibility_gain (visibility
// - 1) + score_noise n) (false positives: sigmoid(false_positive_logit + score_noise n)), so the
// score ranks detections by their true error as an IoU-aware head does, imperfectly.
// Reported sigma: the model's total sd per parameter (centre sds from the ray decomposition),
// times one log-normal factor exp(sigma_miscalibration n) per detection, as a network's
// predicted uncertainty is only approximately the true error scale.
// 2D box: the ground truth's box2d (amodal, clipped to the image) with N(0, box2d_sigma_px) noise
// on each side; 2D detection is far more accurate than 3D for monocular networks.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <numbers>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "badet/geometry/iou.hpp"
#include "badet/geometry/detection.hpp"
#include "badet/sim/render.hpp"

namespace badet::sim {

/// Parameters of the monocular error model (see the header comment). Defaults are calibrated so
/// that the first-stage AP by distance band is of the order of MonoFlex on Waymo (docs/sim.md).
struct DetectorOptions {
  double depth_sigma0 = 0.05;      ///< m
  double depth_sigma_rel = 0.016;  ///< per m of distance
  double depth_sigma_quad = 2e-4;  ///< per m^2
  double depth_outlier_probability = 0.3;
  double depth_outlier_scale = 3.0;
  double lateral_sigma_px = 1.5;   ///< pixels at the object's distance
  double vertical_sigma_px = 1.5;  ///< pixels
  double size_sigma_rel = 0.06;    ///< log sd of the length
  double shape_sigma_rel = 0.04;   ///< log sd of width and height
  double yaw_sigma0 = 0.06;        ///< rad
  double yaw_sigma_rel = 0.001;    ///< rad per m
  double flip_probability0 = 0.02;
  double flip_probability_rel = 0.0005;  ///< per m
  double persistent_share = 0.6;         ///< share of the variance that is per-object bias
  double size_persistent_share = 0.85;   ///< the same for l, w, h
  double drift = 0.5;                    ///< share of the bias amplitude that oscillates
  double bias_period_min = 4, bias_period_max = 12;  ///< s
  double detect_probability = 0.97;
  double miss_range = 70;  ///< m
  double min_visibility = 0.05, full_visibility = 0.3;
  double max_truncation = 0.8;
  double min_box_height_px = 8;
  double false_positives_per_frame = 0.3;
  double score_bias = -2.0, score_iou_gain = 5.0, score_visibility_gain = 1.0, score_noise = 0.6;
  double false_positive_logit = -1.5;
  double sigma_miscalibration = 0.2;
  double box2d_sigma_px = 1.5;

  bool is_valid(std::string* why = nullptr) const {
    const auto fail = [why](const char* msg) {
      if (why != nullptr) *why = msg;
      return false;
    };
    const auto nonneg = [](double x) { return std::isfinite(x) && x >= 0; };
    const auto unit = [](double x) { return std::isfinite(x) && x >= 0 && x <= 1; };
    if (!nonneg(depth_sigma0) || !nonneg(depth_sigma_rel) || !nonneg(depth_sigma_quad) || !nonneg(lateral_sigma_px) ||
        !nonneg(vertical_sigma_px) || !nonneg(size_sigma_rel) || !nonneg(shape_sigma_rel) || !nonneg(yaw_sigma0) ||
        !nonneg(yaw_sigma_rel) || !nonneg(box2d_sigma_px) || !nonneg(sigma_miscalibration) || !nonneg(score_noise)) {
      return fail("error sigmas must be finite and >= 0");
    }
    if (!unit(depth_outlier_probability) || !(depth_outlier_scale >= 1) || !std::isfinite(depth_outlier_scale)) {
      return fail("depth_outlier_probability must be in [0, 1] and depth_outlier_scale >= 1");
    }
    if (!unit(flip_probability0) || !nonneg(flip_probability_rel)) return fail("flip probabilities must be in [0, 1]");
    if (!unit(persistent_share) || !unit(size_persistent_share) || !unit(drift)) return fail("shares and drift must be in [0, 1]");
    if (!(bias_period_min > 0) || !(bias_period_max >= bias_period_min) || !std::isfinite(bias_period_max)) return fail("bias periods must satisfy 0 < min <= max");
    if (!unit(detect_probability) || !(miss_range > 0) || !std::isfinite(miss_range)) return fail("detect_probability in [0, 1], miss_range > 0");
    if (!unit(min_visibility) || !unit(full_visibility) || !(full_visibility > min_visibility)) return fail("need 0 <= min_visibility < full_visibility <= 1");
    if (!unit(max_truncation) || !nonneg(min_box_height_px)) return fail("max_truncation in [0, 1], min_box_height_px >= 0");
    if (!nonneg(false_positives_per_frame) || false_positives_per_frame > 100) return fail("false_positives_per_frame must be in [0, 100]");
    if (!std::isfinite(score_bias) || !std::isfinite(score_iou_gain) || !std::isfinite(score_visibility_gain) ||
        !std::isfinite(false_positive_logit)) {
      return fail("score parameters must be finite");
    }
    return true;
  }

  void validate(std::string_view where) const {
    std::string why;
    const bool ok = is_valid(&why);
    badet::detail::require(ok, where, "options: " + why);
  }
};

/// One simulated detection and the ground-truth object it came from (-1: a false positive).
struct SimDetection {
  Detection det;
  int gt_id{-1};
};

/// Ground truth perturbed by the monocular error model of the header comment.
class SimulatedMonocularDetector {
 public:
  explicit SimulatedMonocularDetector(const DetectorOptions& options = {}, std::uint64_t seed = 0)
      : options_(options), seed_(seed) {
    options_.validate("SimulatedMonocularDetector");
  }

  const DetectorOptions& options() const { return options_; }

  /// Detections of one frame of the sequence `sequence_seed` seen by `camera` with images of
  /// width x height pixels.
  std::vector<SimDetection> detect(const Frame& frame, const PinholeCamera<double>& camera, int width, int height,
                                   std::uint64_t sequence_seed, double camera_height = 1.65) const {
    const auto& o = options_;
    std::vector<SimDetection> out;
    const double fx = camera.fx;
    for (const auto& g : frame.objects) {
      const auto id = static_cast<std::uint64_t>(g.id);
      Rng jit(derive_seed({seed_, sequence_seed, id, static_cast<std::uint64_t>(frame.index), 11}));
      const Eigen::Vector3d c = g.box_cam.center;
      const double r = c.norm();
      double p = o.detect_probability * std::exp(-(r / o.miss_range) * (r / o.miss_range));
      p *= std::clamp((g.visibility - o.min_visibility) / (o.full_visibility - o.min_visibility), 0.0, 1.0);
      if (g.truncation > o.max_truncation || g.box2d.height() < o.min_box_height_px || c.z() <= 0) p = 0;
      if (!jit.bernoulli(p)) continue;

      // Persistent parts: one stream per object, independent of the frame.
      Rng per(derive_seed({seed_, sequence_seed, id, 12}));
      const auto bias = [&](double share) {
        const double z0 = per.normal();
        const double period = per.uniform(o.bias_period_min, o.bias_period_max);
        const double phase = per.uniform(0, 2 * std::numbers::pi);
        const double pt = std::sqrt(1 - o.drift * o.drift) * z0 +
                          o.drift * std::sqrt(2.0) * std::sin(2 * std::numbers::pi * frame.time / period + phase);
        return std::sqrt(share) * pt + std::sqrt(1 - share) * jit.normal();
      };
      const bool outlier = per.bernoulli(o.depth_outlier_probability);
      const double s_r = (o.depth_sigma0 + o.depth_sigma_rel * r + o.depth_sigma_quad * r * r) *
                         (outlier ? o.depth_outlier_scale : 1.0);
      const double s_x = o.lateral_sigma_px * r / fx;
      const double s_y = o.vertical_sigma_px * r / fx;
      const double s_yaw = o.yaw_sigma0 + o.yaw_sigma_rel * r;
      const double e_r = s_r * bias(o.persistent_share);
      const double e_x = s_x * bias(o.persistent_share);
      const double e_y = s_y * bias(o.persistent_share);
      const double e_l = o.size_sigma_rel * bias(o.size_persistent_share);
      const double e_w = o.shape_sigma_rel * bias(o.size_persistent_share);
      const double e_h = o.shape_sigma_rel * bias(o.size_persistent_share);
      const double e_yaw = s_yaw * bias(o.persistent_share);
      const bool flip = jit.bernoulli(std::min(1.0, o.flip_probability0 + o.flip_probability_rel * r));

      const Eigen::Vector3d ray = c / r;
      const Eigen::Vector3d across = Eigen::Vector3d(ray.z(), 0, -ray.x()).normalized();
      const Eigen::Vector3d up = ray.cross(across);
      Detection d;
      d.cls = g.cls;
      d.box3d = g.box_cam;
      d.box3d.center = c + e_r * ray + e_x * across + e_y * up;
      d.box3d.l = g.box_cam.l * std::exp(e_l);
      d.box3d.w = g.box_cam.w * std::exp(e_w);
      d.box3d.h = g.box_cam.h * std::exp(e_h);
      d.box3d.yaw = wrap_angle(g.box_cam.yaw + e_yaw + (flip ? std::numbers::pi : 0.0));
      const double iou = iou_3d(d.box3d, g.box_cam);
      d.score = sigmoid(o.score_bias + o.score_iou_gain * iou + o.score_visibility_gain * (g.visibility - 1) +
                        o.score_noise * jit.normal());
      const double k = std::exp(o.sigma_miscalibration * jit.normal());
      const Eigen::Matrix3d cov = s_r * s_r * ray * ray.transpose() + s_x * s_x * across * across.transpose() +
                                  s_y * s_y * up * up.transpose();
      Eigen::Matrix<double, 7, 1> sigma;
      sigma << std::sqrt(cov(0, 0)), std::sqrt(cov(1, 1)), std::sqrt(cov(2, 2)), o.size_sigma_rel * d.box3d.l,
          o.shape_sigma_rel * d.box3d.w, o.shape_sigma_rel * d.box3d.h, s_yaw;
      d.sigma = k * sigma;
      d.box2d = noisy_box2d(g.box2d, jit, width, height);
      out.push_back({d, g.id});
    }
    add_false_positives(frame, camera, width, height, sequence_seed, camera_height, out);
    return out;
  }

  /// Detections of frame `frame` of a scene (its camera, image size and seed).
  std::vector<SimDetection> detect(const Scene& scene, const Frame& frame) const {
    return detect(frame, scene.camera, scene.options.width, scene.options.height, scene.seed,
                  scene.options.camera_height);
  }

  /// Detections of frame k of a rendered sequence.
  std::vector<SimDetection> detect(const Sequence& seq, std::size_t k) const {
    badet::detail::require(k < seq.frames.size(), "SimulatedMonocularDetector::detect", "frame index out of range");
    return detect(seq.frames[k], seq.camera, seq.options.width, seq.options.height, seq.seed,
                  seq.options.camera_height);
  }

 private:
  static double sigmoid(double x) { return 1.0 / (1.0 + std::exp(-x)); }

  Box2D<double> noisy_box2d(const Box2D<double>& b, Rng& rng, int width, int height) const {
    const double s = options_.box2d_sigma_px;
    double x1 = std::clamp(b.x1 + s * rng.normal(), 0.0, double(width));
    double y1 = std::clamp(b.y1 + s * rng.normal(), 0.0, double(height));
    double x2 = std::clamp(b.x2 + s * rng.normal(), 0.0, double(width));
    double y2 = std::clamp(b.y2 + s * rng.normal(), 0.0, double(height));
    if (x2 < x1) std::swap(x1, x2);
    if (y2 < y1) std::swap(y1, y2);
    return {x1, y1, x2, y2};
  }

  void add_false_positives(const Frame& frame, const PinholeCamera<double>& camera, int width, int height,
                           std::uint64_t sequence_seed, double camera_height, std::vector<SimDetection>& out) const {
    const auto& o = options_;
    Rng fp(derive_seed({seed_, sequence_seed, static_cast<std::uint64_t>(frame.index), 13}));
    const int n = fp.poisson(o.false_positives_per_frame);
    for (int i = 0; i < n; ++i) {
      for (int attempt = 0; attempt < 5; ++attempt) {
        const double z = fp.uniform(5, 70);
        const double u = fp.uniform(0, width);
        const double l = 3.9 + 0.4 * std::clamp(fp.normal(), -2.5, 2.5);
        const double w = 1.6 + 0.1 * std::clamp(fp.normal(), -2.5, 2.5);
        const double h = 1.5 + 0.1 * std::clamp(fp.normal(), -2.5, 2.5);
        const double yaw = fp.uniform(-std::numbers::pi, std::numbers::pi);
        const double logit = o.false_positive_logit + o.score_noise * fp.normal();
        Box3D<double> box{Eigen::Vector3d((u - camera.cx) * z / camera.fx, camera_height - h / 2, z), l, w, h, yaw};
        bool overlaps = false;
        for (const auto& g : frame.objects) overlaps = overlaps || iou_bev(box, g.box_cam) > 0;
        if (overlaps) continue;
        double u0 = 0, v0 = 0, u1 = 0, v1 = 0;
        if (!detail::projected_rect(box, camera, u0, v0, u1, v1)) continue;
        Detection d;
        d.cls = ObjectClass::car;
        d.box3d = box;
        d.score = sigmoid(logit);
        d.box2d = Box2D<double>{std::clamp(u0, 0.0, double(width)), std::clamp(v0, 0.0, double(height)),
                                std::clamp(u1, 0.0, double(width)), std::clamp(v1, 0.0, double(height))};
        Eigen::Matrix<double, 7, 1> sigma;
        const double s_r = o.depth_sigma0 + o.depth_sigma_rel * z + o.depth_sigma_quad * z * z;
        sigma << s_r, s_r, s_r, o.size_sigma_rel * l, o.shape_sigma_rel * w, o.shape_sigma_rel * h,
            o.yaw_sigma0 + o.yaw_sigma_rel * z;
        d.sigma = sigma;
        out.push_back({d, -1});
        break;
      }
    }
  }

  DetectorOptions options_;
  std::uint64_t seed_{0};
};

}  // namespace badet::sim
