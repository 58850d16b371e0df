// The BA-Det inference pipeline (paper Sec. 4.4): first-stage detections, 3D tracking into
// tracklets, dense feature matching between the frames of each tracklet (t, t+1) and (t, t+tau)
// with RANSAC, feature tracks by graph partitioning, object-centric bundle adjustment per
// tracklet, then tracklet rescoring and interpolation. A network plugs in through the Detector
// concept (detector.hpp). See docs/pipeline.md.
#pragma once

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstddef>
#include <deque>
#include <functional>
#include <numbers>
#include <optional>
#include <span>
#include <stdexcept>
#include <string>
#include <vector>

#include "badet/common/error.hpp"
#include "badet/features/roi.hpp"
#include "badet/features/tracklet_tracks.hpp"
#include "badet/features/tracks.hpp"
#include "badet/geometry/camera.hpp"
#include "badet/geometry/ray_box.hpp"
#include "badet/oba/motion_test.hpp"
#include "badet/oba/solver.hpp"
#include "badet/pipeline/confidence.hpp"
#include "badet/pipeline/detector.hpp"
#include "badet/pipeline/postprocess.hpp"
#include "badet/tracking/tracker.hpp"

namespace badet {

/// The stages of the paper's ablation (Table 4), each adding to the one before.
enum class PipelineStage { first_stage, tracking, oba, rescoring, interpolation };
inline constexpr std::size_t kNumPipelineStages = 5;

inline const char* to_string(PipelineStage s) {
  switch (s) {
    case PipelineStage::first_stage: return "first stage";
    case PipelineStage::tracking: return "+ 3D tracking";
    case PipelineStage::oba: return "+ OBA";
    case PipelineStage::rescoring: return "+ rescoring";
    case PipelineStage::interpolation: return "+ interpolation";
  }
  return "unknown";
}

/// ImmortalTracker's settings (Wang et al. 2021): tracks never die, association on 3D GIoU with
/// 1 - GIoU < 1.5, every matched track reported from its first frame.
inline tracking::TrackerOptions immortal_tracker_options() {
  tracking::TrackerOptions o;
  o.metric = tracking::AssociationMetric::giou_3d;
  o.threshold = -0.5;
  o.policy = tracking::TrackPolicy::immortal;
  o.min_hits = 1;
  return o;
}

/// Feature tracks of at least 3 frames: a 2-frame track adds one unknown point and only one
/// independent constraint on the poses. The match filter's LO-RANSAC keeps its iterated refit on
/// the inliers but draws no inner samples: on a pair's few dozen matches the refit converges
/// alone, and the inner samples took about a quarter of matching + RANSAC for the same AP
/// (docs/pipeline.md, "Matching and RANSAC time"). The matcher skips the softmax (paper Eq. 6),
/// which only training uses.
inline features::TrackletTrackOptions default_track_options() {
  features::TrackletTrackOptions o;
  o.min_track_length = 3;
  o.filter.ransac.lo_inner_samples = 0;
  o.match.probabilities = false;  // the tracks weigh matches by their similarity only
  return o;
}

/// OBA as the pipeline runs it: the paper's settings with a Cauchy loss (scale 1 px) on the
/// reprojection residuals. Classical dense features on a coarse RoI grid give 10-20% outlying
/// observations (occluders, silhouette edges), which a squared loss lets pull whole boxes away;
/// the Cauchy loss bounds each one's influence (docs/benchmarks.md, "OBA variants: loss, priors only").
inline oba::ObaOptions default_oba_options() {
  oba::ObaOptions o;
  o.loss = solver::Loss::cauchy(1.0);
  // Stop once an accepted step lowers the cost by less than 1e-2 of it (ObaOptions: 1e-6, as
  // Ceres). A Cauchy-weighted solve converges linearly near its end, with the boxes creeping
  // along directions that only the priors fix: the last steps move the boxes by a small fraction
  // of the detections' own sigma at many times the cost of the first ones (docs/pipeline.md,
  // "OBA's stopping rule"; the figures are in docs/benchmarks.md).
  o.solver.function_tolerance = 1e-2;
  // Long tracklets' reduced systems by conjugate gradients (docs/oba.md, "schur_pcg"): cheaper per
  // step than the dense reduced Cholesky once a tracklet has many frames, with the same boxes to
  // within the stopping rule's accuracy (docs/benchmarks.md).
  o.solver.linear_solver = solver::LinearSolverType::schur_pcg;
  // The featuremetric refinement on the tracklets' RoI features (paper Eq. 9; docs/oba.md): the
  // observations' cells tie the reprojection solution to cell centres, the refinement aligns each
  // point's projections below the cell size (AP70 of every later stage higher on both seed ranges
  // of the benchmark, docs/benchmarks.md).
  o.featuremetric.enabled = true;
  return o;
}

struct TrackletRecord;

namespace detail {
/// The pipeline keeps each tracklet's frames itself (with the first-stage detection, the RoI grid
/// and the refined box), so its tracker records none.
inline tracking::TrackerOptions without_history(tracking::TrackerOptions o) {
  o.record_history = false;
  return o;
}
/// OBA's options with another motion prior (the static test's second solver).
inline oba::ObaOptions with_motion(oba::ObaOptions o, oba::MotionModel motion) {
  o.motion = motion;
  return o;
}
}  // namespace detail

/// The pipeline's tracker: ImmortalTracker's settings with the association gate at GIoU > 0
/// instead of its -0.5. For two equal boxes d apart along their length, GIoU = -(d - l) / (d + l)
/// once they are disjoint, so GIoU > -0.5 admits a detection up to 3 box lengths from a track's
/// prediction, and with it the next car of a queue; GIoU > 0 admits only a detection that overlaps
/// the prediction. With monocular depth errors of metres the wider gate lets a track pass from
/// one car to the next, and one tracklet then holds several objects, which OBA (one size, one
/// smooth path) cannot fit (docs/pipeline.md, "The tracker's gate and mixed tracklets").
inline tracking::TrackerOptions default_tracker_options() {
  tracking::TrackerOptions o = immortal_tracker_options();
  o.threshold = 0.0;
  return o;
}

struct PipelineOptions {
  tracking::TrackerOptions tracker = default_tracker_options();
  /// Matching of the entries (k, k + 1) and (k, k + tau) of a tracklet (paper: tau = 5, top
  /// k = 50), the RANSAC filter and the minimum feature-track length.
  features::TrackletTrackOptions tracks = default_track_options();
  /// min_frames, min keypoints, priors, loss, LM limits; oba.featuremetric.enabled (on by
  /// default) adds the featuremetric refinement on the tracklets' RoI features, for which the
  /// pipeline keeps every tracked box's features (rows * cols * C floats) until it is destroyed.
  oba::ObaOptions oba = default_oba_options();
  bool refine = true;           ///< run OBA (false: the tracking stage is passed on)
  bool keep_observations = false;  ///< keep each tracklet's OBA observations in its TrackletRecord
  /// Optional: called with each tracklet (its frames filled) and its OBA observations before OBA
  /// is solved; it may remove observations or change their weights (for instance a filter of the
  /// caller's own, or an oracle against ground truth when measuring). Empty: observations as built.
  std::function<void(const TrackletRecord&, std::vector<oba::Observation>&)> observation_filter;
  /// Optional: called with the OBA inputs (frames, observations, camera) of each tracklet (and,
  /// online, of each window) just before OBA solves them, for measurements such as solving the
  /// same problem with other options. Its time is not counted in the OBA stage. Empty: nothing is
  /// called.
  std::function<void(std::span<const oba::FrameInput>, std::span<const oba::Observation>, const PinholeCamera<double>&)>
      oba_input_observer;
  /// Match only cells whose ray meets the detected 3D box: a 2D box also holds background (road,
  /// other objects), which moves differently and would pull OBA off the object.
  bool mask_to_box = true;
  /// Weight each observation by its cell's quantisation error (see refine_tracklet).
  bool cell_quantisation_weights = true;
  /// Give OBA the frame indices as time stamps, so that the constant-velocity prior is right
  /// across missed frames (false: frames taken as equally spaced, for comparison).
  bool oba_frame_times = true;
  /// With mask_to_box, also drop the cells whose ray meets another detection's 3D box before
  /// this one's: an occluder inside the RoI moves on its own and would pull OBA off the object.
  bool mask_occluded = true;
  /// Acceptance test of an OBA solution: it replaces the tracked boxes only when the mean over
  /// the tracklet's frames of the squared whitened prior residual (x, y, z, l, w, h, yaw against
  /// the detection and its sigma; chi-square with 7 degrees of freedom for a consistent solution)
  /// is at most this. 18.48 is the chi2(7) 99% quantile; 0 accepts every solution.
  double acceptance_chi2 = 18.48;
  /// Solve a tracklet whose detections are consistent with a standing object (the
  /// likelihood-ratio test of oba/motion_test.hpp at its chi2(3) 99 % quantile) with OBA's static
  /// prior (oba::MotionModel::static_object), where the ego motion fixes the object's scale; a
  /// static solution that fails the acceptance test is solved again with `oba.motion`. Needs ego
  /// poses; false: every tracklet is solved with `oba.motion`.
  bool static_test = true;
  /// The score of every box from the OBA stage on (confidence.hpp): the probability that the
  /// box overlaps its object by IoU >= 0.7, from its first-stage score and the OBA evidence.
  /// ConfidenceModel::none() keeps the first-stage score.
  ConfidenceModel confidence = default_confidence_model();
  RescoreOptions rescore{};
  InterpolationOptions interpolation{};
  /// Online mode: boxes of frame t are emitted when frame t + delay has been pushed, refined by
  /// OBA over the tracklet's entries in [t - window, t + delay]. With `online` false, push()
  /// returns nothing and skips those per-frame window solves (about one OBA per tracked box per
  /// frame): offline use, where finish() alone gives the result.
  bool online = true;
  int online_delay = 5;
  int online_window = 30;

  bool is_valid(std::string* why = nullptr) const {
    auto fail = [&](const std::string& msg) {
      if (why != nullptr) *why = msg;
      return false;
    };
    std::string inner;
    if (!tracker.is_valid(&inner)) return fail("tracker: " + inner);
    // Each tracklet frame is a detection (its RoI features, its box for OBA); missed frames are
    // the interpolation's.
    if (tracker.report_unmatched_frames != 0) {
      return fail("tracker.report_unmatched_frames must be 0 (the pipeline interpolates missed frames)");
    }
    if (!tracks.is_valid(&inner)) return fail("tracks: " + inner);
    if (!oba.is_valid(&inner)) return fail("oba: " + inner);
    if (!interpolation.is_valid(&inner)) return fail("interpolation: " + inner);
    if (!confidence.is_valid(&inner)) return fail("confidence: " + inner);
    if (tracks.min_track_length < 2) return fail("tracks.min_track_length must be >= 2");
    if (online_delay < 0) return fail("online_delay must be >= 0");
    if (online_window < 1) return fail("online_window must be >= 1");
    if (!(acceptance_chi2 >= 0) || !std::isfinite(acceptance_chi2)) return fail("acceptance_chi2 must be finite and >= 0");
    return true;
  }
};

/// One output box of one stage in one frame.
struct OutputBox {
  int frame{0};
  int track_id{-1};      ///< -1 in the first stage
  int detection{-1};     ///< index into that frame's detections; -1 for interpolated boxes
  ObjectClass cls{ObjectClass::car};
  double score{0};
  Box3D<double> box{};   ///< camera frame of `frame`
  bool interpolated{false};
};

/// One frame of a tracklet as the pipeline saw it.
struct TrackletFrame {
  int frame{0};
  int detection{-1};
  Detection first_stage{};      ///< the detector's box (OBA's prior)
  Box3D<double> tracked{};      ///< the tracker's filtered box
  Box3D<double> refined{};      ///< after OBA (= tracked when not refined)
  features::RoiGrid grid{};     ///< the RoI grid of the features (the detection's 2D box)
  int observations{0};          ///< OBA keypoint observations in this frame (0 when not built)
};

/// A tracklet and what OBA did with it.
struct TrackletRecord {
  int id{-1};
  std::vector<TrackletFrame> frames;
  oba::ObaStatus status{oba::ObaStatus::too_few_frames};
  int keypoint_tracks{0};        ///< feature tracks kept (length >= min_track_length)
  double mean_track_length{0};   ///< their mean length, frames
  int observations{0};
  int iterations{0};
  double initial_cost{0}, final_cost{0};
  double prior_chi2{0};   ///< mean squared whitened prior residual per frame of the OBA solution
  bool accepted{false};   ///< the OBA boxes passed the acceptance test and replaced the tracked ones
  bool featuremetric{false};  ///< the boxes are the featuremetric refinement's (ObaOptions::featuremetric)
  /// The motion prior of the solution kept: static_object when the static test took the tracklet
  /// for a standing object and its static solution passed the acceptance test.
  oba::MotionModel motion{oba::MotionModel::constant_velocity};
  std::vector<oba::Observation> kept_observations;  ///< when PipelineOptions::keep_observations
};

/// Seconds spent in each step and counts, summed over the frames pushed.
struct PipelineStats {
  long frames{0};
  long detections{0};
  double detect_s{0};      ///< detector.detect (the network)
  double features_s{0};    ///< detector.roi_features (the network)
  double tracking_s{0};
  double matching_s{0};    ///< similarity, mutual NN, top-k and RANSAC
  double tracks_s{0};      ///< feature-track graph partitioning
  double oba_s{0};
  double post_s{0};        ///< rescoring and interpolation
  long frame_pairs{0};
  long matches{0};         ///< before RANSAC
  long inliers{0};         ///< accepted by RANSAC
  long ransac_runs{0};     ///< RANSAC runs over the frame pairs (a fallback model adds one)
  long ransac_iterations{0};
  long ransac_refinements{0};  ///< local optimisations (LO-RANSAC)
  std::array<long, 3> pairs_by_model{};  ///< frame pairs accepted by none, the essential, the fundamental matrix
  long tracklets{0};
  long refined_tracklets{0};
  long rejected_tracklets{0};  ///< solved by OBA but failing the acceptance test (tracked boxes kept)
  long featuremetric_tracklets{0};  ///< refined tracklets whose boxes are the featuremetric refinement's
  long static_tracklets{0};  ///< accepted tracklets solved as standing objects (PipelineOptions::static_test)
  long keypoint_tracks{0};
  double mean_keypoint_track_length{0};  ///< over the kept feature tracks of refined-or-not tracklets

  /// Seconds per frame of the steps badet owns (everything but the network).
  double badet_s_per_frame() const {
    return frames > 0 ? (tracking_s + matching_s + tracks_s + oba_s + post_s) / static_cast<double>(frames) : 0;
  }
};

/// Everything an offline run produces.
struct PipelineResult {
  /// stages[s][f]: the boxes of stage s in frame f.
  std::array<std::vector<std::vector<OutputBox>>, kNumPipelineStages> stages;
  std::vector<TrackletRecord> tracklets;
  PipelineStats stats;

  const std::vector<std::vector<OutputBox>>& stage(PipelineStage s) const {
    return stages[static_cast<std::size_t>(s)];
  }
};

/// Flags the cells of `grid` whose ray from the camera centre meets detection `self`'s 3D box in
/// front of the camera and, when `occlusion`, meets no other detection's box before it (1: the
/// cell sees the object, 0: background or an occluder).
inline void cell_box_mask(const PinholeCamera<double>& camera, std::span<const Detection> dets, int self,
                          const features::RoiGrid& grid, bool occlusion, std::vector<std::uint8_t>& mask) {
  const Eigen::Vector3d origin = Eigen::Vector3d::Zero();
  const PreparedRayBox box(dets[static_cast<std::size_t>(self)].box3d, origin);
  // The occluders, each with the image rectangle of its corners when all of them are in front
  // of the camera: the box then projects inside it, so a cell centre more than a pixel outside
  // sees no part of that box and its ray is not cast (the mask is the same).
  struct Occluder {
    PreparedRayBox box;
    Eigen::Vector2d lo, hi;
    bool bounded;
  };
  std::vector<Occluder> occluders;
  if (occlusion) {
    occluders.reserve(dets.size());
    for (std::size_t k = 0; k < dets.size(); ++k) {
      if (static_cast<int>(k) == self) continue;
      Occluder o{PreparedRayBox(dets[k].box3d, origin), Eigen::Vector2d::Zero(), Eigen::Vector2d::Zero(), false};
      const auto corners = dets[k].box3d.corners();
      if ((corners.row(2).array() > 0).all()) {
        Eigen::Matrix<double, 2, 8> uv;
        uv.row(0) = (corners.row(0).array() / corners.row(2).array() * camera.fx + camera.cx).matrix();
        uv.row(1) = (corners.row(1).array() / corners.row(2).array() * camera.fy + camera.cy).matrix();
        o.lo = uv.rowwise().minCoeff().array() - 1.0;
        o.hi = uv.rowwise().maxCoeff().array() + 1.0;
        o.bounded = o.lo.allFinite() && o.hi.allFinite();
      }
      occluders.push_back(o);
    }
  }
  mask.resize(static_cast<std::size_t>(grid.size()));
  for (int c = 0; c < grid.size(); ++c) {
    const Eigen::Vector2d px = grid.cell_center(c);
    const Eigen::Vector3d d = camera.ray(px);
    const auto span = box.span(d);
    bool on = span && span->t_far > 0;
    if (on && occlusion) {
      const double t_hit = std::max(0.0, span->t_near);
      for (std::size_t k = 0; on && k < occluders.size(); ++k) {
        const Occluder& o = occluders[k];
        if (o.bounded && ((px.array() < o.lo.array()).any() || (px.array() > o.hi.array()).any())) continue;
        const auto other = o.box.span(d);
        on = !(other && other->t_far > 0 && std::max(0.0, other->t_near) < t_hit);
      }
    }
    mask[static_cast<std::size_t>(c)] = on ? 1 : 0;
  }
}

/// The pipeline over one sequence. Push frames in order (indices 0, 1, 2, ...), then call
/// finish() for the offline result; in online use, push() returns the boxes of frame t - delay.
template <Detector D>
class Pipeline {
 public:
  Pipeline(D& detector, const PinholeCamera<double>& camera, const PipelineOptions& options = {})
      : detector_(&detector),
        camera_(camera),
        options_(options),
        tracker_(detail::without_history(options.tracker)),
        oba_(options.oba),
        oba_static_(detail::with_motion(options.oba, oba::MotionModel::static_object)),
        pair_matcher_(options.tracks) {
    std::string why;
    const bool valid = options.is_valid(&why);
    detail::require(valid, "Pipeline", "options: " + why);
    camera.validate("Pipeline: camera");
  }

  const PipelineOptions& options() const { return options_; }
  const PipelineStats& stats() const { return stats_; }

  /// Detects, tracks and matches one frame. Returns the online output: the boxes of frame
  /// index - online_delay (empty until then, and always with options.online false). Throws
  /// std::invalid_argument when frames come out of order, ego poses are given for some frames
  /// only, or the detector returns bad boxes.
  std::vector<OutputBox> push(const PipelineFrame& frame) {
    constexpr std::string_view where = "Pipeline::push";
    detail::require(frame.index == static_cast<int>(frames_.size()), where,
                    "frame.index must be " + std::to_string(frames_.size()) + " (frames in order from 0), got " +
                        std::to_string(frame.index));
    detail::require(frames_.empty() || frame.T_world_cam.has_value() == has_poses_, where,
                    "T_world_cam must be given for every frame or for none");
    if (frames_.empty()) has_poses_ = frame.T_world_cam.has_value();

    auto t0 = Clock::now();
    FrameDetections dets = detector_->detect(frame);
    stats_.detect_s += seconds_since(t0);
    for (std::size_t k = 0; k < dets.size(); ++k) {
      dets[k].box3d.validate(where, "detection[" + std::to_string(k) + "].box3d.");
      dets[k].box2d.validate(where, "detection[" + std::to_string(k) + "].box2d.");
      detail::require_finite(dets[k].score, where, "detection[" + std::to_string(k) + "].score");
    }
    ++stats_.frames;
    stats_.detections += static_cast<long>(dets.size());

    t0 = Clock::now();
    boxes_.clear();
    scores_.clear();
    for (const auto& d : dets) {
      boxes_.push_back(d.box3d);
      scores_.push_back(d.score);
    }
    const auto reported = tracker_.update(boxes_, scores_, frame.T_world_cam ? &*frame.T_world_cam : nullptr);
    std::vector<OutputBox> tracked;
    for (const auto& r : reported) {
      const auto& d = dets[static_cast<std::size_t>(r.detection)];
      tracked.push_back({frame.index, r.id, r.detection, d.cls, d.score, r.box, false});
    }
    stats_.tracking_s += seconds_since(t0);

    // RoI features of the tracked detections, from the network.
    t0 = Clock::now();
    roi_boxes_.clear();
    for (const auto& t : tracked) roi_boxes_.push_back(dets[static_cast<std::size_t>(t.detection)].box2d);
    roi_features_.clear();
    detector_->roi_features(frame, roi_boxes_, roi_features_);
    stats_.features_s += seconds_since(t0);
    detail::require(roi_features_.size() == roi_boxes_.size(), where,
                    "detector.roi_features must give one RoiFeatures per box, got " +
                        std::to_string(roi_features_.size()) + " for " + std::to_string(roi_boxes_.size()));

    t0 = Clock::now();
    for (std::size_t k = 0; k < tracked.size(); ++k) {
      const auto& t = tracked[k];
      TrackState& s = state_of(t.track_id);
      const auto& d = dets[static_cast<std::size_t>(t.detection)];
      auto& f = roi_features_[k];
      detail::require(f.features.rows() == f.grid.size() && f.features.cols() > 0, where,
                      "roi_features[" + std::to_string(k) + "] must be (grid rows * cols) x C");
      // The matcher's inner product is the cosine similarity of paper Eq. 5 only for unit rows,
      // and a network's features need not be unit rows.
      detail::require(features::normalise_rows(f.features), where,
                      "roi_features[" + std::to_string(k) + "] must be finite (a NaN or infinite feature)");
      if (reported[k].turned) turn_tracklet(s);
      s.frames.push_back({frame.index, t.detection, d, t.box, t.box, f.grid});
      const int entry = static_cast<int>(s.frames.size()) - 1;
      s.recent.push_back({entry, std::move(f), {}, {}});
      s.recent.back().on_track.assign(static_cast<std::size_t>(s.recent.back().roi.grid.size()), 0);
      if (options_.mask_to_box) box_mask(dets, t.detection, s.recent.back().roi.grid, s.recent.back().on_box);
      if (options_.oba.featuremetric.enabled) s.features.emplace_back();
      match_pending(s);
    }
    stats_.matching_s += seconds_since(t0);

    frames_.push_back({frame.T_world_cam, std::move(dets), std::move(tracked)});
    if (!options_.online) return {};
    return online_output();
  }

  /// Offline result over every frame pushed: OBA per tracklet, then rescoring and interpolation,
  /// with the boxes of every ablation stage.
  PipelineResult finish() {
    PipelineResult out;
    const std::size_t nf = frames_.size();
    for (auto& s : out.stages) s.assign(nf, {});
    for (std::size_t f = 0; f < nf; ++f) {
      const auto& fr = frames_[f];
      for (std::size_t k = 0; k < fr.detections.size(); ++k) {
        const auto& d = fr.detections[k];
        out.stages[0][f].push_back({static_cast<int>(f), -1, static_cast<int>(k), d.cls, d.score, d.box3d, false});
      }
      out.stages[1][f] = fr.tracked;
    }
    std::vector<SE3<double>> poses;
    if (has_poses_) {
      for (const auto& fr : frames_) poses.push_back(*fr.T_world_cam);
    }
    double track_length_sum = 0;
    for (auto& s : states_) {
      if (s.frames.empty()) continue;
      TrackletRecord rec = refine_tracklet(s, 0, s.frames.size(), true);
      track_length_sum += rec.mean_track_length * rec.keypoint_tracks;
      for (std::size_t e = 0; e < s.frames.size(); ++e) s.frames[e].refined = rec.frames[e].refined;
      auto t0 = Clock::now();
      // Stage 2: OBA boxes replace the tracked boxes; stage 3: rescored; stage 4: interpolated.
      // The rescoring rule runs on the first-stage scores (paper Sec. 4.4); the confidence of a
      // box then takes the rescored score in place of its own.
      std::vector<TrackletBox> boxes;
      ObjectClass cls = s.frames.front().first_stage.cls;
      for (std::size_t k = 0; k < s.frames.size(); ++k) {
        const auto& e = s.frames[k];
        out.stages[2][static_cast<std::size_t>(e.frame)].push_back(
            {e.frame, s.id, e.detection, e.first_stage.cls, confidence(rec, k, s.frames.size(), e.first_stage.score),
             e.refined, false});
        boxes.push_back({e.frame, e.refined, e.first_stage.score, false});
      }
      rescore_tracklet(boxes, options_.rescore);
      for (std::size_t e = 0; e < s.frames.size(); ++e) {
        const auto& fe = s.frames[e];
        boxes[e].score = confidence(rec, e, s.frames.size(), boxes[e].score, true);
        out.stages[3][static_cast<std::size_t>(fe.frame)].push_back(
            {fe.frame, s.id, fe.detection, fe.first_stage.cls, boxes[e].score, fe.refined, false});
      }
      const auto filled = interpolate_tracklet(boxes, poses, options_.interpolation);
      std::size_t e = 0;
      for (const auto& b : filled) {
        int det = -1;
        ObjectClass c = cls;
        if (!b.interpolated) {
          det = s.frames[e].detection;
          c = s.frames[e].first_stage.cls;
          ++e;
        }
        out.stages[4][static_cast<std::size_t>(b.frame)].push_back(
            {b.frame, s.id, det, c, b.score, b.box, b.interpolated});
      }
      stats_.post_s += seconds_since(t0);
      out.tracklets.push_back(std::move(rec));
    }
    stats_.mean_keypoint_track_length =
        stats_.keypoint_tracks > 0 ? track_length_sum / static_cast<double>(stats_.keypoint_tracks) : 0;
    out.stats = stats_;
    return out;
  }

  /// Forgets the sequence (options and detector kept).
  void reset() {
    tracker_.reset();
    states_.clear();
    frames_.clear();
    stats_ = {};
    has_poses_ = false;
  }

 private:
  using Clock = std::chrono::steady_clock;
  static double seconds_since(Clock::time_point t0) {
    return std::chrono::duration<double>(Clock::now() - t0).count();
  }

  struct Edge {
    int entry_a, cell_a, entry_b, cell_b;
    float similarity;
    Eigen::Vector2f offset;  ///< FeatureMatch::offset
  };
  struct RecentFeatures {
    int entry;
    RoiFeatures roi;
    std::vector<std::uint8_t> on_box;  ///< per cell; empty when mask_to_box is off
    std::vector<std::uint8_t> on_track;  ///< per cell: in an accepted match (TrackletTrackOptions::continue_tracks)
  };
  struct TrackState {
    int id{-1};
    std::vector<TrackletFrame> frames;
    /// The features matching still needs: the last tau entries', and every entry's while the
    /// tracklet is shorter than match_min_entries().
    std::deque<RecentFeatures> recent;
    int matched_entries{0};  ///< entries [0, matched_entries) have been matched
    /// With the featuremetric refinement: per entry, its RoI features once they left `recent`.
    std::vector<features::FeatureMatrix> features;
    std::vector<Edge> edges;
  };
  struct FrameRecord {
    std::optional<SE3<double>> T_world_cam;
    FrameDetections detections;
    std::vector<OutputBox> tracked;
  };

  TrackState& state_of(int id) {
    const auto k = static_cast<std::size_t>(id);
    if (states_.size() <= k) states_.resize(k + 1);
    states_[k].id = id;
    return states_[k];
  }

  /// The tracker's heading vote turned this track by pi: its earlier boxes, here and in the
  /// tracking stage's output, are turned with it, so that a tracklet has one heading side.
  void turn_tracklet(TrackState& s) {
    for (auto& e : s.frames) {
      e.tracked.yaw = opposite_heading(e.tracked.yaw);
      e.refined.yaw = opposite_heading(e.refined.yaw);
      for (auto& o : frames_[static_cast<std::size_t>(e.frame)].tracked) {
        if (o.track_id == s.id) o.box.yaw = opposite_heading(o.box.yaw);
      }
    }
  }

  /// The RoI features of entry `entry` of a tracklet (with the featuremetric refinement).
  static const features::FeatureMatrix& features_of(const TrackState& s, int entry) {
    for (const auto& r : s.recent) {
      if (r.entry == entry) return r.roi.features;
    }
    return s.features[static_cast<std::size_t>(entry)];
  }

  /// The fewest entries a tracklet needs before its frame pairs are matched: with OBA on, OBA's
  /// min_frames, since no OBA (offline or in an online window, which is never longer than its
  /// tracklet) solves a shorter tracklet and its matches would serve no one. Most tracklets
  /// never get that long (false positives, far objects the detector finds only now and then),
  /// so this skips a large share of the pipeline's matching without changing any box.
  int match_min_entries() const { return options_.refine ? std::max(2, options_.oba.min_frames) : 2; }

  /// Matches the pairs (entry - 1, entry) and (entry - tau, entry) (paper Sec. 4.4 "Dense
  /// feature matching") of every entry not yet matched, once the tracklet has
  /// match_min_entries() entries, in the order the entries arrived, so that the track
  /// continuation flags (on_track) are what matching each entry on arrival would set. Then drops
  /// the features matching no longer needs (the featuremetric refinement keeps them all).
  void match_pending(TrackState& s) {
    const int n = static_cast<int>(s.frames.size());
    if (n < match_min_entries()) return;
    const int tau = options_.tracks.tau;
    for (auto& cur : s.recent) {
      if (cur.entry < s.matched_entries) continue;
      for (auto& prev : s.recent) {
        const int gap = cur.entry - prev.entry;
        if (gap == 1 || (gap == tau && tau > 1)) match_pair(s, prev, cur);
      }
    }
    s.matched_entries = n;
    while (!s.recent.empty() && s.recent.front().entry <= n - 1 - tau) {
      if (options_.oba.featuremetric.enabled) {
        s.features[static_cast<std::size_t>(s.recent.front().entry)] = std::move(s.recent.front().roi.features);
      }
      s.recent.pop_front();
    }
  }

  void match_pair(TrackState& s, RecentFeatures& a, RecentFeatures& b) {
    const features::RoiFrame fa{a.entry, a.roi.grid, &a.roi.features};
    const features::RoiFrame fb{b.entry, b.roi.grid, &b.roi.features};
    const features::FramePairStats st =
        pair_matcher_.match_frames(fa, fb, camera_, accepted_, a.on_box, b.on_box, a.on_track, b.on_track);
    ++stats_.frame_pairs;
    stats_.matches += st.matches;
    stats_.inliers += st.inliers;
    stats_.ransac_runs += st.ransac_runs;
    stats_.ransac_iterations += st.ransac_iterations;
    stats_.ransac_refinements += st.ransac_refinements;
    ++stats_.pairs_by_model[static_cast<std::size_t>(st.model)];
    for (const auto& m : accepted_) s.edges.push_back({a.entry, m.cell_a, b.entry, m.cell_b, m.similarity, m.offset});
  }

  void box_mask(const FrameDetections& dets, int self, const features::RoiGrid& grid,
                std::vector<std::uint8_t>& mask) const {
    cell_box_mask(camera_, dets, self, grid, options_.mask_occluded, mask);
  }

  /// Mean over frames of the squared whitened prior residual of `boxes` against the priors of
  /// the problem `solver` just solved (its detections and weights 1 / sigma, oba/problem.hpp).
  static double prior_chi2(const oba::ObaSolver& solver, std::span<const Box3D<double>> boxes) {
    const auto& priors = solver.problem().priors;
    double sum = 0;
    for (std::size_t t = 0; t < priors.size(); ++t) {
      const auto& p = priors[t];
      const double r_yaw = p.yaw_residual(boxes[t].yaw);
      sum += p.center_residual(boxes[t].center).squaredNorm() +
             p.size_residual(Eigen::Vector3d(boxes[t].l, boxes[t].w, boxes[t].h)).squaredNorm() + r_yaw * r_yaw;
    }
    return priors.empty() ? 0 : sum / static_cast<double>(priors.size());
  }

  /// Builds the feature tracks of entries [begin, end) of a tracklet and solves its OBA; `count`
  /// adds the work to the statistics (the offline pass; online windows are not counted).
  TrackletRecord refine_tracklet(const TrackState& s, std::size_t begin, std::size_t end, bool count) {
    TrackletRecord rec;
    rec.id = s.id;
    rec.frames.assign(s.frames.begin() + static_cast<std::ptrdiff_t>(begin),
                      s.frames.begin() + static_cast<std::ptrdiff_t>(end));
    if (count) ++stats_.tracklets;
    const int n = static_cast<int>(end - begin);
    const int b = static_cast<int>(begin);
    auto t0 = Clock::now();
    builder_.clear();
    for (int e = 0; e < n; ++e) builder_.add_frame(rec.frames[static_cast<std::size_t>(e)].grid.size());
    for (const auto& ed : s.edges) {
      if (ed.entry_a < b || ed.entry_b >= b + n) continue;
      builder_.add_edge(ed.entry_a - b, ed.cell_a, ed.entry_b - b, ed.cell_b, ed.similarity, ed.offset);
    }
    const features::FeatureTracks ft = builder_.build(options_.tracks.min_track_length);
    // An observation is its matched cell's centre moved by the track's sub-cell offset (the
    // centre with tracks.subcell off). The point a cell stands for lies anywhere in the cell, a
    // uniform error of variance (cell_width^2 + cell_height^2) / 24 per axis; the weight keeps
    // that variance with sub-cell offsets too (docs/pipeline.md). Its
    // weight sigma_px^2 / (sigma_px^2 + that variance) whitens by the total std dev, so that big
    // (near) boxes with coarse cells do not count as more precise than they are.
    observations_.clear();
    const double s2 = options_.oba.pixel_sigma * options_.oba.pixel_sigma;
    for (std::size_t t = 0; t < ft.tracks.size(); ++t) {
      for (const auto& v : ft.tracks[t]) {
        const auto& g = rec.frames[static_cast<std::size_t>(v.frame)].grid;
        const double q2 = (g.cell_width() * g.cell_width() + g.cell_height() * g.cell_height()) / 24.0;
        const double weight = options_.cell_quantisation_weights ? s2 / (s2 + q2) : 1.0;
        observations_.push_back({v.frame, static_cast<int>(t), g.cell_point(v.cell, v.offset), weight});
      }
    }
    if (options_.observation_filter) options_.observation_filter(rec, observations_);
    for (const auto& o : observations_) {
      if (o.frame >= 0 && o.frame < n) ++rec.frames[static_cast<std::size_t>(o.frame)].observations;
    }
    rec.keypoint_tracks = ft.stats.num_tracks;
    rec.mean_track_length = ft.stats.mean_length;
    rec.observations = static_cast<int>(observations_.size());
    if (options_.keep_observations) rec.kept_observations = observations_;
    if (count) {
      stats_.keypoint_tracks += rec.keypoint_tracks;
      stats_.tracks_s += seconds_since(t0);
    }
    if (!options_.refine) return rec;

    t0 = Clock::now();
    oba_frames_.clear();
    for (const auto& f : rec.frames) {
      // Monocular detectors confuse front and back; the tracker's heading has the flips
      // resolved, so a detection more than 90 degrees off it is turned by pi before OBA.
      Box3D<double> det = f.first_stage.box3d;
      if (std::abs(heading_difference(det.yaw, f.tracked.yaw)) > std::numbers::pi / 2) {
        det.yaw = opposite_heading(det.yaw);
      }
      // Frame indices as time stamps: a tracklet with missed frames keeps a correct velocity prior.
      oba_frames_.push_back(
          {det, f.first_stage.sigma, frames_[static_cast<std::size_t>(f.frame)].T_world_cam,
           options_.oba_frame_times ? std::optional<double>(f.frame) : std::nullopt, std::nullopt});
      if (options_.oba.featuremetric.enabled) {
        const int entry = b + static_cast<int>(oba_frames_.size()) - 1;
        oba_frames_.back().features = features::grid_view(features_of(s, entry), f.grid);
      }
    }
    double observer_s = 0;
    if (options_.oba_input_observer) {
      const auto t_observer = Clock::now();
      options_.oba_input_observer(oba_frames_, observations_, camera_);
      observer_s = seconds_since(t_observer);
    }
    const auto solve = [&](oba::ObaSolver& solver, oba::ObaResult& r) {
      try {
        r = solver.solve(oba_frames_, observations_, camera_);
      } catch (const std::invalid_argument&) {
        // A tracklet OBA cannot take (a detection at the camera, a keypoint that cannot be
        // initialised) keeps its tracked boxes.
        r.status = oba::ObaStatus::solver_failed;
        r.refined = false;
      }
      rec.prior_chi2 = r.refined ? prior_chi2(solver, r.boxes) : 0.0;
      rec.accepted = r.refined && (options_.acceptance_chi2 == 0 || rec.prior_chi2 <= options_.acceptance_chi2);
    };
    oba::ObaResult r;
    bool solved = false;
    if (options_.static_test && options_.oba.motion != oba::MotionModel::static_object) {
      const auto statistic = oba::static_object_statistic(oba_frames_, options_.oba);
      if (statistic && *statistic <= oba::kStaticObjectChi2) {
        solve(oba_static_, r);
        solved = rec.accepted;
        if (solved) rec.motion = oba::MotionModel::static_object;
      }
    }
    if (!solved) {
      solve(oba_, r);
      rec.motion = options_.oba.motion;
    }
    rec.status = r.status;
    if (r.refined) {
      if (count) ++stats_.refined_tracklets;
      rec.iterations = r.summary.iterations;
      rec.initial_cost = r.summary.initial_cost;
      rec.final_cost = r.summary.final_cost;
      rec.featuremetric = r.featuremetric;
      if (count && r.featuremetric) ++stats_.featuremetric_tracklets;
      if (rec.accepted) {
        if (count && rec.motion == oba::MotionModel::static_object) ++stats_.static_tracklets;
        for (std::size_t e = 0; e < rec.frames.size(); ++e) rec.frames[e].refined = r.boxes[e];
      } else if (count) {
        ++stats_.rejected_tracklets;
      }
    }
    if (count) stats_.oba_s += seconds_since(t0) - observer_s;
    return rec;
  }

  /// The confidence of entry k of `rec` (the whole tracklet, or an online window of a tracklet of
  /// `tracklet_frames` frames) from what OBA did with it (confidence.hpp). `score`: the
  /// first-stage score, or with `rescored` the rescored one (the rescoring stage's model).
  double confidence(const TrackletRecord& rec, std::size_t k, std::size_t tracklet_frames, double score,
                    bool rescored = false) const {
    const TrackletFrame& f = rec.frames[k];
    BoxEvidence ev;
    ev.score = score;
    ev.accepted = rec.status == oba::ObaStatus::refined && rec.accepted;
    ev.observations = f.observations;
    ev.tracklet_frames = static_cast<int>(tracklet_frames);
    const double z = f.first_stage.box3d.center.z();
    // The depth sigma OBA's prior used: the detection's own, else OBA's default at its depth.
    const double sigma_z = f.first_stage.sigma ? (*f.first_stage.sigma)[2] : options_.oba.default_sigma(z)[2];
    ev.sigma_z = sigma_z;
    ev.depth_shift = sigma_z > 0 ? std::abs(f.refined.center.z() - z) / sigma_z : 0.0;
    return rescored ? options_.confidence.rescored_confidence(ev) : options_.confidence.confidence(ev);
  }

  /// The score of entry e of a tracklet as the rescoring stage gives it from the entries seen so
  /// far: the offline rule over what has arrived (a windowed mean with half_window <=
  /// online_delay is the offline one) on the first-stage scores, then the confidence of the
  /// entry's box in `rec` (entry k of `rec` is entry begin + k of the tracklet).
  double online_score(const TrackState& s, std::size_t e, const TrackletRecord& rec, std::size_t begin) const {
    std::vector<TrackletBox> boxes;
    boxes.reserve(s.frames.size());
    for (const TrackletFrame& fe : s.frames) boxes.push_back({fe.frame, fe.tracked, fe.first_stage.score, false});
    rescore_tracklet(boxes, options_.rescore);
    return confidence(rec, e - begin, s.frames.size(), boxes[e].score, true);
  }

  /// Boxes of frame t - delay, refined over each tracklet's recent window, with their rescored
  /// scores.
  std::vector<OutputBox> online_output() {
    const int t = static_cast<int>(frames_.size()) - 1;
    const int f = t - options_.online_delay;
    if (f < 0) return {};
    std::vector<OutputBox> out;
    for (const auto& tb : frames_[static_cast<std::size_t>(f)].tracked) {
      const TrackState& s = states_[static_cast<std::size_t>(tb.track_id)];
      // The entry of frame f and the window around it.
      const auto it = std::find_if(s.frames.begin(), s.frames.end(), [&](const TrackletFrame& e) { return e.frame == f; });
      if (it == s.frames.end()) continue;
      const auto e = static_cast<std::size_t>(it - s.frames.begin());
      std::size_t begin = e;
      while (begin > 0 && s.frames[begin - 1].frame >= f - options_.online_window) --begin;
      OutputBox ob = tb;
      TrackletRecord rec;
      if (options_.refine) {
        rec = refine_tracklet(s, begin, s.frames.size(), false);
        ob.box = rec.frames[e - begin].refined;
      } else {
        rec.frames.assign(s.frames.begin() + static_cast<std::ptrdiff_t>(begin), s.frames.end());
      }
      ob.score = online_score(s, e, rec, begin);
      out.push_back(ob);
    }
    return out;
  }

  D* detector_;
  PinholeCamera<double> camera_;
  PipelineOptions options_;
  tracking::Tracker<double> tracker_;
  oba::ObaSolver oba_;
  oba::ObaSolver oba_static_;  ///< the same options with MotionModel::static_object (static_test)
  features::TrackletTrackBuilder pair_matcher_;
  features::FeatureTrackBuilder builder_;
  PipelineStats stats_;
  bool has_poses_{false};
  /// Indexed by track id. A deque: growing it never moves a state, where a vector would copy
  /// every state with its features (std::deque, TrackState's member, has no noexcept move).
  std::deque<TrackState> states_;
  std::vector<FrameRecord> frames_;
  // Scratch, reused across frames.
  std::vector<Box3D<double>> boxes_;
  std::vector<double> scores_;
  std::vector<Box2D<double>> roi_boxes_;
  std::vector<RoiFeatures> roi_features_;
  std::vector<features::FeatureMatch> accepted_;
  std::vector<oba::Observation> observations_;
  std::vector<oba::FrameInput> oba_frames_;
};

}  // namespace badet
