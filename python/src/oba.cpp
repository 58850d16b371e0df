// Object-centric bundle adjustment bindings of badet._core (submodule `oba`): one tracklet from
// numpy arrays to refined boxes. Options are passed as a dict (or keyword arguments); an unknown
// name raises ValueError listing the known ones.
#include <cmath>
#include <optional>
#include <string>
#include <vector>

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include "badet/oba/solver.hpp"
#include "bindings.hpp"

namespace py = pybind11;

namespace {

using badet::python::Array;
using badet::python::as_float64;
using badet::python::check_shape;
using badet::python::get_as;
using badet::python::get_choice;
using badet::python::merged;
using badet::python::value_error;
using IntArray = py::array_t<long long, py::array::c_style | py::array::forcecast>;

badet::oba::ObaOptions oba_options(const py::object& options, const py::kwargs& kwargs) {
  const py::dict d = merged(options, kwargs);
  badet::oba::ObaOptions o;
  std::string loss = "trivial";
  double loss_scale = 1.0;
  static const char* known =
      "'pose_model', 'keypoint_init', 'max_iterations', 'pixel_sigma', 'loss', 'loss_scale', 'lateral_sigma_a', "
      "'lateral_sigma_b', 'depth_sigma_a', 'depth_sigma_b', 'size_sigma_a', 'size_sigma_b', 'yaw_sigma_a', "
      "'yaw_sigma_b', 'tilt_sigma', 'constant_velocity', 'velocity_sigma', 'constant_yaw_rate', "
      "'yaw_rate_sigma', 'keypoint_prior', 'keypoint_prior_scale', 'keypoint_prior_centre', "
      "'keypoints_inside_box', 'inside_box_sigma', 'min_depth', 'min_frames', 'min_mean_keypoints_per_frame', "
      "'compute_covariance', 'function_tolerance', 'gradient_tolerance', 'parameter_tolerance', 'linear_solver', "
      "'iterative_min_size', 'elimination', 'max_linear_iterations', 'linear_model_tolerance'";
  for (auto item : d) {
    const auto name = py::str(item.first).cast<std::string>();
    const auto& v = item.second;
    auto dbl = [&](double& field) { field = get_as<double>(v, name); };
    if (name == "pose_model") {
      o.pose_model = get_choice<badet::oba::PoseModel>(
          v, name, {{"yaw_only", badet::oba::PoseModel::yaw_only}, {"se3", badet::oba::PoseModel::se3}});
    } else if (name == "keypoint_init") {
      o.keypoint_init = get_choice<badet::oba::KeypointInit>(
          v, name, {{"origin", badet::oba::KeypointInit::origin}, {"ray_cast", badet::oba::KeypointInit::ray_cast}});
    } else if (name == "max_iterations") {
      o.solver.max_iterations = get_as<int>(v, name);
    } else if (name == "min_frames") {
      o.min_frames = get_as<int>(v, name);
    } else if (name == "loss") {
      loss = get_as<std::string>(v, name);
    } else if (name == "loss_scale") {
      dbl(loss_scale);
    } else if (name == "pixel_sigma") {
      dbl(o.pixel_sigma);
    } else if (name == "lateral_sigma_a") {
      dbl(o.lateral_sigma_a);
    } else if (name == "lateral_sigma_b") {
      dbl(o.lateral_sigma_b);
    } else if (name == "depth_sigma_a") {
      dbl(o.depth_sigma_a);
    } else if (name == "depth_sigma_b") {
      dbl(o.depth_sigma_b);
    } else if (name == "size_sigma_a") {
      dbl(o.size_sigma_a);
    } else if (name == "size_sigma_b") {
      dbl(o.size_sigma_b);
    } else if (name == "yaw_sigma_a") {
      dbl(o.yaw_sigma_a);
    } else if (name == "yaw_sigma_b") {
      dbl(o.yaw_sigma_b);
    } else if (name == "tilt_sigma") {
      dbl(o.tilt_sigma);
    } else if (name == "constant_velocity") {
      o.constant_velocity = get_as<bool>(v, name);
    } else if (name == "velocity_sigma") {
      dbl(o.velocity_sigma);
    } else if (name == "constant_yaw_rate") {
      o.constant_yaw_rate = get_as<bool>(v, name);
    } else if (name == "yaw_rate_sigma") {
      dbl(o.yaw_rate_sigma);
    } else if (name == "keypoint_prior") {
      o.keypoint_prior = get_as<bool>(v, name);
    } else if (name == "keypoint_prior_scale") {
      dbl(o.keypoint_prior_scale);
    } else if (name == "keypoint_prior_centre") {
      o.keypoint_prior_centre = get_choice<badet::oba::KeypointPriorCentre>(
          v, name, {{"start", badet::oba::KeypointPriorCentre::start}, {"box_centre", badet::oba::KeypointPriorCentre::box_centre}});
    } else if (name == "keypoints_inside_box") {
      o.keypoints_inside_box = get_as<bool>(v, name);
    } else if (name == "inside_box_sigma") {
      dbl(o.inside_box_sigma);
    } else if (name == "min_depth") {
      dbl(o.min_depth);
    } else if (name == "min_mean_keypoints_per_frame") {
      dbl(o.min_mean_keypoints_per_frame);
    } else if (name == "compute_covariance") {
      o.compute_covariance = get_as<bool>(v, name);
    } else if (name == "function_tolerance") {
      dbl(o.solver.function_tolerance);
    } else if (name == "gradient_tolerance") {
      dbl(o.solver.gradient_tolerance);
    } else if (name == "parameter_tolerance") {
      dbl(o.solver.parameter_tolerance);
    } else if (name == "linear_solver") {
      const auto t = badet::solver::parse_linear_solver(get_as<std::string>(v, name));
      if (!t) value_error("options['linear_solver']: expected 'schur_dense' or 'schur_pcg'");
      o.solver.linear_solver = *t;
    } else if (name == "iterative_min_size") {
      o.iterative_min_size = get_as<int>(v, name);
    } else if (name == "elimination") {
      o.elimination = get_choice<badet::oba::Elimination>(v, name,
                                                          {{"automatic", badet::oba::Elimination::automatic},
                                                           {"keypoints", badet::oba::Elimination::keypoints},
                                                           {"poses", badet::oba::Elimination::poses}});
    } else if (name == "max_linear_iterations") {
      o.solver.max_linear_iterations = get_as<int>(v, name);
    } else if (name == "linear_model_tolerance") {
      dbl(o.solver.linear_model_tolerance);
    } else {
      value_error("options: unknown name '" + name + "'; known: " + known);
    }
  }
  if (!(std::isfinite(loss_scale) && loss_scale > 0)) value_error("options['loss_scale']: must be positive");
  const auto l = badet::solver::parse_loss(loss, loss_scale);
  if (!l) value_error("options['loss']: expected 'trivial', 'huber', 'cauchy', 'tukey', 'soft_l1' or 'arctan'");
  o.loss = *l;
  std::string why;
  if (!o.is_valid(&why)) value_error("options: " + why);
  return o;
}

IntArray as_int_array(const py::handle& obj, const char* name) {
  if (py::isinstance<py::array>(obj)) {
    const auto a = py::reinterpret_borrow<py::array>(obj);
    if (a.dtype().kind() != 'i' && a.dtype().kind() != 'u') {
      value_error(std::string(name) + ": expected an integer array, got dtype " + std::string(py::str(a.dtype())));
    }
  }
  auto out = IntArray::ensure(obj);
  if (!out) value_error(std::string(name) + ": expected an integer array");
  return out;
}

Array box_array(const std::vector<badet::Box3D<double>>& boxes) {
  Array out({static_cast<py::ssize_t>(boxes.size()), py::ssize_t{7}});
  auto a = out.mutable_unchecked<2>();
  for (std::size_t t = 0; t < boxes.size(); ++t) {
    const auto v = boxes[t].to_vector();
    for (int k = 0; k < 7; ++k) a(static_cast<py::ssize_t>(t), k) = v[k];
  }
  return out;
}

py::dict solve_oba(const py::object& detections_obj, const py::object& frame_obj, const py::object& keypoint_obj,
                   const py::object& px_obj, const py::object& camera_obj, const py::object& sigma_obj,
                   const py::object& T_world_cam_obj, const py::object& weight_obj, const py::object& options,
                   const py::kwargs& kwargs) {
  const auto o = oba_options(options, kwargs);
  const Array det = as_float64(detections_obj, "detections");
  check_shape(det, "detections", {7}, 1, "(T, 7)");
  const auto T = det.shape(0);
  if (T == 0) value_error("detections: expected shape (T, 7) with T >= 1, got (0, 7)");
  const IntArray frame = as_int_array(frame_obj, "frame");
  const IntArray keypoint = as_int_array(keypoint_obj, "keypoint");
  if (frame.ndim() != 1) value_error("frame: expected shape (N,), got " + badet::python::shape_of(frame));
  const auto N = frame.shape(0);
  if (keypoint.ndim() != 1 || keypoint.shape(0) != N) {
    value_error("keypoint: expected shape (" + std::to_string(N) + ",), got " + badet::python::shape_of(keypoint));
  }
  const Array px = as_float64(px_obj, "px");
  if (px.ndim() != 2 || px.shape(0) != N || px.shape(1) != 2) {
    value_error("px: expected shape (" + std::to_string(N) + ", 2), got " + badet::python::shape_of(px));
  }
  const Array cam = as_float64(camera_obj, "camera");
  check_shape(cam, "camera", {4}, 0, "(4,) = (fx, fy, cx, cy)");
  const auto c = cam.unchecked<1>();
  badet::PinholeCamera<double> camera;
  camera.fx = c(0), camera.fy = c(1), camera.cx = c(2), camera.cy = c(3);
  std::vector<badet::oba::FrameInput> frames(static_cast<std::size_t>(T));
  const auto d = det.unchecked<2>();
  for (py::ssize_t t = 0; t < T; ++t) {
    Eigen::Matrix<double, 7, 1> v;
    for (int k = 0; k < 7; ++k) v[k] = d(t, k);
    frames[static_cast<std::size_t>(t)].detection = badet::Box3D<double>::from_vector(v);
  }
  if (!sigma_obj.is_none()) {
    const Array sigma = as_float64(sigma_obj, "sigma");
    if (sigma.ndim() != 2 || sigma.shape(0) != T || sigma.shape(1) != 7) {
      value_error("sigma: expected shape (" + std::to_string(T) + ", 7), got " + badet::python::shape_of(sigma));
    }
    const auto s = sigma.unchecked<2>();
    for (py::ssize_t t = 0; t < T; ++t) {
      Eigen::Matrix<double, 7, 1> v;
      for (int k = 0; k < 7; ++k) v[k] = s(t, k);
      frames[static_cast<std::size_t>(t)].sigma = v;
    }
  }
  if (!T_world_cam_obj.is_none()) {
    const Array P = as_float64(T_world_cam_obj, "T_world_cam");
    if (P.ndim() != 3 || P.shape(0) != T || P.shape(1) != 4 || P.shape(2) != 4) {
      value_error("T_world_cam: expected shape (" + std::to_string(T) + ", 4, 4), got " + badet::python::shape_of(P));
    }
    const auto p = P.unchecked<3>();
    for (py::ssize_t t = 0; t < T; ++t) {
      Eigen::Matrix4d M;
      for (int r = 0; r < 4; ++r) {
        for (int k = 0; k < 4; ++k) M(r, k) = p(t, r, k);
      }
      if (!M.allFinite()) value_error("T_world_cam[" + std::to_string(t) + "]: must be finite");
      const Eigen::Matrix3d R = M.topLeftCorner<3, 3>();
      if ((R.transpose() * R - Eigen::Matrix3d::Identity()).norm() > 1e-6 || R.determinant() < 0) {
        value_error("T_world_cam[" + std::to_string(t) + "]: the rotation part is not a rotation");
      }
      frames[static_cast<std::size_t>(t)].T_world_cam = badet::SE3<double>::from_matrix(M);
    }
  }
  std::vector<badet::oba::Observation> obs(static_cast<std::size_t>(N));
  const auto f = frame.unchecked<1>();
  const auto k = keypoint.unchecked<1>();
  const auto q = px.unchecked<2>();
  std::optional<Array> weight;
  if (!weight_obj.is_none()) {
    weight = as_float64(weight_obj, "weight");
    if (weight->ndim() != 1 || weight->shape(0) != N) {
      value_error("weight: expected shape (" + std::to_string(N) + ",), got " + badet::python::shape_of(*weight));
    }
  }
  for (py::ssize_t j = 0; j < N; ++j) {
    auto& ob = obs[static_cast<std::size_t>(j)];
    if (f(j) < 0 || f(j) >= T) value_error("frame[" + std::to_string(j) + "]: must be in [0, " + std::to_string(T) + ")");
    if (k(j) < 0 || k(j) >= badet::oba::ObaProblem::kMaxKeypointId) value_error("keypoint[" + std::to_string(j) + "]: must be in [0, 2^24)");
    ob.frame = static_cast<int>(f(j));
    ob.keypoint = static_cast<int>(k(j));
    ob.px = Eigen::Vector2d(q(j, 0), q(j, 1));
    if (weight) ob.weight = weight->unchecked<1>()(j);
  }
  badet::oba::ObaResult res;
  {
    py::gil_scoped_release release;
    badet::oba::ObaSolver solver(o);
    res = solver.solve(frames, obs, camera);
  }
  py::dict out;
  out["boxes"] = box_array(res.boxes);
  out["boxes_world"] = res.boxes_world.empty() ? py::object(py::none()) : py::object(box_array(res.boxes_world));
  out["refined"] = res.refined;
  out["status"] = badet::oba::to_string(res.status);
  Array kp({static_cast<py::ssize_t>(res.keypoints_obj.size()), py::ssize_t{3}});
  auto kpa = kp.mutable_unchecked<2>();
  for (std::size_t i = 0; i < res.keypoints_obj.size(); ++i) {
    for (int a = 0; a < 3; ++a) kpa(static_cast<py::ssize_t>(i), a) = res.keypoints_obj[i][a];
  }
  out["keypoints"] = kp;
  out["size"] = Array(3, res.size.data());
  if (!res.pose_covariance.empty() || !res.pose_covariance_se3.empty()) {
    const py::ssize_t D = res.pose_covariance.empty() ? 6 : 4;
    Array cov({T, D, D});
    auto ca = cov.mutable_unchecked<3>();
    for (py::ssize_t t = 0; t < T; ++t) {
      for (py::ssize_t r = 0; r < D; ++r) {
        for (py::ssize_t cc = 0; cc < D; ++cc) {
          ca(t, r, cc) = D == 4 ? res.pose_covariance[static_cast<std::size_t>(t)](r, cc)
                                : res.pose_covariance_se3[static_cast<std::size_t>(t)](r, cc);
        }
      }
    }
    out["pose_covariance"] = cov;
  } else {
    out["pose_covariance"] = py::none();
  }
  py::dict s;
  s["status"] = badet::solver::to_string(res.summary.status);
  s["message"] = res.summary.message;
  s["iterations"] = res.summary.iterations;
  s["initial_cost"] = res.summary.initial_cost;
  s["final_cost"] = res.summary.final_cost;
  s["total_time_s"] = res.summary.total_time_s;
  s["linear_iterations"] = res.summary.linear_iterations;
  s["preconditioner_fallbacks"] = res.preconditioner_fallbacks;
  s["elimination"] = res.elimination == badet::oba::Elimination::poses ? "poses" : "keypoints";
  out["summary"] = s;
  return out;
}

}  // namespace

namespace badet::python {

void bind_oba(py::module_& m) {
  auto s = m.def_submodule("oba", "Object-centric bundle adjustment of one tracklet (badet::oba).");
  s.def("solve_oba", &solve_oba, py::arg("detections"), py::arg("frame"), py::arg("keypoint"), py::arg("px"),
        py::arg("camera"), py::kw_only(), py::arg("sigma") = py::none(), py::arg("T_world_cam") = py::none(),
        py::arg("weight") = py::none(), py::arg("options") = py::none(),
        R"doc(Refines one tracklet by object-centric bundle adjustment (paper Eq. 7; docs/oba.md).

detections: (T, 7) first-stage boxes (x, y, z, l, w, h, yaw), camera frame, geometric centre.
frame, keypoint: (N,) integer arrays, the frame index and keypoint id of each observation.
px: (N, 2) observed pixels. camera: (fx, fy, cx, cy).
sigma: (T, 7) std dev of the detections, or None for the depth-dependent default.
T_world_cam: (T, 4, 4) ego poses (enables the constant-velocity prior and boxes_world).
weight: (N,) observation weights. options (dict) or keyword arguments: see ObaOptions.

Returns a dict: boxes (T, 7), boxes_world (T, 7) or None, refined, status, keypoints (K, 3),
size (3,), pose_covariance (T, 4, 4) / (T, 6, 6) or None, summary (dict).
Raises ValueError on bad shapes, values or options.)doc");
}

}  // namespace badet::python
