// Post-processing of tracklets (paper Sec. 4.4 "Post-processing" and appendix "Inference
// details"): tracklet rescoring and interpolation of the frames a tracklet missed.
#pragma once

#include <algorithm>
#include <cstddef>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "badet/common/error.hpp"
#include "badet/geometry/box3d.hpp"
#include "badet/geometry/box_transform.hpp"
#include "badet/geometry/se3.hpp"

namespace badet {

/// One box of a tracklet in one frame, in that frame's camera coordinates.
struct TrackletBox {
  int frame{0};
  Box3D<double> box{};
  double score{0};
  bool interpolated{false};  ///< made by interpolate_tracklet, not observed
};

/// How rescore_tracklet sets the scores of a tracklet's boxes.
enum class RescoreRule {
  max,   ///< the tracklet's maximum score (Kang et al., T-CNN; the paper's appendix)
  mean,  ///< the mean score over the tracklet's boxes within RescoreOptions::half_window frames
  none,  ///< every box keeps its own score
};

/// The rule's name: "max", "mean" or "none".
inline const char* rescore_rule_name(RescoreRule rule) {
  switch (rule) {
    case RescoreRule::max: return "max";
    case RescoreRule::mean: return "mean";
    case RescoreRule::none: return "none";
  }
  return "none";
}

/// A rule by its name (rescore_rule_name); nullopt otherwise.
inline std::optional<RescoreRule> parse_rescore_rule(std::string_view name) {
  for (const RescoreRule r : {RescoreRule::max, RescoreRule::mean, RescoreRule::none}) {
    if (name == rescore_rule_name(r)) return r;
  }
  return std::nullopt;
}

/// The default is a local mean, not the paper's maximum: with an IoU-aware detector score (the
/// simulated detector's, docs/sim.md) a tracklet's maximum gives its worst frames the score of its
/// best, while a mean over nearby frames keeps the ranking by quality and averages out the
/// per-frame score noise (docs/pipeline.md, "Rescoring").
struct RescoreOptions {
  RescoreRule rule = RescoreRule::mean;
  /// For RescoreRule::mean: boxes at most this many frames apart share their scores (a negative
  /// value: the whole tracklet). 5 is the paper's tau, half a second at 10 Hz, and the online
  /// mode's default delay, so the online scores are the offline ones.
  int half_window = 5;
};

/// Tracklet rescoring. With RescoreRule::max (the paper's) every box takes the maximum score of
/// its tracklet: a tracklet seen confidently once is confident everywhere. With RescoreRule::mean
/// every box takes the mean score of the tracklet's boxes within half_window frames of its own.
/// Throws std::invalid_argument for a windowed mean over boxes not sorted by frame.
inline void rescore_tracklet(std::span<TrackletBox> boxes, const RescoreOptions& options = {}) {
  if (boxes.empty() || options.rule == RescoreRule::none) return;
  if (options.rule == RescoreRule::mean && options.half_window >= 0) {
    for (std::size_t k = 1; k < boxes.size(); ++k) {
      detail::require(boxes[k].frame >= boxes[k - 1].frame, "rescore_tracklet",
                      "boxes[" + std::to_string(k) + "].frame is before the previous box's (a windowed mean needs them sorted)");
    }
  }
  if (options.rule == RescoreRule::max) {
    double best = boxes[0].score;
    for (const auto& b : boxes) best = std::max(best, b.score);
    for (auto& b : boxes) b.score = best;
    return;
  }
  std::vector<double> prefix(boxes.size() + 1, 0.0);
  for (std::size_t k = 0; k < boxes.size(); ++k) prefix[k + 1] = prefix[k] + boxes[k].score;
  // The window [lo, hi) of box k; the prefix sums hold the original scores, so each box's new
  // score can be written at once.
  std::size_t lo = 0, hi = options.half_window < 0 ? boxes.size() : 0;
  for (std::size_t k = 0; k < boxes.size(); ++k) {
    if (options.half_window >= 0) {
      while (boxes[lo].frame < boxes[k].frame - options.half_window) ++lo;
      while (hi < boxes.size() && boxes[hi].frame <= boxes[k].frame + options.half_window) ++hi;
    }
    boxes[k].score = (prefix[hi] - prefix[lo]) / static_cast<double>(hi - lo);
  }
}

struct InterpolationOptions {
  /// Gaps of more than this many missing frames in a row are left empty: over a long gap the
  /// linear motion model is not trustworthy.
  int max_gap = 10;

  bool is_valid(std::string* why = nullptr) const {
    if (max_gap >= 0) return true;
    if (why != nullptr) *why = "max_gap must be >= 0";
    return false;
  }
};

/// Fills the frames a tracklet missed between two observations (paper appendix: "only the
/// nearest two observations are considered"): centre, size and yaw are interpolated linearly in
/// the world frame between the observation before and the one after, yaw along the shorter way
/// round (wrapped), and the box is moved back into the missed frame's camera coordinates. The
/// score of a filled box is the lower of the two neighbours' scores.
///
/// `boxes` must be sorted by strictly increasing frame. `T_world_cam` holds one ego pose per frame
/// of the sequence (indexed by frame number); pass an empty span to interpolate in camera
/// coordinates (no ego motion). Returns the observed and the filled boxes, sorted by frame.
/// Throws std::invalid_argument for unsorted frames, invalid boxes or missing poses.
inline std::vector<TrackletBox> interpolate_tracklet(std::span<const TrackletBox> boxes,
                                                     std::span<const SE3<double>> T_world_cam,
                                                     const InterpolationOptions& options = {}) {
  constexpr std::string_view where = "interpolate_tracklet";
  std::string why;
  const bool options_ok = options.is_valid(&why);
  detail::require(options_ok, where, "options: " + why);
  for (std::size_t k = 0; k < boxes.size(); ++k) {
    const std::string name = "boxes[" + std::to_string(k) + "]";
    boxes[k].box.validate(where, name + ".box.");
    detail::require(boxes[k].frame >= 0, where, name + ".frame must be >= 0");
    detail::require(k == 0 || boxes[k].frame > boxes[k - 1].frame, where,
                    name + ".frame must be greater than the previous frame (sorted, unique)");
    detail::require(T_world_cam.empty() || static_cast<std::size_t>(boxes[k].frame) < T_world_cam.size(), where,
                    name + ".frame has no pose in T_world_cam (" + std::to_string(T_world_cam.size()) + " poses)");
  }
  const auto to_world = [&](const TrackletBox& b) {
    return T_world_cam.empty() ? b.box : transform_box(T_world_cam[static_cast<std::size_t>(b.frame)], b.box);
  };
  std::vector<TrackletBox> out;
  out.reserve(boxes.size());
  for (std::size_t k = 0; k < boxes.size(); ++k) {
    out.push_back(boxes[k]);
    if (k + 1 == boxes.size()) break;
    const TrackletBox& a = boxes[k];
    const TrackletBox& b = boxes[k + 1];
    const int missing = b.frame - a.frame - 1;
    if (missing == 0 || missing > options.max_gap) continue;
    const Box3D<double> wa = to_world(a);
    const Box3D<double> wb = to_world(b);
    const double dyaw = heading_difference(wb.yaw, wa.yaw);
    for (int f = a.frame + 1; f < b.frame; ++f) {
      const double s = static_cast<double>(f - a.frame) / static_cast<double>(b.frame - a.frame);
      Box3D<double> w;
      w.center = (1 - s) * wa.center + s * wb.center;
      w.l = (1 - s) * wa.l + s * wb.l;
      w.w = (1 - s) * wa.w + s * wb.w;
      w.h = (1 - s) * wa.h + s * wb.h;
      w.yaw = wrap_angle(wa.yaw + s * dyaw);
      const Box3D<double> cam =
          T_world_cam.empty() ? w : transform_box(T_world_cam[static_cast<std::size_t>(f)].inverse(), w);
      out.push_back({f, cam, std::min(a.score, b.score), true});
    }
  }
  return out;
}

}  // namespace badet
