// 3D detection evaluation bindings of badet._core: ApEvaluator (AP / APH at 3D IoU thresholds by
// distance band, with pose errors) fed with numpy arrays frame by frame, and the 40-point
// integration rule on its own.
#include <cmath>
#include <string>
#include <vector>

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include "badet/eval/ap3d.hpp"
#include "bindings.hpp"

namespace py = pybind11;

namespace {

using badet::python::Array;
using badet::python::as_float64;
using badet::python::check_shape;
using badet::python::value_error;
using badet::python::boxes_from;


py::dict band_dict(const badet::eval::BandResult& b) {
  py::dict d;
  d["lo"] = b.lo;
  d["hi"] = b.hi;
  d["num_gt"] = b.num_gt;
  d["ap"] = b.ap;
  d["aph"] = b.aph;
  d["tp"] = b.tp;
  d["fp"] = b.fp;
  const auto& p = b.pose;
  py::dict pose;
  pose["count"] = p.count;
  pose["depth_abs_mean"] = p.depth_abs_mean;
  pose["depth_abs_median"] = p.depth_abs_median;
  pose["depth_rel_mean"] = p.depth_rel_mean;
  pose["depth_mean"] = p.depth_mean;
  pose["lateral_abs_mean"] = p.lateral_abs_mean;
  pose["yaw_abs_mean"] = p.yaw_abs_mean;
  pose["yaw_abs_median"] = p.yaw_abs_median;
  pose["flip_rate"] = p.flip_rate;
  pose["l_abs_mean"] = p.l_abs_mean;
  pose["w_abs_mean"] = p.w_abs_mean;
  pose["h_abs_mean"] = p.h_abs_mean;
  d["pose"] = pose;
  return d;
}

std::vector<double> vector_from(const py::handle& obj, const char* name, std::size_t n) {
  const Array a = as_float64(obj, name);
  if (a.ndim() != 1 || static_cast<std::size_t>(a.shape(0)) != n) {
    value_error(std::string(name) + ": expected shape (" + std::to_string(n) + ",), got " + badet::python::shape_of(a));
  }
  return {a.data(), a.data() + n};
}

std::vector<bool> flags_from(const py::handle& obj, const char* name, std::size_t n) {
  if (obj.is_none()) return std::vector<bool>(n, false);
  const auto a = py::array_t<bool, py::array::c_style | py::array::forcecast>::ensure(obj);
  if (!a || a.ndim() != 1 || static_cast<std::size_t>(a.shape(0)) != n) {
    value_error(std::string(name) + ": expected a boolean array of shape (" + std::to_string(n) + ",)");
  }
  std::vector<bool> out(n);
  for (std::size_t i = 0; i < n; ++i) out[i] = a.data()[i];
  return out;
}

badet::ObjectClass class_from(const std::string& s, const char* name) {
  if (s == "car") return badet::ObjectClass::car;
  if (s == "van") return badet::ObjectClass::van;
  if (s == "truck") return badet::ObjectClass::truck;
  if (s == "pedestrian") return badet::ObjectClass::pedestrian;
  if (s == "cyclist") return badet::ObjectClass::cyclist;
  if (s == "other") return badet::ObjectClass::other;
  value_error(std::string(name) + ": unknown class '" + s + "'");
}

std::vector<badet::ObjectClass> classes_from(const py::handle& obj, const char* name, std::size_t n) {
  if (obj.is_none()) return std::vector<badet::ObjectClass>(n, badet::ObjectClass::car);
  std::vector<std::string> s;
  try {
    s = obj.cast<std::vector<std::string>>();
  } catch (const py::cast_error&) {
    value_error(std::string(name) + ": expected a list of class names");
  }
  if (s.size() != n) value_error(std::string(name) + ": expected " + std::to_string(n) + " class names, got " + std::to_string(s.size()));
  std::vector<badet::ObjectClass> out;
  for (const auto& c : s) out.push_back(class_from(c, name));
  return out;
}

badet::eval::ApOptions ap_options(const py::object& thresholds, const py::object& band_edges, bool match_class,
                                  int recall_points, double pose_gate_abs, double pose_gate_rel) {
  badet::eval::ApOptions o;
  try {
    if (!thresholds.is_none()) o.iou_thresholds = thresholds.cast<std::vector<double>>();
    if (!band_edges.is_none()) o.band_edges = band_edges.cast<std::vector<double>>();
  } catch (const py::cast_error&) {
    value_error("iou_thresholds, band_edges: expected sequences of numbers");
  }
  o.match_class = match_class;
  o.recall_points = recall_points;
  o.pose_gate_abs = pose_gate_abs;
  o.pose_gate_rel = pose_gate_rel;
  std::string why;
  if (!o.is_valid(&why)) value_error("ApEvaluator: " + why);
  return o;
}

}  // namespace

namespace badet::python {

py::dict ap_result_dict(const eval::ApResult& r) {
  py::dict d;
  d["iou_thresholds"] = r.iou_thresholds;
  py::list bands;
  for (const auto& b : r.bands) bands.append(band_dict(b));
  d["bands"] = bands;
  d["overall"] = band_dict(r.overall);
  d["num_frames"] = r.num_frames;
  d["num_detections"] = r.num_detections;
  return d;
}

void bind_eval(py::module_& m) {
  using badet::eval::ApEvaluator;
  py::class_<ApEvaluator>(m, "ApEvaluator",
                          "3D AP / APH at 3D IoU thresholds by distance band (KITTI 40-point rule, greedy matching "
                          "by score, Waymo heading weight), with pose errors; see docs/sim.md.")
      .def(py::init([](const py::object& thresholds, const py::object& band_edges, bool match_class, int recall_points,
                       double pose_gate_abs, double pose_gate_rel) {
             return ApEvaluator(ap_options(thresholds, band_edges, match_class, recall_points, pose_gate_abs, pose_gate_rel));
           }),
           py::arg("iou_thresholds") = py::none(), py::arg("band_edges") = py::none(), py::arg("match_class") = false,
           py::arg("recall_points") = 40, py::arg("pose_gate_abs") = 2.0, py::arg("pose_gate_rel") = 0.1,
           "iou_thresholds (default [0.7, 0.5]), band_edges in metres (default [30, 50]: bands [0, 30), [30, 50), "
           "[50, inf)), match_class, recall_points, and the pose-matching gate abs + rel * distance.")
      .def(
          "add_frame",
          [](ApEvaluator& ev, const py::handle& boxes, const py::handle& scores, const py::handle& gt_boxes,
             const py::handle& gt_ignore, const py::handle& classes, const py::handle& gt_classes) {
            const auto b = boxes_from(boxes, "boxes");
            const auto s = vector_from(scores, "scores", b.size());
            const auto g = boxes_from(gt_boxes, "gt_boxes");
            const auto ig = flags_from(gt_ignore, "gt_ignore", g.size());
            const auto dc = classes_from(classes, "classes", b.size());
            const auto gc = classes_from(gt_classes, "gt_classes", g.size());
            std::vector<badet::Detection> dets(b.size());
            for (std::size_t i = 0; i < b.size(); ++i) {
              dets[i].box3d = b[i];
              dets[i].score = s[i];
              dets[i].cls = dc[i];
            }
            std::vector<badet::eval::GroundTruthBox> gts(g.size());
            for (std::size_t j = 0; j < g.size(); ++j) gts[j] = {g[j], gc[j], static_cast<bool>(ig[j])};
            ev.add_frame(dets, gts);
          },
          py::arg("boxes"), py::arg("scores"), py::arg("gt_boxes"), py::arg("gt_ignore") = py::none(),
          py::arg("classes") = py::none(), py::arg("gt_classes") = py::none(),
          "One frame: detections (N, 7) boxes (x, y, z, l, w, h, yaw; camera frame) with (N,) scores, ground truth "
          "(M, 7) with an optional (M,) ignore mask; optional class name lists (default 'car'). ValueError on "
          "bad shapes or non-finite boxes.")
      .def(
          "result", [](const ApEvaluator& ev) { return ap_result_dict(ev.result()); },
          "AP, APH (fractions in [0, 1], NaN without ground truth), tp / fp counts and pose errors per band and "
          "overall, as a dict.")
      .def("reset", &ApEvaluator::reset, "Forget every frame.");

  m.def(
      "interpolated_ap",
      [](const py::handle& recall, const py::handle& precision, int recall_points) {
        const Array r = as_float64(recall, "recall");
        if (r.ndim() != 1) value_error("recall: expected shape (K,), got " + badet::python::shape_of(r));
        const auto p = vector_from(precision, "precision", static_cast<std::size_t>(r.shape(0)));
        if (recall_points < 1) value_error("recall_points: must be >= 1");
        return badet::eval::interpolated_ap(std::vector<double>(r.data(), r.data() + r.shape(0)), p, recall_points);
      },
      py::arg("recall"), py::arg("precision"), py::arg("recall_points") = 40,
      "KITTI-style interpolated AP of a PR curve in detection order: 1/R sum_i max{p_k : r_k >= i/R}.");
}

}  // namespace badet::python
