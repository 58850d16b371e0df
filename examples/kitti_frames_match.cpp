// Dense matching of the default descriptor on three real KITTI frames (sequence 0001, frames 10,
// 15 and 20): for each car seen in two or more frames, the dense descriptors inside its
// ground-truth 2D boxes are matched for every frame pair, filtered with RANSAC (essential matrix,
// fundamental fallback) and partitioned into feature tracks. Reported per car and overall:
// matches, RANSAC inliers, track lengths, and the epipolar error (pixels) of the accepted matches
// under the ground-truth relative motion of that car, T_b_a = T_cam_obj(b) T_cam_obj(a)^-1 from
// the labels (E = [t]x R, F = K^-T E K^-1). Target: for pairs where the car is at least 40 px
// tall in both frames, >= 20 accepted matches and a median epipolar error below 2 px.
// A label-noise diagnostic goes with it: the same error under the median label motion of the
// other cars seen in both frames (the ego motion where most cars are parked, as in 0001); the
// angle between the car's own label translation and that median; and how far the two references
// disagree on this car: the median epipolar error, under the car's own labels, of the points of
// its labelled box surface that face the camera and fall inside both images after moving by the
// other cars' median motion. Also the image area, in each frame, of the box surface that faces
// the camera and falls inside both images under the car's own label motion (occlusion by other
// objects is not modelled).
// With --features learned, the RoI features are badet.learned's trained network (the committed
// TorchScript extractor through libtorch, on the same per-box grids) instead of the descriptor.
// Exit code 2 when the data folder is missing.
// ctest: ../shared/data/kitti-frames/0001
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <limits>
#include <map>
#include <numbers>
#include <optional>
#include <span>
#include <stdexcept>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>
#include <stb/stb_image.h>

#include "badet/common/image.hpp"
#include "badet/eval/kitti_io.hpp"
#include "badet/features/descriptor.hpp"
#include "badet/features/matching.hpp"
#include "badet/features/tracklet_tracks.hpp"
#include "example_common.hpp"
#include "feature_source.hpp"

namespace fs = std::filesystem;
namespace bf = badet::features;
using Clock = std::chrono::steady_clock;
using badet::examples::median;
using badet::examples::number_or_null;

namespace {

bool load_grey(const fs::path& file, badet::ImageF& out) {
  int w = 0, h = 0, n = 0;
  unsigned char* data = stbi_load(file.string().c_str(), &w, &h, &n, 1);
  if (data == nullptr) return false;
  out.resize(h, w);
  for (int v = 0; v < h; ++v) {
    for (int u = 0; u < w; ++u) out(v, u) = static_cast<float>(data[static_cast<std::size_t>(v) * w + u]) / 255.0f;
  }
  stbi_image_free(data);
  return true;
}

double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

struct CarFrame {
  int frame_index = 0;  // into the frames list
  const badet::eval::KittiLabel* label = nullptr;
};

/// Fundamental matrix of the relative motion T_b_a: F = K^-T [t]x R K^-1.
Eigen::Matrix3d fundamental_of(const badet::SE3<double>& T_b_a, const Eigen::Matrix3d& K) {
  const Eigen::Matrix3d Kinv = K.inverse();
  return Kinv.transpose() * badet::SO3<double>::hat(T_b_a.translation()) * T_b_a.rotation_matrix() * Kinv;
}

/// T_cam_obj of a label in camera 2: the box pose in rectified coordinates, then P2's offset.
badet::SE3<double> label_pose(const badet::eval::KittiLabel& l, const badet::KittiProjection& P2) {
  return P2.T_cam_rect() * badet::SE3<double>(badet::SO3<double>::rot_y(l.box3d.yaw), l.box3d.center);
}

/// The label motion T_b_a = T_cam_obj(b) T_cam_obj(a)^-1 of every car labelled in frames a and b.
std::map<int, badet::SE3<double>> label_motions(const std::vector<badet::eval::KittiLabel>& labels, int frame_a, int frame_b,
                                                 const badet::KittiProjection& P2) {
  std::map<int, badet::SE3<double>> T_a, out;
  for (const auto& l : labels) {
    if (l.type == "Car" && l.frame == frame_a) T_a.emplace(l.track_id, label_pose(l, P2));
  }
  for (const auto& l : labels) {
    if (l.type != "Car" || l.frame != frame_b) continue;
    const auto it = T_a.find(l.track_id);
    if (it != T_a.end()) out.emplace(l.track_id, label_pose(l, P2) * it->second.inverse());
  }
  return out;
}

/// Points of a box's faces seen in two frames: their median epipolar distance under F and the
/// image area (square pixels) they cover in each frame; NaN when no point is seen in both.
struct CovisibleSurface {
  double median_epipolar = std::numeric_limits<double>::quiet_NaN();
  double area_a = std::numeric_limits<double>::quiet_NaN(), area_b = std::numeric_limits<double>::quiet_NaN();
};

/// The points of the box's faces (an s x s grid per face, bottom excluded) that face the camera
/// and fall inside the width x height image in frame a (pose T_a) and, moved by T_b_a, in frame b.
/// A face patch of area dA at X with unit normal n covers fx fy |n . X| dA / Z^3 square pixels.
CovisibleSurface covisible_surface(const badet::Box3D<double>& box, const badet::SE3<double>& T_a,
                                   const badet::SE3<double>& T_b_a, const Eigen::Matrix3d& F,
                                   const badet::PinholeCamera<double>& camera, double width, double height, int s = 40) {
  const auto seen = [&](const Eigen::Vector3d& X, const Eigen::Vector3d& n) -> std::optional<Eigen::Vector2d> {
    if (X.z() < 0.3 || n.dot(X) >= 0) return std::nullopt;
    const auto x = camera.project(X);
    if (!x || x->x() < 0 || x->y() < 0 || x->x() >= width || x->y() >= height) return std::nullopt;
    return x;
  };
  const Eigen::Vector3d half(box.l / 2, box.h / 2, box.w / 2);
  std::vector<double> err;
  double area_a = 0, area_b = 0;
  for (const auto& [axis, sign] : {std::pair{0, 1.0}, {0, -1.0}, {2, 1.0}, {2, -1.0}, {1, -1.0}}) {
    const int u_axis = axis == 1 ? 0 : 1, v_axis = axis == 2 ? 0 : 2;
    for (int i = 0; i < s; ++i) {
      for (int j = 0; j < s; ++j) {
        Eigen::Vector3d p = Eigen::Vector3d::Zero(), n = Eigen::Vector3d::Zero();
        p[axis] = sign * half[axis];
        p[u_axis] = ((i + 0.5) / s - 0.5) * 2 * half[u_axis];
        p[v_axis] = ((j + 0.5) / s - 0.5) * 2 * half[v_axis];
        const double dA = 4 * half[u_axis] * half[v_axis] / (s * s);
        n[axis] = sign;
        const Eigen::Vector3d Xa = T_a * p, na = T_a.rotation_matrix() * n;
        const Eigen::Vector3d Xb = T_b_a * Xa, nb = T_b_a.rotation_matrix() * na;
        const auto xa = seen(Xa, na), xb = seen(Xb, nb);
        if (!xa || !xb) continue;
        err.push_back(bf::epipolar_distance(F, *xa, *xb));
        area_a += camera.fx * camera.fy * std::abs(na.dot(Xa)) * dA / std::pow(Xa.z(), 3);
        area_b += camera.fx * camera.fy * std::abs(nb.dot(Xb)) * dA / std::pow(Xb.z(), 3);
      }
    }
  }
  CovisibleSurface out;
  if (err.empty()) return out;
  out.median_epipolar = median(err);
  out.area_a = area_a;
  out.area_b = area_b;
  return out;
}

/// Component-wise median translation and median yaw of the label motions of every car but
/// `exclude` (labels rotate about the camera y axis only); nullopt when no other car is left.
std::optional<badet::SE3<double>> median_motion(const std::map<int, badet::SE3<double>>& motions, int exclude) {
  std::vector<double> tx, ty, tz, yaw;
  for (const auto& [id, T] : motions) {
    if (id == exclude) continue;
    const Eigen::Matrix3d R = T.rotation_matrix();
    tx.push_back(T.translation().x());
    ty.push_back(T.translation().y());
    tz.push_back(T.translation().z());
    yaw.push_back(std::atan2(R(0, 2), R(0, 0)));
  }
  if (tx.empty()) return std::nullopt;
  return badet::SE3<double>(badet::SO3<double>::rot_y(median(yaw)), Eigen::Vector3d(median(tx), median(ty), median(tz)));
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"Dense descriptor matching and feature tracks on real KITTI frames"};
  std::string dir;
  bool json = false;
  double cell_px = 4.0;
  int rows = 0, cols = 0, k = 50, tau = 0;
  double radius_cells = 2.5, radius_m = 0.0, ratio = 1.0, threshold = 2.0, threshold_cells = 0.5, min_height = 40;
  std::string normalization = "per_point";
  int rings = 2, orientations = 8;
  bool top_k_after = true;
  app.add_option("dir", dir, "kitti-frames/0001 folder (PNG frames, labels, calib)")->required();
  app.add_flag("--json", json, "print one JSON object instead of tables");
  app.add_option("--cell-px", cell_px, "target cell size in pixels when --rows/--cols are 0");
  app.add_option("--rows", rows, "grid rows H (0: box height / cell-px, in [8, 60])");
  app.add_option("--cols", cols, "grid columns W (0: box width / cell-px, in [8, 80])");
  app.add_option("--radius-cells", radius_cells, "descriptor support radius in cells");
  app.add_option("--radius-m", radius_m,
                 "descriptor support radius in metres at the car's distance, radius_m fx / z px (0: --radius-cells)");
  app.add_option("--rings", rings, "descriptor rings");
  app.add_option("--orientations", orientations, "descriptor orientation bins");
  app.add_option("--normalization", normalization, "per_point or global");
  app.add_option("--k", k, "top-k matches per frame pair (0: all)");
  app.add_option("--ratio", ratio, "Lowe ratio on feature distances (1: off)");
  app.add_option("--threshold", threshold, "RANSAC threshold, pixels (at least)");
  app.add_option("--threshold-cells", threshold_cells, "RANSAC threshold in cells (at least)");
  app.add_option("--tau", tau, "frame offset of the second pairs (0: every pair of frames)");
  app.add_option("--top-k-after-ransac", top_k_after, "apply k to the RANSAC inliers (else to the matches)");
  bool no_subcell = false;
  app.add_flag("--no-subcell", no_subcell, "score matches at the cell centres (default: with their sub-cell offsets)");
  bool no_continuation = false;
  app.add_flag("--no-track-continuation", no_continuation,
               "rank the top k by similarity alone (default: matches that continue a track first)");
  bool no_upright = false;
  app.add_flag("--no-upright", no_upright, "RANSAC with the 5-point essential matrix (default: 3-point upright)");
  app.add_option("--min-height", min_height, "box height in pixels (both frames) for a pair to count in the target");
  std::string features_kind = "classical", extractor_file;
  app.add_option("--features", features_kind,
                 "RoI features: the classical dense descriptor, or the learned network (badet.learned's TorchScript "
                 "extractor through libtorch)")
      ->check(CLI::IsMember({"classical", "learned"}));
  app.add_option("--extractor", extractor_file,
                 "with --features learned: the TorchScript extractor (default: the committed "
                 "python/badet/data/roi_features.torchscript.pt)");
  CLI11_PARSE(app, argc, argv);

  const fs::path root(dir);
  const std::vector<int> frame_ids{10, 15, 20};
  if (!fs::is_directory(root) || !fs::exists(root / "calib.txt")) {
    std::cerr << "kitti_frames_match: data folder not found: " << root << "\n";
    return 2;
  }
  try {
    const auto P2 = badet::eval::read_kitti_p2(root / "calib.txt");
    const auto& camera = P2.camera;
    const auto labels = badet::eval::read_kitti_labels(root / "label_frames_10_15_20.txt");
    std::vector<badet::ImageF> images(frame_ids.size());
    for (std::size_t f = 0; f < frame_ids.size(); ++f) {
      char name[32];
      std::snprintf(name, sizeof name, "%06d.png", frame_ids[f]);
      if (!load_grey(root / name, images[f])) {
        std::cerr << "kitti_frames_match: cannot read " << (root / name) << "\n";
        return 2;
      }
    }
    bf::DenseDescriptorOptions dopt;
    dopt.radius_cells = radius_cells;
    dopt.rings = rings;
    dopt.orientations = orientations;
    if (normalization == "global") dopt.normalization = bf::DescriptorNormalization::global;
    else if (normalization != "per_point") throw std::invalid_argument("--normalization: expected per_point or global");

    const bool learned = features_kind == "learned";
    const auto learned_features =
        learned ? badet::examples::learned_roi_features(extractor_file) : badet::examples::RoiFeatureFunction{};
    auto t0 = Clock::now();
    std::vector<bf::GradientPyramid> pyramids(learned ? 0 : frame_ids.size());
    for (std::size_t f = 0; f < pyramids.size(); ++f) pyramids[f].build(images[f], orientations);
    const double pyramid_ms = 1e3 * seconds_since(t0) / static_cast<double>(frame_ids.size());
    std::vector<badet::RoiFeatures> learned_roi;

    // Cars by track id, seen in >= 2 frames.
    std::map<int, std::vector<CarFrame>> cars;
    for (const auto& l : labels) {
      if (l.type != "Car") continue;
      const auto it = std::find(frame_ids.begin(), frame_ids.end(), l.frame);
      if (it == frame_ids.end()) continue;
      cars[l.track_id].push_back({static_cast<int>(it - frame_ids.begin()), &l});
    }

    bf::TrackletTrackOptions topt;
    topt.match.k = k;
    topt.match.max_ratio = static_cast<float>(ratio);
    topt.filter.ransac.threshold = threshold;
    topt.threshold_cells = threshold_cells;
    topt.top_k_after_ransac = top_k_after;
    topt.keep_matches = true;
    topt.subcell = !no_subcell;
    topt.continue_tracks = !no_continuation;
    topt.filter.upright = !no_upright;
    topt.tau = tau > 0 ? tau : static_cast<int>(frame_ids.size()) - 1;
    bf::TrackletTrackBuilder builder(topt);

    nlohmann::json jcars = nlohmann::json::array();
    std::vector<double> all_err, target_err;
    int total_matches = 0, total_inliers = 0, total_tracks = 0, target_pairs = 0, target_pairs_ok = 0;
    double total_track_len = 0, descriptor_ms = 0, run_ms = 0;
    int rois = 0, target_min_accepted = 1 << 30;
    double target_worst_median = 0;
    if (!json) {
      if (learned) {
        std::printf("kitti_frames_match: %s, camera fx %.1f, learned features (%s)\n", root.string().c_str(), camera.fx,
                    extractor_file.empty() ? "the committed extractor" : extractor_file.c_str());
      } else {
        std::printf("kitti_frames_match: %s, camera fx %.1f, descriptor C=%d (R = %.2f cells, %s)\n",
                    root.string().c_str(), camera.fx, dopt.dimension(), radius_cells, normalization.c_str());
      }
      std::printf("%5s %9s %10s %7s %8s %7s %8s %6s %11s %11s %9s %8s %10s %9s %10s %15s\n", "car", "pair", "heights",
                  "grid", "matches", "ransac", "accepted", "model", "median epi", "frac<2px", "target", "F check",
                  "others epi", "label dev", "ref spread", "covis area a/b");
    }
    for (const auto& [id, seen] : cars) {
      if (seen.size() < 2) continue;
      std::vector<bf::FeatureMatrix> feats(seen.size());
      std::vector<bf::RoiFrame> frames(seen.size());
      for (std::size_t i = 0; i < seen.size(); ++i) {
        const auto& b = seen[i].label->box2d;
        const int r = rows > 0 ? rows : std::clamp(static_cast<int>(std::lround(b.height() / cell_px)), 8, 60);
        const int c = cols > 0 ? cols : std::clamp(static_cast<int>(std::lround(b.width() / cell_px)), 8, 80);
        frames[i].frame = frame_ids[static_cast<std::size_t>(seen[i].frame_index)];
        const auto frame_index = static_cast<std::size_t>(seen[i].frame_index);
        const auto td = Clock::now();
        if (learned) {
          // The network pools its features on the box clipped to the image (clip_roi_box); the
          // grid is the one it pooled on. Its rows need not be unit vectors, the matcher's do.
          learned_features(images[frame_index], std::span(&b, 1), learned_roi, r, c);
          frames[i].grid = learned_roi[0].grid;
          feats[i] = std::move(learned_roi[0].features);
          if (!bf::normalise_rows(feats[i])) throw std::invalid_argument("the network gave non-finite features");
        } else {
          frames[i].grid = bf::RoiGrid(b, r, c);
          bf::DenseDescriptorOptions d = dopt;
          if (radius_m > 0) d.radius_px = radius_m * camera.fx / seen[i].label->box3d.center.z();
          bf::dense_descriptor(pyramids[frame_index], frames[i].grid, d, feats[i]);
        }
        descriptor_ms += 1e3 * seconds_since(td);
        ++rois;
        frames[i].features = &feats[i];
      }
      const auto tr = Clock::now();
      const auto result = builder.run(frames, camera);
      run_ms += 1e3 * seconds_since(tr);
      nlohmann::json jpairs = nlohmann::json::array();
      std::vector<double> car_err;
      for (const auto& ps : result.stats.per_pair) {
        const auto& la = *seen[static_cast<std::size_t>(ps.frame_a)].label;
        const auto& lb = *seen[static_cast<std::size_t>(ps.frame_b)].label;
        const auto T_a = label_pose(la, P2);
        const auto T_b_a = label_pose(lb, P2) * T_a.inverse();
        const Eigen::Matrix3d F = fundamental_of(T_b_a, camera.K());
        const auto T_med = median_motion(label_motions(labels, la.frame, lb.frame, P2), id);
        const Eigen::Matrix3d F_med = T_med ? fundamental_of(*T_med, camera.K()) : Eigen::Matrix3d::Zero();
        const double img_w = static_cast<double>(images[0].cols());
        const double img_h = static_cast<double>(images[0].rows());
        const CovisibleSurface covis = covisible_surface(la.box3d, T_a, T_b_a, F, camera, img_w, img_h);
        const double spread = T_med ? covisible_surface(la.box3d, T_a, *T_med, F, camera, img_w, img_h).median_epipolar
                                    : std::numeric_limits<double>::quiet_NaN();
        const double cos_dev = T_med && T_med->translation().norm() > 0 && T_b_a.translation().norm() > 0
                                   ? T_b_a.translation().normalized().dot(T_med->translation().normalized())
                                   : std::nan("");
        const double dev_deg = 180.0 / std::numbers::pi * std::acos(std::clamp(cos_dev, -1.0, 1.0));
        // Self-check of F: the box corners of both frames must satisfy it exactly.
        double gt_check = 0;
        const auto ca = la.box3d.corners(), cb = lb.box3d.corners();
        for (int c = 0; c < 8; ++c) {
          const auto pa = camera.project(Eigen::Vector3d(ca.col(c) + P2.t_cam_rect));
          const auto pb = camera.project(Eigen::Vector3d(cb.col(c) + P2.t_cam_rect));
          if (pa && pb) gt_check = std::max(gt_check, bf::epipolar_distance(F, *pa, *pb));
        }
        std::vector<double> err, err_med;
        const auto& ga = frames[static_cast<std::size_t>(ps.frame_a)].grid;
        const auto& gb = frames[static_cast<std::size_t>(ps.frame_b)].grid;
        // The point at cell_a's centre lies `offset` cells off cell_b's centre (FeatureMatch).
        for (const auto& m : ps.accepted) {
          const Eigen::Vector2d xb = gb.cell_point(m.cell_b, m.offset.cast<double>());
          err.push_back(bf::epipolar_distance(F, ga.cell_center(m.cell_a), xb));
          if (T_med) err_med.push_back(bf::epipolar_distance(F_med, ga.cell_center(m.cell_a), xb));
        }
        const double med = median(err), med_med = median(err_med);
        const double frac = err.empty() ? 0.0
                                        : static_cast<double>(std::count_if(err.begin(), err.end(), [](double e) { return e < 2; })) /
                                              static_cast<double>(err.size());
        const double ha = la.box2d.height(), hb = lb.box2d.height();
        const bool in_target = std::min(ha, hb) >= min_height;
        const bool ok = ps.inliers >= 20 && med < 2;
        if (in_target) {
          ++target_pairs;
          target_pairs_ok += ok ? 1 : 0;
          target_err.insert(target_err.end(), err.begin(), err.end());
          target_min_accepted = std::min(target_min_accepted, ps.inliers);
          target_worst_median = std::max(target_worst_median, std::isnan(med) ? std::numeric_limits<double>::infinity() : med);
        }
        car_err.insert(car_err.end(), err.begin(), err.end());
        const char* model = ps.model == bf::MatchModel::essential ? "E" : ps.model == bf::MatchModel::fundamental ? "F" : "-";
        if (!json) {
          char pair[16], heights[24], grid[16];
          std::snprintf(pair, sizeof pair, "%d-%d", frame_ids[static_cast<std::size_t>(seen[static_cast<std::size_t>(ps.frame_a)].frame_index)],
                        frame_ids[static_cast<std::size_t>(seen[static_cast<std::size_t>(ps.frame_b)].frame_index)]);
          std::snprintf(heights, sizeof heights, "%.0f/%.0f", ha, hb);
          std::snprintf(grid, sizeof grid, "%dx%d", ga.rows, ga.cols);
          std::printf("%5d %9s %10s %7s %8d %7d %8d %6s %11.2f %11.2f %9s %8.1e %10.2f %5.2f deg %7.2f px %6.0f/%.0f px2\n",
                      id, pair, heights, grid, ps.matches, ps.ransac_inliers, ps.inliers, model, med, frac,
                      in_target ? (ok ? "ok" : "MISSED") : "-", gt_check, med_med, dev_deg, spread, covis.area_a,
                      covis.area_b);
        }
        jpairs.push_back({{"frame_a", frames[static_cast<std::size_t>(ps.frame_a)].frame},
                          {"frame_b", frames[static_cast<std::size_t>(ps.frame_b)].frame},
                          {"height_a", ha},
                          {"height_b", hb},
                          {"matches", ps.matches},
                          {"accepted", ps.inliers},
                          {"ransac_inliers", ps.ransac_inliers},
                          {"gt_corner_check_px", gt_check},
                          {"model", model},
                          {"median_epipolar_px", number_or_null(med)},
                          {"fraction_below_2px", frac},
                          {"median_epipolar_px_other_cars_motion", number_or_null(med_med)},
                          {"label_translation_deviation_deg", number_or_null(dev_deg)},
                          {"reference_spread_px", number_or_null(spread)},
                          {"covisible_area_px2_a", number_or_null(covis.area_a)},
                          {"covisible_area_px2_b", number_or_null(covis.area_b)},
                          {"in_target", in_target},
                          {"target_ok", ok}});
      }
      all_err.insert(all_err.end(), car_err.begin(), car_err.end());
      total_matches += result.stats.matches;
      total_inliers += result.stats.inliers;
      total_tracks += result.stats.num_tracks;
      total_track_len += result.stats.mean_length * result.stats.num_tracks;
      if (!json) {
        std::printf("%5d tracks %d, mean length %.2f, median epipolar error %.2f px over %zu accepted matches\n", id,
                    result.stats.num_tracks, result.stats.mean_length, median(car_err), car_err.size());
      }
      const double cmed = median(car_err);
      jcars.push_back({{"track_id", id},
                       {"frames", seen.size()},
                       {"pairs", jpairs},
                       {"tracks", result.stats.num_tracks},
                       {"mean_track_length", result.stats.mean_length},
                       {"median_epipolar_px", number_or_null(cmed)}});
    }
    const double mean_len = total_tracks > 0 ? total_track_len / total_tracks : 0.0;
    const bool target = target_pairs > 0 && target_pairs_ok == target_pairs;
    if (json) {
      nlohmann::json j{{"cars", jcars},
                       {"matches", total_matches},
                       {"accepted", total_inliers},
                       {"tracks", total_tracks},
                       {"mean_track_length", mean_len},
                       {"median_epipolar_px", median(all_err)},
                       {"target_pairs", target_pairs},
                       {"target_pairs_ok", target_pairs_ok},
                       {"target_median_epipolar_px", median(target_err)},
                       {"target_reached", target},
                       {"features", features_kind},
                       {"descriptor_ms_per_roi", descriptor_ms / std::max(rois, 1)},
                       {"pyramid_ms_per_frame", pyramid_ms},
                       {"tracklet_ms", run_ms}};
      std::cout << j.dump(2) << "\n";
    } else {
      std::printf("overall: matches %d, accepted %d, tracks %d, mean track length %.2f, median epipolar error %.2f px\n",
                  total_matches, total_inliers, total_tracks, mean_len, median(all_err));
      std::printf("target (cars >= %.0f px tall in both frames): %d/%d pairs with >= 20 accepted and median < 2 px "
                  "(fewest accepted %d, worst median %.2f px (inf: a pair without matches), pooled median %.2f px): %s\n",
                  min_height, target_pairs_ok, target_pairs, target_pairs > 0 ? target_min_accepted : 0, target_worst_median,
                  median(target_err), target ? "reached" : "NOT reached");
      std::printf("time: pyramid %.1f ms per frame, %s %.3f ms per RoI, matching + RANSAC + tracks %.1f ms in all\n",
                  pyramid_ms, learned ? "network" : "descriptor", descriptor_ms / std::max(rois, 1), run_ms);
    }
  } catch (const std::exception& e) {
    std::cerr << "kitti_frames_match: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
