// Shared pieces of the badet._core bindings: float64 array conversion and shape checks that
// raise ValueError naming the argument, vector and box conversions to numpy arrays, and the
// per-area bind functions module.cpp calls.
#pragma once

#include <algorithm>
#include <cmath>
#include <initializer_list>
#include <string>
#include <utility>
#include <vector>

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include "badet/common/image.hpp"
#include "badet/geometry/box3d.hpp"
#include "badet/geometry/se3.hpp"

namespace badet {
namespace tracking {
struct TrackerOptions;
}  // namespace tracking
struct PipelineOptions;
struct PipelineResult;
namespace eval {
struct ApResult;
}  // namespace eval
namespace sim {
struct SequenceOptions;
struct DetectorOptions;
}  // namespace sim
}  // namespace badet

namespace badet::python {

namespace py = pybind11;

using Array = py::array_t<double, py::array::c_style>;

[[noreturn]] inline void value_error(const std::string& msg) { throw py::value_error(msg); }

inline std::string shape_of(const py::array& a) {
  std::string s = "(";
  for (py::ssize_t i = 0; i < a.ndim(); ++i) s += (i ? ", " : "") + std::to_string(a.shape(i));
  return s + (a.ndim() == 1 ? ",)" : ")");
}

// Converts `obj` to a C-contiguous float64 array. Lists and tuples are converted; an existing
// numpy array must already be float64 (no silent precision change), but may have any layout.
inline Array as_float64(const py::handle& obj, const char* name) {
  if (py::isinstance<py::array>(obj)) {
    const auto a = py::reinterpret_borrow<py::array>(obj);
    // Equality, not identity: an unpickled array (multiprocessing, Dask) has its own dtype object.
    if (!a.dtype().equal(py::dtype::of<double>())) {
      value_error(std::string(name) + ": expected dtype float64, got " + std::string(py::str(a.dtype())));
    }
  }
  auto out = Array::ensure(obj);
  if (!out) value_error(std::string(name) + ": expected a float64 array");
  return out;
}

// Converts a grey image, an (H, W) float32 or float64 array of values in [0, 1] (or a nested
// list), to badet's float image. Other dtypes are refused: an 8-bit image passed as is would be
// 255 times too bright for the descriptor's floors, silently.
inline badet::ImageF image_from(const py::handle& obj, const char* name) {
  if (py::isinstance<py::array>(obj)) {
    const auto a = py::reinterpret_borrow<py::array>(obj);
    if (!a.dtype().equal(py::dtype::of<float>()) && !a.dtype().equal(py::dtype::of<double>())) {
      value_error(std::string(name) + ": expected dtype float32 or float64 (grey values in [0, 1]), got " +
                  std::string(py::str(a.dtype())));
    }
  }
  const auto a = py::array_t<float, py::array::c_style | py::array::forcecast>::ensure(obj);
  if (!a) value_error(std::string(name) + ": expected a float32 or float64 array");
  if (a.ndim() != 2 || a.shape(0) < 2 || a.shape(1) < 2) {
    value_error(std::string(name) + ": expected shape (H, W) with H, W >= 2, got " + shape_of(a));
  }
  badet::ImageF img(a.shape(0), a.shape(1));
  std::copy(a.data(), a.data() + a.size(), img.data());
  if (!img.allFinite()) value_error(std::string(name) + ": must be finite");
  return img;
}

// Checks the trailing dimensions; `lead` = 0 means exactly `dims`, 1 means (N, *dims).
inline void check_shape(const Array& a, const char* name, std::initializer_list<py::ssize_t> dims, int lead,
                 const char* expected) {
  bool ok = a.ndim() == static_cast<py::ssize_t>(dims.size()) + lead;
  py::ssize_t k = lead;
  for (py::ssize_t d : dims) ok = ok && a.shape(k++) == d;
  if (!ok) value_error(std::string(name) + ": expected shape " + expected + ", got " + shape_of(a));
}

/// "'a', 'b', 'c'": the known names in an error message.
inline std::string joined(const std::vector<std::string>& names) {
  std::string s;
  for (const auto& n : names) s += (s.empty() ? "'" : ", '") + n + "'";
  return s;
}

/// Merges a dict (or None) and keyword arguments into one dict; a name given twice is an error.
inline py::dict merged(const py::object& options, const py::kwargs& kwargs) {
  py::dict out;
  if (!options.is_none()) {
    if (!py::isinstance<py::dict>(options)) value_error("options: expected a dict or None");
    for (auto item : py::reinterpret_borrow<py::dict>(options)) out[item.first] = item.second;
  }
  for (auto item : kwargs) {
    if (out.contains(item.first)) value_error("options: '" + py::str(item.first).cast<std::string>() + "' given twice");
    out[item.first] = item.second;
  }
  return out;
}

/// Casts an option value, raising ValueError("options['name']: wrong type ...") on mismatch.
template <class T>
T get_as(const py::handle& v, const std::string& name) {
  try {
    return v.cast<T>();
  } catch (const py::cast_error&) {
    value_error("options['" + name + "']: wrong type " + std::string(py::str(py::type::handle_of(v))));
  }
}

/// The value of the choice named by option `name` (a string), raising
/// ValueError("options['name']: expected 'a', 'b' or 'c'") for any other string.
template <class E>
E get_choice(const py::handle& v, const std::string& name, std::initializer_list<std::pair<const char*, E>> choices) {
  const auto s = get_as<std::string>(v, name);
  std::string expected;
  std::size_t k = 0;
  for (const auto& [text, value] : choices) {
    if (s == text) return value;
    expected.append(k == 0 ? "'" : k + 1 == choices.size() ? " or '" : ", '").append(text).append("'");
    ++k;
  }
  value_error("options['" + name + "']: expected " + expected);
}

/// An (N, 7) array of finite boxes (x, y, z, l, w, h, yaw), checked and converted.
inline std::vector<Box3D<double>> boxes_from(const py::handle& obj, const char* name) {
  const Array a = as_float64(obj, name);
  check_shape(a, name, {7}, 1, "(N, 7)");
  std::vector<Box3D<double>> out;
  out.reserve(static_cast<std::size_t>(a.shape(0)));
  for (py::ssize_t i = 0; i < a.shape(0); ++i) {
    const double* r = a.data() + 7 * i;
    for (int k = 0; k < 7; ++k) {
      if (!std::isfinite(r[k])) value_error(std::string(name) + ": must be finite, row " + std::to_string(i) + " is not");
    }
    out.push_back(Box3D<double>{Eigen::Vector3d(r[0], r[1], r[2]), r[3], r[4], r[5], r[6]});
  }
  return out;
}

/// The track id reported for each of a frame's `n` detections, -1 where none is: what
/// Tracker.update returns. Reports without a match this frame (detection -1) have no entry.
template <class Reports>
std::vector<long long> ids_per_detection(const Reports& reports, std::size_t n) {
  std::vector<long long> ids(n, -1);
  for (const auto& o : reports) {
    if (o.detection >= 0) ids[static_cast<std::size_t>(o.detection)] = o.id;
  }
  return ids;
}

/// A vector as a new one-dimensional numpy array of the same element type.
template <class T>
py::array_t<T> vec_to_array(const std::vector<T>& v) {
  py::array_t<T> out(static_cast<py::ssize_t>(v.size()));
  std::copy(v.begin(), v.end(), out.mutable_data());
  return out;
}

/// Boxes as an (N, 7) array (x, y, z, l, w, h, yaw).
inline Array boxes_to_array(const std::vector<Box3D<double>>& boxes) {
  Array out({static_cast<py::ssize_t>(boxes.size()), py::ssize_t{7}});
  double* o = out.mutable_data();
  for (std::size_t i = 0; i < boxes.size(); ++i) {
    const auto v = boxes[i].to_vector();
    for (int k = 0; k < 7; ++k) o[7 * i + static_cast<std::size_t>(k)] = v[k];
  }
  return out;
}

/// Image boxes as an (N, 4) array (x1, y1, x2, y2).
inline Array box2d_to_array(const std::vector<Box2D<double>>& boxes) {
  Array out({static_cast<py::ssize_t>(boxes.size()), py::ssize_t{4}});
  double* o = out.mutable_data();
  for (std::size_t i = 0; i < boxes.size(); ++i) {
    o[4 * i] = boxes[i].x1;
    o[4 * i + 1] = boxes[i].y1;
    o[4 * i + 2] = boxes[i].x2;
    o[4 * i + 3] = boxes[i].y2;
  }
  return out;
}

/// A rigid (4, 4) pose T_world_cam: finite, last row (0, 0, 0, 1), orthonormal rotation with
/// determinant +1 (tolerance 1e-6); ValueError naming `name` otherwise.
inline SE3<double> pose_from(const py::handle& obj, const char* name) {
  const Array T = as_float64(obj, name);
  check_shape(T, name, {4, 4}, 0, "(4, 4)");
  Eigen::Map<const Eigen::Matrix<double, 4, 4, Eigen::RowMajor>> M(T.data());
  if (!M.allFinite()) value_error(std::string(name) + ": must be finite");
  if ((M.row(3) - Eigen::RowVector4d(0, 0, 0, 1)).norm() > 1e-9) {
    value_error(std::string(name) + ": last row must be (0, 0, 0, 1)");
  }
  const Eigen::Matrix3d R = M.topLeftCorner<3, 3>();
  if ((R.transpose() * R - Eigen::Matrix3d::Identity()).norm() > 1e-6 || R.determinant() < 0) {
    value_error(std::string(name) + ": rotation block must be orthonormal with determinant +1 (tolerance 1e-6)");
  }
  return SE3<double>::from_matrix(M);
}

/// Tracker options from a dict (tracking.cpp); unknown names raise ValueError listing the known ones.
tracking::TrackerOptions tracker_options_from(const py::dict& d);
/// Pipeline options from a dict (pipeline.cpp), the names badet.Pipeline takes.
PipelineOptions pipeline_options_from(const py::dict& d);
/// The dict badet.Pipeline.finish() returns (pipeline.cpp).
py::dict pipeline_result_dict(const PipelineResult& r);
/// The dict badet.evaluation.ApEvaluator.result() returns (eval.cpp).
py::dict ap_result_dict(const eval::ApResult& r);
/// Simulator sequence options from a dict and keywords, and detector options from a dict (sim.cpp).
sim::SequenceOptions sequence_options_from(const py::object& options, const py::kwargs& kwargs);
sim::DetectorOptions detector_options_from(const py::object& options);

/// Each area of badet registers its bindings on the module (or a submodule of it).
void bind_geometry(py::module_& m);
void bind_ransac(py::module_& m);
void bind_tracking(py::module_& m);
void bind_solver(py::module_& m);
void bind_sim(py::module_& m);
void bind_eval(py::module_& m);
void bind_features(py::module_& m);
void bind_oba(py::module_& m);
void bind_pipeline(py::module_& m);
void bind_batch(py::module_& m);

}  // namespace badet::python
