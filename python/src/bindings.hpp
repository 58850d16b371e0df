// Shared pieces of the badet._core bindings: float64 array conversion and shape checks that
// raise ValueError naming the argument, and the per-area bind functions module.cpp calls.
#pragma once

#include <initializer_list>
#include <string>

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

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
    if (!a.dtype().is(py::dtype::of<double>())) {
      value_error(std::string(name) + ": expected dtype float64, got " + std::string(py::str(a.dtype())));
    }
  }
  auto out = Array::ensure(obj);
  if (!out) value_error(std::string(name) + ": expected a float64 array");
  return out;
}

// Checks the trailing dimensions; `lead` = 0 means exactly `dims`, 1 means (N, *dims).
inline void check_shape(const Array& a, const char* name, std::initializer_list<py::ssize_t> dims, int lead,
                 const char* expected) {
  bool ok = a.ndim() == static_cast<py::ssize_t>(dims.size()) + lead;
  py::ssize_t k = lead;
  for (py::ssize_t d : dims) ok = ok && a.shape(k++) == d;
  if (!ok) value_error(std::string(name) + ": expected shape " + expected + ", got " + shape_of(a));
}

/// Each area of badet registers its bindings on the module (or a submodule of it).
void bind_geometry(py::module_& m);
void bind_ransac(py::module_& m);
void bind_tracking(py::module_& m);
void bind_solver(py::module_& m);

}  // namespace badet::python
