// Simulator bindings of badet._core: render a deterministic driving sequence (images, depth, ego
// poses, ground-truth boxes) and run the simulated monocular detector on it. Options are passed as
// a dict and/or keyword arguments; an unknown name raises ValueError listing the known ones.
#include <algorithm>
#include <cstdint>
#include <functional>
#include <map>
#include <string>
#include <vector>

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include "badet/sim/detector.hpp"
#include "badet/sim/render.hpp"
#include "bindings.hpp"

namespace py = pybind11;

namespace {

using badet::python::value_error;
using Box = badet::Box3D<double>;
using FloatArray32 = py::array_t<float, py::array::c_style>;
using Array = badet::python::Array;
using badet::python::box2d_to_array;
using badet::python::boxes_to_array;
using badet::python::vec_to_array;

const char* class_name(badet::ObjectClass c) {
  switch (c) {
    case badet::ObjectClass::car: return "car";
    case badet::ObjectClass::van: return "van";
    case badet::ObjectClass::truck: return "truck";
    case badet::ObjectClass::pedestrian: return "pedestrian";
    case badet::ObjectClass::cyclist: return "cyclist";
    case badet::ObjectClass::other: return "other";
  }
  return "other";
}

const char* motion_name(badet::sim::VehicleMotion m) {
  switch (m) {
    case badet::sim::VehicleMotion::parked: return "parked";
    case badet::sim::VehicleMotion::lane: return "lane";
    case badet::sim::VehicleMotion::turning: return "turning";
  }
  return "lane";
}

std::string known_names(const std::map<std::string, std::function<void(const py::handle&)>>& m) {
  std::string s;
  for (const auto& [k, v] : m) s += (s.empty() ? "'" : ", '") + k + "'";
  return s;
}

// Applies a dict (or None) and keyword arguments through a table of named setters.
void apply_options(const py::object& options, const py::kwargs& kwargs,
                   const std::map<std::string, std::function<void(const py::handle&)>>& setters, const char* what) {
  const auto set = [&](const py::handle& key, const py::handle& value) {
    const auto name = py::str(key).cast<std::string>();
    const auto it = setters.find(name);
    if (it == setters.end()) value_error(std::string(what) + ": unknown option '" + name + "'; known: " + known_names(setters));
    try {
      it->second(value);
    } catch (const py::cast_error&) {
      value_error(std::string(what) + "['" + name + "']: wrong type " + std::string(py::str(py::type::handle_of(value))));
    }
  };
  if (!options.is_none()) {
    if (!py::isinstance<py::dict>(options)) value_error(std::string(what) + ": expected a dict or None");
    for (auto item : py::reinterpret_borrow<py::dict>(options)) set(item.first, item.second);
  }
  for (auto item : kwargs) set(item.first, item.second);
}

badet::sim::SequenceOptions sequence_options(const py::object& options, const py::kwargs& kwargs) {
  badet::sim::SequenceOptions o;
  std::map<std::string, std::function<void(const py::handle&)>> s;
  const auto dbl = [&](const char* n, double& f) { s[n] = [&f](const py::handle& v) { f = v.cast<double>(); }; };
  const auto integer = [&](const char* n, int& f) { s[n] = [&f](const py::handle& v) { f = v.cast<int>(); }; };
  const auto boolean = [&](const char* n, bool& f) { s[n] = [&f](const py::handle& v) { f = v.cast<bool>(); }; };
  integer("num_frames", o.num_frames);
  integer("width", o.width);
  integer("height", o.height);
  dbl("fx", o.fx);
  dbl("fy", o.fy);
  dbl("cx", o.cx);
  dbl("cy", o.cy);
  dbl("frame_rate", o.frame_rate);
  dbl("camera_height", o.camera_height);
  dbl("city_speed_min", o.city_speed_min);
  dbl("city_speed_max", o.city_speed_max);
  dbl("highway_speed_min", o.highway_speed_min);
  dbl("highway_speed_max", o.highway_speed_max);
  dbl("lane_width", o.lane_width);
  dbl("max_range", o.max_range);
  dbl("traffic_density", o.traffic_density);
  dbl("parked_density", o.parked_density);
  dbl("turning_fraction", o.turning_fraction);
  boolean("render", o.render);
  boolean("rgb", o.rgb);
  s["road"] = [&o](const py::handle& v) {
    o.road = badet::python::get_choice<badet::sim::RoadKind>(
        v, "road",
        {{"from_seed", badet::sim::RoadKind::from_seed}, {"city", badet::sim::RoadKind::city}, {"highway", badet::sim::RoadKind::highway}});
  };
  apply_options(options, kwargs, s, "options");
  std::string why;
  if (!o.is_valid(&why)) value_error("options: " + why);
  return o;
}

badet::sim::DetectorOptions detector_options(const py::object& options) {
  badet::sim::DetectorOptions o;
  std::map<std::string, std::function<void(const py::handle&)>> s;
  const auto dbl = [&](const char* n, double& f) { s[n] = [&f](const py::handle& v) { f = v.cast<double>(); }; };
  dbl("depth_sigma0", o.depth_sigma0);
  dbl("depth_sigma_rel", o.depth_sigma_rel);
  dbl("depth_sigma_quad", o.depth_sigma_quad);
  dbl("depth_outlier_probability", o.depth_outlier_probability);
  dbl("depth_outlier_scale", o.depth_outlier_scale);
  dbl("lateral_sigma_px", o.lateral_sigma_px);
  dbl("vertical_sigma_px", o.vertical_sigma_px);
  dbl("size_sigma_rel", o.size_sigma_rel);
  dbl("shape_sigma_rel", o.shape_sigma_rel);
  dbl("yaw_sigma0", o.yaw_sigma0);
  dbl("yaw_sigma_rel", o.yaw_sigma_rel);
  dbl("flip_probability0", o.flip_probability0);
  dbl("flip_probability_rel", o.flip_probability_rel);
  dbl("persistent_share", o.persistent_share);
  dbl("size_persistent_share", o.size_persistent_share);
  dbl("drift", o.drift);
  dbl("bias_period_min", o.bias_period_min);
  dbl("bias_period_max", o.bias_period_max);
  dbl("detect_probability", o.detect_probability);
  dbl("miss_range", o.miss_range);
  dbl("min_visibility", o.min_visibility);
  dbl("full_visibility", o.full_visibility);
  dbl("max_truncation", o.max_truncation);
  dbl("min_box_height_px", o.min_box_height_px);
  dbl("false_positives_per_frame", o.false_positives_per_frame);
  dbl("score_bias", o.score_bias);
  dbl("score_iou_gain", o.score_iou_gain);
  dbl("score_visibility_gain", o.score_visibility_gain);
  dbl("score_noise", o.score_noise);
  dbl("false_positive_logit", o.false_positive_logit);
  dbl("sigma_miscalibration", o.sigma_miscalibration);
  dbl("box2d_sigma_px", o.box2d_sigma_px);
  apply_options(options, py::kwargs(), s, "detector_options");
  std::string why;
  if (!o.is_valid(&why)) value_error("detector_options: " + why);
  return o;
}

std::vector<int> frame_indices(const py::object& frames, int num_frames) {
  std::vector<int> idx;
  if (frames.is_none()) {
    for (int k = 0; k < num_frames; ++k) idx.push_back(k);
    return idx;
  }
  try {
    idx = frames.cast<std::vector<int>>();
  } catch (const py::cast_error&) {
    value_error("frames: expected a sequence of frame indices or None");
  }
  for (const int k : idx) {
    if (k < 0 || k >= num_frames) value_error("frames: index " + std::to_string(k) + " outside [0, num_frames)");
  }
  return idx;
}

py::dict objects_to_dict(const std::vector<badet::sim::GroundTruthObject>& objs) {
  std::vector<long long> id, vis_px, sil_px;
  std::vector<double> vis, trunc;
  std::vector<Box> cam, world;
  std::vector<badet::Box2D<double>> b2;
  py::list cls, motion;
  for (const auto& g : objs) {
    id.push_back(g.id);
    vis_px.push_back(g.visible_pixels);
    sil_px.push_back(g.silhouette_pixels);
    vis.push_back(g.visibility);
    trunc.push_back(g.truncation);
    cam.push_back(g.box_cam);
    world.push_back(g.box_world);
    b2.push_back(g.box2d);
    cls.append(class_name(g.cls));
    motion.append(motion_name(g.motion));
  }
  py::dict d;
  d["id"] = vec_to_array(id);
  d["cls"] = cls;
  d["motion"] = motion;
  d["box_cam"] = boxes_to_array(cam);
  d["box_world"] = boxes_to_array(world);
  d["box2d"] = box2d_to_array(b2);
  d["visibility"] = vec_to_array(vis);
  d["truncation"] = vec_to_array(trunc);
  d["visible_pixels"] = vec_to_array(vis_px);
  d["silhouette_pixels"] = vec_to_array(sil_px);
  return d;
}

py::dict detections_to_dict(const std::vector<badet::sim::SimDetection>& dets) {
  std::vector<Box> b3;
  std::vector<badet::Box2D<double>> b2;
  std::vector<double> score;
  std::vector<long long> gt;
  Array sigma({static_cast<py::ssize_t>(dets.size()), py::ssize_t{7}});
  auto sm = sigma.mutable_unchecked<2>();
  py::list cls;
  for (std::size_t i = 0; i < dets.size(); ++i) {
    const auto& d = dets[i].det;
    b3.push_back(d.box3d);
    b2.push_back(d.box2d);
    score.push_back(d.score);
    gt.push_back(dets[i].gt_id);
    cls.append(class_name(d.cls));
    for (int k = 0; k < 7; ++k) sm(static_cast<py::ssize_t>(i), k) = d.sigma ? (*d.sigma)[k] : 0.0;
  }
  py::dict out;
  out["boxes"] = boxes_to_array(b3);
  out["scores"] = vec_to_array(score);
  out["box2d"] = box2d_to_array(b2);
  out["sigma"] = sigma;
  out["gt_id"] = vec_to_array(gt);
  out["cls"] = cls;
  return out;
}

py::dict camera_dict(const badet::sim::Scene& sc) {
  Array K({py::ssize_t{3}, py::ssize_t{3}});
  auto k = K.mutable_unchecked<2>();
  const Eigen::Matrix3d M = sc.camera.K();
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) k(r, c) = M(r, c);
  }
  py::dict d;
  d["K"] = K;
  d["width"] = sc.options.width;
  d["height"] = sc.options.height;
  return d;
}

}  // namespace

namespace badet::python {

sim::SequenceOptions sequence_options_from(const py::object& options, const py::kwargs& kwargs) {
  return sequence_options(options, kwargs);
}

sim::DetectorOptions detector_options_from(const py::object& options) { return detector_options(options); }

void bind_sim(py::module_& m) {
  m.def(
      "generate_sequence",
      [](std::uint64_t seed, const py::object& frames, const py::object& options, const py::kwargs& kwargs) {
        const auto o = sequence_options(options, kwargs);
        const auto idx = frame_indices(frames, o.num_frames);
        std::vector<badet::sim::Frame> out;
        badet::sim::Scene sc;
        {
          py::gil_scoped_release release;
          sc = badet::sim::make_scene(seed, o);
          out.reserve(idx.size());
          for (const int k : idx) out.push_back(badet::sim::render_frame(sc, k));
        }
        const auto nf = static_cast<py::ssize_t>(out.size());
        const py::ssize_t H = o.height;
        const py::ssize_t W = o.width;
        py::dict d;
        d["seed"] = seed;
        d["highway"] = sc.highway;
        d["ego_speed"] = sc.ego_speed;
        d["camera"] = camera_dict(sc);
        d["frames"] = vec_to_array(std::vector<long long>(idx.begin(), idx.end()));
        std::vector<double> times;
        Array poses({nf, py::ssize_t{4}, py::ssize_t{4}});
        auto pm = poses.mutable_unchecked<3>();
        py::list objects;
        for (py::ssize_t f = 0; f < nf; ++f) {
          const auto& fr = out[static_cast<std::size_t>(f)];
          times.push_back(fr.time);
          const Eigen::Matrix4d T = fr.T_world_cam.matrix();
          for (int r = 0; r < 4; ++r) {
            for (int c = 0; c < 4; ++c) pm(f, r, c) = T(r, c);
          }
          objects.append(objects_to_dict(fr.objects));
        }
        d["times"] = vec_to_array(times);
        d["T_world_cam"] = poses;
        d["objects"] = objects;
        if (o.render) {
          FloatArray32 images({nf, H, W});
          FloatArray32 depth({nf, H, W});
          const auto plane = static_cast<std::size_t>(H * W);
          for (py::ssize_t f = 0; f < nf; ++f) {
            const auto& fr = out[static_cast<std::size_t>(f)];
            std::copy(fr.image.data(), fr.image.data() + plane, images.mutable_data() + static_cast<std::size_t>(f) * plane);
            std::copy(fr.depth.data(), fr.depth.data() + plane, depth.mutable_data() + static_cast<std::size_t>(f) * plane);
          }
          d["images"] = images;
          d["depth"] = depth;
          if (o.rgb) {
            FloatArray32 rgb({nf, H, W, py::ssize_t{3}});
            auto rm = rgb.mutable_unchecked<4>();
            for (py::ssize_t f = 0; f < nf; ++f) {
              const auto& fr = out[static_cast<std::size_t>(f)];
              for (py::ssize_t v = 0; v < H; ++v) {
                for (py::ssize_t u = 0; u < W; ++u) {
                  for (int c = 0; c < 3; ++c) rm(f, v, u, c) = fr.rgb[static_cast<std::size_t>(c)](v, u);
                }
              }
            }
            d["rgb"] = rgb;
          }
        }
        return d;
      },
      py::arg("seed"), py::arg("frames") = py::none(), py::arg("options") = py::none(),
      "Renders the simulated driving sequence of `seed` (deterministic). `frames`: indices to render "
      "(default all); options (dict and/or keywords): num_frames, width, height, fx, fy, cx, cy, frame_rate, "
      "camera_height, road ('from_seed', 'city', 'highway'), speeds, lane_width, max_range, traffic_density, "
      "parked_density, turning_fraction, render, rgb. Returns a dict: images and depth (F, H, W) float32 "
      "(depth = z in metres, inf on sky), rgb (F, H, W, 3) when asked, T_world_cam (F, 4, 4), times, camera "
      "(K, width, height), and objects: per frame a dict of id, cls, motion, box_cam / box_world (N, 7), "
      "box2d (N, 4), visibility, truncation, visible_pixels, silhouette_pixels.");

  m.def(
      "simulate_detections",
      [](std::uint64_t seed, const py::object& frames, std::uint64_t detector_seed, const py::object& det_options,
         const py::object& options, const py::kwargs& kwargs) {
        auto o = sequence_options(options, kwargs);
        o.render = false;
        const auto idx = frame_indices(frames, o.num_frames);
        const badet::sim::SimulatedMonocularDetector detector(detector_options(det_options), detector_seed);
        std::vector<std::vector<badet::sim::SimDetection>> out;
        {
          py::gil_scoped_release release;
          const auto sc = badet::sim::make_scene(seed, o);
          for (const int k : idx) out.push_back(detector.detect(sc, badet::sim::render_frame(sc, k)));
        }
        py::list l;
        for (const auto& f : out) l.append(detections_to_dict(f));
        return l;
      },
      py::arg("seed"), py::arg("frames") = py::none(), py::arg("detector_seed") = 0,
      py::arg("detector_options") = py::none(), py::arg("options") = py::none(),
      "Runs the SimulatedMonocularDetector (ground truth perturbed by a monocular error model, see docs/sim.md) "
      "on the frames of the sequence `seed` with the same sequence options as generate_sequence. Returns one "
      "dict per frame: boxes (M, 7), scores (M,), box2d (M, 4), sigma (M, 7) (reported standard deviations of "
      "x, y, z, l, w, h, yaw), gt_id (M,) (-1: false positive), cls.");
}

}  // namespace badet::python
