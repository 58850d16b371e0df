// 3D multi-object tracking of the PointRCNN car detections on KITTI tracking sequences, in the
// camera frame (no ego poses): runs badet::tracking::Tracker, writes one KITTI tracking result file per
// sequence (the devkit's format), evaluates CLEAR-MOT / sAMOTA with KITTI's rules at 3D IoU 0.25,
// 0.5 and 0.7, and reports the tracker's frames per second (tracking only, no I/O).
// ctest: --seqs 0000,0002 --json --repeat 1
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <limits>
#include <map>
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

// Runs the tracker over a sequence; returns the result rows and adds the tracking time.
std::vector<badet::eval::KittiTrackingResult> track(const Frames& f, const badet::tracking::TrackerOptions& options,
                                              double& seconds) {
  using Clock = std::chrono::steady_clock;
  badet::tracking::Tracker<double> tracker(options);
  std::vector<badet::eval::KittiTrackingResult> out;
  out.reserve(4096);
  double elapsed = 0;
  for (std::size_t k = 0; k < f.boxes.size(); ++k) {
    const auto t0 = Clock::now();
    const auto objs = tracker.update(f.boxes[k], f.scores[k]);
    elapsed += std::chrono::duration<double>(Clock::now() - t0).count();
    for (const auto& o : objs) {
      const auto& det = *f.rows[k][static_cast<std::size_t>(o.detection)];
      out.push_back({static_cast<int>(k), o.id, "Car", det.alpha, det.box2d, o.box, o.score});
    }
  }
  seconds += elapsed;
  return out;
}

nlohmann::json to_json(const badet::eval::ClearMotResult& r) {
  return {{"mota", r.mota},         {"motp", r.motp},         {"moda", r.moda},         {"precision", r.precision},
          {"recall", r.recall},     {"f1", r.f1},             {"tp", r.tp},             {"fp", r.fp},
          {"fn", r.fn},             {"id_switches", r.id_switches}, {"fragments", r.fragments},
          {"num_gt", r.num_gt},     {"trajectories", r.trajectories}, {"mostly_tracked", r.mostly_tracked},
          {"partly_tracked", r.partly_tracked}, {"mostly_lost", r.mostly_lost},
          {"score_threshold", r.score_threshold}};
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
  std::string metric = "iou_3d", policy = "max_age", assignment = "optimal";
  badet::tracking::TrackerOptions options;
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
  app.add_option("--metric", metric, "association: iou_3d, giou_3d, iou_bev, center_distance");
  app.add_option("--threshold", options.threshold, "association threshold (overlap >= it, or distance <= it)");
  app.add_option("--policy", policy, "max_age (AB3DMOT) or immortal (ImmortalTracker)");
  app.add_option("--assignment", assignment, "optimal or greedy");
  app.add_option("--max-age", options.max_age, "frames unmatched before deletion (max_age policy)");
  app.add_option("--min-hits", options.min_hits, "consecutive matches before a track is reported");
  app.add_option("--score-threshold", options.score_threshold, "drop detections scored below this");
  CLI11_PARSE(app, argc, argv);

  try {
    if (!fs::is_directory(data / "label_02") || !fs::is_directory(data / "detections" / "pointrcnn_Car")) {
      std::cerr << "no label_02/ or detections/pointrcnn_Car/ under " << data << " (pass --data or set BADET_DATA_DIR)\n";
      return 2;
    }
    const auto m = badet::tracking::parse_association_metric(metric);
    const auto p = badet::tracking::parse_track_policy(policy);
    if (!m || !p || (assignment != "optimal" && assignment != "greedy")) {
      std::cerr << "error: unknown --metric, --policy or --assignment\n";
      return 1;
    }
    options.metric = *m;
    options.policy = *p;
    options.assignment = assignment == "greedy" ? badet::tracking::AssignmentMethod::greedy : badet::tracking::AssignmentMethod::optimal;
    if (seqs.empty()) {
      for (const auto& e : fs::directory_iterator(data / "label_02")) seqs.push_back(e.path().stem().string());
      std::sort(seqs.begin(), seqs.end());
    }
    fs::create_directories(out_dir);

    std::vector<badet::eval::MotSequence> mot;
    std::vector<double> seconds(seqs.size(), 0.0);
    long total_frames = 0;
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
      total_frames += s.num_frames;
      mot.push_back(std::move(s));
    }

    nlohmann::json jout;
    jout["tracker"] = {{"metric", metric},     {"threshold", options.threshold}, {"policy", policy},
                       {"assignment", assignment}, {"max_age", options.max_age}, {"min_hits", options.min_hits},
                       {"score_threshold", options.score_threshold}};
    jout["dontcare_overlap"] = dontcare;
    double total_seconds = 0;
    for (double s : seconds) total_seconds += s;
    const double fps = static_cast<double>(total_frames) * repeat / std::max(total_seconds, 1e-12);
    jout["frames"] = total_frames;
    jout["frames_per_second"] = fps;
    jout["results_dir"] = out_dir.string();
    if (!json) {
      std::printf("tracker: %s >= %g, %s, %s (max_age %d, min_hits %d); result files in %s\n", metric.c_str(),
                  options.threshold, policy.c_str(), assignment.c_str(), options.max_age, options.min_hits,
                  out_dir.string().c_str());
    }
    for (double iou : ious) {
      badet::eval::ClearMotOptions eo;
      eo.min_overlap = iou;
      eo.dontcare_min_overlap = dontcare;
      nlohmann::json rows = nlohmann::json::array();
      if (!json) {
        std::printf("\n3D IoU %.2f\n%-6s %6s %7s %7s %7s %7s %7s %6s %6s %6s %5s %5s %6s %4s %4s %11s\n", iou, "seq",
                    "frames", "sAMOTA", "AMOTA", "MOTA", "MOTP", "MOTA*", "TP", "FP", "FN", "IDS", "FRAG", "recall",
                    "MT", "ML", "frames/s");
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
          std::printf("%-6s %6ld %7.2f %7.2f %7.2f %7.2f %7.2f %6ld %6ld %6ld %5ld %5ld %6.3f %4d %4d %11.0f\n",
                      name.c_str(), frames, 100 * s.samota, 100 * s.amota, 100 * b.mota, 100 * b.motp,
                      100 * s.all.mota, b.tp, b.fp, b.fn, b.id_switches, b.fragments, b.recall, b.mostly_tracked,
                      b.mostly_lost, seq_fps);
        }
      }
      jout["iou_" + std::to_string(iou).substr(0, 4)] = rows;
    }
    if (json) {
      std::cout << jout.dump(2) << "\n";
    } else {
      std::printf("\nMOTA, MOTP, TP ... ML at the score threshold of the best MOTA (AB3DMOT's protocol); MOTA* with "
                  "every box.\nframes/s: tracker.update only, %d runs, %ld frames: %.0f frames/s overall\n",
                  repeat, total_frames, fps);
    }
    std::fflush(stdout);
  } catch (const std::exception& e) {
    std::cerr << "error: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
