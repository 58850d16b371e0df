// Pipeline bindings of badet._core: badet::Pipeline with any Python object as the detector. The
// detector has two methods (see python/badet/pipeline.py):
//   detect(index, image, T_world_cam) -> dict with "boxes3d" (N, 7), "boxes2d" (N, 4),
//       "scores" (N,), optional "classes" (N,) ints and "sigma" (N, 7)
//   roi_features(index, image, boxes2d (M, 4)) -> (M, C, H, W) float32 or float64 array, or a
//       dict of it ("features") and the (M, 4) boxes it was pooled on ("boxes2d")
// The pipeline runs with the GIL released and takes it back only to call the detector.
#include <cstdint>
#include <optional>
#include <span>
#include <stdexcept>
#include <string>
#include <vector>

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include "badet/pipeline/pipeline.hpp"
#include "badet/tracking/tracker.hpp"
#include "bindings.hpp"

namespace py = pybind11;

namespace {

using badet::python::Array;
using badet::python::as_float64;
using badet::python::boxes_to_array;
using badet::python::check_shape;
using badet::python::get_as;
using badet::python::joined;
using badet::python::merged;
using badet::python::value_error;

/// The frame's image as a read-only (H, W) float32 array (a copy; None without an image).
py::object image_of(const badet::PipelineFrame& f) {
  if (f.image == nullptr) return py::none();
  py::array_t<float> a({f.image->rows(), f.image->cols()});
  std::copy(f.image->data(), f.image->data() + f.image->size(), a.mutable_data());
  return a;
}

py::object pose_of(const badet::PipelineFrame& f) {
  if (!f.T_world_cam) return py::none();
  const Eigen::Matrix4d T = f.T_world_cam->matrix();
  Array a({py::ssize_t{4}, py::ssize_t{4}});
  for (int r = 0; r < 4; ++r) {
    for (int c = 0; c < 4; ++c) a.mutable_at(r, c) = T(r, c);
  }
  return a;
}

/// Binds a Python object to the Detector concept.
class PyDetector {
 public:
  explicit PyDetector(py::object obj) : obj_(std::move(obj)) {
    for (const char* m : {"detect", "roi_features"}) {
      if (!py::hasattr(obj_, m)) value_error(std::string("detector: needs a method '") + m + "'");
    }
  }

  badet::FrameDetections detect(const badet::PipelineFrame& f) {
    py::gil_scoped_acquire gil;
    const py::object r = obj_.attr("detect")(f.index, image_of(f), pose_of(f));
    if (!py::isinstance<py::dict>(r)) value_error("detector.detect: must return a dict");
    const auto d = py::reinterpret_borrow<py::dict>(r);
    for (auto item : d) {
      const auto k = py::str(item.first).cast<std::string>();
      if (k != "boxes3d" && k != "boxes2d" && k != "scores" && k != "classes" && k != "sigma") {
        value_error("detector.detect: unknown key '" + k + "', expected 'boxes3d', 'boxes2d', 'scores', 'classes', 'sigma'");
      }
    }
    for (const char* k : {"boxes3d", "boxes2d", "scores"}) {
      if (!d.contains(k)) value_error(std::string("detector.detect: missing key '") + k + "'");
    }
    const Array b3 = as_float64(d["boxes3d"], "detect()['boxes3d']");
    check_shape(b3, "detect()['boxes3d']", {7}, 1, "(N, 7)");
    const py::ssize_t n = b3.shape(0);
    const Array b2 = as_float64(d["boxes2d"], "detect()['boxes2d']");
    check_shape(b2, "detect()['boxes2d']", {n, 4}, 0, "(N, 4)");
    const Array sc = as_float64(d["scores"], "detect()['scores']");
    check_shape(sc, "detect()['scores']", {n}, 0, "(N,)");
    std::optional<Array> sigma;
    if (d.contains("sigma") && !d["sigma"].is_none()) {
      sigma = as_float64(d["sigma"], "detect()['sigma']");
      check_shape(*sigma, "detect()['sigma']", {n, 7}, 0, "(N, 7)");
    }
    std::vector<int> classes;
    if (d.contains("classes") && !d["classes"].is_none()) {
      classes = get_as<std::vector<int>>(d["classes"], "classes");
      if (static_cast<py::ssize_t>(classes.size()) != n) value_error("detect()['classes']: expected shape (N,)");
    }
    badet::FrameDetections out(static_cast<std::size_t>(n));
    for (py::ssize_t i = 0; i < n; ++i) {
      auto& det = out[static_cast<std::size_t>(i)];
      const double* r3 = b3.data() + 7 * i;
      det.box3d = badet::Box3D<double>{Eigen::Vector3d(r3[0], r3[1], r3[2]), r3[3], r3[4], r3[5], r3[6]};
      const double* r2 = b2.data() + 4 * i;
      det.box2d = {r2[0], r2[1], r2[2], r2[3]};
      det.score = sc.data()[i];
      if (!classes.empty()) {
        const int c = classes[static_cast<std::size_t>(i)];
        if (c < 0 || c > static_cast<int>(badet::ObjectClass::other)) {
          value_error("detect()['classes']: class codes are 0 car, 1 van, 2 truck, 3 pedestrian, 4 cyclist, 5 other");
        }
        det.cls = static_cast<badet::ObjectClass>(c);
      }
      if (sigma) det.sigma = Eigen::Map<const Eigen::Matrix<double, 7, 1>>(sigma->data() + 7 * i);
    }
    return out;
  }

  void roi_features(const badet::PipelineFrame& f, std::span<const badet::Box2D<double>> boxes,
                    std::vector<badet::RoiFeatures>& out) {
    py::gil_scoped_acquire gil;
    Array b({static_cast<py::ssize_t>(boxes.size()), py::ssize_t{4}});
    for (std::size_t i = 0; i < boxes.size(); ++i) {
      b.mutable_at(static_cast<py::ssize_t>(i), 0) = boxes[i].x1;
      b.mutable_at(static_cast<py::ssize_t>(i), 1) = boxes[i].y1;
      b.mutable_at(static_cast<py::ssize_t>(i), 2) = boxes[i].x2;
      b.mutable_at(static_cast<py::ssize_t>(i), 3) = boxes[i].y2;
    }
    const py::object r = obj_.attr("roi_features")(f.index, image_of(f), b);
    // Either the (M, C, H, W) features, pooled on the given boxes, or a dict of those features
    // and the (M, 4) boxes they were pooled on (clipped to the image, for example).
    py::object feats = r;
    std::optional<Array> pooled;
    if (py::isinstance<py::dict>(r)) {
      const auto d = py::reinterpret_borrow<py::dict>(r);
      if (!d.contains("features")) value_error("detector.roi_features: a returned dict must have 'features'");
      feats = d["features"];
      if (d.contains("boxes2d")) {
        pooled = as_float64(d["boxes2d"], "detector.roi_features()['boxes2d']");
        if (pooled->ndim() != 2 || pooled->shape(0) != static_cast<py::ssize_t>(boxes.size()) || pooled->shape(1) != 4) {
          value_error("detector.roi_features()['boxes2d']: expected shape (" + std::to_string(boxes.size()) +
                      ", 4), got " + badet::python::shape_of(*pooled));
        }
      }
    }
    if (py::isinstance<py::array>(feats)) {
      const auto dt = py::reinterpret_borrow<py::array>(feats).dtype();
      if (!dt.equal(py::dtype::of<float>()) && !dt.equal(py::dtype::of<double>())) {
        value_error("detector.roi_features: expected float32 or float64 features, got dtype " +
                    std::string(py::str(dt)));
      }
    }
    const auto a = py::array_t<float, py::array::c_style | py::array::forcecast>::ensure(feats);
    if (!a || a.ndim() != 4 || a.shape(0) != static_cast<py::ssize_t>(boxes.size()) || a.shape(1) < 1 ||
        a.shape(2) < 1 || a.shape(3) < 1) {
      value_error("detector.roi_features: expected an array of shape (M, C, H, W) with M = " +
                  std::to_string(boxes.size()) + ", got " +
                  (a ? badet::python::shape_of(a) : std::string("something else")));
    }
    const auto C = a.shape(1), H = a.shape(2), W = a.shape(3);
    out.resize(boxes.size());
    for (std::size_t i = 0; i < boxes.size(); ++i) {
      if (pooled) {
        const auto k = static_cast<py::ssize_t>(i);
        const badet::Box2D<double> box{pooled->at(k, 0), pooled->at(k, 1), pooled->at(k, 2), pooled->at(k, 3)};
        try {
          out[i].grid = badet::features::RoiGrid(box, static_cast<int>(H), static_cast<int>(W));
        } catch (const std::invalid_argument& e) {
          value_error("detector.roi_features()['boxes2d'][" + std::to_string(i) + "]: " + e.what());
        }
      } else {
        out[i].grid = badet::features::RoiGrid(boxes[i], static_cast<int>(H), static_cast<int>(W));
      }
      auto& F = out[i].features;
      F.resize(H * W, C);
      const float* src = a.data() + static_cast<py::ssize_t>(i) * C * H * W;
      for (py::ssize_t c = 0; c < C; ++c) {
        for (py::ssize_t p = 0; p < H * W; ++p) F(p, c) = src[c * H * W + p];
      }
    }
  }

 private:
  py::object obj_;
};

badet::PipelineOptions pipeline_options(const py::dict& d) {
  static const std::vector<std::string> names{"tau",          "k",           "min_track_length", "refine",
                                              "online_delay", "online_window", "max_gap",        "tracker",
                                              "oba_min_frames", "oba_max_iterations", "pixel_sigma",
                                              "acceptance_chi2", "mask_occluded", "cell_quantisation_weights",
                                              "subcell", "constant_yaw_rate", "online", "upright",
                                              "rescore", "rescore_half_window", "oba_function_tolerance",
                                              "confidence", "featuremetric", "continue_tracks", "static_test"};
  badet::PipelineOptions o;
  for (auto item : d) {
    const auto name = py::str(item.first).cast<std::string>();
    const auto& v = item.second;
    if (name == "tau") {
      o.tracks.tau = get_as<int>(v, name);
    } else if (name == "k") {
      o.tracks.match.k = get_as<int>(v, name);
    } else if (name == "min_track_length") {
      o.tracks.min_track_length = get_as<int>(v, name);
    } else if (name == "refine") {
      o.refine = get_as<bool>(v, name);
    } else if (name == "online_delay") {
      o.online_delay = get_as<int>(v, name);
    } else if (name == "online_window") {
      o.online_window = get_as<int>(v, name);
    } else if (name == "max_gap") {
      o.interpolation.max_gap = get_as<int>(v, name);
    } else if (name == "tracker") {
      if (!py::isinstance<py::dict>(v)) value_error("options['tracker']: expected a dict of tracker options");
      // Tracker options start from the pipeline's (default_tracker_options: ImmortalTracker's
      // with the GIoU gate at 0); the dict overrides single fields.
      const auto td = py::reinterpret_borrow<py::dict>(v);
      py::dict full;
      const auto base = badet::default_tracker_options();
      full["metric"] = "giou_3d";
      full["threshold"] = base.threshold;
      full["policy"] = "immortal";
      full["min_hits"] = base.min_hits;
      for (auto t : td) full[t.first] = t.second;
      o.tracker = badet::python::tracker_options_from(full);
    } else if (name == "oba_min_frames") {
      o.oba.min_frames = get_as<int>(v, name);
    } else if (name == "oba_max_iterations") {
      o.oba.solver.max_iterations = get_as<int>(v, name);
    } else if (name == "oba_function_tolerance") {
      o.oba.solver.function_tolerance = get_as<double>(v, name);
    } else if (name == "pixel_sigma") {
      o.oba.pixel_sigma = get_as<double>(v, name);
    } else if (name == "acceptance_chi2") {
      o.acceptance_chi2 = get_as<double>(v, name);
    } else if (name == "featuremetric") {
      o.oba.featuremetric.enabled = get_as<bool>(v, name);
    } else if (name == "mask_occluded") {
      o.mask_occluded = get_as<bool>(v, name);
    } else if (name == "cell_quantisation_weights") {
      o.cell_quantisation_weights = get_as<bool>(v, name);
    } else if (name == "online") {
      o.online = get_as<bool>(v, name);
    } else if (name == "subcell") {
      o.tracks.subcell = get_as<bool>(v, name);
    } else if (name == "continue_tracks") {
      o.tracks.continue_tracks = get_as<bool>(v, name);
    } else if (name == "constant_yaw_rate") {
      o.oba.constant_yaw_rate = get_as<bool>(v, name);
    } else if (name == "static_test") {
      o.static_test = get_as<bool>(v, name);
    } else if (name == "upright") {
      o.tracks.filter.upright = get_as<bool>(v, name);
    } else if (name == "rescore") {
      const auto rule = get_as<std::string>(v, name);
      const auto parsed = badet::parse_rescore_rule(rule);
      if (!parsed) value_error("options['rescore']: unknown rule '" + rule + "', expected one of max, mean, none");
      o.rescore.rule = *parsed;
    } else if (name == "rescore_half_window") {
      o.rescore.half_window = get_as<int>(v, name);
    } else if (name == "confidence") {
      const auto model = get_as<std::string>(v, name);
      if (model == "default") o.confidence = badet::default_confidence_model();
      else if (model == "none") o.confidence = badet::ConfidenceModel::none();
      else value_error("options['confidence']: unknown model '" + model + "', expected 'default' or 'none'");
    } else {
      value_error("options: unknown name '" + name + "', expected one of " + joined(names));
    }
  }
  std::string why;
  if (!o.is_valid(&why)) value_error("options: " + why);
  return o;
}

py::dict boxes_dict(const std::vector<badet::OutputBox>& boxes) {
  std::vector<badet::Box3D<double>> b;
  py::array_t<double> scores(static_cast<py::ssize_t>(boxes.size()));
  py::array_t<long long> ids(static_cast<py::ssize_t>(boxes.size()));
  py::array_t<long long> det(static_cast<py::ssize_t>(boxes.size()));
  py::array_t<bool> interp(static_cast<py::ssize_t>(boxes.size()));
  for (std::size_t i = 0; i < boxes.size(); ++i) {
    b.push_back(boxes[i].box);
    scores.mutable_at(static_cast<py::ssize_t>(i)) = boxes[i].score;
    ids.mutable_at(static_cast<py::ssize_t>(i)) = boxes[i].track_id;
    det.mutable_at(static_cast<py::ssize_t>(i)) = boxes[i].detection;
    interp.mutable_at(static_cast<py::ssize_t>(i)) = boxes[i].interpolated;
  }
  py::dict d;
  d["boxes"] = boxes_to_array(b);
  d["scores"] = scores;
  d["track_ids"] = ids;
  d["detections"] = det;
  d["interpolated"] = interp;
  return d;
}

py::dict stats_dict(const badet::PipelineStats& s) {
  py::dict d;
  d["frames"] = s.frames;
  d["detections"] = s.detections;
  d["detect_s"] = s.detect_s;
  d["features_s"] = s.features_s;
  d["tracking_s"] = s.tracking_s;
  d["matching_s"] = s.matching_s;
  d["tracks_s"] = s.tracks_s;
  d["oba_s"] = s.oba_s;
  d["post_s"] = s.post_s;
  d["frame_pairs"] = s.frame_pairs;
  d["matches"] = s.matches;
  d["inliers"] = s.inliers;
  d["ransac_runs"] = s.ransac_runs;
  d["ransac_samples"] = s.ransac_iterations;
  d["ransac_local_optimisations"] = s.ransac_refinements;
  d["pairs_by_model"] = py::make_tuple(s.pairs_by_model[0], s.pairs_by_model[1], s.pairs_by_model[2]);
  d["tracklets"] = s.tracklets;
  d["refined_tracklets"] = s.refined_tracklets;
  d["rejected_tracklets"] = s.rejected_tracklets;
  d["featuremetric_tracklets"] = s.featuremetric_tracklets;
  d["static_tracklets"] = s.static_tracklets;
  d["keypoint_tracks"] = s.keypoint_tracks;
  d["mean_keypoint_track_length"] = s.mean_keypoint_track_length;
  return d;
}

class PyPipeline {
 public:
  PyPipeline(py::object detector, const badet::PinholeCamera<double>& camera, const badet::PipelineOptions& o)
      : detector_(std::move(detector)), pipeline_(detector_, camera, o) {}

  py::dict push(const py::object& image, const py::object& pose) {
    badet::PipelineFrame f;
    f.index = next_++;
    std::optional<badet::ImageF> img;
    if (!image.is_none()) {
      img = badet::python::image_from(image, "image");
      f.image = &*img;
    }
    if (!pose.is_none()) {
      const Array p = as_float64(pose, "T_world_cam");
      check_shape(p, "T_world_cam", {4, 4}, 0, "(4, 4)");
      Eigen::Matrix4d T;
      for (int r = 0; r < 4; ++r) {
        for (int c = 0; c < 4; ++c) T(r, c) = p.at(r, c);
      }
      f.T_world_cam = badet::SE3<double>::from_matrix(T);
    }
    std::vector<badet::OutputBox> out;
    try {
      py::gil_scoped_release release;
      out = pipeline_.push(f);
    } catch (...) {
      --next_;
      throw;
    }
    return boxes_dict(out);
  }

  py::dict finish() {
    badet::PipelineResult r;
    {
      py::gil_scoped_release release;
      r = pipeline_.finish();
    }
    return badet::python::pipeline_result_dict(r);
  }

 private:
  PyDetector detector_;
  badet::Pipeline<PyDetector> pipeline_;
  int next_{0};
};

}  // namespace

namespace badet::python {

PipelineOptions pipeline_options_from(const py::dict& d) { return pipeline_options(d); }

py::dict pipeline_result_dict(const PipelineResult& r) {
  py::dict d;
  py::list stages;
  for (std::size_t s = 0; s < badet::kNumPipelineStages; ++s) {
    py::list frames;
    for (const auto& f : r.stages[s]) frames.append(boxes_dict(f));
    stages.append(frames);
  }
  d["stages"] = stages;
  py::list names;
  for (std::size_t s = 0; s < badet::kNumPipelineStages; ++s) names.append(badet::to_string(static_cast<badet::PipelineStage>(s)));
  d["stage_names"] = names;
  py::list tracklets;
  for (const auto& t : r.tracklets) {
    py::dict td;
    td["id"] = t.id;
    td["status"] = badet::oba::to_string(t.status);
    std::vector<int> frames;
    std::vector<badet::Box3D<double>> first, refined;
    for (const auto& e : t.frames) {
      frames.push_back(e.frame);
      first.push_back(e.first_stage.box3d);
      refined.push_back(e.refined);
    }
    td["frames"] = frames;
    td["first_stage"] = boxes_to_array(first);
    td["refined"] = boxes_to_array(refined);
    td["keypoint_tracks"] = t.keypoint_tracks;
    td["mean_track_length"] = t.mean_track_length;
    td["iterations"] = t.iterations;
    td["prior_chi2"] = t.prior_chi2;
    td["accepted"] = t.accepted;
    td["featuremetric"] = t.featuremetric;
    td["static"] = t.motion == badet::oba::MotionModel::static_object;
    tracklets.append(td);
  }
  d["tracklets"] = tracklets;
  d["stats"] = stats_dict(r.stats);
  return d;
}

void bind_pipeline(py::module_& m) {
  py::class_<PyPipeline>(m, "Pipeline",
                         "The BA-Det pipeline (tracking, matching, feature tracks, OBA, rescoring, interpolation) "
                         "around a Python detector object with detect() and roi_features() methods.")
      .def(py::init([](py::object detector, const py::handle& camera, const py::object& options, const py::kwargs& kw) {
             const Array c = as_float64(camera, "camera");
             check_shape(c, "camera", {4}, 0, "(4,) = (fx, fy, cx, cy)");
             badet::PinholeCamera<double> cam;
             try {
               cam = badet::PinholeCamera<double>(c.at(0), c.at(1), c.at(2), c.at(3));
             } catch (const std::invalid_argument& e) {
               value_error(std::string("camera: ") + e.what());
             }
             return std::make_unique<PyPipeline>(std::move(detector), cam, pipeline_options(merged(options, kw)));
           }),
           py::arg("detector"), py::arg("camera"), py::arg("options") = py::none(),
           "Pipeline(detector, camera=(fx, fy, cx, cy), options=None, **options). Options: tau, k, "
           "min_track_length, continue_tracks (the top k ranks the matches that continue a track first; default true), refine, online_delay, online_window, max_gap, tracker (dict), oba_min_frames, "
           "oba_max_iterations, oba_function_tolerance (default 1e-2), pixel_sigma, acceptance_chi2, featuremetric (refine "
           "OBA's solution on the RoI features, paper Eq. 9; default false), mask_occluded, cell_quantisation_weights, subcell, "
           "constant_yaw_rate, static_test (solve the tracklets whose detections stand still with OBA's static prior; "
           "default true), online (false: push() returns nothing and skips the online refinement), upright (RANSAC "
           "with the 3-point upright essential matrix; false: 5-point), rescore ('max' the paper's, 'mean', 'none'), "
           "rescore_half_window (frames either side sharing the mean score; negative: the whole tracklet), confidence "
           "('default': the score of the boxes from the OBA stage on is the fitted box confidence; 'none': the "
           "first-stage score).")
      .def("push", &PyPipeline::push, py::arg("image") = py::none(), py::arg("T_world_cam") = py::none(),
           "Processes the next frame (image (H, W) grey, T_world_cam (4, 4) or None for every frame). Returns "
           "the online output, the boxes of frame t - online_delay: dict of boxes (N, 7), scores, track_ids, "
           "detections, interpolated.")
      .def("finish", &PyPipeline::finish,
           "The offline result: dict with 'stages' (5 lists, one dict of arrays per frame: first stage, "
           "+ 3D tracking, + OBA, + rescoring, + interpolation), 'stage_names', 'tracklets' and 'stats'.");
}

}  // namespace badet::python
