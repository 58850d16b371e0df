// CLEAR-MOT evaluation of tracking results with the rules of the KITTI tracking devkit
// (evaluate_tracking.py) as AB3DMOT extends it to 3D (3D IoU matching, sAMOTA / AMOTA over
// recall steps). Every rule is written down in docs/tracking.md; in short, per frame:
//   - ground truth of the evaluated class and of its neighbour classes (Van for Car) is matched
//     to the tracker boxes of the class by optimal assignment on overlap >= min_overlap;
//   - a ground-truth box of a neighbour class, truncated above max_truncation or occluded above
//     max_occlusion is ignored: unmatched it is no miss, matched its tracker box is neither a true
//     nor a false positive;
//   - an unmatched tracker box of min_height pixels or less, or lying more than
//     dontcare_min_overlap (share of its own area) inside a DontCare region, is no false positive.
// ID switches, fragmentations and MT / PT / ML follow the devkit's per-trajectory pass.
#pragma once

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstddef>
#include <limits>
#include <map>
#include <optional>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "badet/common/error.hpp"
#include "badet/eval/hota.hpp"
#include "badet/eval/kitti_io.hpp"
#include "badet/geometry/iou.hpp"
#include "badet/tracking/assignment.hpp"

namespace badet::eval {

/// The overlap that decides whether a tracker box matches a ground-truth box.
enum class MotOverlap { iou_3d, iou_bev, iou_2d };

inline std::optional<MotOverlap> parse_mot_overlap(std::string_view name) {
  if (name == "iou_3d") return MotOverlap::iou_3d;
  if (name == "iou_bev") return MotOverlap::iou_bev;
  if (name == "iou_2d") return MotOverlap::iou_2d;
  return std::nullopt;
}

/// Evaluation rules. Defaults: KITTI devkit values, with AB3DMOT's 3D IoU at 0.25.
struct ClearMotOptions {
  std::string object_class = "Car";                ///< evaluated class (case-insensitive)
  std::vector<std::string> neighbour_classes{"Van"};  ///< ground truth neither missed nor a false positive
  MotOverlap overlap = MotOverlap::iou_3d;
  double min_overlap = 0.25;          ///< a pair matches when overlap >= min_overlap
  double max_truncation = 0;          ///< ground truth truncated above this is ignored
  int max_occlusion = 2;              ///< ground truth occluded above this is ignored
  double min_height = 25;             ///< unmatched tracker boxes this high (px) or less are ignored
  double dontcare_min_overlap = 0.5;  ///< unmatched tracker boxes more than this inside DontCare are ignored
  int recall_steps = 40;              ///< sAMOTA / AMOTA recall steps 1/L, 2/L, ..., 1
  /// Also compute HOTA (eval/hota.hpp) on the boxes CLEAR MOT evaluates, with the overlap as the
  /// similarity. evaluate_kitti_mot computes it for `all` and `best` only.
  bool hota = true;

  bool is_valid(std::string* why = nullptr) const {
    auto fail = [&](const char* msg) {
      if (why != nullptr) *why = msg;
      return false;
    };
    if (object_class.empty()) return fail("object_class must not be empty");
    if (!(min_overlap > 0 && min_overlap <= 1)) return fail("min_overlap must be in (0, 1]");
    if (!std::isfinite(max_truncation)) return fail("max_truncation must be finite");
    if (!std::isfinite(min_height)) return fail("min_height must be finite");
    if (!(dontcare_min_overlap >= 0 && dontcare_min_overlap <= 1)) return fail("dontcare_min_overlap must be in [0, 1]");
    if (recall_steps < 1) return fail("recall_steps must be >= 1");
    return true;
  }
};

/// One sequence to evaluate: its ground truth (label_02 rows, DontCare included) and the tracker's
/// result rows. Frames run from 0 to max(num_frames, last frame + 1) - 1.
struct MotSequence {
  std::string name;
  int num_frames{0};
  std::vector<KittiLabel> ground_truth;
  std::vector<KittiTrackingResult> results;
};

/// CLEAR-MOT counts and metrics of one evaluation.
struct ClearMotResult {
  long num_gt{0};            ///< evaluated (non-ignored) ground-truth boxes
  long num_tracker{0};       ///< tracker boxes of the class above the score threshold
  long tp{0};
  long fp{0};
  long fn{0};
  long id_switches{0};
  long fragments{0};
  long ignored_gt{0};        ///< ground-truth boxes ignored (neighbour class, truncation, occlusion)
  long ignored_tp{0};        ///< tracker boxes matched to ignored ground truth (neither TP nor FP)
  long ignored_tracker{0};   ///< unmatched tracker boxes ignored (height, DontCare)
  double overlap_sum{0};     ///< sum of the overlap of the true positives
  int trajectories{0};       ///< ground-truth trajectories not ignored throughout
  int mostly_tracked{0};     ///< tracked in more than 80% of their evaluated frames
  int partly_tracked{0};
  int mostly_lost{0};        ///< tracked in less than 20%
  double mota{0};            ///< 1 - (fn + fp + id_switches) / num_gt
  double moda{0};            ///< 1 - (fn + fp) / num_gt
  double motp{0};            ///< overlap_sum / tp
  double precision{0};
  double recall{0};
  double f1{0};
  double smota{0};           ///< at the recall target r: clamp(1 - (fn + fp + ids - (1 - r) num_gt) / (r num_gt), 0, 1)
  double recall_target{1};
  double score_threshold{-std::numeric_limits<double>::infinity()};
  std::optional<HotaResult> hota;  ///< with ClearMotOptions::hota
};

/// The full KITTI / AB3DMOT protocol: all boxes, then one evaluation per recall step.
struct KittiMotSummary {
  ClearMotResult all;              ///< every tracker box (no score threshold)
  ClearMotResult best;             ///< at the step threshold of the highest MOTA (AB3DMOT's reported MOTA)
  double samota{0};                ///< mean over the L recall steps of sMOTA (unreached steps count 0)
  double amota{0};                 ///< mean over the L steps of MOTA (unreached steps count 0)
  double amotp{0};                 ///< mean over the L steps of MOTP (unreached steps count 0)
  std::vector<double> recalls;     ///< recall target of each reached step
  std::vector<double> thresholds;  ///< track-score threshold of each step
  std::vector<double> motas;
  std::vector<double> smotas;
};

namespace detail {

inline std::string lower(std::string_view s) {
  std::string out(s);
  for (auto& c : out) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return out;
}

/// Intersection of two image boxes over the area of `a` (the devkit's boxoverlap(a, b, "a")).
inline double overlap_of_a(const Box2D<double>& a, const Box2D<double>& b) {
  const double w = std::min(a.x2, b.x2) - std::max(a.x1, b.x1);
  const double h = std::min(a.y2, b.y2) - std::max(a.y1, b.y1);
  if (w <= 0 || h <= 0) return 0;
  const double area = a.area();
  return area > 0 ? w * h / area : 0;
}

inline void finish_metrics(ClearMotResult& r, double recall_target) {
  r.recall_target = recall_target;
  const auto ngt = static_cast<double>(r.num_gt);
  if (r.tp + r.fp > 0 && r.tp + r.fn > 0) {
    r.precision = static_cast<double>(r.tp) / static_cast<double>(r.tp + r.fp);
    r.recall = static_cast<double>(r.tp) / static_cast<double>(r.tp + r.fn);
  }
  r.f1 = r.precision + r.recall > 0 ? 2 * r.precision * r.recall / (r.precision + r.recall) : 0;
  const auto errors = static_cast<double>(r.fn + r.fp + r.id_switches);
  if (r.num_gt > 0) {
    r.mota = 1 - errors / ngt;
    r.moda = 1 - static_cast<double>(r.fn + r.fp) / ngt;
    r.smota = std::clamp(1 - (errors - (1 - recall_target) * ngt) / (recall_target * ngt), 0.0, 1.0);
  } else {
    r.mota = r.moda = r.smota = -std::numeric_limits<double>::infinity();
  }
  r.motp = r.tp > 0 ? r.overlap_sum / static_cast<double>(r.tp) : 0;
}

inline double mot_overlap(const KittiLabel& g, const KittiTrackingResult& t, MotOverlap m) {
  switch (m) {
    case MotOverlap::iou_3d: return badet::detail::iou_3d_prepared(badet::detail::PreparedBox<double>(g.box3d), badet::detail::PreparedBox<double>(t.box3d));
    case MotOverlap::iou_bev: return badet::detail::iou_bev_prepared(badet::detail::PreparedBox<double>(g.box3d), badet::detail::PreparedBox<double>(t.box3d));
    case MotOverlap::iou_2d: return iou_2d(g.box2d, t.box2d);
  }
  return 0;
}

inline void validate_sequences(std::span<const MotSequence> seqs, const ClearMotOptions& options) {
  constexpr std::string_view where = "evaluate_clear_mot";
  std::string why;
  const bool valid = options.is_valid(&why);
  badet::detail::require(valid, where, "options: " + why);
  for (std::size_t s = 0; s < seqs.size(); ++s) {
    const std::string p = "sequences[" + std::to_string(s) + "].";
    badet::detail::require(seqs[s].num_frames >= 0, where, p + "num_frames must be >= 0");
    for (std::size_t i = 0; i < seqs[s].ground_truth.size(); ++i) {
      const auto& g = seqs[s].ground_truth[i];
      const std::string q = p + "ground_truth[" + std::to_string(i) + "].";
      badet::detail::require(g.frame >= 0, where, q + "frame must be >= 0");
      g.box2d.validate(where, q + "box2d.");
      if (!g.is_dont_care()) g.box3d.validate(where, q + "box3d.");
    }
    for (std::size_t i = 0; i < seqs[s].results.size(); ++i) {
      const auto& t = seqs[s].results[i];
      const std::string q = p + "results[" + std::to_string(i) + "].";
      badet::detail::require(t.frame >= 0, where, q + "frame must be >= 0");
      badet::detail::require_finite(t.score, where, q + "score");
      t.box2d.validate(where, q + "box2d.");
      t.box3d.validate(where, q + "box3d.");
    }
  }
}

}  // namespace detail

/// CLEAR-MOT over the sequences with the tracker boxes of tracks whose mean score (over the
/// track's boxes in its sequence) is at least `score_threshold`; sMOTA at `recall_target`. When
/// `tp_track_scores` is non-null, the track score of every matched tracker box (true positives
/// and matches to ignored ground truth, as AB3DMOT collects them) is appended to it.
/// Throws std::invalid_argument for invalid options or boxes, naming them.
inline ClearMotResult evaluate_clear_mot(std::span<const MotSequence> sequences, const ClearMotOptions& options,
                                         double score_threshold = -std::numeric_limits<double>::infinity(),
                                         double recall_target = 1.0, std::vector<double>* tp_track_scores = nullptr) {
  detail::validate_sequences(sequences, options);
  badet::detail::require(recall_target > 0 && recall_target <= 1, "evaluate_clear_mot", "recall_target must be in (0, 1]");
  const std::string cls = detail::lower(options.object_class);
  std::vector<std::string> neighbours;
  for (const auto& n : options.neighbour_classes) neighbours.push_back(detail::lower(n));
  auto is_neighbour = [&](const std::string& t) {
    return std::find(neighbours.begin(), neighbours.end(), t) != neighbours.end();
  };

  ClearMotResult r;
  r.score_threshold = score_threshold;
  std::optional<HotaAccumulator> hota_acc;
  if (options.hota) hota_acc.emplace();
  HotaAccumulator* hota = hota_acc ? &*hota_acc : nullptr;
  tracking::LinearAssignment<double> solver;
  std::vector<tracking::AssignmentPair> pairs;
  Eigen::MatrixXd cost;
  for (const auto& seq : sequences) {
    int frames = seq.num_frames;
    for (const auto& g : seq.ground_truth) frames = std::max(frames, g.frame + 1);
    for (const auto& t : seq.results) frames = std::max(frames, t.frame + 1);
    const auto nf = static_cast<std::size_t>(frames);

    // Track scores: the mean score of each track's boxes of the class.
    std::map<int, std::pair<double, int>> sums;
    for (const auto& t : seq.results) {
      if (detail::lower(t.type) != cls) continue;
      auto& s = sums[t.track_id];
      s.first += t.score;
      ++s.second;
    }
    std::map<int, double> track_score;
    for (const auto& [id, s] : sums) track_score[id] = s.first / s.second;

    std::vector<std::vector<std::size_t>> gt(nf), dc(nf), trk(nf);
    std::vector<char> gt_neighbour(seq.ground_truth.size(), 0);
    for (std::size_t i = 0; i < seq.ground_truth.size(); ++i) {
      const auto& g = seq.ground_truth[i];
      const std::string type = detail::lower(g.type);
      const auto f = static_cast<std::size_t>(g.frame);
      if (g.is_dont_care()) {
        dc[f].push_back(i);
      } else if (type == cls || is_neighbour(type)) {
        gt[f].push_back(i);
        gt_neighbour[i] = type != cls ? 1 : 0;
      }
    }
    for (std::size_t i = 0; i < seq.results.size(); ++i) {
      const auto& t = seq.results[i];
      if (detail::lower(t.type) != cls || track_score[t.track_id] < score_threshold) continue;
      trk[static_cast<std::size_t>(t.frame)].push_back(i);
    }

    // Per ground-truth track: the tracker id matched in each frame it is present (-1: none),
    // and whether it is ignored there.
    std::map<int, std::vector<int>> traj;
    std::map<int, std::vector<char>> traj_ignored;
    // HOTA on what CLEAR MOT evaluates: ignored ground truth, the tracker boxes matched to it and
    // the ignored unmatched tracker boxes are left out; ids made dense per sequence.
    HotaSequence hota_seq;
    std::map<int, int> hota_gt_id, hota_tracker_id;
    auto dense = [](std::map<int, int>& ids, int id) { return ids.emplace(id, static_cast<int>(ids.size())).first->second; };
    std::vector<int> hota_rows, hota_cols;
    for (std::size_t f = 0; f < nf; ++f) {
      const auto& g = gt[f];
      const auto& t = trk[f];
      r.num_tracker += static_cast<long>(t.size());
      cost.resize(static_cast<Eigen::Index>(g.size()), static_cast<Eigen::Index>(t.size()));
      for (std::size_t i = 0; i < g.size(); ++i) {
        for (std::size_t j = 0; j < t.size(); ++j) {
          cost(static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(j)) =
              -detail::mot_overlap(seq.ground_truth[g[i]], seq.results[t[j]], options.overlap);
        }
      }
      solver.solve(cost, -options.min_overlap, tracking::AssignmentMethod::optimal, pairs);
      std::vector<int> gt_match(g.size(), -1);
      std::vector<char> trk_matched(t.size(), 0);
      for (const auto& p : pairs) {
        gt_match[static_cast<std::size_t>(p.row)] = p.col;
        trk_matched[static_cast<std::size_t>(p.col)] = 1;
      }
      std::vector<char> trk_kept(t.size(), 1);
      hota_rows.clear();
      for (std::size_t i = 0; i < g.size(); ++i) {
        const auto& gg = seq.ground_truth[g[i]];
        const bool ignored = gt_neighbour[g[i]] || gg.truncated > options.max_truncation ||
                             gg.occluded > options.max_occlusion;
        const int j = gt_match[i];
        if (ignored && j >= 0) trk_kept[static_cast<std::size_t>(j)] = 0;
        if (!ignored) hota_rows.push_back(static_cast<int>(i));
        if (j >= 0 && tp_track_scores != nullptr) {
          tp_track_scores->push_back(track_score[seq.results[t[static_cast<std::size_t>(j)]].track_id]);
        }
        if (ignored) {
          ++r.ignored_gt;
          if (j >= 0) ++r.ignored_tp;
        } else {
          ++r.num_gt;
          if (j >= 0) {
            ++r.tp;
            r.overlap_sum -= cost(static_cast<Eigen::Index>(i), j);
          } else {
            ++r.fn;
          }
        }
        traj[gg.track_id].push_back(j >= 0 ? seq.results[t[static_cast<std::size_t>(j)]].track_id : -1);
        traj_ignored[gg.track_id].push_back(ignored ? 1 : 0);
      }
      for (std::size_t j = 0; j < t.size(); ++j) {
        if (trk_matched[j]) continue;
        const auto& tt = seq.results[t[j]];
        bool ignored = std::abs(tt.box2d.y2 - tt.box2d.y1) <= options.min_height;
        for (std::size_t d = 0; d < dc[f].size() && !ignored; ++d) {
          ignored = detail::overlap_of_a(tt.box2d, seq.ground_truth[dc[f][d]].box2d) > options.dontcare_min_overlap;
        }
        if (ignored) {
          ++r.ignored_tracker;
          trk_kept[j] = 0;
        } else {
          ++r.fp;
        }
      }
      if (hota != nullptr) {
        hota_cols.clear();
        for (std::size_t j = 0; j < t.size(); ++j) {
          if (trk_kept[j]) hota_cols.push_back(static_cast<int>(j));
        }
        HotaFrame hf;
        hf.similarity.resize(static_cast<Eigen::Index>(hota_rows.size()), static_cast<Eigen::Index>(hota_cols.size()));
        for (std::size_t a = 0; a < hota_rows.size(); ++a) {
          hf.gt_ids.push_back(dense(hota_gt_id, seq.ground_truth[g[static_cast<std::size_t>(hota_rows[a])]].track_id));
          for (std::size_t b = 0; b < hota_cols.size(); ++b) {
            hf.similarity(static_cast<Eigen::Index>(a), static_cast<Eigen::Index>(b)) =
                std::clamp(-cost(hota_rows[a], hota_cols[b]), 0.0, 1.0);
          }
        }
        for (const int b : hota_cols) hf.tracker_ids.push_back(dense(hota_tracker_id, seq.results[t[static_cast<std::size_t>(b)]].track_id));
        hota_seq.frames.push_back(std::move(hf));
      }
    }

    if (hota != nullptr) {
      hota_seq.num_gt_ids = static_cast<int>(hota_gt_id.size());
      hota_seq.num_tracker_ids = static_cast<int>(hota_tracker_id.size());
      hota->add(hota_seq);
    }

    // The devkit's trajectory pass: ID switches, fragmentations, MT / PT / ML.
    for (const auto& [id, g] : traj) {
      const auto& ign = traj_ignored[id];
      if (std::all_of(ign.begin(), ign.end(), [](char c) { return c != 0; })) continue;
      ++r.trajectories;
      if (std::all_of(g.begin(), g.end(), [](int v) { return v == -1; })) {
        ++r.mostly_lost;
        continue;
      }
      int last_id = g[0];
      int tracked = g[0] >= 0 ? 1 : 0;
      const std::size_t n = g.size();
      for (std::size_t f = 1; f < n; ++f) {
        if (ign[f]) {
          last_id = -1;
          continue;
        }
        if (last_id != g[f] && last_id != -1 && g[f] != -1 && g[f - 1] != -1) ++r.id_switches;
        if (f < n - 1 && g[f - 1] != g[f] && last_id != -1 && g[f] != -1 && g[f + 1] != -1) ++r.fragments;
        if (g[f] != -1) {
          ++tracked;
          last_id = g[f];
        }
      }
      if (n > 1 && g[n - 2] != g[n - 1] && last_id != -1 && g[n - 1] != -1 && !ign[n - 1]) ++r.fragments;
      const auto evaluated = static_cast<double>(std::count(ign.begin(), ign.end(), 0));
      const double ratio = tracked / evaluated;
      if (ratio > 0.8) {
        ++r.mostly_tracked;
      } else if (ratio < 0.2) {
        ++r.mostly_lost;
      } else {
        ++r.partly_tracked;
      }
    }
  }
  detail::finish_metrics(r, recall_target);
  if (hota != nullptr) r.hota = hota->result();
  return r;
}

/// AB3DMOT's choice of score thresholds: with the true-positive scores sorted in descending
/// order, the score at which the recall (rank / num_gt) is nearest to each step k / L. Returns
/// (recall target, threshold) for k = 1, 2, ... as far as the scores reach.
inline std::vector<std::pair<double, double>> recall_step_thresholds(std::vector<double> scores, long num_gt,
                                                                     int steps) {
  badet::detail::require(steps >= 1, "recall_step_thresholds", "steps must be >= 1");
  std::vector<std::pair<double, double>> out;
  if (num_gt <= 0) return out;
  std::sort(scores.begin(), scores.end(), std::greater<>());
  double current = 0;
  bool first = true;
  const auto ngt = static_cast<double>(num_gt);
  for (std::size_t i = 0; i < scores.size(); ++i) {
    const double l_recall = static_cast<double>(i + 1) / ngt;
    const bool last = i + 1 == scores.size();
    const double r_recall = last ? l_recall : static_cast<double>(i + 2) / ngt;
    if (!last && (r_recall - current) < (current - l_recall)) continue;
    if (!first) out.emplace_back(current, scores[i]);
    first = false;
    current += 1.0 / steps;
  }
  return out;
}

/// The KITTI / AB3DMOT protocol: an evaluation with every box; the recall-step thresholds from its
/// matched boxes' track scores; one evaluation per step; sAMOTA, AMOTA and AMOTP over L steps;
/// and the evaluation at the step of the highest MOTA.
inline KittiMotSummary evaluate_kitti_mot(std::span<const MotSequence> sequences, const ClearMotOptions& options) {
  KittiMotSummary s;
  std::vector<double> scores;
  s.all = evaluate_clear_mot(sequences, options, -std::numeric_limits<double>::infinity(), 1.0, &scores);
  s.best = s.all;
  ClearMotOptions step_options = options;
  step_options.hota = false;
  double best_threshold = -std::numeric_limits<double>::infinity();
  // AB3DMOT's recall base: every matched box plus the misses (tp + ignored_tp + fn).
  const auto steps = recall_step_thresholds(scores, s.all.tp + s.all.ignored_tp + s.all.fn, options.recall_steps);
  double best_mota = -std::numeric_limits<double>::infinity();
  for (const auto& [recall, threshold] : steps) {
    if (recall > 1.0 + 1e-9) break;
    const auto r = evaluate_clear_mot(sequences, step_options, threshold, std::min(recall, 1.0));
    s.recalls.push_back(recall);
    s.thresholds.push_back(threshold);
    s.motas.push_back(r.mota);
    s.smotas.push_back(r.smota);
    s.samota += r.smota;
    s.amota += r.mota;
    s.amotp += r.motp;
    if (r.mota > best_mota) {
      best_mota = r.mota;
      best_threshold = threshold;
      s.best = r;
    }
  }
  if (options.hota && !s.thresholds.empty()) {
    s.best.hota = evaluate_clear_mot(sequences, options, best_threshold, s.best.recall_target).hota;
  }
  s.samota /= options.recall_steps;
  s.amota /= options.recall_steps;
  s.amotp /= options.recall_steps;
  return s;
}

}  // namespace badet::eval
