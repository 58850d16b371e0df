// 3D detection average precision (AP) and heading-weighted AP (APH) at 3D IoU thresholds, by
// distance band, with per-object pose errors: the first-stage and final tables of BA-Det (paper
// Table 3 reports AP and APH at IoU 0.7 and 0.5 for [0, 30), [30, 50), [50, inf) m on Waymo).
//
// Matching, per frame and threshold: detections in decreasing score order (ties: input order)
// each take the unmatched, non-ignored ground truth of highest 3D IoU (badet::iou_3d) if that IoU is
// >= the threshold (true positive); otherwise a detection that overlaps an ignored ground truth
// by >= the threshold is dropped (neither TP nor FP); otherwise it is a false positive. Matching
// is done once over all distances; then a TP counts in the band of its ground truth and an FP in
// the band of its own distance, and a band's recall is over its non-ignored ground truths. Distance
// is the bird's-eye-view range sqrt(x^2 + z^2) of the box centre in the camera frame.
//
// Integration (KITTI's 40-point rule, Simonelli et al. 2019): with the band's detections sorted by
// score, recall r_k = TP_k / N_gt and precision p_k = TP_k / k after the k-th,
//   AP = 1/40 sum_{i=1..40} max { p_k : r_k >= i / 40 }   (0 where no k reaches i / 40).
// APH is the same with p_k replaced by H_k / k, H_k the sum over the first k of the TPs' heading
// accuracy 1 - |wrap(yaw_det - yaw_gt)| / pi (Waymo's heading weight); recall stays unweighted.
// A band without ground truth has AP = APH = NaN.
//
// Pose errors: a separate greedy matching by score to the nearest unmatched non-ignored ground
// truth by BEV centre distance, within pose_gate_abs + pose_gate_rel * distance (so far objects
// with large depth errors, which have no IoU overlap, are still measured); errors are reported in
// the ground truth's band.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <limits>
#include <numbers>
#include <numeric>
#include <span>
#include <string>
#include <vector>

#include "badet/common/error.hpp"
#include "badet/geometry/box3d.hpp"
#include "badet/geometry/iou.hpp"
#include "badet/geometry/detection.hpp"

namespace badet::eval {

/// A ground-truth box for the evaluator (camera frame); `ignore`d boxes neither count as misses
/// nor make their detections false positives.
struct GroundTruthBox {
  Box3D<double> box;
  ObjectClass cls{ObjectClass::car};
  bool ignore{false};
};

/// Evaluation settings.
struct ApOptions {
  std::vector<double> iou_thresholds{0.7, 0.5};  ///< each in (0, 1]
  std::vector<double> band_edges{30, 50};        ///< increasing, > 0: bands [0, e0), [e0, e1), ..., [e_last, inf)
  bool match_class{false};  ///< true: a detection matches ground truth of its class only (false: Waymo's VEHICLE)
  int recall_points{40};    ///< the integration rule's recall points (KITTI: 40)
  double pose_gate_abs{2.0};  ///< m
  double pose_gate_rel{0.1};  ///< per m of the ground truth's distance

  bool is_valid(std::string* why = nullptr) const {
    const auto fail = [why](const char* msg) {
      if (why != nullptr) *why = msg;
      return false;
    };
    if (iou_thresholds.empty()) return fail("iou_thresholds must not be empty");
    for (const double t : iou_thresholds) {
      if (!(t > 0 && t <= 1)) return fail("iou_thresholds must be in (0, 1]");
    }
    for (std::size_t i = 0; i < band_edges.size(); ++i) {
      if (!(band_edges[i] > 0) || !std::isfinite(band_edges[i])) return fail("band_edges must be finite and > 0");
      if (i > 0 && !(band_edges[i] > band_edges[i - 1])) return fail("band_edges must increase");
    }
    if (recall_points < 1 || recall_points > 10000) return fail("recall_points must be in [1, 10000]");
    if (!(pose_gate_abs >= 0) || !(pose_gate_rel >= 0) || !std::isfinite(pose_gate_abs) || !std::isfinite(pose_gate_rel)) {
      return fail("pose gates must be finite and >= 0");
    }
    return true;
  }

  void validate(std::string_view where) const {
    std::string why;
    const bool ok = is_valid(&why);
    badet::detail::require(ok, where, "options: " + why);
  }
};

/// Pose errors of matched detections (detection minus ground truth, camera frame).
struct PoseErrors {
  int count{0};
  double depth_abs_mean{std::numeric_limits<double>::quiet_NaN()};    ///< mean |dz|, m
  double depth_abs_median{std::numeric_limits<double>::quiet_NaN()};  ///< median |dz|, m
  double depth_rel_mean{std::numeric_limits<double>::quiet_NaN()};    ///< mean |dz| / z_gt
  double depth_mean{std::numeric_limits<double>::quiet_NaN()};        ///< mean dz (bias), m
  double lateral_abs_mean{std::numeric_limits<double>::quiet_NaN()};  ///< mean |dx|, m
  double yaw_abs_mean{std::numeric_limits<double>::quiet_NaN()};      ///< mean |wrap(dyaw)|, rad (flips included)
  double yaw_abs_median{std::numeric_limits<double>::quiet_NaN()};    ///< median, rad
  double flip_rate{std::numeric_limits<double>::quiet_NaN()};         ///< share with |dyaw| > pi / 2
  double l_abs_mean{std::numeric_limits<double>::quiet_NaN()};        ///< mean |dl|, m
  double w_abs_mean{std::numeric_limits<double>::quiet_NaN()};        ///< mean |dw|, m
  double h_abs_mean{std::numeric_limits<double>::quiet_NaN()};        ///< mean |dh|, m
};

/// Results of one distance band (or of all distances).
struct BandResult {
  double lo{0};                                         ///< m, inclusive
  double hi{std::numeric_limits<double>::infinity()};  ///< m, exclusive
  int num_gt{0};                                        ///< non-ignored ground truths
  std::vector<double> ap, aph;  ///< per threshold, in [0, 1] (NaN without ground truth)
  std::vector<int> tp, fp;      ///< per threshold, over all scores
  /// Per threshold, the precision-recall curve the AP integrates: (recall, precision) after each
  /// detection in descending score order (empty without ground truth).
  std::vector<std::vector<double>> recall, precision;
  PoseErrors pose;
};

/// All results: per threshold (in ApOptions order) and band.
struct ApResult {
  std::vector<double> iou_thresholds;
  std::vector<BandResult> bands;  ///< one per band, nearest first
  BandResult overall;             ///< all distances
  int num_frames{0};
  int num_detections{0};
};

/// The interpolated precision max { p_k : r_k >= r } of a precision-recall curve given as points
/// (r_k, p_k) in detection order (r non-decreasing), at each recall r of `at` (non-decreasing). A
/// recall is reached when r_k >= r - 1e-12 (so 1/3 + 1/3 + 1/3 reaches 1); the result stops at the
/// first recall of `at` the curve does not reach, so it may be shorter than `at`.
inline std::vector<double> interpolated_precision(std::span<const double> recall, std::span<const double> precision,
                                                  std::span<const double> at) {
  badet::detail::require(recall.size() == precision.size(), "interpolated_precision",
                         "recall and precision must have the same size");
  // Suffix maxima of precision.
  std::vector<double> best(precision.size() + 1, 0.0);
  for (std::size_t k = precision.size(); k-- > 0;) best[k] = std::max(best[k + 1], precision[k]);
  std::vector<double> out;
  out.reserve(at.size());
  std::size_t k = 0;
  for (const double r : at) {
    while (k < recall.size() && recall[k] < r - 1e-12) ++k;
    if (k == recall.size()) break;
    out.push_back(best[k]);
  }
  return out;
}

/// The KITTI-style interpolated AP of a precision-recall curve given as points (r_k, p_k) in
/// detection order (r non-decreasing): 1/R sum_{i=1..R} max { p_k : r_k >= i / R }
/// (interpolated_precision at i / R; recalls the curve does not reach count 0).
inline double interpolated_ap(std::span<const double> recall, std::span<const double> precision, int recall_points = 40) {
  badet::detail::require(recall.size() == precision.size(), "interpolated_ap", "recall and precision must have the same size");
  badet::detail::require(recall_points >= 1, "interpolated_ap", "recall_points must be >= 1");
  std::vector<double> at(static_cast<std::size_t>(recall_points));
  for (int i = 1; i <= recall_points; ++i) at[static_cast<std::size_t>(i - 1)] = static_cast<double>(i) / recall_points;
  double sum = 0;
  for (const double p : interpolated_precision(recall, precision, at)) sum += p;
  return sum / recall_points;
}

/// Accumulates frames of detections and ground truth; result() computes AP, APH and pose errors.
class ApEvaluator {
 public:
  explicit ApEvaluator(const ApOptions& options = {}) : options_(options) {
    options_.validate("ApEvaluator");
    entries_.resize(options_.iou_thresholds.size());
    num_gt_.assign(num_bands(), 0);
    pose_.resize(num_bands());
  }

  const ApOptions& options() const { return options_; }

  /// Adds one frame. Throws std::invalid_argument (naming e.g. "detections[2].box3d.w") for a
  /// non-finite or degenerate box or a non-finite score; nothing is added then.
  void add_frame(std::span<const Detection> detections, std::span<const GroundTruthBox> ground_truth) {
    constexpr std::string_view where = "ApEvaluator::add_frame";
    for (std::size_t i = 0; i < detections.size(); ++i) {
      const std::string name = "detections[" + std::to_string(i) + "].";
      detections[i].box3d.validate(where, name + "box3d.");
      badet::detail::require_finite(detections[i].score, where, name + "score");
    }
    for (std::size_t j = 0; j < ground_truth.size(); ++j) {
      ground_truth[j].box.validate(where, "ground_truth[" + std::to_string(j) + "].box.");
    }
    const std::size_t nd = detections.size();
    const std::size_t ng = ground_truth.size();
    std::vector<std::size_t> order(nd);
    std::iota(order.begin(), order.end(), std::size_t{0});
    std::stable_sort(order.begin(), order.end(),
                     [&](std::size_t a, std::size_t b) { return detections[a].score > detections[b].score; });
    std::vector<double> iou(nd * ng, 0.0);
    for (std::size_t i = 0; i < nd; ++i) {
      for (std::size_t j = 0; j < ng; ++j) {
        const bool same = !options_.match_class || detections[i].cls == ground_truth[j].cls;
        iou[i * ng + j] = same ? iou_3d(detections[i].box3d, ground_truth[j].box) : 0.0;
      }
    }
    for (const auto& g : ground_truth) {
      if (!g.ignore) ++num_gt_[band_of(distance(g.box))];
    }
    for (std::size_t t = 0; t < options_.iou_thresholds.size(); ++t) {
      const double thr = options_.iou_thresholds[t];
      std::vector<bool> taken(ng, false);
      for (const std::size_t i : order) {
        std::size_t best = ng;
        double best_iou = -1;
        bool hits_ignored = false;
        for (std::size_t j = 0; j < ng; ++j) {
          const double v = iou[i * ng + j];
          if (v < thr) continue;
          if (ground_truth[j].ignore) {
            hits_ignored = true;
          } else if (!taken[j] && v > best_iou) {
            best_iou = v;
            best = j;
          }
        }
        Entry e;
        e.score = detections[i].score;
        if (best < ng) {
          taken[best] = true;
          e.tp = true;
          e.heading = 1.0 - std::abs(heading_difference(detections[i].box3d.yaw, ground_truth[best].box.yaw)) / std::numbers::pi;
          e.band = band_of(distance(ground_truth[best].box));
        } else if (hits_ignored) {
          continue;
        } else {
          e.band = band_of(distance(detections[i].box3d));
        }
        entries_[t].push_back(e);
      }
    }
    add_pose_errors(detections, ground_truth, order);
    ++num_frames_;
    num_detections_ += static_cast<int>(nd);
  }

  /// AP, APH, counts and pose errors over the frames added so far.
  ApResult result() const {
    ApResult r;
    r.iou_thresholds = options_.iou_thresholds;
    r.num_frames = num_frames_;
    r.num_detections = num_detections_;
    const std::size_t nb = num_bands();
    for (std::size_t b = 0; b <= nb; ++b) {
      BandResult br;
      const bool all = b == nb;
      br.lo = all || b == 0 ? 0.0 : options_.band_edges[b - 1];
      br.hi = all || b == nb - 1 ? std::numeric_limits<double>::infinity() : options_.band_edges[b];
      br.num_gt = all ? std::accumulate(num_gt_.begin(), num_gt_.end(), 0) : num_gt_[b];
      for (std::size_t t = 0; t < entries_.size(); ++t) {
        std::vector<Entry> es;
        for (const auto& e : entries_[t]) {
          if (all || e.band == b) es.push_back(e);
        }
        std::stable_sort(es.begin(), es.end(), [](const Entry& x, const Entry& y) { return x.score > y.score; });
        std::vector<double> rec, prec, prec_h;
        double tp = 0, h = 0;
        int fp = 0;
        for (std::size_t k = 0; k < es.size(); ++k) {
          if (es[k].tp) {
            tp += 1;
            h += es[k].heading;
          } else {
            ++fp;
          }
          const double n = static_cast<double>(k + 1);
          rec.push_back(br.num_gt > 0 ? tp / br.num_gt : 0.0);
          prec.push_back(tp / n);
          prec_h.push_back(h / n);
        }
        const double nan = std::numeric_limits<double>::quiet_NaN();
        br.ap.push_back(br.num_gt > 0 ? interpolated_ap(rec, prec, options_.recall_points) : nan);
        br.aph.push_back(br.num_gt > 0 ? interpolated_ap(rec, prec_h, options_.recall_points) : nan);
        br.tp.push_back(static_cast<int>(tp));
        br.fp.push_back(fp);
        if (br.num_gt == 0) {
          rec.clear();
          prec.clear();
        }
        br.recall.push_back(std::move(rec));
        br.precision.push_back(std::move(prec));
      }
      std::vector<PoseSample> ps;
      for (std::size_t k = 0; k < nb; ++k) {
        if (all || k == b) ps.insert(ps.end(), pose_[k].begin(), pose_[k].end());
      }
      br.pose = summarise(ps);
      if (all) {
        r.overall = br;
      } else {
        r.bands.push_back(br);
      }
    }
    return r;
  }

  void reset() {
    for (auto& e : entries_) e.clear();
    num_gt_.assign(num_bands(), 0);
    for (auto& p : pose_) p.clear();
    num_frames_ = 0;
    num_detections_ = 0;
  }

  /// BEV distance sqrt(x^2 + z^2) of a camera-frame box centre, the band criterion.
  static double distance(const Box3D<double>& b) { return std::hypot(b.center.x(), b.center.z()); }

 private:
  struct Entry {
    double score{0};
    bool tp{false};
    double heading{0};
    std::size_t band{0};
  };
  struct PoseSample {
    double dz, z, dx, dyaw, dl, dw, dh;
  };

  std::size_t num_bands() const { return options_.band_edges.size() + 1; }

  std::size_t band_of(double d) const {
    std::size_t b = 0;
    while (b < options_.band_edges.size() && d >= options_.band_edges[b]) ++b;
    return b;
  }

  void add_pose_errors(std::span<const Detection> dets, std::span<const GroundTruthBox> gts,
                       const std::vector<std::size_t>& order) {
    std::vector<bool> taken(gts.size(), false);
    for (const std::size_t i : order) {
      const auto& d = dets[i].box3d;
      std::size_t best = gts.size();
      double best_dist = std::numeric_limits<double>::infinity();
      for (std::size_t j = 0; j < gts.size(); ++j) {
        if (gts[j].ignore || taken[j]) continue;
        if (options_.match_class && dets[i].cls != gts[j].cls) continue;
        const auto& g = gts[j].box;
        const double dist = std::hypot(d.center.x() - g.center.x(), d.center.z() - g.center.z());
        if (dist <= options_.pose_gate_abs + options_.pose_gate_rel * distance(g) && dist < best_dist) {
          best_dist = dist;
          best = j;
        }
      }
      if (best == gts.size()) continue;
      taken[best] = true;
      const auto& g = gts[best].box;
      pose_[band_of(distance(g))].push_back({d.center.z() - g.center.z(), g.center.z(), d.center.x() - g.center.x(),
                                             heading_difference(d.yaw, g.yaw), d.l - g.l, d.w - g.w, d.h - g.h});
    }
  }

  static double median(std::vector<double> v) {
    if (v.empty()) return std::numeric_limits<double>::quiet_NaN();
    const std::size_t m = v.size() / 2;
    std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(m), v.end());
    const double hi = v[m];
    if (v.size() % 2 == 1) return hi;
    return 0.5 * (hi + *std::max_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(m)));
  }

  static PoseErrors summarise(const std::vector<PoseSample>& ps) {
    PoseErrors e;
    e.count = static_cast<int>(ps.size());
    if (ps.empty()) return e;
    const double n = static_cast<double>(ps.size());
    double adz = 0, rdz = 0, dz = 0, adx = 0, ayaw = 0, flips = 0, al = 0, aw = 0, ah = 0;
    std::vector<double> vz, vyaw;
    for (const auto& p : ps) {
      adz += std::abs(p.dz);
      rdz += std::abs(p.dz) / std::max(p.z, 1e-9);
      dz += p.dz;
      adx += std::abs(p.dx);
      ayaw += std::abs(p.dyaw);
      flips += std::abs(p.dyaw) > std::numbers::pi / 2 ? 1 : 0;
      al += std::abs(p.dl);
      aw += std::abs(p.dw);
      ah += std::abs(p.dh);
      vz.push_back(std::abs(p.dz));
      vyaw.push_back(std::abs(p.dyaw));
    }
    e.depth_abs_mean = adz / n;
    e.depth_abs_median = median(vz);
    e.depth_rel_mean = rdz / n;
    e.depth_mean = dz / n;
    e.lateral_abs_mean = adx / n;
    e.yaw_abs_mean = ayaw / n;
    e.yaw_abs_median = median(vyaw);
    e.flip_rate = flips / n;
    e.l_abs_mean = al / n;
    e.w_abs_mean = aw / n;
    e.h_abs_mean = ah / n;
    return e;
  }

  ApOptions options_;
  std::vector<std::vector<Entry>> entries_;  ///< per threshold
  std::vector<int> num_gt_;                  ///< per band
  std::vector<std::vector<PoseSample>> pose_;  ///< per band
  int num_frames_{0};
  int num_detections_{0};
};

}  // namespace badet::eval
