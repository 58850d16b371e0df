// 3D multi-object tracking of the PointRCNN car detections on KITTI tracking sequences, in the
// camera frame (no ego poses): runs badet::tracking::Tracker (badet's default or AB3DMOT v1's
// settings), writes one KITTI tracking result file per sequence (the devkit's format), evaluates
// CLEAR-MOT, sAMOTA and HOTA with KITTI's rules at 3D IoU 0.25, 0.5 and 0.7, compares the rows
// with reference result files (--reference), and reports the tracker's frames per second
// (tracking only, no I/O).
// ctest: --seqs 0000,0002 --json --repeat 1
// ctest: --preset ab3dmot --reference ab3dmot_v1_results --min-agreement 0.99 --iou 0.25 --json --repeat 1
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <limits>
#include <map>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "badet/eval/clear_mot.hpp"
#include "badet/eval/kitti_io.hpp"
#include "badet/tracking/tracker.hpp"

namespace fs = std::filesystem;

namespace {

fs::path default_data_dir() {
  if (const char* env = std::getenv("BADET_DATA_DIR")) return fs::path(env) / "kitti-tracking";
  return fs::path("..") / "shared" / "data" / "kitti-tracking";
}

struct Frames {
  std::vector<std::vector<badet::Box3D<double>>> boxes;
  std::vector<std::vector<double>> scores;
  std::vector<std::vector<const badet::eval::KittiDetection*>> rows;
};

Frames by_frame(const std::vector<badet::eval::KittiDetection>& dets, int num_frames) {
  Frames f;
  const auto n = static_cast<std::size_t>(num_frames);
  f.boxes.resize(n);
  f.scores.resize(n);
  f.rows.resize(n);
  for (const auto& d : dets) {
    if (d.type != 2) continue;
    const auto k = static_cast<std::size_t>(d.frame);
    f.boxes[k].push_back(d.box3d);
    f.scores[k].push_back(d.score);
    f.rows[k].push_back(&d);
  }
  return f;
}

// Runs the tracker over a sequence; returns the result rows and adds the tracking time. A track
// reported without a match in a frame (TrackerOptions::report_unmatched_frames) carries the 2D box
// and alpha of its last matched detection, as AB3DMOT writes it.
std::vector<badet::eval::KittiTrackingResult> track(const Frames& f, const badet::tracking::TrackerOptions& options,
                                                    double& seconds) {
  using Clock = std::chrono::steady_clock;
  badet::tracking::Tracker<double> tracker(options);
  std::vector<badet::eval::KittiTrackingResult> out;
  out.reserve(4096);
  std::map<int, const badet::eval::KittiDetection*> last_match;
  double elapsed = 0;
  for (std::size_t k = 0; k < f.boxes.size(); ++k) {
    const auto t0 = Clock::now();
    const auto objs = tracker.update(f.boxes[k], f.scores[k]);
    elapsed += std::chrono::duration<double>(Clock::now() - t0).count();
    for (const auto& o : objs) {
      const badet::eval::KittiDetection* det = nullptr;
      if (o.detection >= 0) {
        det = f.rows[k][static_cast<std::size_t>(o.detection)];
        last_match[o.id] = det;
      } else {
        det = last_match.at(o.id);
      }
      out.push_back({static_cast<int>(k), o.id, "Car", det->alpha, det->box2d, o.box, o.score});
    }
  }
  seconds += elapsed;
  return out;
}

// Row agreement with reference result files of the same detections (AB3DMOT's): a row agrees
// when the reference has a row in the same frame with the same 2D box, 3D box and score (to the
// files' 6 decimals) and the same id up to one offset per sequence (AB3DMOT's id counter runs on
// through the sequences; the offset is the most common difference of box-matched rows).
struct RowAgreement {
  long rows{0}, reference_rows{0}, equal{0};
};

RowAgreement compare_rows(const std::vector<badet::eval::KittiTrackingResult>& ours,
                          const std::vector<badet::eval::KittiTrackingResult>& ref) {
  auto same_box = [](const badet::eval::KittiTrackingResult& a, const badet::eval::KittiTrackingResult& b) {
    constexpr double tol = 1.5e-6;  // the files' 6 decimals, and round-off
    auto near = [](double x, double y) { return std::abs(x - y) <= tol * std::max(1.0, std::abs(y)); };
    const Eigen::Vector3d ca = a.box3d.kitti_bottom_center(), cb = b.box3d.kitti_bottom_center();
    const auto& ba = a.box3d;
    const auto& bb = b.box3d;
    return near(ca.x(), cb.x()) && near(ca.y(), cb.y()) && near(ca.z(), cb.z()) && near(ba.l, bb.l) &&
           near(ba.w, bb.w) && near(ba.h, bb.h) && near(ba.yaw, bb.yaw) && near(a.score, b.score) &&
           near(a.box2d.x1, b.box2d.x1) && near(a.box2d.y1, b.box2d.y1) && near(a.box2d.x2, b.box2d.x2) &&
           near(a.box2d.y2, b.box2d.y2);
  };
  std::map<int, std::vector<const badet::eval::KittiTrackingResult*>> ref_by_frame;
  for (const auto& r : ref) ref_by_frame[r.frame].push_back(&r);
  std::map<int, long> offsets;
  std::vector<std::vector<int>> candidates(ours.size());
  for (std::size_t i = 0; i < ours.size(); ++i) {
    const auto it = ref_by_frame.find(ours[i].frame);
    if (it == ref_by_frame.end()) continue;
    for (const auto* r : it->second) {
      if (same_box(ours[i], *r)) {
        candidates[i].push_back(r->track_id - ours[i].track_id);
        ++offsets[r->track_id - ours[i].track_id];
      }
    }
  }
  int offset = 0;
  long best = -1;
  for (const auto& [o, n] : offsets) {
    if (n > best) {
      best = n;
      offset = o;
    }
  }
  RowAgreement a;
  a.rows = static_cast<long>(ours.size());
  a.reference_rows = static_cast<long>(ref.size());
  for (const auto& c : candidates) {
    if (std::find(c.begin(), c.end(), offset) != c.end()) ++a.equal;
  }
  return a;
}

nlohmann::json to_json(const badet::eval::ClearMotResult& r) {
  nlohmann::json j = {{"mota", r.mota},           {"motp", r.motp},     {"moda", r.moda}, {"precision", r.precision},
          {"recall", r.recall},     {"f1", r.f1},             {"tp", r.tp},             {"fp", r.fp},
          {"fn", r.fn},             {"id_switches", r.id_switches}, {"fragments", r.fragments},
          {"num_gt", r.num_gt},     {"trajectories", r.trajectories}, {"mostly_tracked", r.mostly_tracked},
          {"partly_tracked", r.partly_tracked}, {"mostly_lost", r.mostly_lost},
          {"score_threshold", r.score_threshold}};
  if (r.hota) {
    j["hota"] = r.hota->hota;
    j["deta"] = r.hota->deta;
    j["assa"] = r.hota->assa;
    j["loca"] = r.hota->loca;
  }
  return j;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"badet 3D multi-object tracking on KITTI tracking data with CLEAR-MOT / sAMOTA evaluation"};
  fs::path data = default_data_dir();
  fs::path out_dir = fs::temp_directory_path() / "badet_kitti_track";
  std::vector<std::string> seqs;
  std::vector<double> ious{0.25, 0.5, 0.7};
  bool json = false;
  int repeat = 5;
  std::string preset = "default";
  std::optional<std::string> metric, policy, assignment;
  std::optional<double> threshold, score_threshold;
  std::optional<int> max_age, min_hits;
  fs::path reference;
  double min_agreement = 0;
  app.add_option("--data", data, "KITTI tracking folder with label_02/, detections/pointrcnn_Car/, calib/");
  app.add_option("--seqs", seqs, "sequences (default: every label file)")->delimiter(',');
  app.add_option("--out", out_dir, "folder for the result files (SSSS.txt, KITTI tracking format; default: a temp folder)");
  app.add_option("--iou", ious, "3D IoU thresholds to evaluate at")->delimiter(',');
  double dontcare = 0.5;
  app.add_option("--dontcare-overlap", dontcare,
                 "unmatched tracker boxes more than this share inside DontCare are ignored (1: rule off, as AB3DMOT's 3D mode)")
      ->check(CLI::Range(0.0, 1.0));
  app.add_flag("--json", json, "print one JSON object instead of a table");
  app.add_option("--repeat", repeat, "timing runs of the tracker (the first one's results are evaluated)")
      ->check(CLI::Range(1, 1000));
  app.add_option("--preset", preset,
                 "tracker settings the flags below change: default (badet's) or ab3dmot (AB3DMOT v1's released code)")
      ->check(CLI::IsMember({"default", "ab3dmot"}));
  app.add_option("--metric", metric, "association: iou_3d, giou_3d, iou_bev, center_distance");
  app.add_option("--threshold", threshold, "association threshold (overlap >= it, or distance <= it)");
  app.add_option("--policy", policy, "max_age (AB3DMOT) or immortal (ImmortalTracker)");
  app.add_option("--assignment", assignment, "optimal or greedy");
  app.add_option("--max-age", max_age, "frames unmatched before deletion (max_age policy)");
  app.add_option("--min-hits", min_hits, "matches before a track is reported");
  app.add_option("--score-threshold", score_threshold, "drop detections scored below this");
  std::optional<bool> gate_after, count_all_hits, flip_track, heading_vote, bottom_center;
  std::optional<int> report_unmatched;
  std::optional<double> birth_score;
  app.add_option("--birth-score-threshold", birth_score, "detections scored below this start no track");
  app.add_option("--gate-after-assignment", gate_after, "true: assign on every pair, then gate (AB3DMOT)");
  app.add_option("--count-all-hits", count_all_hits, "true: min_hits counts every match, not consecutive ones");
  app.add_option("--report-unmatched-frames", report_unmatched, "report a track this many frames after its last match");
  app.add_option("--flip-track", flip_track, "true: turn the track's heading towards the detection (AB3DMOT v1)");
  app.add_option("--heading-vote", heading_vote, "true: the detections' majority decides a track's side");
  app.add_option("--bottom-center-state", bottom_center, "true: filter KITTI's bottom centre (AB3DMOT)");
  app.add_option("--reference", reference,
                 "folder of result files of the same detections (SSSS.txt) to compare rows with, e.g. "
                 "kitti-tracking/ab3dmot_v1_results");
  app.add_option("--min-agreement", min_agreement,
                 "with --reference: exit with status 3 when a smaller share of rows agrees")
      ->check(CLI::Range(0.0, 1.0));
  CLI11_PARSE(app, argc, argv);

  try {
    if (!fs::is_directory(data / "label_02") || !fs::is_directory(data / "detections" / "pointrcnn_Car")) {
      std::cerr << "no label_02/ or detections/pointrcnn_Car/ under " << data << " (pass --data or set BADET_DATA_DIR)\n";
      return 2;
    }
    badet::tracking::TrackerOptions options =
        preset == "ab3dmot" ? badet::tracking::ab3dmot_v1_options() : badet::tracking::TrackerOptions{};
    if (!reference.empty() && reference.is_relative() && !fs::exists(reference)) reference = data / reference;
    if (metric) {
      const auto m = badet::tracking::parse_association_metric(*metric);
      if (!m) throw std::invalid_argument("unknown --metric " + *metric);
      options.metric = *m;
      // AB3DMOT's gate after the assignment is defined for the overlaps that are never negative.
      if (*m != badet::tracking::AssociationMetric::iou_3d && *m != badet::tracking::AssociationMetric::iou_bev) {
        options.gate_after_assignment = false;
      }
    }
    if (policy) {
      const auto p = badet::tracking::parse_track_policy(*policy);
      if (!p) throw std::invalid_argument("unknown --policy " + *policy);
      options.policy = *p;
    }
    if (assignment) {
      if (*assignment != "optimal" && *assignment != "greedy") throw std::invalid_argument("unknown --assignment " + *assignment);
      options.assignment = *assignment == "greedy" ? badet::tracking::AssignmentMethod::greedy
                                                   : badet::tracking::AssignmentMethod::optimal;
    }
    if (threshold) options.threshold = *threshold;
    if (max_age) {
      options.max_age = *max_age;
      if (options.report_unmatched_frames > 0) options.report_unmatched_frames = *max_age - 1;
    }
    if (min_hits) options.min_hits = *min_hits;
    if (gate_after) options.gate_after_assignment = *gate_after;
    if (birth_score) options.birth_score_threshold = *birth_score;
    if (count_all_hits) options.count_all_hits = *count_all_hits;
    if (report_unmatched) options.report_unmatched_frames = *report_unmatched;
    if (flip_track) options.flip_track = *flip_track;
    if (heading_vote) options.heading_vote = *heading_vote;
    if (bottom_center) options.bottom_center_state = *bottom_center;
    if (score_threshold) options.score_threshold = *score_threshold;
    if (seqs.empty()) {
      for (const auto& e : fs::directory_iterator(data / "label_02")) seqs.push_back(e.path().stem().string());
      std::sort(seqs.begin(), seqs.end());
    }
    fs::create_directories(out_dir);

    std::vector<badet::eval::MotSequence> mot;
    std::vector<double> seconds(seqs.size(), 0.0);
    long total_frames = 0;
    nlohmann::json agreement = nlohmann::json::array();
    RowAgreement total_agreement;
    for (std::size_t k = 0; k < seqs.size(); ++k) {
      std::cerr << "[" << k + 1 << "/" << seqs.size() << "] sequence " << seqs[k] << "\n";
      badet::eval::MotSequence s;
      s.name = seqs[k];
      s.ground_truth = badet::eval::read_kitti_labels(data / "label_02" / (seqs[k] + ".txt"));
      const auto dets = badet::eval::read_kitti_detections(data / "detections" / "pointrcnn_Car" / (seqs[k] + ".txt"));
      for (const auto& g : s.ground_truth) s.num_frames = std::max(s.num_frames, g.frame + 1);
      for (const auto& d : dets) s.num_frames = std::max(s.num_frames, d.frame + 1);
      const Frames f = by_frame(dets, s.num_frames);
      s.results = track(f, options, seconds[k]);
      for (int r = 1; r < repeat; ++r) track(f, options, seconds[k]);
      badet::eval::write_kitti_tracking_results(out_dir / (seqs[k] + ".txt"), s.results);
      if (!reference.empty()) {
        const auto a = compare_rows(s.results, badet::eval::read_kitti_tracking_results(reference / (seqs[k] + ".txt")));
        agreement.push_back({{"sequence", seqs[k]}, {"rows", a.rows}, {"reference_rows", a.reference_rows}, {"equal", a.equal}});
        total_agreement.rows += a.rows;
        total_agreement.reference_rows += a.reference_rows;
        total_agreement.equal += a.equal;
      }
      total_frames += s.num_frames;
      mot.push_back(std::move(s));
    }

    nlohmann::json jout;
    const std::string metric_name = badet::tracking::to_string(options.metric);
    const std::string policy_name = badet::tracking::to_string(options.policy);
    const char* assignment_name = options.assignment == badet::tracking::AssignmentMethod::greedy ? "greedy" : "optimal";
    jout["tracker"] = {{"preset", preset},
                       {"metric", metric_name},
                       {"threshold", options.threshold},
                       {"gate_after_assignment", options.gate_after_assignment},
                       {"policy", policy_name},
                       {"assignment", assignment_name},
                       {"max_age", options.max_age},
                       {"min_hits", options.min_hits},
                       {"count_all_hits", options.count_all_hits},
                       {"report_unmatched_frames", options.report_unmatched_frames},
                       {"flip_track", options.flip_track},
                       {"heading_vote", options.heading_vote},
                       {"bottom_center_state", options.bottom_center_state},
                       {"score_threshold", options.score_threshold},
                       {"birth_score_threshold", options.birth_score_threshold}};
    jout["dontcare_overlap"] = dontcare;
    double total_seconds = 0;
    for (double s : seconds) total_seconds += s;
    const double fps = static_cast<double>(total_frames) * repeat / std::max(total_seconds, 1e-12);
    jout["frames"] = total_frames;
    jout["frames_per_second"] = fps;
    jout["results_dir"] = out_dir.string();
    if (!json) {
      std::printf("tracker: preset %s, %s >= %g, %s, %s (max_age %d, min_hits %d); result files in %s\n",
                  preset.c_str(), metric_name.c_str(), options.threshold, policy_name.c_str(), assignment_name,
                  options.max_age, options.min_hits,
                  out_dir.string().c_str());
    }
    for (double iou : ious) {
      badet::eval::ClearMotOptions eo;
      eo.min_overlap = iou;
      eo.dontcare_min_overlap = dontcare;
      nlohmann::json rows = nlohmann::json::array();
      if (!json) {
        std::printf("\n3D IoU %.2f\n%-6s %6s %7s %7s %7s %7s %7s %6s %6s %6s %6s %6s %6s %5s %5s %6s %4s %4s %11s\n", iou,
                    "seq", "frames", "sAMOTA", "AMOTA", "MOTA", "MOTP", "MOTA*", "HOTA", "DetA", "AssA", "TP", "FP",
                    "FN", "IDS", "FRAG", "recall", "MT", "ML", "frames/s");
      }
      for (std::size_t k = 0; k <= mot.size(); ++k) {
        const bool overall = k == mot.size();
        const std::span<const badet::eval::MotSequence> sel =
            overall ? std::span<const badet::eval::MotSequence>(mot) : std::span<const badet::eval::MotSequence>(&mot[k], 1);
        const auto s = badet::eval::evaluate_kitti_mot(sel, eo);
        const std::string name = overall ? "all" : mot[k].name;
        const long frames = overall ? total_frames : mot[k].num_frames;
        const double sec = overall ? total_seconds : seconds[k];
        const double seq_fps = static_cast<double>(frames) * repeat / std::max(sec, 1e-12);
        rows.push_back({{"sequence", name},   {"frames", frames},        {"samota", s.samota},
                        {"amota", s.amota},   {"amotp", s.amotp},        {"best", to_json(s.best)},
                        {"all", to_json(s.all)}, {"frames_per_second", seq_fps}});
        if (!json) {
          const auto& b = s.best;
          const badet::eval::HotaResult h = b.hota.value_or(badet::eval::HotaResult{});
          std::printf("%-6s %6ld %7.2f %7.2f %7.2f %7.2f %7.2f %6.2f %6.2f %6.2f %6ld %6ld %6ld %5ld %5ld %6.3f %4d %4d %11.0f\n",
                      name.c_str(), frames, 100 * s.samota, 100 * s.amota, 100 * b.mota, 100 * b.motp,
                      100 * s.all.mota, 100 * h.hota, 100 * h.deta, 100 * h.assa, b.tp, b.fp, b.fn, b.id_switches,
                      b.fragments, b.recall, b.mostly_tracked, b.mostly_lost, seq_fps);
        }
      }
      const std::string key = "iou_" + std::to_string(iou).substr(0, 4);
      jout["overall"][key] = rows.back();  // all sequences evaluated together
      jout[key] = rows;
    }
    // Share of the rows of both sides that agree: equal rows over the larger of the two counts.
    const double agreed = static_cast<double>(total_agreement.equal) /
                          static_cast<double>(std::max({total_agreement.rows, total_agreement.reference_rows, 1L}));
    if (!reference.empty()) {
      agreement.push_back({{"sequence", "all"}, {"rows", total_agreement.rows},
                           {"reference_rows", total_agreement.reference_rows}, {"equal", total_agreement.equal},
                           {"share", agreed}});
      jout["reference"] = {{"dir", reference.string()}, {"rows", agreement}};
    }
    if (json) {
      std::cout << jout.dump(2) << "\n";
    } else {
      std::printf("\nMOTA, MOTP, TP ... ML at the score threshold of the best MOTA (AB3DMOT's protocol); MOTA* with "
                  "every box.\nframes/s: tracker.update only, %d runs, %ld frames: %.0f frames/s overall\n",
                  repeat, total_frames, fps);
    }
    if (!reference.empty() && !json) {
      std::printf("rows equal to %s: %ld of %ld (reference %ld rows), share %.4f\n", reference.string().c_str(),
                  total_agreement.equal, total_agreement.rows, total_agreement.reference_rows, agreed);
    }
    std::fflush(stdout);
    if (!reference.empty() && agreed < min_agreement) {
      std::cerr << "row agreement " << agreed << " below --min-agreement " << min_agreement << "\n";
      return 3;
    }
  } catch (const std::exception& e) {
    std::cerr << "error: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
