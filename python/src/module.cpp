// badet._core: the compiled half of the Python package. Arrays cross as float64 numpy arrays;
// every argument's shape and dtype is checked, and a wrong one raises ValueError naming it.
// Each area binds itself in its own source file (see bindings.hpp).
#include "bindings.hpp"

PYBIND11_MODULE(_core, m) {
  m.doc() = "badet's compiled core (private; import badet instead).";
  badet::python::bind_geometry(m);
  badet::python::bind_ransac(m);
  badet::python::bind_tracking(m);
  badet::python::bind_solver(m);
  badet::python::bind_sim(m);
  badet::python::bind_eval(m);
  badet::python::bind_features(m);
  badet::python::bind_oba(m);
  badet::python::bind_pipeline(m);
  badet::python::bind_batch(m);
}
