// badet's main job: the BA-Det pipeline on the simulated driving benchmark, with the paper's
// ablation (Table 4): first stage; + 3D tracking; + OBA; + rescoring; + interpolation.
//
// Per seed it renders a sequence (include/badet/sim/), runs the reference detector (the
// SimulatedMonocularDetector's boxes and the default dense descriptor,
// pipeline/reference_detector.hpp; with --features learned, the learned RoI features of
// badet.learned's TorchScript extractor through libtorch, badet/torch/roi_features.hpp) through
// badet::Pipeline, and evaluates every stage with 3D AP / APH (KITTI 40-point rule) by
// distance band and CLEAR-MOT. It prints the ablation table, the pose errors, the mean
// keypoint-track length and the time of every stage per frame; --json writes every figure, --out
// two SVG figures: a bird's-eye view of a few tracklets (ground truth, first stage, tracking, OBA,
// the camera; metric axes) and the precision-recall curves of every stage by distance band.
#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <limits>
#include <map>
#include <numbers>
#include <optional>
#include <stdexcept>
#include <random>
#include <span>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "../example_common.hpp"
#include "../svg_figure.hpp"
#include "feature_source.hpp"
#include "badet/eval/ap3d.hpp"
#include "badet/eval/clear_mot.hpp"
#include "badet/geometry/ray_box.hpp"
#include "badet/pipeline/pipeline.hpp"
#include "badet/sim/detector.hpp"
#include "badet/sim/render.hpp"
#include "badet/pipeline/reference_detector.hpp"

namespace {

using badet::PipelineStage;
using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

/// The reference detector's boxes with its dense-descriptor features, or the learned RoI features
/// when `learned` is set (--features learned): one detector type, so one Pipeline is compiled.
template <class Source>
struct DemoDetector {
  badet::ReferenceDetector<Source> reference;
  const badet::examples::RoiFeatureFunction* learned{nullptr};
  int learned_rows{0}, learned_cols{0};  ///< the learned features' grid (0 x 0: the extractor's own)

  badet::FrameDetections detect(const badet::PipelineFrame& f) { return reference.detect(f); }
  void roi_features(const badet::PipelineFrame& f, std::span<const badet::Box2D<double>> boxes,
                    std::vector<badet::RoiFeatures>& out) {
    if (learned != nullptr) {
      badet::detail::require(f.image != nullptr, "DemoDetector::roi_features", "the learned features need the image");
      (*learned)(*f.image, boxes, out, learned_rows, learned_cols);
    } else {
      reference.roi_features(f, boxes, out);
    }
  }
};

constexpr std::size_t kStages = badet::kNumPipelineStages;

/// What the bird's-eye-view figure needs of one tracklet, per frame: the ground truth and every
/// stage's box in the world frame, the ego pose, and each stage's depth error (camera z).
struct PictureTrack {
  int id{-1};
  std::vector<int> frame;
  std::vector<badet::Box3D<double>> gt, first, tracked, refined;
  std::vector<badet::SE3<double>> T_world_cam;
  std::vector<double> dz_first, dz_tracked, dz_refined;  ///< |z - z_true| in the camera frame, m
};

double mean_of(const std::vector<double>& v) {
  double s = 0;
  for (const double x : v) s += x;
  return v.empty() ? std::numeric_limits<double>::quiet_NaN() : s / static_cast<double>(v.size());
}

/// A box footprint in the (x, z) plane of its frame.
std::vector<Eigen::Vector2d> footprint(const badet::Box3D<double>& b) {
  const auto c = b.corners();
  std::vector<Eigen::Vector2d> out;
  for (int k = 0; k < 4; ++k) out.emplace_back(c(0, k), c(2, k));
  return out;
}

// One colour per pipeline stage, shared by both figures; the ground truth is black.
const std::array<badet::examples::svg::Stroke, kStages> kStageStrokes{{{"#d62728", 1.2, ""},
                                                                      {"#ff7f0e", 1.2, "4 2"},
                                                                      {"#1f77b4", 1.6, ""},
                                                                      {"#9467bd", 1.2, "2 2"},
                                                                      {"#2ca02c", 1.2, "6 3"}}};
const badet::examples::svg::Stroke kTruthStroke{"#111", 1.6, ""};

/// Bird's-eye-view panels, two per row, one per tracklet: `window` consecutive frames from the
/// middle of the tracklet, every frame's footprint of the ground truth, the first stage, the
/// tracker and OBA, in the camera frame of the window's middle frame (x right, depth z up the
/// page, metres, equal aspect), with the lines of sight from that camera to the true centres, so
/// that a depth error is an offset along them. The camera is drawn where it falls in the panel,
/// else its distance is written; each stage's mean depth error over the whole tracklet is in the
/// panel's title.
void write_bev_svg(const std::filesystem::path& file, const std::vector<PictureTrack>& tracks, int window) {
  namespace svg = badet::examples::svg;
  const double pw = 420, ph = 420, left = 70, top = 96, gap_x = 90, gap_y = 120;
  const std::size_t cols = std::min<std::size_t>(2, tracks.size());
  const std::size_t rows = (tracks.size() + cols - 1) / cols;
  svg::Figure fig(left + static_cast<double>(cols) * (pw + gap_x), top + static_cast<double>(rows) * (ph + gap_y) - 40);
  fig.text(left, 22, "Bird's-eye view: " + std::to_string(window) +
                         " frames from the middle of the longest refined tracklets, in the middle frame's camera",
           15);
  const svg::Stroke sight{"#999", 0.8, "1 3"};
  const std::pair<svg::Stroke, std::string> legend[] = {{kTruthStroke, "ground truth"},
                                                        {kStageStrokes[0], "first stage"},
                                                        {kStageStrokes[1], "3D tracking"},
                                                        {kStageStrokes[2], "OBA"},
                                                        {sight, "line of sight to the true centre"}};
  double lx = left;
  for (const auto& [stroke, label] : legend) {
    fig.line(lx, 44, lx + 26, 44, stroke);
    fig.text(lx + 32, 48, label, 12);
    lx += 50 + 7.0 * static_cast<double>(label.size());
  }
  for (std::size_t t = 0; t < tracks.size(); ++t) {
    const auto& tr = tracks[t];
    const std::size_t n = tr.gt.size();
    const std::size_t w = std::min<std::size_t>(static_cast<std::size_t>(window), n);
    const std::size_t begin = (n - w) / 2, mid = begin + w / 2;
    const badet::SE3<double> T_mid_world = tr.T_world_cam[mid].inverse();
    auto in_mid = [&](const badet::Box3D<double>& b) { return badet::transform_box(T_mid_world, b); };
    double xmin = 1e300, xmax = -1e300, zmin = 1e300, zmax = -1e300;
    for (std::size_t k = begin; k < begin + w; ++k) {
      for (const auto* v : {&tr.gt, &tr.first, &tr.tracked, &tr.refined}) {
        for (const auto& q : footprint(in_mid((*v)[k]))) {
          xmin = std::min(xmin, q.x()), xmax = std::max(xmax, q.x());
          zmin = std::min(zmin, q.y()), zmax = std::max(zmax, q.y());
        }
      }
    }
    const double pad = 0.1 * std::max(xmax - xmin, zmax - zmin) + 0.5;
    const double ox = left + static_cast<double>(t % cols) * (pw + gap_x);
    const double oy = top + static_cast<double>(t / cols) * (ph + gap_y);
    const svg::Axes ax(ox, oy, pw, ph, xmin - pad, xmax + pad, zmin - pad, zmax + pad, true);
    char title[160];
    std::snprintf(title, sizeof title, "tracklet %d (%zu frames; frames %d-%d shown)", tr.id, n, tr.frame[begin],
                  tr.frame[begin + w - 1]);
    ax.draw_frame(fig, "x (m)", "depth z (m)", "");
    fig.text(ox, oy - 26, title, 13);
    std::snprintf(title, sizeof title, "mean |dz| over the tracklet: first stage %.2f m, tracking %.2f m, OBA %.2f m",
                  mean_of(tr.dz_first), mean_of(tr.dz_tracked), mean_of(tr.dz_refined));
    fig.text(ox, oy - 8, title, 12, "start", "#333");
    for (std::size_t k = begin; k < begin + w; ++k) {
      const Eigen::Vector3d c = in_mid(tr.gt[k]).center;
      ax.polyline(fig, {Eigen::Vector2d::Zero(), Eigen::Vector2d(c.x(), c.z())}, sight);
    }
    if (ax.contains(0, 0)) {
      const Eigen::Vector2d c0 = ax.px(0, 0);
      fig.path({c0 + Eigen::Vector2d(0, -10), c0 + Eigen::Vector2d(-7, 5), c0 + Eigen::Vector2d(7, 5)},
               svg::Stroke{"#555", 1.0, ""}, true, "#bbb");
    } else {
      const double d = std::hypot(0.5 * (xmin + xmax), zmin);
      std::snprintf(title, sizeof title, "camera at (0, 0), %.0f m away", d);
      fig.text(ox + 8, oy + ph - 8, title, 11, "start", "#555");
    }
    const std::pair<const std::vector<badet::Box3D<double>>*, svg::Stroke> layers[] = {
        {&tr.gt, kTruthStroke}, {&tr.first, kStageStrokes[0]}, {&tr.tracked, kStageStrokes[1]},
        {&tr.refined, kStageStrokes[2]}};
    for (const auto& [boxes, stroke] : layers) {
      for (std::size_t k = begin; k < begin + w; ++k) ax.polyline(fig, footprint(in_mid((*boxes)[k])), stroke, true);
    }
  }
  fig.write(file);
}

/// Precision-recall curves at each IoU threshold (rows) and distance band (columns, all
/// distances first), one curve per stage, AP in the legend; each panel's recall axis ends at the
/// tenth above the highest recall a stage reaches. The curve drawn is the interpolated precision
/// max { p_k : r_k >= r } (the envelope the KITTI AP integrates), at 200 recalls along the axis.
void write_pr_svg(const std::filesystem::path& file, const std::array<badet::eval::ApResult, kStages>& res) {
  namespace svg = badet::examples::svg;
  const auto& r0 = res[0];
  std::vector<const badet::eval::BandResult*> bands0{&r0.overall};
  for (const auto& b : r0.bands) bands0.push_back(&b);
  const double pw = 300, ph = 260, left = 70, top = 60, gap_x = 290, gap_y = 90;
  const std::size_t cols = bands0.size(), rows = r0.iou_thresholds.size();
  svg::Figure fig(left + static_cast<double>(cols) * (pw + gap_x) - 60, top + static_cast<double>(rows) * (ph + gap_y));
  fig.text(left, 24, "Precision-recall by distance band, every stage (3D IoU; all seeds of the run)", 15);
  for (std::size_t t = 0; t < rows; ++t) {
    for (std::size_t b = 0; b < cols; ++b) {
      const double ox = left + static_cast<double>(b) * (pw + gap_x), oy = top + static_cast<double>(t) * (ph + gap_y);
      // Recall up to the highest any stage reaches (in tenths): far bands reach little of it.
      double max_recall = 0;
      for (std::size_t s = 0; s < kStages; ++s) {
        const auto& br = b == 0 ? res[s].overall : res[s].bands[b - 1];
        if (!br.recall[t].empty()) max_recall = std::max(max_recall, br.recall[t].back());
      }
      const double recall_axis = std::clamp(std::ceil(10 * max_recall + 1e-9) / 10, 0.1, 1.0);
      const svg::Axes ax(ox, oy, pw, ph, 0, recall_axis, 0, 1, false);
      const std::string band = b == 0 ? "all distances" : badet::examples::band_label(*bands0[b]) + " m";
      char title[96];
      std::snprintf(title, sizeof title, "IoU %.2g, %s (%d truths)", r0.iou_thresholds[t], band.c_str(),
                    bands0[b]->num_gt);
      ax.draw_frame(fig, "recall", "precision", title);
      std::vector<std::pair<svg::Stroke, std::string>> entries;
      for (std::size_t s = 0; s < kStages; ++s) {
        const auto& br = b == 0 ? res[s].overall : res[s].bands[b - 1];
        const auto& rec = br.recall[t];
        const auto& prec = br.precision[t];
        if (rec.empty()) continue;
        std::vector<double> at(201);
        for (std::size_t i = 0; i < at.size(); ++i) at[i] = recall_axis * static_cast<double>(i) / 200.0;
        const auto envelope = badet::eval::interpolated_precision(rec, prec, at);
        std::vector<Eigen::Vector2d> curve;
        for (std::size_t i = 0; i < envelope.size(); ++i) curve.emplace_back(at[i], envelope[i]);
        ax.polyline(fig, curve, kStageStrokes[s]);
        char label[96];
        std::snprintf(label, sizeof label, "%s  AP %.2f", badet::to_string(static_cast<PipelineStage>(s)),
                      100 * br.ap[t]);
        entries.emplace_back(kStageStrokes[s], label);
      }
      ax.legend(fig, entries, true);
    }
  }
  fig.write(file);
}

badet::eval::KittiLabel to_label(const badet::sim::GroundTruthObject& o, int frame, bool ignored) {
  badet::eval::KittiLabel l;
  l.frame = frame;
  l.track_id = o.id;
  l.type = "Car";
  l.truncated = ignored ? 1.0 : 0.0;  // ignored through ClearMotOptions::max_truncation below
  l.occluded = 0;
  l.box2d = o.box2d;
  l.box3d = o.box_cam;
  return l;
}

/// Errors of the boxes a stage made from detections of a ground-truth object, against that
/// object's box in the same frame (boxes matched by detection, not by the AP evaluator's greedy
/// assignment): the component view of what changes from stage to stage.
struct ComponentErrors {
  std::vector<double> dx, dy, dz, dl, dw, dh, dyaw, iou;

  void add(const badet::Box3D<double>& b, const badet::Box3D<double>& g) {
    dx.push_back(std::abs(b.center.x() - g.center.x()));
    dy.push_back(std::abs(b.center.y() - g.center.y()));
    dz.push_back(std::abs(b.center.z() - g.center.z()));
    dl.push_back(std::abs(b.l - g.l));
    dw.push_back(std::abs(b.w - g.w));
    dh.push_back(std::abs(b.h - g.h));
    // Heading modulo pi: a box turned by pi has the same IoU.
    const double d = std::abs(badet::heading_difference(b.yaw, g.yaw));
    dyaw.push_back(std::min(d, std::numbers::pi - d));
    iou.push_back(badet::iou_3d(b, g));
  }

  static double median(std::vector<double> v) {
    if (v.empty()) return std::nan("");
    std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2), v.end());
    return v[v.size() / 2];
  }
  static double share_above(const std::vector<double>& v, double t) {
    if (v.empty()) return std::nan("");
    return static_cast<double>(std::count_if(v.begin(), v.end(), [t](double x) { return x >= t; })) /
           static_cast<double>(v.size());
  }
};

/// The distance band of range r: i with edges[i] <= r < edges[i + 1] (the last band is open).
std::size_t band_of(std::span<const double> edges, double r) {
  std::size_t band = 0;
  while (band + 2 < edges.size() && r >= edges[band + 1]) ++band;
  return band;
}

/// The ground-truth box (of `gt`, per frame by id) of detection `detection` in frame `frame`;
/// null for a false positive or an object without a box in that map.
const badet::Box3D<double>* truth_box(const std::vector<std::vector<int>>& det_gt,
                                      const std::vector<std::map<int, badet::Box3D<double>>>& gt, int frame,
                                      int detection) {
  const auto f = static_cast<std::size_t>(frame);
  const int g = det_gt[f][static_cast<std::size_t>(detection)];
  const auto it = gt[f].find(g);
  return g < 0 || it == gt[f].end() ? nullptr : &it->second;
}

/// A tracklet's observations grouped by keypoint, each track in frame order.
std::map<int, std::vector<const badet::oba::Observation*>> tracks_by_keypoint(
    std::span<const badet::oba::Observation> obs) {
  std::map<int, std::vector<const badet::oba::Observation*>> tracks;
  for (const auto& o : obs) tracks[o.keypoint].push_back(&o);
  for (auto& [id, track] : tracks) {
    std::sort(track.begin(), track.end(), [](const auto* a, const auto* b) { return a->frame < b->frame; });
  }
  return tracks;
}

/// What the observation check and the oracle read of one sequence's ground truth.
struct GroundTruthView {
  const std::vector<std::vector<int>>& det_gt;                       ///< gt id of each detection per frame
  const std::vector<std::map<int, badet::Box3D<double>>>& gt_cam;  ///< gt boxes per frame, camera frame
  const badet::PinholeCamera<double>& camera;
  std::span<const double> band_edges;
};

/// One observation against the truth (see ObservationCheck).
struct ObservationError {
  int band = -1;         ///< distance band of its ground-truth box; -1: its detection has none
  bool off_box = false;  ///< its ray misses the ground-truth box
  bool anchor = false;   ///< the track's first on-box observation, which defines the point
  double px = std::nan("");     ///< error in pixels (NaN: off the box, the anchor, or not measurable)
  double cells = std::nan("");  ///< px / sqrt(cell width * cell height)
  Eigen::Vector2d signed_cells = Eigen::Vector2d::Constant(std::nan(""));  ///< (x, y) error in cells
  Eigen::Vector2d truth_px = Eigen::Vector2d::Constant(std::nan(""));  ///< where the point projects
};

/// The errors of one keypoint track's observations (in frame order), one per observation.
std::vector<ObservationError> observation_errors(const badet::TrackletRecord& t,
                                                 std::span<const badet::oba::Observation* const> track,
                                                 const GroundTruthView& truth) {
  std::vector<ObservationError> out(track.size());
  const auto& cam = truth.camera;
  std::optional<Eigen::Vector3d> p_obj;
  for (std::size_t k = 0; k < track.size(); ++k) {
    const auto* o = track[k];
    ObservationError& r = out[k];
    const auto& e = t.frames[static_cast<std::size_t>(o->frame)];
    const badet::Box3D<double>* gt = truth_box(truth.det_gt, truth.gt_cam, e.frame, e.detection);
    if (gt == nullptr) continue;
    const badet::Box3D<double>& box = *gt;
    r.band = static_cast<int>(band_of(truth.band_edges, box.center.norm()));
    const Eigen::Vector3d d = cam.ray(o->px);
    const auto span = badet::ray_box_span(box, Eigen::Vector3d::Zero(), d);
    if (!span || span->t_near <= 0) {
      r.off_box = true;
      continue;
    }
    const Eigen::Matrix3d R = box.rotation();
    if (!p_obj) {
      p_obj = R.transpose() * (span->t_near * d - box.center);
      r.anchor = true;
      r.truth_px = o->px;
      continue;
    }
    const Eigen::Vector3d p = R * *p_obj + box.center;
    if (!(p.z() > 0)) continue;
    const Eigen::Vector2d px(cam.fx * p.x() / p.z() + cam.cx, cam.fy * p.y() / p.z() + cam.cy);
    r.truth_px = px;
    r.px = (px - o->px).norm();
    r.cells = r.px / std::sqrt(e.grid.cell_width() * e.grid.cell_height());
    r.signed_cells = {(o->px.x() - px.x()) / e.grid.cell_width(), (o->px.y() - px.y()) / e.grid.cell_height()};
  }
  return out;
}

/// How far OBA's observations are from the truth (`--check-observations`): each keypoint track's
/// first observation whose ray meets the ground-truth box of its detection gives the point on
/// that box's surface (simulated vehicles are boxes; occlusion by other vehicles is ignored),
/// carried into the other frames by the ground-truth poses, where its distance to the observation
/// is the observation's error. Observations whose ray misses the box are counted apart.
struct ObservationCheck {
  long observations = 0, off_box = 0;
  std::vector<double> error_px, error_cells;
  Eigen::Vector2d bias_cells = Eigen::Vector2d::Zero();  ///< sum of the signed errors within one cell
  long within_cell = 0;

  struct Summary {
    long observations = 0;
    double off_box_share, median_px, p90_px, median_cells, above_one_cell;
    Eigen::Vector2d bias_cells;  ///< mean signed error (x, y) of those within one cell, in cells
  };

  Summary summary() const {
    auto quantile = [](std::vector<double> v, double q) {
      if (v.empty()) return std::nan("");
      const auto k = static_cast<std::ptrdiff_t>(q * static_cast<double>(v.size() - 1));
      std::nth_element(v.begin(), v.begin() + k, v.end());
      return v[static_cast<std::size_t>(k)];
    };
    auto share = [](double part, double all) { return all > 0 ? part / all : std::nan(""); };
    const auto above = std::count_if(error_cells.begin(), error_cells.end(), [](double x) { return x > 1; });
    return {observations,
            share(static_cast<double>(off_box), static_cast<double>(observations)),
            quantile(error_px, 0.5),
            quantile(error_px, 0.9),
            quantile(error_cells, 0.5),
            share(static_cast<double>(above), static_cast<double>(error_cells.size())),
            within_cell > 0 ? Eigen::Vector2d(bias_cells / static_cast<double>(within_cell))
                            : Eigen::Vector2d::Constant(std::nan(""))};
  }

  static void add_track(const badet::TrackletRecord& t, std::span<const badet::oba::Observation* const> track,
                        const GroundTruthView& truth, std::span<ObservationCheck> bands) {
    for (const auto& e : observation_errors(t, track, truth)) {
      if (e.band < 0) continue;
      ObservationCheck& c = bands[static_cast<std::size_t>(e.band)];
      ++c.observations;
      if (e.off_box) ++c.off_box;
      if (!std::isfinite(e.px)) continue;
      c.error_px.push_back(e.px);
      c.error_cells.push_back(e.cells);
      if (e.signed_cells.norm() <= 1) {
        c.bias_cells += e.signed_cells;
        ++c.within_cell;
      }
    }
  }
};

/// --check-convergence: every OBA problem solved with the pipeline's options and again to
/// convergence (function tolerance 1e-9), and how far the first stops from the second: per
/// refined tracklet, the mean over its frames of |z - z converged|, in metres and in units of
/// the frame's detection sigma_z.
struct ConvergenceCheck {
  badet::oba::ObaOptions stopped, converged;
  long tracklets = 0, steps_stopped = 0, steps_converged = 0;
  double cost_stopped = 0, cost_converged = 0;
  std::vector<double> depth_m, depth_sigma;

  explicit ConvergenceCheck(const badet::oba::ObaOptions& o) : stopped(o), converged(o) {
    converged.solver.function_tolerance = 1e-9;
  }

  void add(std::span<const badet::oba::FrameInput> frames, std::span<const badet::oba::Observation> obs,
           const badet::PinholeCamera<double>& camera) {
    badet::oba::ObaResult a, b;
    try {
      a = badet::oba::ObaSolver(stopped).solve(frames, obs, camera);
      b = badet::oba::ObaSolver(converged).solve(frames, obs, camera);
    } catch (const std::invalid_argument&) {
      return;  // the pipeline keeps such a tracklet's tracked boxes
    }
    if (!a.refined || !b.refined) return;
    ++tracklets;
    steps_stopped += a.summary.iterations;
    steps_converged += b.summary.iterations;
    cost_stopped += a.summary.final_cost;
    cost_converged += b.summary.final_cost;
    double m = 0, q = 0;
    for (std::size_t t = 0; t < frames.size(); ++t) {
      const double dz = std::abs(a.boxes[t].center.z() - b.boxes[t].center.z());
      const double sigma_z =
          frames[t].sigma ? (*frames[t].sigma)[2] : stopped.default_sigma(frames[t].detection.center.z())[2];
      m += dz;
      q += dz / sigma_z;
    }
    depth_m.push_back(m / static_cast<double>(frames.size()));
    depth_sigma.push_back(q / static_cast<double>(frames.size()));
  }

  static double quantile(std::vector<double> v, double p) {
    if (v.empty()) return 0;
    std::sort(v.begin(), v.end());
    return v[static_cast<std::size_t>(p * static_cast<double>(v.size() - 1))];
  }

  nlohmann::json summary() const {
    const double n = tracklets > 0 ? static_cast<double>(tracklets) : 1.0;
    double mean = 0;
    for (const double x : depth_m) mean += x / n;
    return {{"tracklets", tracklets},
            {"function_tolerance", stopped.solver.function_tolerance},
            {"steps_per_solve", static_cast<double>(steps_stopped) / n},
            {"steps_per_solve_converged", static_cast<double>(steps_converged) / n},
            {"final_cost", cost_stopped},
            {"final_cost_converged", cost_converged},
            {"depth_off_m", {{"mean", mean}, {"median", quantile(depth_m, 0.5)}, {"p90", quantile(depth_m, 0.9)}}},
            {"depth_off_sigma_z", {{"median", quantile(depth_sigma, 0.5)}, {"p90", quantile(depth_sigma, 0.9)}}}};
  }
};

/// Measurement only, not a method (it reads the ground truth): `--oracle-observations C` keeps of
/// each keypoint track its anchor and the observations within C cells of the truth
/// (observation_errors); `--oracle-noise S` replaces every measurable observation by its true
/// position plus Gaussian noise of S cells per axis (the anchor kept, the rest dropped). They say
/// what OBA would gain from a perfect outlier filter, or from features of a given accuracy.
struct Oracle {
  double max_cells = 0;   ///< > 0: the threshold filter
  double noise_cells = -1;  ///< >= 0: the noise model
  std::mt19937_64 rng{1};

  void apply(const badet::TrackletRecord& t, std::vector<badet::oba::Observation>& obs, const GroundTruthView& truth) {
    std::vector<badet::oba::Observation> kept;
    std::normal_distribution<double> normal;
    for (const auto& [id, track] : tracks_by_keypoint(obs)) {
      const auto errors = observation_errors(t, track, truth);
      for (std::size_t k = 0; k < track.size(); ++k) {
        const ObservationError& e = errors[k];
        badet::oba::Observation o = *track[k];
        if (noise_cells >= 0) {
          if (!e.anchor && !std::isfinite(e.px)) continue;
          const auto& g = t.frames[static_cast<std::size_t>(o.frame)].grid;
          o.px = e.truth_px;
          if (!e.anchor) {
            const double noise_y = normal(rng);  // y first, in its own statement (argument order is unspecified)
            o.px += noise_cells * Eigen::Vector2d(g.cell_width() * normal(rng), g.cell_height() * noise_y);
          }
          kept.push_back(o);
        } else if (e.anchor || e.cells <= max_cells) {
          kept.push_back(o);
        }
      }
    }
    obs = std::move(kept);
  }
};

/// `--detector-errors`: the simulated detector's error model as it is (`full`) or reduced, to bound
/// what refinement can reach on this benchmark (measurement only). With e = sigma (sqrt(s) p(t) +
/// sqrt(1 - s) n) and p(t) = sqrt(1 - drift^2) z0 + drift sqrt(2) sin(2 pi t / T + phi)
/// (docs/sim.md), `persistent` keeps sigma sqrt(s) p(t), the per-frame jitter n and the flips
/// removed: what a perfect temporal smoother of the detections would leave. `constant` keeps
/// sigma sqrt(s (1 - drift^2)) z0, the oscillating bias removed as well. `depth-scale` keeps only
/// that constant part of the depth error and makes every other parameter exact: what multi-view
/// geometry leaves when it cannot observe an object's range (a constant-velocity object seen from
/// a constant-velocity ego, docs/pipeline.md). The same random streams are drawn, so each
/// object's z0, period and phase are those of the full model.
badet::sim::DetectorOptions reduced_detector_errors(const std::string& mode) {
  badet::sim::DetectorOptions o;
  if (mode == "full") return o;
  const double keep_drift = mode == "persistent" ? 1.0 : 1 - o.drift * o.drift;
  const double pose = std::sqrt(o.persistent_share * keep_drift);
  const double size = std::sqrt(o.size_persistent_share * keep_drift);
  o.depth_sigma0 *= pose;
  o.depth_sigma_rel *= pose;
  o.depth_sigma_quad *= pose;
  const double other_pose = mode == "depth-scale" ? 0.0 : pose;
  const double other_size = mode == "depth-scale" ? 0.0 : size;
  o.lateral_sigma_px *= other_pose;
  o.vertical_sigma_px *= other_pose;
  o.yaw_sigma0 *= other_pose;
  o.yaw_sigma_rel *= other_pose;
  o.size_sigma_rel *= other_size;
  o.shape_sigma_rel *= other_size;
  o.persistent_share = o.size_persistent_share = 1;
  if (mode != "persistent") o.drift = 0;
  o.flip_probability0 = o.flip_probability_rel = 0;
  return o;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"badet_demo: the BA-Det pipeline on the simulated driving benchmark, with the paper's ablation"};
  std::string seeds = "0-19";
  std::string json_path, out_dir;
  int frames = 150;
  int pictures = 4;
  bool quiet = false;
  badet::examples::GroundTruthRule rule;
  badet::ReferenceDetectorOptions ref_options;
  badet::PipelineOptions options;
  app.add_option("--seeds", seeds, "seed range A-B (inclusive) or one seed");
  app.add_option("--frames", frames, "frames per sequence")->check(CLI::Range(2, 100000));
  app.add_option("--json", json_path, "write every figure as JSON to this file");
  app.add_option("--out", out_dir,
                 "write the pictures into this folder: bev_tracklets.svg (bird's-eye view of the longest refined "
                 "tracklets) and pr_curves.svg (precision-recall by distance band, every stage)");
  app.add_option("--pictures", pictures, "tracklets in the picture")->check(CLI::Range(1, 16));
  std::string features_kind = "classical", extractor_file;
  app.add_option("--features", features_kind,
                 "RoI features: the classical dense descriptor, or the learned network (badet.learned's TorchScript "
                 "extractor through libtorch)")
      ->capture_default_str()
      ->check(CLI::IsMember({"classical", "learned"}));
  app.add_option("--extractor", extractor_file,
                 "with --features learned: the TorchScript extractor (default: the committed "
                 "python/badet/data/roi_features.torchscript.pt)");
  app.add_option("--grid-rows", ref_options.rows, "RoI grid rows of both feature sources")->check(CLI::Range(2, 128));
  app.add_option("--grid-cols", ref_options.cols, "RoI grid columns of both feature sources")->check(CLI::Range(2, 128));
  app.add_option("--tau", options.tracks.tau, "also match tracklet entries k and k + tau")->check(CLI::Range(1, 100));
  // OBA variants, for measuring the choices behind the defaults (docs/pipeline.md).
  std::string loss_name = "cauchy";
  double loss_scale = 1.0;
  app.add_option("--pixel-sigma", options.oba.pixel_sigma, "OBA reprojection std dev, pixels")->check(CLI::PositiveNumber);
  app.add_option("--loss", loss_name, "OBA robust loss on the reprojection residuals")
      ->check(CLI::IsMember({"none", "huber", "cauchy", "soft_l1", "arctan", "tukey"}));
  app.add_option("--loss-scale", loss_scale, "scale of the robust loss, whitened units")->check(CLI::PositiveNumber);
  app.add_option("--velocity-sigma", options.oba.velocity_sigma, "OBA constant-velocity prior std dev, metres")
      ->check(CLI::PositiveNumber);
  app.add_option("--yaw-rate-sigma", options.oba.yaw_rate_sigma, "OBA constant-yaw-rate prior std dev, radians")
      ->check(CLI::PositiveNumber);
  bool no_yaw_rate = false;
  app.add_flag("--no-yaw-rate", no_yaw_rate, "no constant-yaw-rate prior in OBA");
  bool no_keypoint_prior = false;
  app.add_flag("--no-keypoint-prior", no_keypoint_prior, "no weak Gaussian prior on the keypoints");
  std::string prior_centre = "start";
  app.add_option("--keypoint-prior-centre", prior_centre,
                 "where the keypoint prior is centred: each keypoint's starting point, or the box centre")
      ->check(CLI::IsMember({"start", "box_centre"}));
  app.add_option("--keypoint-prior-scale", options.oba.keypoint_prior_scale,
                 "keypoint prior std dev over the starting box's half diagonal")
      ->check(CLI::PositiveNumber);
  app.add_option("--function-tolerance", options.oba.solver.function_tolerance,
                 "OBA's LM stops when the cost decreases by less than this fraction")
      ->check(CLI::NonNegativeNumber);
  std::string oba_linear_solver = badet::solver::to_string(options.oba.solver.linear_solver);
  app.add_option("--oba-linear-solver", oba_linear_solver,
                 "OBA's reduced system: dense Cholesky, or conjugate gradients on the implicit Schur complement")
      ->check(CLI::IsMember({"schur_dense", "schur_pcg"}));
  app.add_option("--oba-linear-model-tolerance", options.oba.solver.linear_model_tolerance,
                 "schur_pcg: Nash-Sofer stopping tolerance of the conjugate gradients")
      ->check(CLI::Range(1e-12, 0.999));
  app.add_option("--min-frames", options.oba.min_frames, "tracklets shorter than this are not refined")
      ->check(CLI::Range(1, 100000));
  app.add_option("--tracker-giou-gate", options.tracker.threshold,
                 "the tracker associates a detection with a track when their 3D GIoU exceeds this "
                 "(ImmortalTracker: -0.5)")
      ->capture_default_str()
      ->check(CLI::Range(-1.0, 1.0));
  bool no_cell_weights = false, no_frame_times = false;
  app.add_flag("--no-cell-weights", no_cell_weights, "weight every observation alike (not by its cell's quantisation error)");
  app.add_flag("--equal-spacing", no_frame_times, "velocity prior as if a tracklet's frames were equally spaced");
  bool no_occlusion_mask = false, no_subcell = false;
  app.add_flag("--no-subcell", no_subcell, "observations at the matched cells' centres (no sub-cell peaks)");
  app.add_option("--top-k", options.tracks.match.k, "keep the k most similar RANSAC inliers per frame pair (0: all)")
      ->check(CLI::NonNegativeNumber);
  bool no_continuation = false;
  app.add_flag("--no-track-continuation", no_continuation,
               "rank the top k by similarity alone (default: matches that continue a track first)");
  bool no_featuremetric = false;
  app.add_flag("--no-featuremetric", no_featuremetric,
               "OBA's reprojection solution alone (no featuremetric refinement on the RoI features, paper Eq. 9)");
  bool no_static_test = false;
  app.add_flag("--no-static-test", no_static_test,
               "solve every tracklet with the constant-velocity prior (default: tracklets whose detections stand still "
               "with the static one)");
  bool no_upright = false;
  app.add_flag("--no-upright", no_upright, "RANSAC with the 5-point essential matrix (default: 3-point upright)");
  app.add_option("--lo-inner-samples", options.tracks.filter.ransac.lo_inner_samples,
                 "LO-RANSAC inner samples per new best model in the match filter")
      ->check(CLI::NonNegativeNumber)
      ->default_val(options.tracks.filter.ransac.lo_inner_samples);
  bool no_final_refinement = false;
  app.add_flag("--no-final-refinement", no_final_refinement,
               "match filter: the inliers of the LO-RANSAC model, without its final Sampson polish");
  bool no_fundamental = false;
  app.add_flag("--no-fundamental-fallback", no_fundamental,
               "no fundamental-matrix RANSAC when the essential matrix finds no model");
  app.add_flag("--no-occlusion-mask", no_occlusion_mask, "keep cells whose ray meets another detection first");
  app.add_option("--acceptance-chi2", options.acceptance_chi2,
                 "OBA boxes replace the tracked ones when their mean prior chi-square is at most this (0: always)")
      ->check(CLI::NonNegativeNumber);
  app.add_flag("--quiet", quiet, "no progress display");
  bool check_observations = false;
  bool check_convergence = false;
  app.add_flag("--check-convergence", check_convergence,
               "solve every OBA problem again to convergence (function tolerance 1e-9) and report how far the "
               "pipeline's solves stop from it");
  app.add_flag("--check-observations", check_observations,
               "measure the OBA observations against the ground-truth boxes (off-box share, errors)");
  Oracle oracle;
  app.add_option("--oracle-observations", oracle.max_cells,
                 "measurement only: before OBA keep the observations within this many cells of the ground truth")
      ->check(CLI::PositiveNumber);
  app.add_option("--oracle-noise", oracle.noise_cells,
                 "measurement only: OBA observations at their true positions plus Gaussian noise of this many cells")
      ->check(CLI::NonNegativeNumber);
  std::string rescore = badet::rescore_rule_name(options.rescore.rule);
  app.add_option("--rescore", rescore, "tracklet rescoring: the tracklet's maximum score (the paper), the mean over nearby frames, or none")
      ->capture_default_str()
      ->check(CLI::IsMember({"max", "mean", "none"}));
  app.add_option("--rescore-half-window", options.rescore.half_window,
                 "with --rescore mean: frames either side that share a score (negative: the whole tracklet)")
      ->capture_default_str();
  std::string confidence = "default";
  app.add_option("--confidence", confidence,
                 "score of the boxes from the OBA stage on: the fitted box confidence (default) or the first-stage "
                 "score (none)")
      ->capture_default_str()
      ->check(CLI::IsMember({"default", "none"}));
  std::string dump_boxes;
  app.add_option("--dump-boxes", dump_boxes,
                 "write one CSV row per box of the OBA stage (its evidence and its IoU with the ground truth) to this "
                 "file, for fitting the box confidence (scripts/fit_confidence.py)");
  bool oracle_scores = false;
  app.add_flag("--oracle-scores", oracle_scores,
               "measurement only: every stage's box scored as the simulated detector scores its own box "
               "(its logit moved by the IoU gain times the change of IoU with the ground truth)");
  std::string detector_errors = "full";
  app.add_option("--detector-errors", detector_errors,
                 "measurement only: the simulated detector's errors as modelled (full), without their per-frame parts "
                 "(persistent), reduced to their constant per-object parts (constant), or to the constant part of "
                 "the depth alone (depth-scale)")
      ->capture_default_str()
      ->check(CLI::IsMember({"full", "persistent", "constant", "depth-scale"}));
  CLI11_PARSE(app, argc, argv);
  // The learned features on the reference grid only when one is asked for: the extractor's own
  // grid otherwise (its forward, which the torch tests compare with Python).
  const bool grid_given = app.count("--grid-rows") + app.count("--grid-cols") > 0;
  const int learned_rows = grid_given ? ref_options.rows : 0, learned_cols = grid_given ? ref_options.cols : 0;
  options.rescore.rule = *badet::parse_rescore_rule(rescore);  // CLI11 checked the name
  if (confidence == "none") options.confidence = badet::ConfidenceModel::none();
  if (!dump_boxes.empty() && confidence != "none") {
    std::cerr << "--dump-boxes needs --confidence none (the rescored first-stage scores are read from the "
                 "rescoring stage)\n";
    return 2;
  }
  options.oba.loss = *badet::solver::parse_loss(loss_name, loss_scale);
  options.oba.solver.linear_solver = *badet::solver::parse_linear_solver(oba_linear_solver);
  options.cell_quantisation_weights = !no_cell_weights;
  options.oba_frame_times = !no_frame_times;
  options.mask_occluded = !no_occlusion_mask;
  options.tracks.subcell = !no_subcell;
  options.tracks.continue_tracks = !no_continuation;
  options.oba.featuremetric.enabled = !no_featuremetric;
  options.static_test = !no_static_test;
  options.tracks.filter.upright = !no_upright;
  options.tracks.filter.ransac.final_refinement = !no_final_refinement;
  options.tracks.filter.fundamental_fallback = !no_fundamental;
  options.oba.constant_yaw_rate = !no_yaw_rate;
  options.oba.keypoint_prior = !no_keypoint_prior;
  options.oba.keypoint_prior_centre =
      prior_centre == "start" ? badet::oba::KeypointPriorCentre::start : badet::oba::KeypointPriorCentre::box_centre;
  options.online = false;  // the offline result (finish()) is evaluated; no per-frame window solves
  options.keep_observations = check_observations;

  std::uint64_t first_seed = 0, last_seed = 0;
  if (!badet::examples::parse_range(seeds, first_seed, last_seed)) {
    std::cerr << "error: --seeds must be A-B with A <= B\n";
    return 1;
  }
  try {
    std::optional<badet::examples::RoiFeatureFunction> learned_features;
    if (features_kind == "learned") learned_features = badet::examples::learned_roi_features(extractor_file);
    badet::sim::SequenceOptions so;
    so.num_frames = frames;
    const badet::sim::SimulatedMonocularDetector sim_detector(reduced_detector_errors(detector_errors));
    std::array<badet::eval::ApEvaluator, kStages> ap;
    std::array<std::vector<badet::eval::MotSequence>, kStages> mot;
    badet::PipelineStats total;
    double render_s = 0, track_length_sum = 0;
    // The tracks of the tracklets OBA solved (the paper optimises only objects seen in >= 10
    // frames): summed over tracks, and per object (the paper's "average keypoint tracklet length
    // for each object", Table 6).
    long solved_tracks = 0, solved_objects = 0;
    double solved_length_sum = 0, solved_object_mean_sum = 0;
    long sequences = 0;
    std::vector<PictureTrack> picture;
    constexpr std::size_t kBands = 3;
    const double band_edges[kBands + 1] = {0, 30, 50, 1e300};
    const char* const kBandNames[kBands] = {"[0, 30)", "[30, 50)", "[50, inf)"};
    std::array<std::array<ComponentErrors, kBands>, 3> comp;  // first stage, tracking, OBA
    // The same for the boxes of the tracklets whose OBA boxes were accepted.
    std::array<std::array<ComponentErrors, kBands>, 3> comp_refined;
    // Boxes per band by what happened to their tracklet: accepted, rejected by the acceptance
    // test, too few frames, too few keypoints, solver failed (or no tracklet).
    std::array<std::array<long, 5>, kBands> box_fate{};
    std::array<ObservationCheck, kBands> obs_check;
    nlohmann::json tracklet_depths = nlohmann::json::array();
    ConvergenceCheck convergence(options.oba);
    const auto wall0 = Clock::now();
    const badet::examples::SeedProgress progress(first_seed, last_seed, frames, quiet);

    std::ofstream dump;
    if (!dump_boxes.empty()) {
      dump.open(dump_boxes);
      if (!dump) throw std::runtime_error("cannot write " + dump_boxes);
      dump << std::setprecision(9)
           << "seed,frame,detection,gt_distance,score,accepted,tracklet_frames,frame_observations,keypoint_tracks,"
              "z_first_stage,z_refined,sigma_z,iou_first_stage,iou_refined,track_id,score_rescored\n";
    }
    for (std::uint64_t seed = first_seed; seed <= last_seed; ++seed) {
      const auto scene = badet::sim::make_scene(seed, so);
      const badet::sim::Frame* current = nullptr;
      std::vector<std::vector<int>> det_gt(static_cast<std::size_t>(frames));  // gt id of each detection
      auto source = [&](const badet::PipelineFrame& f) {
        const auto dets = sim_detector.detect(scene, *current);
        badet::FrameDetections out;
        for (const auto& d : dets) {
          out.push_back(d.det);
          det_gt[static_cast<std::size_t>(f.index)].push_back(d.gt_id);
        }
        return out;
      };
      std::vector<std::vector<badet::eval::GroundTruthBox>> gt(static_cast<std::size_t>(frames));
      std::vector<std::map<int, badet::Box3D<double>>> gt_world(static_cast<std::size_t>(frames));
      std::vector<std::map<int, badet::Box3D<double>>> gt_cam(static_cast<std::size_t>(frames));
      const GroundTruthView truth_view{det_gt, gt_cam, scene.camera, band_edges};
      badet::PipelineOptions seq_options = options;
      if (oracle.max_cells > 0 || oracle.noise_cells >= 0) {
        oracle.rng.seed(seed);
        seq_options.observation_filter = [&](const badet::TrackletRecord& t, std::vector<badet::oba::Observation>& o) {
          oracle.apply(t, o, truth_view);
        };
      }
      if (check_convergence) {
        seq_options.oba_input_observer = [&](std::span<const badet::oba::FrameInput> f,
                                             std::span<const badet::oba::Observation> o,
                                             const badet::PinholeCamera<double>& c) { convergence.add(f, o, c); };
      }
      DemoDetector<decltype(source)> detector{badet::ReferenceDetector(source, ref_options),
                                              learned_features ? &*learned_features : nullptr, learned_rows,
                                              learned_cols};
      badet::Pipeline pipeline(detector, scene.camera, seq_options);
      std::vector<badet::SE3<double>> poses;
      badet::eval::MotSequence truth;
      truth.name = std::to_string(seed);
      truth.num_frames = frames;
      for (int f = 0; f < frames; ++f) {
        progress.frame(seed, f);
        auto t0 = Clock::now();
        const auto frame = badet::sim::render_frame(scene, f);
        render_s += seconds_since(t0);
        current = &frame;
        gt[static_cast<std::size_t>(f)] = rule.boxes(frame);
        for (const auto& o : frame.objects) {
          gt_world[static_cast<std::size_t>(f)][o.id] = o.box_world;
          gt_cam[static_cast<std::size_t>(f)][o.id] = o.box_cam;
          truth.ground_truth.push_back(to_label(o, f, rule.ignored(o)));
        }
        poses.push_back(frame.T_world_cam);
        pipeline.push({f, &frame.image, frame.T_world_cam});
      }
      const badet::PipelineResult result = pipeline.finish();
      progress.sequence_done(seed);

      // `--oracle-scores`: the score a box would get from the simulated detector's IoU-aware score
      // model, given the same noise and visibility as its detection.
      // Up to the OBA stage the oracle starts from the detection's own score (the OBA stage's
      // score is the box confidence); the later stages from their rescored scores.
      auto stage_score = [&](const badet::OutputBox& b, int f, std::size_t stage) {
        if (!oracle_scores || b.detection < 0) return b.score;
        const auto* g = truth_box(det_gt, gt_cam, f, b.detection);
        if (g == nullptr) return b.score;
        const badet::OutputBox* det = nullptr;
        for (const auto& b0 : result.stages[0][static_cast<std::size_t>(f)]) {
          if (b0.detection == b.detection) det = &b0;
        }
        if (det == nullptr) return b.score;
        const double base = stage <= 2 ? det->score : b.score;
        const double logit = std::log(base / (1 - base)) + sim_detector.options().score_iou_gain *
                                                              (badet::iou_3d(b.box, *g) - badet::iou_3d(det->box, *g));
        return 1 / (1 + std::exp(-logit));
      };
      for (std::size_t s = 0; s < kStages; ++s) {
        badet::eval::MotSequence seq = truth;
        for (int f = 0; f < frames; ++f) {
          std::vector<badet::Detection> dets;
          for (const auto& b : result.stages[s][static_cast<std::size_t>(f)]) {
            badet::Detection d;
            d.cls = b.cls;
            d.score = stage_score(b, f, s);
            d.box3d = b.box;
            dets.push_back(d);
            if (s > 0) {
              badet::eval::KittiTrackingResult r;
              r.frame = f;
              r.track_id = b.track_id;
              r.box3d = b.box;
              r.score = b.score;
              seq.results.push_back(r);
            }
          }
          ap[s].add_frame(dets, gt[static_cast<std::size_t>(f)]);
        }
        if (s > 0) mot[s].push_back(std::move(seq));
      }

      if (dump.is_open()) {
        // The rescoring stage's score of each box: with --confidence none, the rescored
        // first-stage score (the input of the rescoring stage's confidence).
        std::map<std::pair<int, int>, double> rescored;
        for (const auto& frame_boxes : result.stages[3]) {
          for (const auto& b : frame_boxes) rescored[{b.frame, b.track_id}] = b.score;
        }
        for (const auto& t : result.tracklets) {
          const bool accepted = t.status == badet::oba::ObaStatus::refined && t.accepted;
          for (const auto& e : t.frames) {
            const auto* g = truth_box(det_gt, gt_cam, e.frame, e.detection);
            const auto& d = e.first_stage;
            const double sigma_z = d.sigma ? (*d.sigma)[2] : std::numeric_limits<double>::quiet_NaN();
            dump << seed << ',' << e.frame << ',' << e.detection << ',' << (g != nullptr ? g->center.norm() : -1.0)
                 << ',' << d.score << ',' << (accepted ? 1 : 0) << ',' << t.frames.size() << ',' << e.observations
                 << ',' << t.keypoint_tracks << ',' << d.box3d.center.z() << ',' << e.refined.center.z() << ','
                 << sigma_z << ',' << (g != nullptr ? badet::iou_3d(d.box3d, *g) : 0.0) << ','
                 << (g != nullptr ? badet::iou_3d(e.refined, *g) : 0.0) << ',' << t.id << ','
                 << rescored.at({e.frame, t.id}) << '\n';
          }
        }
      }

      // (frame, detection) -> index into box_fate (0: in an accepted OBA tracklet).
      std::map<std::pair<int, int>, std::size_t> fate;
      for (const auto& t : result.tracklets) {
        const std::size_t k = t.status == badet::oba::ObaStatus::refined ? (t.accepted ? 0 : 1)
                              : t.status == badet::oba::ObaStatus::too_few_frames    ? 2
                              : t.status == badet::oba::ObaStatus::too_few_keypoints ? 3
                                                                                     : 4;
        for (const auto& e : t.frames) fate[{e.frame, e.detection}] = k;
      }
      for (std::size_t s = 0; s < comp.size(); ++s) {
        for (int f = 0; f < frames; ++f) {
          for (const auto& b : result.stages[s][static_cast<std::size_t>(f)]) {
            if (b.detection < 0) continue;
            const auto* g = truth_box(det_gt, gt_cam, f, b.detection);
            if (g == nullptr) continue;
            const std::size_t band = band_of(band_edges, g->center.norm());
            const auto it = fate.find({f, b.detection});
            const std::size_t k = it == fate.end() ? 4 : it->second;
            comp[s][band].add(b.box, *g);
            if (k == 0) comp_refined[s][band].add(b.box, *g);
            if (s == 0) ++box_fate[band][k];
          }
        }
      }

      // The picture: the longest refined tracklets of the first sequence, in the world frame.
      if (seed == first_seed && !out_dir.empty()) {
        std::vector<const badet::TrackletRecord*> refined;
        for (const auto& t : result.tracklets) {
          if (t.status == badet::oba::ObaStatus::refined) refined.push_back(&t);
        }
        std::sort(refined.begin(), refined.end(),
                  [](const auto* a, const auto* b) { return a->frames.size() > b->frames.size(); });
        for (const auto* t : refined) {
          if (static_cast<int>(picture.size()) >= pictures) break;
          PictureTrack p;
          p.id = t->id;
          for (const auto& e : t->frames) {
            const auto* g = truth_box(det_gt, gt_world, e.frame, e.detection);
            const auto* g_cam = truth_box(det_gt, gt_cam, e.frame, e.detection);
            if (g == nullptr || g_cam == nullptr) continue;
            const auto& T = poses[static_cast<std::size_t>(e.frame)];
            p.frame.push_back(e.frame);
            p.gt.push_back(*g);
            p.first.push_back(badet::transform_box(T, e.first_stage.box3d));
            p.tracked.push_back(badet::transform_box(T, e.tracked));
            p.refined.push_back(badet::transform_box(T, e.refined));
            p.T_world_cam.push_back(T);
            p.dz_first.push_back(std::abs(e.first_stage.box3d.center.z() - g_cam->center.z()));
            p.dz_tracked.push_back(std::abs(e.tracked.center.z() - g_cam->center.z()));
            p.dz_refined.push_back(std::abs(e.refined.center.z() - g_cam->center.z()));
          }
          if (!p.gt.empty()) picture.push_back(std::move(p));
        }
      }

      // Per solved tracklet, the depth of each stage's boxes over the true depth (mean and sd over
      // the frames): OBA with consistent observations narrows the sd; the mean is its scale.
      if (!json_path.empty()) {
        for (const auto& t : result.tracklets) {
          if (t.status != badet::oba::ObaStatus::refined) continue;
          std::array<std::vector<double>, 3> ratio;  // first stage, tracking, OBA
          double z_sum = 0;
          for (const auto& e : t.frames) {
            const auto* g = truth_box(det_gt, gt_cam, e.frame, e.detection);
            if (g == nullptr) continue;
            const double z = g->center.z();
            z_sum += z;
            ratio[0].push_back(e.first_stage.box3d.center.z() / z);
            ratio[1].push_back(e.tracked.center.z() / z);
            ratio[2].push_back(e.refined.center.z() / z);
          }
          if (ratio[0].empty()) continue;
          const auto n = static_cast<double>(ratio[0].size());
          nlohmann::json jt{{"seed", seed}, {"id", t.id}, {"frames", t.frames.size()}, {"observations", t.observations},
                            {"keypoint_tracks", t.keypoint_tracks}, {"iterations", t.iterations},
                            {"prior_chi2", t.prior_chi2}, {"accepted", t.accepted}, {"mean_true_depth", z_sum / n}};
          const char* const names[3] = {"first_stage", "tracking", "oba"};
          for (std::size_t k = 0; k < 3; ++k) {
            double m = 0, q = 0;
            for (const double x : ratio[k]) m += x / n;
            for (const double x : ratio[k]) q += (x - m) * (x - m) / n;
            jt[std::string("depth_ratio_") + names[k]] = {{"mean", m}, {"sd", std::sqrt(q)}};
          }
          tracklet_depths.push_back(std::move(jt));
        }
      }
      if (check_observations) {
        for (const auto& t : result.tracklets) {
          for (const auto& [id, track] : tracks_by_keypoint(t.kept_observations)) {
            ObservationCheck::add_track(t, track, truth_view, obs_check);
          }
        }
      }
      for (const auto& t : result.tracklets) {
        if (t.status != badet::oba::ObaStatus::refined || t.keypoint_tracks == 0) continue;
        solved_tracks += t.keypoint_tracks;
        solved_length_sum += t.mean_track_length * static_cast<double>(t.keypoint_tracks);
        ++solved_objects;
        solved_object_mean_sum += t.mean_track_length;
      }
      const auto& st = result.stats;
      total.frames += st.frames;
      total.detections += st.detections;
      total.detect_s += st.detect_s;
      total.features_s += st.features_s;
      total.tracking_s += st.tracking_s;
      total.matching_s += st.matching_s;
      total.tracks_s += st.tracks_s;
      total.oba_s += st.oba_s;
      total.post_s += st.post_s;
      total.frame_pairs += st.frame_pairs;
      total.matches += st.matches;
      total.inliers += st.inliers;
      total.ransac_runs += st.ransac_runs;
      total.ransac_iterations += st.ransac_iterations;
      total.ransac_refinements += st.ransac_refinements;
      for (std::size_t k = 0; k < total.pairs_by_model.size(); ++k) total.pairs_by_model[k] += st.pairs_by_model[k];
      total.tracklets += st.tracklets;
      total.refined_tracklets += st.refined_tracklets;
      total.rejected_tracklets += st.rejected_tracklets;
      total.featuremetric_tracklets += st.featuremetric_tracklets;
      total.static_tracklets += st.static_tracklets;
      total.keypoint_tracks += st.keypoint_tracks;
      track_length_sum += st.mean_keypoint_track_length * static_cast<double>(st.keypoint_tracks);
      ++sequences;
      if (seed == last_seed) break;
    }
    progress.done();
    total.mean_keypoint_track_length =
        total.keypoint_tracks > 0 ? track_length_sum / static_cast<double>(total.keypoint_tracks) : 0;

    // Results.
    std::array<badet::eval::ApResult, kStages> res;
    for (std::size_t s = 0; s < kStages; ++s) res[s] = ap[s].result();
    badet::eval::ClearMotOptions mo;
    mo.max_truncation = 0.5;  // ignored ground truth carries truncation 1 (to_label)
    mo.max_occlusion = 3;
    mo.min_height = 0;
    mo.neighbour_classes.clear();
    std::array<badet::eval::ClearMotResult, kStages> mres{};
    for (std::size_t s = 1; s < kStages; ++s) mres[s] = badet::eval::evaluate_clear_mot(mot[s], mo);

    const double nfr = static_cast<double>(std::max<long>(1, total.frames));
    std::printf("badet_demo: %ld simulated sequences (seeds %llu-%llu), %d frames each, %ld frames, %.1f s\n",
                sequences, static_cast<unsigned long long>(first_seed), static_cast<unsigned long long>(last_seed),
                frames, total.frames, seconds_since(wall0));
    if (detector_errors != "full") std::printf("detector errors reduced: %s (measurement only)\n", detector_errors.c_str());
    std::printf("\nablation (3D AP / APH in %%, KITTI 40-point rule; MOTA / MOTP at 3D IoU 0.25)\n");
    std::printf("%-17s %6s %6s %6s | %-20s | %-20s | %6s %6s\n", "stage", "AP70", "APH70", "AP50",
                "AP70 by band", "AP50 by band", "MOTA", "MOTP");
    for (std::size_t s = 0; s < kStages; ++s) {
      const auto& r = res[s];
      char b70[64], b50[64], mota[16] = "     -", motp[16] = "     -";
      std::snprintf(b70, sizeof b70, "%5.2f %5.2f %5.2f", 100 * r.bands[0].ap[0], 100 * r.bands[1].ap[0],
                    100 * r.bands[2].ap[0]);
      std::snprintf(b50, sizeof b50, "%5.2f %5.2f %5.2f", 100 * r.bands[0].ap[1], 100 * r.bands[1].ap[1],
                    100 * r.bands[2].ap[1]);
      if (s > 0) {
        std::snprintf(mota, sizeof mota, "%6.2f", 100 * mres[s].mota);
        std::snprintf(motp, sizeof motp, "%6.3f", mres[s].motp);
      }
      std::printf("%-17s %6.2f %6.2f %6.2f | %-20s | %-20s | %6s %6s\n", badet::to_string(static_cast<PipelineStage>(s)),
                  100 * r.overall.ap[0], 100 * r.overall.aph[0], 100 * r.overall.ap[1], b70, b50, mota, motp);
    }
    std::printf("(bands [0, 30), [30, 50), [50, inf) m)\n");
    // The 40-point AP adds a point only where the recall reaches k / 40: a band with a few per
    // cent recall at IoU 0.7 (the far one) has an AP70 of one or two precisions, so its figure
    // moves in steps; the counts say how far a band is from its next step.
    std::printf("\ntrue positives at IoU 0.7 by band (recall); the 40-point AP needs a recall of k / 40 for its k-th point\n");
    std::printf("%-17s %-17s %-17s %s\n", "stage", "[0, 30)", "[30, 50)", "[50, inf)");
    for (std::size_t s = 0; s < kStages; ++s) {
      char cells[3][32];
      for (std::size_t b = 0; b < 3; ++b) {
        const auto& br = res[s].bands[b];
        std::snprintf(cells[b], sizeof cells[b], "%d (%.3f)", br.tp[0],
                      br.num_gt > 0 ? br.tp[0] / static_cast<double>(br.num_gt) : 0.0);
      }
      std::printf("%-17s %-17s %-17s %s\n", badet::to_string(static_cast<PipelineStage>(s)), cells[0], cells[1], cells[2]);
    }
    std::printf("%-17s %-17d %-17d %d\n", "ground truths", res[0].bands[0].num_gt, res[0].bands[1].num_gt,
                res[0].bands[2].num_gt);
    std::printf("\npose errors of matched boxes: first stage / + tracking / + OBA\n");
    std::printf("%-11s %22s %22s %22s %22s\n", "band", "|dz| m", "|dz|/z", "|dx| m", "|dyaw| rad");
    const auto& p0 = res[0];
    const auto& p1 = res[static_cast<std::size_t>(PipelineStage::tracking)];
    const auto& p2 = res[static_cast<std::size_t>(PipelineStage::oba)];
    for (std::size_t b = 0; b <= p0.bands.size(); ++b) {
      const auto pick = [&](const badet::eval::ApResult& r) -> const auto& {
        return b < r.bands.size() ? r.bands[b].pose : r.overall.pose;
      };
      const auto &x = pick(p0), &y = pick(p1), &z = pick(p2);
      std::printf("%-11s %6.2f / %5.2f / %5.2f %6.3f / %5.3f / %5.3f %6.2f / %5.2f / %5.2f %6.3f / %5.3f / %5.3f\n",
                  badet::examples::band_label(b < p0.bands.size() ? p0.bands[b] : p0.overall).c_str(),
                  x.depth_abs_mean, y.depth_abs_mean, z.depth_abs_mean, x.depth_rel_mean, y.depth_rel_mean,
                  z.depth_rel_mean, x.lateral_abs_mean, y.lateral_abs_mean, z.lateral_abs_mean, x.yaw_abs_mean,
                  y.yaw_abs_mean, z.yaw_abs_mean);
    }
    std::printf("\nmedian errors of boxes against the ground truth of their detection: first stage / + tracking / + OBA\n");
    std::printf("%-10s %19s %19s %19s %19s %19s %22s %19s\n", "band", "|dx| m", "|dy| m", "|dz| m", "|dl| m", "|dh| m",
                "|dyaw mod pi| rad", "IoU>=0.7 share");
    for (std::size_t b = 0; b < kBands; ++b) {
      const auto& e0 = comp[0][b];
      const auto& e1 = comp[1][b];
      const auto& e2 = comp[2][b];
      const auto m = [](const std::vector<double>& v) { return ComponentErrors::median(v); };
      std::printf("%-10s %5.2f/%5.2f/%5.2f   %5.2f/%5.2f/%5.2f   %5.2f/%5.2f/%5.2f   %5.2f/%5.2f/%5.2f   "
                  "%5.2f/%5.2f/%5.2f   %6.3f/%6.3f/%6.3f   %5.3f/%5.3f/%5.3f\n",
                  kBandNames[b], m(e0.dx), m(e1.dx), m(e2.dx), m(e0.dy),
                  m(e1.dy), m(e2.dy), m(e0.dz), m(e1.dz), m(e2.dz), m(e0.dl), m(e1.dl), m(e2.dl), m(e0.dh), m(e1.dh),
                  m(e2.dh), m(e0.dyaw), m(e1.dyaw), m(e2.dyaw), ComponentErrors::share_above(e0.iou, 0.7),
                  ComponentErrors::share_above(e1.iou, 0.7), ComponentErrors::share_above(e2.iou, 0.7));
    }
    std::printf("\nfirst-stage boxes of real objects by their tracklet's OBA: accepted, rejected by the acceptance test, "
                "too few frames, too few keypoints, failed or no tracklet\n");
    for (std::size_t b = 0; b < kBands; ++b) {
      long n = 0;
      for (long c : box_fate[b]) n += c;
      const auto share = [&](std::size_t k) { return n > 0 ? static_cast<double>(box_fate[b][k]) / static_cast<double>(n) : 0.0; };
      std::printf("%-10s %6ld boxes   %5.3f %5.3f %5.3f %5.3f %5.3f\n", kBandNames[b], n, share(0), share(1), share(2), share(3),
                  share(4));
    }
    std::printf("\nboxes of the tracklets whose OBA boxes were accepted: share of the band's boxes; median |dz| m and "
                "IoU>=0.7 share, first stage / + tracking / + OBA\n");
    for (std::size_t b = 0; b < kBands; ++b) {
      const auto& e0 = comp_refined[0][b];
      const auto& e1 = comp_refined[1][b];
      const auto& e2 = comp_refined[2][b];
      const double share = comp[0][b].iou.empty() ? std::nan("")
                                                  : static_cast<double>(e0.iou.size()) / static_cast<double>(comp[0][b].iou.size());
      std::printf("%-10s %5.3f   %5.2f/%5.2f/%5.2f   %5.3f/%5.3f/%5.3f\n", kBandNames[b], share,
                  ComponentErrors::median(e0.dz), ComponentErrors::median(e1.dz), ComponentErrors::median(e2.dz),
                  ComponentErrors::share_above(e0.iou, 0.7), ComponentErrors::share_above(e1.iou, 0.7),
                  ComponentErrors::share_above(e2.iou, 0.7));
    }
    auto per_pair = [&](long v) {
      return total.frame_pairs > 0 ? static_cast<double>(v) / static_cast<double>(total.frame_pairs) : 0.0;
    };
    std::printf("\ntracklets %ld, solved by OBA %ld (rejected by the acceptance test %ld, featuremetric %ld, accepted as "
                "standing objects %ld); frame pairs %ld, matches %ld, RANSAC inliers %ld\n",
                total.tracklets, total.refined_tracklets, total.rejected_tracklets, total.featuremetric_tracklets,
                total.static_tracklets,
                total.frame_pairs, total.matches, total.inliers);
    std::printf("RANSAC per frame pair: %.2f runs, %.1f samples, %.2f local optimisations; pairs accepted by the "
                "essential matrix %ld, the fundamental matrix %ld, none %ld\n",
                per_pair(total.ransac_runs), per_pair(total.ransac_iterations), per_pair(total.ransac_refinements),
                total.pairs_by_model[1], total.pairs_by_model[2], total.pairs_by_model[0]);
    const double solved_mean = solved_tracks > 0 ? solved_length_sum / static_cast<double>(solved_tracks) : 0;
    const double solved_object_mean =
        solved_objects > 0 ? solved_object_mean_sum / static_cast<double>(solved_objects) : 0;
    std::printf("keypoint tracks %ld, mean keypoint-track length %.2f frames; in the tracklets OBA solved: %ld tracks, "
                "mean %.2f frames, per-tracklet mean %.2f frames\n",
                total.keypoint_tracks, total.mean_keypoint_track_length, solved_tracks, solved_mean,
                solved_object_mean);
    if (check_observations) {
      std::printf("\nOBA observations against the ground-truth boxes (--check-observations)\n");
      std::printf("band           observations  off the box  error px: median  p90 | cells: median  >1 cell | mean "
                  "within 1 cell: x y\n");
      for (std::size_t b = 0; b < kBands; ++b) {
        const auto c = obs_check[b].summary();
        std::printf("%-12s %14ld %12.3f %16.2f %5.2f %15.2f %8.3f %13.3f %6.3f\n", kBandNames[b], c.observations,
                    c.off_box_share, c.median_px, c.p90_px, c.median_cells, c.above_one_cell, c.bias_cells.x(),
                    c.bias_cells.y());
      }
    }
    if (check_convergence) {
      const auto c = convergence.summary();
      std::printf("\nOBA against its converged solutions (--check-convergence): %ld tracklets, LM steps per solve %.2f "
                  "(function tolerance %g) and %.2f (1e-9), summed final cost %.6g and %.6g\n",
                  convergence.tracklets, c["steps_per_solve"].get<double>(), options.oba.solver.function_tolerance,
                  c["steps_per_solve_converged"].get<double>(), convergence.cost_stopped, convergence.cost_converged);
      std::printf("depth off the converged solve, per tracklet: mean %.4f, median %.4f, p90 %.4f m; in sigma_z: "
                  "median %.4f, p90 %.4f\n",
                  c["depth_off_m"]["mean"].get<double>(), c["depth_off_m"]["median"].get<double>(),
                  c["depth_off_m"]["p90"].get<double>(), c["depth_off_sigma_z"]["median"].get<double>(),
                  c["depth_off_sigma_z"]["p90"].get<double>());
    }
    std::printf("\ntime per frame (ms, one thread; %.1f detections per frame)\n",
                static_cast<double>(total.detections) / nfr);
    std::printf("  render (simulator)        %8.3f\n", 1e3 * render_s / nfr);
    std::printf("  network: boxes            %8.3f   (SimulatedMonocularDetector)\n", 1e3 * total.detect_s / nfr);
    std::printf("  network: RoI features     %8.3f   (%s)\n", 1e3 * total.features_s / nfr,
                learned_features ? "learned network, libtorch" : "dense descriptor");
    std::printf("  3D tracking               %8.3f\n", 1e3 * total.tracking_s / nfr);
    std::printf("  matching + RANSAC         %8.3f\n", 1e3 * total.matching_s / nfr);
    std::printf("  feature tracks            %8.3f\n", 1e3 * total.tracks_s / nfr);
    std::printf("  OBA                       %8.3f\n", 1e3 * total.oba_s / nfr);
    std::printf("  rescoring + interpolation %8.3f\n", 1e3 * total.post_s / nfr);
    std::printf("  badet total (no network)  %8.3f\n", 1e3 * total.badet_s_per_frame());

    if (!out_dir.empty() && !picture.empty()) {
      std::filesystem::create_directories(out_dir);
      const auto file = std::filesystem::path(out_dir) / "bev_tracklets.svg";
      write_bev_svg(file, picture, 6);
      std::printf("\npicture: %s\n", file.string().c_str());
    }
    if (!out_dir.empty()) {
      std::filesystem::create_directories(out_dir);
      const auto file = std::filesystem::path(out_dir) / "pr_curves.svg";
      write_pr_svg(file, res);
      std::printf("picture: %s\n", file.string().c_str());
    }
    if (!json_path.empty()) {
      nlohmann::json j{{"seeds", {first_seed, last_seed}}, {"frames_per_sequence", frames}, {"frames", total.frames},
                     {"detector_errors", detector_errors}, {"confidence", confidence}};
      j["stages"] = nlohmann::json::array();
      for (std::size_t s = 0; s < kStages; ++s) {
        nlohmann::json js{{"name", badet::to_string(static_cast<PipelineStage>(s))}, {"ap", badet::examples::to_json(res[s])}};
        if (s > 0) {
          js["mot"] = {{"mota", mres[s].mota}, {"motp", mres[s].motp}, {"id_switches", mres[s].id_switches},
                       {"fragments", mres[s].fragments}, {"tp", mres[s].tp}, {"fp", mres[s].fp}, {"fn", mres[s].fn},
                       {"recall", mres[s].recall}, {"precision", mres[s].precision}};
        }
        j["stages"].push_back(js);
      }
      j["tracklets"] = total.tracklets;
      j["refined_tracklets"] = total.refined_tracklets;
      j["rejected_tracklets"] = total.rejected_tracklets;
      j["static_tracklets"] = total.static_tracklets;
      j["featuremetric_tracklets"] = total.featuremetric_tracklets;
      j["frame_pairs"] = total.frame_pairs;
      j["matches"] = total.matches;
      j["inliers"] = total.inliers;
      j["ransac"] = {{"runs", total.ransac_runs},
                     {"samples", total.ransac_iterations},
                     {"local_optimisations", total.ransac_refinements},
                     {"pairs_essential", total.pairs_by_model[1]},
                     {"pairs_fundamental", total.pairs_by_model[2]},
                     {"pairs_none", total.pairs_by_model[0]}};
      j["keypoint_tracks"] = total.keypoint_tracks;
      j["mean_keypoint_track_length"] = total.mean_keypoint_track_length;
      j["solved_keypoint_tracks"] = solved_tracks;
      j["solved_mean_keypoint_track_length"] = solved_mean;
      j["solved_per_tracklet_mean_keypoint_track_length"] = solved_object_mean;
      j["features"] = features_kind;
      if (check_observations) {
        j["observation_check"] = nlohmann::json::array();
        for (std::size_t b = 0; b < kBands; ++b) {
          const auto c = obs_check[b].summary();
          j["observation_check"].push_back({{"band", kBandNames[b]},
                                            {"observations", c.observations},
                                            {"off_box_share", c.off_box_share},
                                            {"median_error_px", c.median_px},
                                            {"p90_error_px", c.p90_px},
                                            {"median_error_cells", c.median_cells},
                                            {"share_above_one_cell", c.above_one_cell},
                                            {"mean_error_within_one_cell", {c.bias_cells.x(), c.bias_cells.y()}}});
        }
      }
      j["tracklet_depth_ratios"] = tracklet_depths;
      if (check_convergence) j["convergence_check"] = convergence.summary();
      j["detections_per_frame"] = static_cast<double>(total.detections) / nfr;
      j["ms_per_frame"] = {{"render", 1e3 * render_s / nfr},
                           {"network_boxes", 1e3 * total.detect_s / nfr},
                           {"network_features", 1e3 * total.features_s / nfr},
                           {"tracking", 1e3 * total.tracking_s / nfr},
                           {"matching", 1e3 * total.matching_s / nfr},
                           {"feature_tracks", 1e3 * total.tracks_s / nfr},
                           {"oba", 1e3 * total.oba_s / nfr},
                           {"post", 1e3 * total.post_s / nfr},
                           {"badet_total", 1e3 * total.badet_s_per_frame()}};
      std::ofstream(json_path) << j.dump(2) << "\n";
    }
  } catch (const std::exception& e) {
    std::cerr << "\nerror: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
