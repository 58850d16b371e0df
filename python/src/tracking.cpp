// Tracking bindings of badet._core: the 3D multi-object tracker, linear assignment, the KITTI
// tracking readers and writer, and the CLEAR-MOT / sAMOTA evaluator. Options are passed as a dict
// (or keyword arguments); an unknown name raises ValueError listing the known ones.
#include <cmath>
#include <utility>
#include <limits>
#include <span>
#include <string>
#include <vector>

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include "badet/eval/clear_mot.hpp"
#include "badet/eval/kitti_io.hpp"
#include "badet/tracking/assignment.hpp"
#include "badet/tracking/tracker.hpp"
#include "bindings.hpp"

namespace py = pybind11;

namespace {

using Box = badet::Box3D<double>;
using badet::python::Array;
using badet::python::as_float64;
using badet::python::check_shape;
using badet::python::box2d_to_array;
using badet::python::boxes_from;
using badet::python::boxes_to_array;
using badet::python::get_as;
using badet::python::get_choice;
using badet::python::joined;
using badet::python::merged;
using badet::python::value_error;
using badet::python::vec_to_array;
using IntArray = py::array_t<long long, py::array::c_style>;

badet::tracking::TrackerOptions tracker_options(const py::dict& d) {
  static const std::vector<std::string> names{"metric",           "threshold",
                                              "assignment",       "policy",
                                              "max_age",          "min_hits",
                                              "score_threshold",  "yaw_flip",
                                              "heading_vote",     "flip_track",
                                              "gate_after_assignment", "count_all_hits",
                                              "report_unmatched_frames", "bottom_center_state",
                                              "birth_score_threshold", "preset",
                                              "initial_variance", "initial_velocity_variance",
                                              "process_variance", "process_velocity_variance",
                                              "measurement_variance"};
  badet::tracking::TrackerOptions o;
  // A preset first, so that the other names change it whatever their order.
  if (d.contains("preset")) {
    const auto preset = get_as<std::string>(d["preset"], "preset");
    if (preset == "ab3dmot") {
      o = badet::tracking::ab3dmot_v1_options();
    } else if (preset != "default") {
      value_error("options['preset']: expected 'default' or 'ab3dmot', got '" + preset + "'");
    }
  }
  for (auto item : d) {
    const auto name = py::str(item.first).cast<std::string>();
    const auto& v = item.second;
    if (name == "preset") {
      continue;
    } else if (name == "metric") {
      const auto m = badet::tracking::parse_association_metric(get_as<std::string>(v, name));
      if (!m) value_error("options['metric']: expected 'iou_3d', 'giou_3d', 'iou_bev' or 'center_distance'");
      o.metric = *m;
    } else if (name == "threshold") {
      o.threshold = get_as<double>(v, name);
    } else if (name == "assignment") {
      o.assignment = get_choice<badet::tracking::AssignmentMethod>(
          v, name, {{"optimal", badet::tracking::AssignmentMethod::optimal}, {"greedy", badet::tracking::AssignmentMethod::greedy}});
    } else if (name == "policy") {
      const auto p = badet::tracking::parse_track_policy(get_as<std::string>(v, name));
      if (!p) value_error("options['policy']: expected 'max_age' or 'immortal'");
      o.policy = *p;
    } else if (name == "max_age") {
      o.max_age = get_as<int>(v, name);
    } else if (name == "min_hits") {
      o.min_hits = get_as<int>(v, name);
    } else if (name == "score_threshold") {
      o.score_threshold = get_as<double>(v, name);
    } else if (name == "yaw_flip") {
      o.yaw_flip = get_as<bool>(v, name);
    } else if (name == "heading_vote") {
      o.heading_vote = get_as<bool>(v, name);
    } else if (name == "flip_track") {
      o.flip_track = get_as<bool>(v, name);
    } else if (name == "gate_after_assignment") {
      o.gate_after_assignment = get_as<bool>(v, name);
    } else if (name == "count_all_hits") {
      o.count_all_hits = get_as<bool>(v, name);
    } else if (name == "report_unmatched_frames") {
      o.report_unmatched_frames = get_as<int>(v, name);
    } else if (name == "bottom_center_state") {
      o.bottom_center_state = get_as<bool>(v, name);
    } else if (name == "birth_score_threshold") {
      o.birth_score_threshold = get_as<double>(v, name);
    } else if (name == "initial_variance") {
      o.initial_variance = get_as<double>(v, name);
    } else if (name == "initial_velocity_variance") {
      o.initial_velocity_variance = get_as<double>(v, name);
    } else if (name == "process_variance") {
      o.process_variance = get_as<double>(v, name);
    } else if (name == "process_velocity_variance") {
      o.process_velocity_variance = get_as<double>(v, name);
    } else if (name == "measurement_variance") {
      o.measurement_variance = get_as<double>(v, name);
    } else {
      value_error("options: unknown name '" + name + "', expected one of " + joined(names));
    }
  }
  std::string why;
  if (!o.is_valid(&why)) value_error("options: " + why);
  return o;
}

badet::eval::ClearMotOptions mot_options(const py::dict& d) {
  static const std::vector<std::string> names{"object_class", "neighbour_classes", "overlap",
                                              "min_overlap",  "max_truncation",    "max_occlusion",
                                              "min_height",   "dontcare_min_overlap", "recall_steps",
                                              "hota"};
  badet::eval::ClearMotOptions o;
  for (auto item : d) {
    const auto name = py::str(item.first).cast<std::string>();
    const auto& v = item.second;
    if (name == "object_class") {
      o.object_class = get_as<std::string>(v, name);
    } else if (name == "neighbour_classes") {
      o.neighbour_classes = get_as<std::vector<std::string>>(v, name);
    } else if (name == "overlap") {
      const auto m = badet::eval::parse_mot_overlap(get_as<std::string>(v, name));
      if (!m) value_error("options['overlap']: expected 'iou_3d', 'iou_bev' or 'iou_2d'");
      o.overlap = *m;
    } else if (name == "min_overlap") {
      o.min_overlap = get_as<double>(v, name);
    } else if (name == "max_truncation") {
      o.max_truncation = get_as<double>(v, name);
    } else if (name == "max_occlusion") {
      o.max_occlusion = get_as<int>(v, name);
    } else if (name == "min_height") {
      o.min_height = get_as<double>(v, name);
    } else if (name == "dontcare_min_overlap") {
      o.dontcare_min_overlap = get_as<double>(v, name);
    } else if (name == "recall_steps") {
      o.recall_steps = get_as<int>(v, name);
    } else if (name == "hota") {
      o.hota = get_as<bool>(v, name);
    } else {
      value_error("options: unknown name '" + name + "', expected one of " + joined(names));
    }
  }
  std::string why;
  if (!o.is_valid(&why)) value_error("options: " + why);
  return o;
}

badet::SE3<double> pose_from(const py::handle& obj) { return badet::python::pose_from(obj, "T_world_cam"); }

class PyTracker {
 public:
  explicit PyTracker(const badet::tracking::TrackerOptions& o) : tracker_(o) {}

  py::array_t<long long> update(const py::handle& boxes_obj, const py::handle& scores_obj, const py::handle& pose_obj) {
    const auto boxes = boxes_from(boxes_obj, "boxes");
    const Array s = as_float64(scores_obj, "scores");
    check_shape(s, "scores", {}, 1, "(N,)");
    if (s.shape(0) != static_cast<py::ssize_t>(boxes.size())) {
      value_error("scores: expected " + std::to_string(boxes.size()) + " scores (one per box), got " +
                  std::to_string(s.shape(0)));
    }
    std::optional<badet::SE3<double>> pose;
    if (!pose_obj.is_none()) pose = pose_from(pose_obj);
    const std::span<const double> scores(s.data(), static_cast<std::size_t>(s.shape(0)));
    const auto out = tracker_.update(boxes, scores, pose ? &*pose : nullptr);
    last_.assign(out.begin(), out.end());
    return vec_to_array(badet::python::ids_per_detection(last_, boxes.size()));
  }

  py::dict tracks() const {
    std::vector<long long> ids, dets;
    std::vector<double> scores;
    std::vector<Box> boxes;
    for (const auto& o : last_) {
      ids.push_back(o.id);
      dets.push_back(o.detection);
      scores.push_back(o.score);
      boxes.push_back(o.box);
    }
    py::dict d;
    d["ids"] = vec_to_array(ids);
    d["boxes"] = boxes_to_array(boxes);
    d["scores"] = vec_to_array(scores);
    d["detections"] = vec_to_array(dets);
    return d;
  }

  py::list tracklets() const {
    py::list out;
    for (const auto& t : tracker_.tracklets()) {
      std::vector<long long> frames, dets;
      std::vector<double> scores;
      std::vector<bool> reported;
      std::vector<Box> boxes;
      for (const auto& e : t.entries) {
        frames.push_back(e.frame);
        dets.push_back(e.detection);
        scores.push_back(e.score);
        reported.push_back(e.reported);
        boxes.push_back(e.box);
      }
      py::dict d;
      d["id"] = t.id;
      d["frames"] = vec_to_array(frames);
      d["boxes"] = boxes_to_array(boxes);
      d["scores"] = vec_to_array(scores);
      d["detections"] = vec_to_array(dets);
      py::array_t<bool> rep(static_cast<py::ssize_t>(reported.size()));
      for (std::size_t i = 0; i < reported.size(); ++i) rep.mutable_data()[i] = reported[i];
      d["reported"] = rep;
      out.append(d);
    }
    return out;
  }

  py::dict stats() const {
    const auto& s = tracker_.stats();
    py::dict d;
    d["frames"] = s.frames;
    d["detections"] = s.detections;
    d["matches"] = s.matches;
    d["tracks_started"] = s.tracks_started;
    d["tracks_deleted"] = s.tracks_deleted;
    d["yaw_flips"] = s.yaw_flips;
    d["heading_turns"] = s.heading_turns;
    d["filter_failures"] = s.filter_failures;
    return d;
  }

  std::size_t num_tracks() const { return tracker_.num_tracks(); }
  void reset() {
    tracker_.reset();
    last_.clear();
  }

 private:
  badet::tracking::Tracker<double> tracker_;
  std::vector<badet::tracking::TrackedObject<double>> last_;
};

py::dict labels_to_dict(const std::vector<badet::eval::KittiLabel>& rows) {
  std::vector<long long> frame, id, occ;
  std::vector<double> trunc, alpha;
  std::vector<std::string> type;
  std::vector<badet::Box2D<double>> b2;
  std::vector<Box> b3;
  for (const auto& r : rows) {
    frame.push_back(r.frame);
    id.push_back(r.track_id);
    type.push_back(r.type);
    trunc.push_back(r.truncated);
    occ.push_back(r.occluded);
    alpha.push_back(r.alpha);
    b2.push_back(r.box2d);
    b3.push_back(r.box3d);
  }
  py::dict d;
  d["frame"] = vec_to_array(frame);
  d["track_id"] = vec_to_array(id);
  d["type"] = type;
  d["truncated"] = vec_to_array(trunc);
  d["occluded"] = vec_to_array(occ);
  d["alpha"] = vec_to_array(alpha);
  d["box2d"] = box2d_to_array(b2);
  d["box3d"] = boxes_to_array(b3);
  return d;
}

std::vector<std::pair<const char*, double>> hota_fields(const badet::eval::HotaResult& h) {
  return {{"hota", h.hota},   {"deta", h.deta},   {"assa", h.assa},   {"detre", h.detre},
          {"detpr", h.detpr}, {"assre", h.assre}, {"asspr", h.asspr}, {"loca", h.loca}};
}

py::dict mot_to_dict(const badet::eval::ClearMotResult& r) {
  py::dict d;
  d["num_gt"] = r.num_gt;
  d["num_tracker"] = r.num_tracker;
  d["tp"] = r.tp;
  d["fp"] = r.fp;
  d["fn"] = r.fn;
  d["id_switches"] = r.id_switches;
  d["fragments"] = r.fragments;
  d["ignored_gt"] = r.ignored_gt;
  d["ignored_tp"] = r.ignored_tp;
  d["ignored_tracker"] = r.ignored_tracker;
  d["trajectories"] = r.trajectories;
  d["mostly_tracked"] = r.mostly_tracked;
  d["partly_tracked"] = r.partly_tracked;
  d["mostly_lost"] = r.mostly_lost;
  d["mota"] = r.mota;
  d["moda"] = r.moda;
  d["motp"] = r.motp;
  d["precision"] = r.precision;
  d["recall"] = r.recall;
  d["f1"] = r.f1;
  d["smota"] = r.smota;
  d["recall_target"] = r.recall_target;
  d["score_threshold"] = r.score_threshold;
  if (r.hota) {
    for (const auto& [key, value] : hota_fields(*r.hota)) d[py::str(key)] = value;
  }
  return d;
}

badet::eval::HotaSequence hota_sequence(const py::handle& obj, std::size_t k) {
  const std::string p = "sequences[" + std::to_string(k) + "]";
  if (!py::isinstance<py::dict>(obj)) value_error(p + ": expected a dict");
  const auto d = py::reinterpret_borrow<py::dict>(obj);
  for (const char* key : {"num_gt_ids", "num_tracker_ids", "gt_ids", "tracker_ids", "similarity_scores"}) {
    if (!d.contains(key)) value_error(p + ": missing '" + key + "'");
  }
  badet::eval::HotaSequence s;
  s.num_gt_ids = get_as<int>(d["num_gt_ids"], "num_gt_ids");
  s.num_tracker_ids = get_as<int>(d["num_tracker_ids"], "num_tracker_ids");
  const auto gt = get_as<std::vector<std::vector<int>>>(d["gt_ids"], "gt_ids");
  const auto tr = get_as<std::vector<std::vector<int>>>(d["tracker_ids"], "tracker_ids");
  const auto sims = py::reinterpret_borrow<py::sequence>(d["similarity_scores"]);
  if (gt.size() != tr.size() || gt.size() != static_cast<std::size_t>(py::len(sims))) {
    value_error(p + ": gt_ids, tracker_ids and similarity_scores must have one entry per frame");
  }
  for (std::size_t f = 0; f < gt.size(); ++f) {
    badet::eval::HotaFrame hf;
    hf.gt_ids = gt[f];
    hf.tracker_ids = tr[f];
    const std::string name = p + ".similarity_scores[" + std::to_string(f) + "]";
    const auto a = as_float64(sims[f], name.c_str());
    const auto rows = static_cast<py::ssize_t>(gt[f].size());
    const auto cols = static_cast<py::ssize_t>(tr[f].size());
    if (a.size() != rows * cols || (a.ndim() != 2 && rows * cols != 0)) {
      value_error(p + ".similarity_scores[" + std::to_string(f) + "]: expected shape (" + std::to_string(rows) + ", " +
                  std::to_string(cols) + ")");
    }
    hf.similarity.resize(rows, cols);
    const double* data = a.data();
    for (py::ssize_t i = 0; i < rows; ++i) {
      for (py::ssize_t j = 0; j < cols; ++j) hf.similarity(i, j) = data[i * cols + j];
    }
    s.frames.push_back(std::move(hf));
  }
  return s;
}

std::vector<badet::eval::MotSequence> sequences_from(const std::vector<std::string>& labels,
                                               const std::vector<std::string>& results) {
  if (labels.size() != results.size()) {
    value_error("result_files: expected " + std::to_string(labels.size()) + " files (one per label file), got " +
                std::to_string(results.size()));
  }
  std::vector<badet::eval::MotSequence> seqs;
  for (std::size_t k = 0; k < labels.size(); ++k) {
    badet::eval::MotSequence s;
    s.name = labels[k];
    s.ground_truth = badet::eval::read_kitti_labels(labels[k]);
    s.results = badet::eval::read_kitti_tracking_results(results[k]);
    seqs.push_back(std::move(s));
  }
  return seqs;
}

}  // namespace

namespace badet::python {

tracking::TrackerOptions tracker_options_from(const py::dict& d) { return tracker_options(d); }

void bind_tracking(py::module_& m) {
  py::class_<PyTracker>(m, "Tracker",
                        "3D multi-object tracker (AB3DMOT / ImmortalTracker): one update() per frame.")
      .def(py::init([](const py::object& options, const py::kwargs& kwargs) {
             return PyTracker(tracker_options(merged(options, kwargs)));
           }),
           py::arg("options") = py::none(),
           "Options as a dict and/or keyword arguments: preset ('default' or 'ab3dmot', AB3DMOT v1's released "
           "code; the other names change it), metric, threshold, assignment, policy, max_age, min_hits, "
           "score_threshold, birth_score_threshold, yaw_flip, heading_vote, flip_track, gate_after_assignment, "
           "count_all_hits, report_unmatched_frames, bottom_center_state and the Kalman variances. Unknown names raise "
           "ValueError.")
      .def(
          "update",
          [](PyTracker& t, const py::handle& boxes, const py::handle& scores, const py::handle& pose) {
            return t.update(boxes, scores, pose);
          },
          py::arg("boxes"), py::arg("scores"), py::arg("T_world_cam") = py::none(),
          "One frame: (N, 7) boxes (x, y, z, l, w, h, yaw), (N,) scores, optional (4, 4) ego pose. Returns the "
          "(N,) track id of each detection, -1 where none is reported.")
      .def("tracks", &PyTracker::tracks,
           "The tracks reported by the last update: dict of ids, boxes (M, 7), scores, detections.")
      .def("tracklets", &PyTracker::tracklets, "Every tracklet so far: list of dicts (id, frames, boxes, ...).")
      .def_property_readonly("stats", &PyTracker::stats, "Counters: frames, detections, matches, ...")
      .def_property_readonly("num_tracks", &PyTracker::num_tracks, "Live tracks.")
      .def("reset", &PyTracker::reset, "Forget every track; ids restart at 1.");

  m.def(
      "linear_assignment",
      [](const py::handle& cost_obj, double max_cost, const std::string& method) {
        const Array c = as_float64(cost_obj, "cost");
        if (c.ndim() != 2) value_error("cost: expected shape (N, M), got " + badet::python::shape_of(c));
        if (method != "optimal" && method != "greedy") value_error("method: expected 'optimal' or 'greedy'");
        Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>> C(
            c.data(), c.shape(0), c.shape(1));
        const auto pairs = badet::tracking::linear_assignment(
            C, max_cost, method == "greedy" ? badet::tracking::AssignmentMethod::greedy : badet::tracking::AssignmentMethod::optimal);
        std::vector<long long> rows, cols;
        for (const auto& p : pairs) {
          rows.push_back(p.row);
          cols.push_back(p.col);
        }
        return py::make_tuple(vec_to_array(rows), vec_to_array(cols));
      },
      py::arg("cost"), py::arg("max_cost") = std::numeric_limits<double>::infinity(), py::arg("method") = "optimal",
      "Rectangular assignment of an (N, M) cost matrix with pairs admissible when cost <= max_cost: the most "
      "admissible pairs, then the least total cost ('optimal'), or greedy. Returns (rows, cols).");

  m.def(
      "read_kitti_labels", [](const std::string& path) { return labels_to_dict(badet::eval::read_kitti_labels(path)); },
      py::arg("path"), "A KITTI tracking label file as a dict of arrays (box3d with the geometric centre).");
  m.def(
      "read_kitti_detections",
      [](const std::string& path) {
        const auto rows = badet::eval::read_kitti_detections(path);
        std::vector<long long> frame, type;
        std::vector<double> score, alpha;
        std::vector<badet::Box2D<double>> b2;
        std::vector<Box> b3;
        for (const auto& r : rows) {
          frame.push_back(r.frame);
          type.push_back(r.type);
          score.push_back(r.score);
          alpha.push_back(r.alpha);
          b2.push_back(r.box2d);
          b3.push_back(r.box3d);
        }
        py::dict d;
        d["frame"] = vec_to_array(frame);
        d["type"] = vec_to_array(type);
        d["score"] = vec_to_array(score);
        d["alpha"] = vec_to_array(alpha);
        d["box2d"] = box2d_to_array(b2);
        d["box3d"] = boxes_to_array(b3);
        return d;
      },
      py::arg("path"), "A comma-separated detection file (AB3DMOT's PointRCNN format) as a dict of arrays.");
  m.def(
      "read_kitti_tracking_results",
      [](const std::string& path) {
        const auto rows = badet::eval::read_kitti_tracking_results(path);
        std::vector<badet::eval::KittiLabel> as_labels;
        std::vector<double> score;
        for (const auto& r : rows) {
          badet::eval::KittiLabel l;
          l.frame = r.frame;
          l.track_id = r.track_id;
          l.type = r.type;
          l.alpha = r.alpha;
          l.box2d = r.box2d;
          l.box3d = r.box3d;
          as_labels.push_back(l);
          score.push_back(r.score);
        }
        py::dict d = labels_to_dict(as_labels);
        d.attr("pop")("truncated");
        d.attr("pop")("occluded");
        d["score"] = vec_to_array(score);
        return d;
      },
      py::arg("path"), "A KITTI tracking result file as a dict of arrays.");
  m.def(
      "write_kitti_tracking_results",
      [](const std::string& path, const py::handle& frame_obj, const py::handle& id_obj, const py::handle& b2_obj,
         const py::handle& b3_obj, const py::handle& score_obj, const std::string& type) {
        const auto b3 = boxes_from(b3_obj, "box3d");
        const auto n = static_cast<py::ssize_t>(b3.size());
        const Array b2 = as_float64(b2_obj, "box2d");
        check_shape(b2, "box2d", {4}, 1, "(N, 4)");
        const Array sc = as_float64(score_obj, "score");
        check_shape(sc, "score", {}, 1, "(N,)");
        const auto frame = py::array_t<long long, py::array::c_style | py::array::forcecast>::ensure(frame_obj);
        const auto ids = py::array_t<long long, py::array::c_style | py::array::forcecast>::ensure(id_obj);
        if (!frame || frame.ndim() != 1) value_error("frame: expected an (N,) integer array");
        if (!ids || ids.ndim() != 1) value_error("track_id: expected an (N,) integer array");
        if (b2.shape(0) != n || sc.shape(0) != n || frame.shape(0) != n || ids.shape(0) != n) {
          value_error("frame, track_id, box2d, box3d, score: expected the same length N = " + std::to_string(n));
        }
        std::vector<badet::eval::KittiTrackingResult> rows;
        for (py::ssize_t i = 0; i < n; ++i) {
          badet::eval::KittiTrackingResult r;
          r.frame = static_cast<int>(frame.at(i));
          r.track_id = static_cast<int>(ids.at(i));
          r.type = type;
          r.box2d = {b2.at(i, 0), b2.at(i, 1), b2.at(i, 2), b2.at(i, 3)};
          r.box3d = b3[static_cast<std::size_t>(i)];
          r.score = sc.at(i);
          const std::string where = "write_kitti_tracking_results";
          r.box2d.validate(where, "box2d[" + std::to_string(i) + "].");
          r.box3d.validate(where, "box3d[" + std::to_string(i) + "].");
          badet::detail::require_finite(r.score, where, "score[" + std::to_string(i) + "]");
          badet::detail::require(r.frame >= 0, where, "frame[" + std::to_string(i) + "] must be >= 0");
          rows.push_back(std::move(r));
        }
        badet::eval::write_kitti_tracking_results(path, rows);
      },
      py::arg("path"), py::arg("frame"), py::arg("track_id"), py::arg("box2d"), py::arg("box3d"), py::arg("score"),
      py::arg("type") = "Car", "Writes KITTI tracking result rows (the devkit's format).");

  m.def(
      "evaluate_clear_mot",
      [](const std::vector<std::string>& labels, const std::vector<std::string>& results, const py::object& options,
         double score_threshold, double recall_target) {
        const auto o = mot_options(merged(options, py::kwargs()));
        const auto seqs = sequences_from(labels, results);
        return mot_to_dict(badet::eval::evaluate_clear_mot(seqs, o, score_threshold, recall_target));
      },
      py::arg("label_files"), py::arg("result_files"), py::arg("options") = py::none(),
      py::arg("score_threshold") = -std::numeric_limits<double>::infinity(), py::arg("recall_target") = 1.0,
      "CLEAR-MOT with KITTI's rules over pairs of label and result files; returns a dict of counts and metrics.");
  m.def(
      "evaluate_hota",
      [](const py::sequence& sequences) {
        badet::eval::HotaAccumulator acc;
        for (std::size_t k = 0; k < static_cast<std::size_t>(py::len(sequences)); ++k) {
          acc.add(hota_sequence(sequences[k], k));
        }
        const auto h = acc.result();
        py::dict d;
        for (const auto& [key, value] : hota_fields(h)) d[py::str(key)] = value;
        d["hota_alpha"] = std::vector<double>(h.hota_alpha.begin(), h.hota_alpha.end());
        d["deta_alpha"] = std::vector<double>(h.deta_alpha.begin(), h.deta_alpha.end());
        d["assa_alpha"] = std::vector<double>(h.assa_alpha.begin(), h.assa_alpha.end());
        return d;
      },
      py::arg("sequences"),
      "HOTA (Luiten et al. 2021) over sequences, each a dict as TrackEval's HOTA takes it: num_gt_ids, "
      "num_tracker_ids, and per frame gt_ids, tracker_ids (dense ids) and similarity_scores (gt x tracker, in [0, 1]). "
      "Returns hota, deta, assa, detre, detpr, assre, asspr, loca (means over alpha = 0.05 ... 0.95) and the per-alpha "
      "hota, deta, assa.");
  m.def(
      "evaluate_kitti_mot",
      [](const std::vector<std::string>& labels, const std::vector<std::string>& results, const py::object& options) {
        const auto o = mot_options(merged(options, py::kwargs()));
        const auto seqs = sequences_from(labels, results);
        const auto s = badet::eval::evaluate_kitti_mot(seqs, o);
        py::dict d;
        d["samota"] = s.samota;
        d["amota"] = s.amota;
        d["amotp"] = s.amotp;
        d["all"] = mot_to_dict(s.all);
        d["best"] = mot_to_dict(s.best);
        d["recalls"] = vec_to_array(s.recalls);
        d["thresholds"] = vec_to_array(s.thresholds);
        d["motas"] = vec_to_array(s.motas);
        d["smotas"] = vec_to_array(s.smotas);
        return d;
      },
      py::arg("label_files"), py::arg("result_files"), py::arg("options") = py::none(),
      "The KITTI / AB3DMOT protocol: sAMOTA, AMOTA, AMOTP over recall steps, and the best-MOTA evaluation.");
}

}  // namespace badet::python
