// The geometry core on real KITTI tracking ground truth, for every labelled sequence:
//  1. projection check: each untruncated, unoccluded car's 3D box, projected through P2, against
//     its independently annotated 2D box (median 2D IoU);
//  2. association by overlap: between consecutive frames, is the same-track box the best match by
//     3D IoU, and by 3D GIoU (which still ranks boxes that no longer overlap)?
// Prints a table, or one JSON object with --json, and the pairwise-IoU throughput.
// ctest: --json --seqs 0000,0002
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <map>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "badet/eval/kitti_io.hpp"
#include "badet/geometry/iou.hpp"

namespace fs = std::filesystem;
using badet::Box3D;
using badet::IouMetric;

namespace {

struct SequenceStats {
  std::string name;
  int frames = 0;
  int objects = 0;
  std::vector<double> projection_ious;
  int association_pairs = 0;  // same-track boxes present in consecutive frames
  int iou_correct = 0;        // ... whose row maximum of 3D IoU is the same track
  int giou_correct = 0;       // ... likewise by 3D GIoU
  double same_track_iou_sum = 0;
  long long pairs_evaluated = 0;
  double seconds_iou = 0;
  double seconds_giou = 0;
};

double median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2), v.end());
  return v[v.size() / 2];
}

fs::path default_data_dir() {
  if (const char* env = std::getenv("BADET_DATA_DIR")) return fs::path(env) / "kitti-tracking";
  return fs::path("..") / "shared" / "data" / "kitti-tracking";
}

// Rows whose best column by `M` is the same track and scores above `floor` (an all-zero IoU row
// matches nothing).
int count_correct(const Eigen::MatrixXd& M, const std::vector<int>& ids_a, const std::vector<int>& ids_b,
                  double floor) {
  int correct = 0;
  for (Eigen::Index i = 0; i < M.rows(); ++i) {
    const auto it = std::find(ids_b.begin(), ids_b.end(), ids_a[static_cast<std::size_t>(i)]);
    if (it == ids_b.end()) continue;
    Eigen::Index best = 0;
    const double score = M.row(i).maxCoeff(&best);
    correct += score > floor && ids_b[static_cast<std::size_t>(best)] == *it ? 1 : 0;
  }
  return correct;
}

SequenceStats run_sequence(const fs::path& root, const std::string& seq) {
  SequenceStats s;
  s.name = seq;
  const auto P2 = badet::eval::read_kitti_p2(root / "calib" / (seq + ".txt"));
  std::map<int, std::vector<badet::eval::KittiLabel>> by_frame;
  for (auto& l : badet::eval::read_kitti_labels(root / "label_02" / (seq + ".txt"))) {
    if (l.is_dont_care()) continue;
    if (l.type == "Car" && l.truncated == 0 && l.occluded == 0) {
      if (const auto projected = badet::eval::project_box(P2, l.box3d)) {
        s.projection_ious.push_back(badet::iou_2d(*projected, l.box2d));
      }
    }
    by_frame[l.frame].push_back(std::move(l));
  }
  s.frames = static_cast<int>(by_frame.size());
  using Clock = std::chrono::steady_clock;
  for (auto it = by_frame.begin(); it != by_frame.end(); ++it) {
    s.objects += static_cast<int>(it->second.size());
    const auto next = std::next(it);
    if (next == by_frame.end() || next->first != it->first + 1) continue;
    std::vector<Box3D<double>> a, b;
    std::vector<int> ids_a, ids_b;
    for (const auto& l : it->second) {
      a.push_back(l.box3d);
      ids_a.push_back(l.track_id);
    }
    for (const auto& l : next->second) {
      b.push_back(l.box3d);
      ids_b.push_back(l.track_id);
    }
    if (a.empty() || b.empty()) continue;
    const auto t0 = Clock::now();
    const Eigen::MatrixXd iou = badet::pairwise_iou<double>(a, b, IouMetric::iou_3d);
    const auto t1 = Clock::now();
    const Eigen::MatrixXd giou = badet::pairwise_iou<double>(a, b, IouMetric::giou_3d);
    const auto t2 = Clock::now();
    s.seconds_iou += std::chrono::duration<double>(t1 - t0).count();
    s.seconds_giou += std::chrono::duration<double>(t2 - t1).count();
    s.pairs_evaluated += iou.size();
    for (std::size_t i = 0; i < ids_a.size(); ++i) {
      const auto j = std::find(ids_b.begin(), ids_b.end(), ids_a[i]);
      if (j == ids_b.end()) continue;
      ++s.association_pairs;
      s.same_track_iou_sum += iou(static_cast<Eigen::Index>(i), j - ids_b.begin());
    }
    s.iou_correct += count_correct(iou, ids_a, ids_b, 0.0);
    s.giou_correct += count_correct(giou, ids_a, ids_b, -1.0);
  }
  return s;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"badet geometry on real KITTI tracking labels: projection check and IoU association"};
  fs::path data = default_data_dir();
  std::vector<std::string> seqs;
  bool json = false;
  app.add_option("--data", data, "KITTI tracking folder with label_02/ and calib/")->check(CLI::ExistingDirectory);
  app.add_option("--seqs", seqs, "sequences to run (default: every label file)")->delimiter(',');
  app.add_flag("--json", json, "print one JSON object instead of a table");
  CLI11_PARSE(app, argc, argv);

  try {
    if (!fs::is_directory(data / "label_02")) {
      std::cerr << "no label_02/ under " << data << " (pass --data or set BADET_DATA_DIR)\n";
      return 2;
    }
    if (seqs.empty()) {
      for (const auto& e : fs::directory_iterator(data / "label_02")) seqs.push_back(e.path().stem().string());
      std::sort(seqs.begin(), seqs.end());
    }
    std::vector<SequenceStats> all;
    for (std::size_t k = 0; k < seqs.size(); ++k) {
      std::cerr << "[" << k + 1 << "/" << seqs.size() << "] sequence " << seqs[k] << "\n";
      all.push_back(run_sequence(data, seqs[k]));
    }

    SequenceStats total;
    total.name = "all";
    for (const auto& s : all) {
      total.frames += s.frames;
      total.objects += s.objects;
      total.projection_ious.insert(total.projection_ious.end(), s.projection_ious.begin(), s.projection_ious.end());
      total.association_pairs += s.association_pairs;
      total.iou_correct += s.iou_correct;
      total.giou_correct += s.giou_correct;
      total.same_track_iou_sum += s.same_track_iou_sum;
      total.pairs_evaluated += s.pairs_evaluated;
      total.seconds_iou += s.seconds_iou;
      total.seconds_giou += s.seconds_giou;
    }
    all.push_back(total);

    auto ratio = [](double a, double b) { return b > 0 ? a / b : 0.0; };
    if (json) {
      nlohmann::json out = nlohmann::json::array();
      for (const auto& s : all) {
        out.push_back({{"sequence", s.name},
                       {"frames", s.frames},
                       {"objects", s.objects},
                       {"projected_cars", s.projection_ious.size()},
                       {"projection_iou_2d_median", median(s.projection_ious)},
                       {"association_pairs", s.association_pairs},
                       {"association_accuracy_iou_3d", ratio(s.iou_correct, s.association_pairs)},
                       {"association_accuracy_giou_3d", ratio(s.giou_correct, s.association_pairs)},
                       {"same_track_iou_3d_mean", ratio(s.same_track_iou_sum, s.association_pairs)},
                       {"pairs_evaluated", s.pairs_evaluated},
                       {"iou_3d_pairs_per_second", ratio(static_cast<double>(s.pairs_evaluated), s.seconds_iou)},
                       {"giou_3d_pairs_per_second", ratio(static_cast<double>(s.pairs_evaluated), s.seconds_giou)}});
      }
      std::cout << nlohmann::json{{"sequences", out}}.dump(2) << "\n";
      return 0;
    }
    std::printf("%-8s %6s %7s %6s %9s %7s %9s %9s %9s %12s %12s\n", "seq", "frames", "objects", "cars",
                "proj IoU", "pairs", "acc IoU", "acc GIoU", "same IoU", "IoU pairs/s", "GIoU pairs/s");
    for (const auto& s : all) {
      std::printf("%-8s %6d %7d %6zu %9.3f %7d %9.3f %9.3f %9.3f %12.3g %12.3g\n", s.name.c_str(), s.frames, s.objects,
                  s.projection_ious.size(), median(s.projection_ious), s.association_pairs,
                  ratio(s.iou_correct, s.association_pairs), ratio(s.giou_correct, s.association_pairs),
                  ratio(s.same_track_iou_sum, s.association_pairs),
                  ratio(static_cast<double>(s.pairs_evaluated), s.seconds_iou),
                  ratio(static_cast<double>(s.pairs_evaluated), s.seconds_giou));
    }
    std::printf("proj IoU: median 2D IoU of projected 3D car boxes vs annotated 2D boxes (untruncated, unoccluded)\n"
                "acc IoU / acc GIoU: share of same-track boxes in consecutive frames that are their row's best match\n");
    std::fflush(stdout);
  } catch (const std::exception& e) {
    std::cerr << "error: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
