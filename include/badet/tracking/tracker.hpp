// 3D multi-object tracking by detection with one constant-velocity Kalman filter per track
// (AB3DMOT, Weng et al. 2020; ImmortalTracker, Wang et al. 2021, the tracker BA-Det uses).
//
// State [x, y, z, yaw, l, w, h, vx, vy, vz] (geometric centre, camera or world frame), measurement
// the 7 box parameters. Each update(): predict every track one frame, associate the detections to
// the predicted boxes (3D IoU, 3D GIoU, BEV IoU or centre distance; optimal or greedy
// assignment), update the matched tracks (a detection whose heading is 90-270 degrees from the
// prediction is turned by pi first), start a track for each unmatched detection, and retire
// tracks by the policy:
//   - max_age (AB3DMOT): a track unmatched for max_age consecutive frames is deleted;
//   - immortal (ImmortalTracker): tracks are never deleted and are predicted on while unmatched.
// A track is reported in a frame when it was matched in that frame (or, with
// report_unmatched_frames, a few frames before) and has min_hits matches (or the sequence is in its
// first min_hits frames). AB3DMOT v1's own rules (the gate after the assignment, the heading
// turned towards the detection, the bottom centre filtered, every match counted, one predicted
// frame reported) are options, set together by ab3dmot_v1_options(), which reproduces its
// released code's output row for row on KITTI (docs/tracking.md).
// Deterministic: tracks are kept in creation order, ids count up from 1.
//
// Cost: an unmatched track's covariance is predicted lazily (the pending predictions are applied
// when it is matched again; its mean and overlap footprint move by the velocity each frame), and
// for overlap metrics with a positive threshold, GIoU with a threshold above -1, or centre
// distance, tracks out of reach of every detection are skipped before any pair is scored, so the
// many lost tracks of the immortal policy cost a few comparisons per frame each.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <limits>
#include <numbers>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "badet/common/error.hpp"
#include "badet/geometry/box3d.hpp"
#include "badet/geometry/box_transform.hpp"
#include "badet/geometry/iou.hpp"
#include "badet/geometry/se3.hpp"
#include "badet/tracking/assignment.hpp"
#include "badet/tracking/kalman.hpp"

namespace badet::tracking {

/// How a detection is compared with a track's predicted box.
enum class AssociationMetric { iou_3d, giou_3d, iou_bev, center_distance };

/// Track retirement.
enum class TrackPolicy { max_age, immortal };

inline std::optional<AssociationMetric> parse_association_metric(std::string_view name) {
  if (name == "iou_3d") return AssociationMetric::iou_3d;
  if (name == "giou_3d") return AssociationMetric::giou_3d;
  if (name == "iou_bev") return AssociationMetric::iou_bev;
  if (name == "center_distance") return AssociationMetric::center_distance;
  return std::nullopt;
}

inline std::optional<TrackPolicy> parse_track_policy(std::string_view name) {
  if (name == "max_age") return TrackPolicy::max_age;
  if (name == "immortal") return TrackPolicy::immortal;
  return std::nullopt;
}

inline const char* to_string(AssociationMetric m) {
  switch (m) {
    case AssociationMetric::iou_3d: return "iou_3d";
    case AssociationMetric::giou_3d: return "giou_3d";
    case AssociationMetric::iou_bev: return "iou_bev";
    case AssociationMetric::center_distance: return "center_distance";
  }
  return "?";
}

inline const char* to_string(TrackPolicy p) { return p == TrackPolicy::immortal ? "immortal" : "max_age"; }

/// Tracker settings. The defaults are badet's (docs/tracking.md, "The default"): AB3DMOT's
/// association, filter and noise, with every track reported from its first match and kept 4
/// frames unmatched; ab3dmot_v1_options() gives AB3DMOT v1 itself.
struct TrackerOptions {
  AssociationMetric metric = AssociationMetric::iou_3d;
  /// Overlap metrics: a pair is admissible when overlap >= threshold. center_distance: when the
  /// centre distance (metres) <= threshold.
  double threshold = 0.01;
  AssignmentMethod assignment = AssignmentMethod::optimal;
  TrackPolicy policy = TrackPolicy::max_age;
  int max_age = 4;   ///< max_age policy: frames unmatched before deletion (>= 1)
  int min_hits = 1;  ///< matches (consecutive unless count_all_hits) before a track is reported (>= 1)
  double score_threshold = -std::numeric_limits<double>::infinity();  ///< lower-scored detections are dropped
  /// Detections scored below this continue tracks but start none (score-aware track birth).
  double birth_score_threshold = -std::numeric_limits<double>::infinity();
  bool yaw_flip = true;  ///< turn a detection by pi when its heading is 90-270 degrees off the prediction
  /// With yaw_flip, the heading is only known up to pi, and a track keeps the side of its first
  /// detection, which a monocular detector may have turned. With heading_vote, each matched
  /// detection votes for the side it agrees with (within 90 degrees) and the track is turned by pi,
  /// its recorded history with it, as soon as more of them disagree than agree (first included).
  bool heading_vote = true;
  /// With yaw_flip, turn the track's heading by pi towards the detection instead of the
  /// detection's towards the track (AB3DMOT v1): the track then takes the side of its latest
  /// detection, and heading_vote has nothing to do.
  bool flip_track = false;
  /// Assign on every pair (the largest total overlap), then unmatch the assigned
  /// pairs whose overlap is below `threshold` (AB3DMOT), instead of assigning among the admissible
  /// pairs only (most pairs, then the largest total overlap). Metrics iou_3d and iou_bev.
  bool gate_after_assignment = false;
  /// min_hits counts every match of the track, not only the current run of consecutive ones
  /// (AB3DMOT v1's `hits`).
  bool count_all_hits = false;
  /// Also report a track unmatched in this frame for up to this many frames, with its predicted
  /// box and the score of its last match (AB3DMOT v1 reports tracks with time_since_update <
  /// max_age, so max_age - 1 = 1 frame). 0: only matched tracks are reported.
  int report_unmatched_frames = 0;
  /// Filter the bottom centre (the centre moved by h / 2 along y, KITTI's location) instead of the
  /// geometric centre, as AB3DMOT does. With the noise models (independent per parameter) the two
  /// are different filters: the bottom y and h are then the independent pair.
  bool bottom_center_state = false;
  /// Keep every track's entries for tracklets(). A caller that keeps its own per-frame record of
  /// each track (the pipeline) turns it off, so that a tracklet's history is kept once; tracklets()
  /// then lists the tracks with no entries.
  bool record_history = true;
  // Kalman noise (AB3DMOT): P0 = 10 I with 10^4 for the velocities, Q = I with 0.01 for the
  // velocities, R = I.
  double initial_variance = 10.0;            ///< P0 for the 7 box parameters
  double initial_velocity_variance = 1e4;    ///< P0 for the velocities
  double process_variance = 1.0;             ///< Q for the 7 box parameters
  double process_velocity_variance = 0.01;   ///< Q for the velocities
  double measurement_variance = 1.0;         ///< R for each measured parameter

  /// True when every field is in range; else false with the reason in *why (when non-null).
  bool is_valid(std::string* why = nullptr) const {
    auto fail = [&](const char* msg) {
      if (why != nullptr) *why = msg;
      return false;
    };
    if (!std::isfinite(threshold)) return fail("threshold must be finite");
    if (metric == AssociationMetric::center_distance && !(threshold > 0)) {
      return fail("threshold must be positive for center_distance");
    }
    if (max_age < 1) return fail("max_age must be >= 1");
    if (min_hits < 1) return fail("min_hits must be >= 1");
    if (report_unmatched_frames < 0) return fail("report_unmatched_frames must be >= 0");
    if (gate_after_assignment && metric != AssociationMetric::iou_3d && metric != AssociationMetric::iou_bev) {
      return fail("gate_after_assignment needs metric iou_3d or iou_bev");
    }
    if (std::isnan(score_threshold)) return fail("score_threshold must not be NaN");
    if (std::isnan(birth_score_threshold)) return fail("birth_score_threshold must not be NaN");
    for (double v : {initial_variance, initial_velocity_variance, process_variance, measurement_variance}) {
      if (!(v > 0) || !std::isfinite(v)) return fail("variances must be finite and positive");
    }
    if (!(process_velocity_variance >= 0) || !std::isfinite(process_velocity_variance)) {
      return fail("process_velocity_variance must be finite and >= 0");
    }
    return true;
  }
};

/// AB3DMOT v1's tracker as its released code runs it on KITTI (github xinshuoweng/AB3DMOT at
/// 5aa5304, main.py and AB3DMOT_libs/model.py): 3D IoU assigned by the Hungarian method on every
/// pair and then gated at 0.01; the track's heading turned towards the detection's side; a track
/// reported once it has 3 matches in all (or in the first 3 frames), also in the frame after a
/// miss with its prediction and the last match's score; deleted after 2 frames unmatched.
inline TrackerOptions ab3dmot_v1_options() {
  TrackerOptions o;
  o.metric = AssociationMetric::iou_3d;
  o.threshold = 0.01;
  o.assignment = AssignmentMethod::optimal;
  o.policy = TrackPolicy::max_age;
  o.max_age = 2;
  o.min_hits = 3;
  o.yaw_flip = true;
  o.flip_track = true;
  o.heading_vote = false;
  o.gate_after_assignment = true;
  o.count_all_hits = true;
  o.report_unmatched_frames = o.max_age - 1;
  o.bottom_center_state = true;
  return o;
}

/// A track reported in one frame.
template <class Scalar>
struct TrackedObject {
  int id{-1};
  Box3D<Scalar> box{};    ///< filtered box (camera frame)
  Scalar score{0};        ///< score of the matched detection (of the last match, when unmatched)
  int detection{-1};      ///< index of the matched detection in this frame's input; -1 when unmatched
                          ///< (TrackerOptions::report_unmatched_frames)
  /// The heading vote turned the track by pi since it was last reported: boxes reported
  /// before have the other side (TrackerOptions::heading_vote).
  bool turned{false};
};

/// One matched frame of a tracklet.
template <class Scalar>
struct TrackletEntry {
  int frame{0};
  Box3D<Scalar> box{};   ///< filtered box (camera frame of that frame)
  Scalar score{0};
  int detection{-1};
  bool reported{false};  ///< whether update() returned it in that frame
};

/// A track's whole history.
template <class Scalar>
struct Tracklet {
  int id{-1};
  std::vector<TrackletEntry<Scalar>> entries;
};

/// The constant-velocity prediction x <- F x, P <- F P F^T + Q of a [x, y, z, yaw, l, w, h, vx,
/// vy, vz] filter, with F = I plus the velocities added to the positions, done as row and column
/// operations instead of KalmanFilter::predict's two 10 x 10 products (same result).
template <class Scalar>
void predict_constant_velocity(KalmanFilter<Scalar, 10, 7>& kf,
                               const typename KalmanFilter<Scalar, 10, 7>::StateMatrix& Q) {
  auto& x = kf.state();
  auto& P = kf.covariance();
  x.template head<3>() += x.template tail<3>();
  P.template topRows<3>() += P.template bottomRows<3>();
  P.template leftCols<3>() += P.template rightCols<3>();
  P += Q;
}

/// Counters over the tracker's life.
struct TrackerStats {
  long frames{0};
  long detections{0};        ///< detections passed to update (before score gating)
  long matches{0};
  long tracks_started{0};
  long tracks_deleted{0};
  long yaw_flips{0};
  long heading_turns{0};     ///< tracks turned by pi by the heading vote
  long filter_failures{0};   ///< updates skipped because S was not positive definite
};

template <class Scalar = double>
class Tracker {
 public:
  static constexpr int NX = 10;
  static constexpr int NZ = 7;
  using Filter = KalmanFilter<Scalar, NX, NZ>;
  using Box = Box3D<Scalar>;

  explicit Tracker(const TrackerOptions& options = {}) : options_(options) {
    std::string why;
    const bool valid = options.is_valid(&why);
    detail::require(valid, "Tracker", "options: " + why);
    Q_.setZero();
    Q_.diagonal().template head<7>().setConstant(Scalar(options.process_variance));
    Q_.diagonal().template tail<3>().setConstant(Scalar(options.process_velocity_variance));
    R_ = Filter::MeasMatrix::Identity() * Scalar(options.measurement_variance);
    P0_.setZero();
    P0_.diagonal().template head<7>().setConstant(Scalar(options.initial_variance));
    P0_.diagonal().template tail<3>().setConstant(Scalar(options.initial_velocity_variance));
  }

  const TrackerOptions& options() const { return options_; }
  const TrackerStats& stats() const { return stats_; }

  /// Processes one frame. `boxes` and `scores` are the frame's detections (camera frame).
  /// With `T_world_cam`, tracking runs in that world frame (boxes are moved there and the
  /// reported boxes back); yaw is then the heading about the world y axis, which assumes the ego
  /// motion rotates mainly about the vertical. Returns the reported tracks, valid until the next
  /// call. Throws std::invalid_argument for mismatched sizes, invalid boxes or non-finite scores.
  std::span<const TrackedObject<Scalar>> update(std::span<const Box> boxes, std::span<const Scalar> scores,
                                                const SE3<Scalar>* T_world_cam = nullptr) {
    constexpr std::string_view where = "Tracker::update";
    if (boxes.size() != scores.size()) {
      detail::require(false, where,
                      "boxes and scores must have the same length, got " + std::to_string(boxes.size()) + " and " +
                          std::to_string(scores.size()));
    }
    detail::validate_boxes(boxes, where, "boxes");
    for (std::size_t k = 0; k < scores.size(); ++k) {
      if (!is_finite(scores[k])) detail::require_finite(scores[k], where, "scores[" + std::to_string(k) + "]");
    }
    ++frame_;
    ++stats_.frames;
    stats_.detections += static_cast<long>(boxes.size());

    // Detections kept by the score gate, moved into the tracking frame.
    det_index_.clear();
    det_boxes_.clear();
    for (std::size_t k = 0; k < boxes.size(); ++k) {
      if (static_cast<double>(scores[k]) < options_.score_threshold) continue;
      det_index_.push_back(static_cast<int>(k));
      det_boxes_.push_back(T_world_cam != nullptr ? transform_box(*T_world_cam, boxes[k]) : boxes[k]);
    }

    // Predict: the means (footprints) now, the covariances when a track is next matched.
    for (auto& t : tracks_) {
      const auto& x = t.kf.state();
      ++t.pending;
      t.prepared->center += detail::Vec2<Scalar>(x[7], x[9]);
      t.prepared->center_y += x[8];
      ++t.age;
      if (t.time_since_update > 0) t.hit_streak = 0;
      ++t.time_since_update;
    }

    if (options_.gate_after_assignment) {
      associate_then_gate();
    } else {
      associate();
      det_used_.assign(det_boxes_.size(), 0);
      for (const auto& p : pairs_) det_used_[static_cast<std::size_t>(p.col)] = 1;
      births_.clear();
      for (std::size_t k = 0; k < det_boxes_.size(); ++k) {
        if (!det_used_[k]) births_.push_back(static_cast<int>(k));
      }
    }

    // Update matched tracks.
    for (const auto& p : pairs_) {
      auto& t = tracks_[static_cast<std::size_t>(p.row)];
      update_track(t, det_boxes_[static_cast<std::size_t>(p.col)]);
      t.score = scores[static_cast<std::size_t>(det_index_[static_cast<std::size_t>(p.col)])];
      t.detection = det_index_[static_cast<std::size_t>(p.col)];
      ++stats_.matches;
    }
    // Start tracks for unmatched detections.
    for (const int k : births_) {
      const auto d = static_cast<std::size_t>(k);
      if (static_cast<double>(scores[static_cast<std::size_t>(det_index_[d])]) < options_.birth_score_threshold) continue;
      start_track(det_boxes_[d], scores[static_cast<std::size_t>(det_index_[d])], det_index_[d]);
    }

    // Report, record, retire.
    const SE3<Scalar> T_cam_world = T_world_cam != nullptr ? T_world_cam->inverse() : SE3<Scalar>();
    output_.clear();
    for (auto& t : tracks_) {
      const bool matched = t.time_since_update == 0;
      if (!matched && t.time_since_update > options_.report_unmatched_frames) continue;
      Box b = matched ? state_box(t.kf) : predicted_box(t);
      if (T_world_cam != nullptr) b = transform_box(T_cam_world, b);
      const int hits = options_.count_all_hits ? t.hits : t.hit_streak;
      const bool report = hits >= options_.min_hits || frame_ <= options_.min_hits;
      if (report) {
        output_.push_back({t.id, b, t.score, matched ? t.detection : -1, t.turned});
        t.turned = false;
      }
      if (matched && options_.record_history) {
        t.history.entries.push_back({frame_ - 1, b, t.score, t.detection, report});
      }
    }
    if (options_.policy == TrackPolicy::max_age) {
      std::size_t kept = 0;
      for (std::size_t k = 0; k < tracks_.size(); ++k) {
        if (tracks_[k].time_since_update >= options_.max_age) {
          finished_.push_back(std::move(tracks_[k].history));
          ++stats_.tracks_deleted;
        } else {
          if (kept != k) tracks_[kept] = std::move(tracks_[k]);
          ++kept;
        }
      }
      tracks_.resize(kept);
    }
    return output_;
  }

  /// Number of live tracks.
  std::size_t num_tracks() const { return tracks_.size(); }

  /// Every tracklet started so far (deleted ones first, then live ones, each in creation order
  /// within its group), sorted by id. Tracklets that were never reported are included.
  std::vector<Tracklet<Scalar>> tracklets() const {
    std::vector<Tracklet<Scalar>> out = finished_;
    for (const auto& t : tracks_) out.push_back(t.history);
    std::sort(out.begin(), out.end(), [](const auto& a, const auto& b) { return a.id < b.id; });
    return out;
  }

  /// Forgets every track and restarts ids and frame counting (options kept).
  void reset() {
    tracks_.clear();
    finished_.clear();
    next_id_ = 1;
    frame_ = 0;
    stats_ = {};
  }

 private:
  struct Track {
    Filter kf;
    int id{-1};
    int age{0};
    int hits{0};
    int hit_streak{0};
    int time_since_update{0};
    int pending{0};  ///< predictions not yet applied to the filter
    int heading_votes{1};  ///< matched detections agreeing with the heading minus those 90+ degrees off
    bool turned{false};    ///< TrackedObject::turned for the next report
    std::optional<detail::PreparedBox<Scalar>> prepared;  ///< predicted footprint for association
    Scalar score{0};
    int detection{-1};
    Tracklet<Scalar> history;
  };

  static void wrap_yaw(Filter& kf) { kf.state()[3] = wrap_angle(kf.state()[3]); }

  /// The box of a state; sizes are kept positive (a filter can in principle drive them below 0).
  Box state_box(const Filter& kf) const {
    const auto& x = kf.state();
    constexpr Scalar min_size = Scalar(1e-3);
    using std::max;
    Box b{typename Box::Vector3(x[0], x[1], x[2]), max(x[4], min_size), max(x[5], min_size), max(x[6], min_size), x[3]};
    if (options_.bottom_center_state) b.center.y() -= b.h / Scalar(2);
    return b;
  }

  typename Filter::MeasVector measurement(const Box& b) const {
    typename Filter::MeasVector z;
    const Scalar y = options_.bottom_center_state ? b.center.y() + b.h / Scalar(2) : b.center.y();
    z << b.center.x(), y, b.center.z(), b.yaw, b.l, b.w, b.h;
    return z;
  }

  void start_track(const Box& b, Scalar score, int detection) {
    typename Filter::StateVector x0 = Filter::StateVector::Zero();
    x0.template head<7>() = measurement(b);
    Track t;
    t.kf = Filter(x0, P0_);
    t.id = next_id_++;
    t.hits = 1;
    t.hit_streak = 1;
    t.time_since_update = 0;
    t.score = score;
    t.detection = detection;
    t.history.id = t.id;
    t.prepared.emplace(b);
    tracks_.push_back(std::move(t));
    ++stats_.tracks_started;
  }

  void update_track(Track& t, const Box& det) {
    constexpr Scalar pi = std::numbers::pi_v<Scalar>;
    for (; t.pending > 0; --t.pending) predict_constant_velocity(t.kf, Q_);
    wrap_yaw(t.kf);
    typename Filter::MeasVector y = measurement(det) - t.kf.state().template head<7>();
    Scalar dyaw = heading_difference(det.yaw, t.kf.state()[3]);
    using std::abs;
    const bool disagrees = abs(dyaw) > pi / Scalar(2);
    if (options_.yaw_flip && disagrees) {
      dyaw = opposite_heading(dyaw);
      if (options_.flip_track) t.kf.state()[3] = opposite_heading(t.kf.state()[3]);
      ++stats_.yaw_flips;
    }
    y[3] = dyaw;
    if (t.kf.update_head(y, R_)) {
      wrap_yaw(t.kf);
    } else {
      ++stats_.filter_failures;
    }
    t.heading_votes += disagrees ? -1 : 1;
    if (options_.yaw_flip && options_.heading_vote && !options_.flip_track && t.heading_votes < 0) {
      t.kf.state()[3] = opposite_heading(t.kf.state()[3]);
      for (auto& e : t.history.entries) e.box.yaw = opposite_heading(e.box.yaw);
      t.heading_votes = -t.heading_votes;
      t.turned = !t.turned;
      ++stats_.heading_turns;
    }
    t.prepared.emplace(state_box(t.kf));
    t.time_since_update = 0;
    ++t.hits;
    ++t.hit_streak;
  }

  /// The predicted box of a track: its state box moved by the pending predictions.
  Box predicted_box(const Track& t) const {
    Box b = state_box(t.kf);
    b.center += Scalar(t.pending) * t.kf.state().template tail<3>();
    return b;
  }

  Scalar pair_cost(const Track& t, std::size_t j) const {
    const auto& det = det_prepared_[j];
    switch (options_.metric) {
      case AssociationMetric::iou_3d: return -detail::iou_prepared(*t.prepared, det, IouMetric::iou_3d);
      case AssociationMetric::giou_3d: return -detail::iou_prepared(*t.prepared, det, IouMetric::giou_3d);
      case AssociationMetric::iou_bev: return -detail::iou_prepared(*t.prepared, det, IouMetric::bev);
      case AssociationMetric::center_distance: return (predicted_box(t).center - det_boxes_[j].center).norm();
    }
    return Scalar(0);
  }

  /// Fills the cost matrix over the tracks with at least one admissible pair (their indices in
  /// cand_rows_) and solves it.
  void associate() {
    using std::max;
    using std::min;
    pairs_.clear();
    const std::size_t nd = det_boxes_.size();
    if (tracks_.empty() || nd == 0) return;
    det_prepared_.clear();
    for (const auto& b : det_boxes_) det_prepared_.emplace_back(b);
    const bool distance = options_.metric == AssociationMetric::center_distance;
    const bool giou = options_.metric == AssociationMetric::giou_3d;
    const Scalar tau = Scalar(options_.threshold);
    const Scalar max_cost = distance ? tau : -tau;
    // Reach: a track farther than this (BEV) from the box around all detections has no
    // admissible pair. Overlaps with a positive threshold need intersecting footprints: the two
    // circumradii. GIoU admits disjoint boxes, but only while GIoU >= tau > -1, and for disjoint
    // boxes GIoU <= (V_a + V_b) / (d (rho_a + rho_b) H) - 1 (detail::giou_3d_upper_bound), which
    // bounds d. Non-positive IoU thresholds (and tau <= -1 for GIoU) admit every pair.
    const bool giou_prune = giou && tau > Scalar(-1);
    const bool prune = distance || (!giou && tau > Scalar(0)) || giou_prune;
    // Slack for round-off: a pair is declared inadmissible only when clearly so.
    const Scalar slack = Scalar(1000) * std::numeric_limits<Scalar>::epsilon();
    Scalar lo_x = det_prepared_[0].center.x(), hi_x = lo_x, lo_z = det_prepared_[0].center.y(), hi_z = lo_z;
    Scalar reach(0), max_volume(0);
    Scalar min_inradius = det_prepared_[0].inradius, min_height = det_prepared_[0].height;
    for (std::size_t j = 0; j < nd; ++j) {
      const auto& d = det_prepared_[j];
      lo_x = min(lo_x, d.center.x());
      hi_x = max(hi_x, d.center.x());
      lo_z = min(lo_z, d.center.y());
      hi_z = max(hi_z, d.center.y());
      reach = max(reach, distance ? tau : d.radius);
      max_volume = max(max_volume, d.volume);
      min_inradius = min(min_inradius, d.inradius);
      min_height = min(min_height, d.height);
    }
    cand_rows_.clear();
    cost_.clear();
    for (std::size_t i = 0; i < tracks_.size(); ++i) {
      const auto& t = tracks_[i];
      const auto& tp = *t.prepared;
      if (prune) {
        Scalar r = distance ? reach : reach + tp.radius;
        if (giou_prune) {
          // Beyond both distances every detection is disjoint and its GIoU bound below tau.
          const Scalar apart = (tp.volume + max_volume) / ((Scalar(1) + tau) * (tp.inradius + min_inradius) *
                                                           max(tp.height, min_height));
          r = max(r, apart) * (Scalar(1) + slack);
        }
        const auto& c = tp.center;
        if (c.x() < lo_x - r || c.x() > hi_x + r || c.y() < lo_z - r || c.y() > hi_z + r) continue;
      }
      const std::size_t base = cost_.size();
      bool any = false;
      for (std::size_t j = 0; j < nd; ++j) {
        Scalar c(0);
        const Scalar bound = giou_prune ? detail::giou_3d_upper_bound(tp, det_prepared_[j]) : Scalar(1);
        if (bound < tau - slack) {
          c = -bound;  // inadmissible: -GIoU >= -bound > max_cost
        } else {
          c = pair_cost(t, j);
        }
        any = any || c <= max_cost;
        cost_.push_back(c);
      }
      if (any) {
        cand_rows_.push_back(static_cast<int>(i));
      } else {
        cost_.resize(base);
      }
    }
    if (cand_rows_.empty()) return;
    const Eigen::Map<const Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>> C(
        cost_.data(), static_cast<Eigen::Index>(cand_rows_.size()), static_cast<Eigen::Index>(nd));
    solver_.solve(C, max_cost, options_.assignment, pairs_);
    for (auto& p : pairs_) p.row = cand_rows_[static_cast<std::size_t>(p.row)];
  }

  /// AB3DMOT's association: the optimal assignment of the detections (rows) to every track
  /// (columns) on -overlap, the Hungarian step taken on the whole matrix, then the assigned pairs
  /// below the threshold undone. New tracks start, as AB3DMOT starts them, for the detections left
  /// unassigned in index order and then for the undone ones: which detections the assignment
  /// pairs with tracks they do not overlap is decided by the solver's tie-breaking, which
  /// LinearAssignment shares with scipy's linear_sum_assignment, so every pair stays in the
  /// matrix; pairs whose footprints are too far apart to overlap get 0 without an overlap test.
  void associate_then_gate() {
    pairs_.clear();
    births_.clear();
    const std::size_t nd = det_boxes_.size();
    const std::size_t nt = tracks_.size();
    if (nt == 0) {
      for (std::size_t k = 0; k < nd; ++k) births_.push_back(static_cast<int>(k));
      return;
    }
    if (nd == 0) return;
    det_prepared_.clear();
    for (const auto& b : det_boxes_) det_prepared_.emplace_back(b);
    cost_.assign(nd * nt, Scalar(0));
    for (std::size_t j = 0; j < nd; ++j) {
      const auto& d = det_prepared_[j];
      for (std::size_t i = 0; i < nt; ++i) {
        const auto& tp = *tracks_[i].prepared;
        const Scalar reach = tp.radius + d.radius;
        if ((tp.center - d.center).squaredNorm() < reach * reach) cost_[j * nt + i] = pair_cost(tracks_[i], j);
      }
    }
    const Eigen::Map<const Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>> C(
        cost_.data(), static_cast<Eigen::Index>(nd), static_cast<Eigen::Index>(nt));
    solver_.solve(C, Scalar(0), options_.assignment, assigned_);
    det_used_.assign(nd, 0);
    for (const auto& p : assigned_) det_used_[static_cast<std::size_t>(p.row)] = 1;
    for (std::size_t k = 0; k < nd; ++k) {
      if (!det_used_[k]) births_.push_back(static_cast<int>(k));
    }
    const Scalar gate = -Scalar(options_.threshold);
    for (const auto& p : assigned_) {  // sorted by detection
      if (C(p.row, p.col) <= gate) {
        pairs_.push_back({p.col, p.row});
      } else {
        births_.push_back(p.row);
      }
    }
  }

  TrackerOptions options_;
  TrackerStats stats_;
  typename Filter::StateMatrix Q_, P0_;
  typename Filter::MeasMatrix R_;
  std::vector<Track> tracks_;
  std::vector<Tracklet<Scalar>> finished_;
  int next_id_{1};
  int frame_{0};
  // Work buffers, reused across frames.
  std::vector<int> det_index_;
  std::vector<Box> det_boxes_;
  std::vector<detail::PreparedBox<Scalar>> det_prepared_;
  std::vector<Scalar> cost_;
  std::vector<int> cand_rows_;
  std::vector<char> det_used_;
  std::vector<AssignmentPair> pairs_;     ///< (track, detection) matches
  std::vector<AssignmentPair> assigned_;  ///< associate_then_gate: (detection, track) before the gate
  std::vector<int> births_;               ///< detections that start a track, in start order
  std::vector<TrackedObject<Scalar>> output_;
  LinearAssignment<Scalar> solver_;
};

}  // namespace badet::tracking
