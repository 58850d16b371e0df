// Solver bindings of badet._core (submodule `solver`): a least-squares solve whose residuals are
// a Python function over numpy arrays, and BAL problems solved natively.
#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include "badet/solver/bal.hpp"
#include "badet/solver/levenberg_marquardt.hpp"
#include "bindings.hpp"

namespace py = pybind11;
namespace bs = badet::solver;

namespace {

using badet::python::Array;
using badet::python::as_float64;
using badet::python::check_shape;
using badet::python::value_error;

bs::Options make_options(const std::string& linear_solver, int max_iterations, double function_tolerance,
                         double gradient_tolerance, double parameter_tolerance) {
  const auto type = bs::parse_linear_solver(linear_solver);
  if (!type) {
    value_error("linear_solver: unknown name '" + linear_solver +
                "', expected one of 'dense_qr', 'dense_normal', 'schur_dense', 'schur_sparse', 'schur_pcg'");
  }
  bs::Options o;
  o.linear_solver = *type;
  o.max_iterations = max_iterations;
  o.function_tolerance = function_tolerance;
  o.gradient_tolerance = gradient_tolerance;
  o.parameter_tolerance = parameter_tolerance;
  std::string why;
  if (!o.is_valid(&why)) value_error("options: " + why);
  return o;
}

bs::Loss make_loss(const std::string& name, double scale) {
  if (!(scale > 0) || !std::isfinite(scale)) value_error("loss_scale: must be finite and positive");
  const auto loss = bs::parse_loss(name, scale);
  if (!loss) {
    value_error("loss: unknown name '" + name + "', expected one of 'trivial', 'huber', 'cauchy', 'tukey', "
                "'soft_l1', 'arctan'");
  }
  return *loss;
}

py::dict summary_dict(const bs::Summary& s) {
  py::dict d;
  d["status"] = bs::to_string(s.status);
  d["message"] = s.message;
  d["success"] = s.is_usable();
  d["converged"] = s.converged();
  d["initial_cost"] = s.initial_cost;
  d["cost"] = s.final_cost;
  d["iterations"] = s.iterations;
  d["successful_steps"] = s.successful_steps;
  d["time_s"] = s.total_time_s;
  d["linear_solver"] = bs::to_string(s.linear_solver);
  return d;
}

// Residuals (and Jacobians) of one parameter block from Python callables. Python exceptions
// propagate out of the solve; a non-finite value rejects the step like any functor's.
struct PythonResidual {
  py::object fun, jac;
  int m, n;
  bool operator()(const double* const* p, double* r, double** J) const {
    auto x = Array({static_cast<py::ssize_t>(n)});
    std::copy(p[0], p[0] + n, x.mutable_data());
    const Array out = as_float64(fun(x), "fun(x)");
    if (out.ndim() != 1 || out.shape(0) != m) {
      value_error("fun(x): must return shape (" + std::to_string(m) + ",) every time");
    }
    std::copy(out.data(), out.data() + m, r);
    if (J == nullptr || J[0] == nullptr) return true;
    if (!jac.is_none()) {
      const Array Jp = as_float64(jac(x), "jac(x)");
      check_shape(Jp, "jac(x)", {m, n}, 0, "(m, n)");
      std::copy(Jp.data(), Jp.data() + static_cast<std::ptrdiff_t>(m) * n, J[0]);
      return true;
    }
    // Central differences, step cbrt(eps) max(1, |x_i|).
    for (int i = 0; i < n; ++i) {
      const double h = 6.0554544523933395e-06 * std::max(1.0, std::abs(p[0][i]));
      auto xp = Array({static_cast<py::ssize_t>(n)});
      auto xm = Array({static_cast<py::ssize_t>(n)});
      std::copy(p[0], p[0] + n, xp.mutable_data());
      std::copy(p[0], p[0] + n, xm.mutable_data());
      xp.mutable_data()[i] += h;
      xm.mutable_data()[i] -= h;
      const Array fp = as_float64(fun(xp), "fun(x)");
      const Array fm = as_float64(fun(xm), "fun(x)");
      if (fp.size() != m || fm.size() != m) value_error("fun(x): must return shape (m,) every time");
      for (int k = 0; k < m; ++k) J[0][k * n + i] = (fp.data()[k] - fm.data()[k]) / (2.0 * h);
    }
    return true;
  }
};

py::dict least_squares(const py::object& fun, const py::handle& x0_obj, const py::object& jac,
                       const std::string& loss, double loss_scale, const std::string& linear_solver, int max_iterations,
                       double function_tolerance, double gradient_tolerance, double parameter_tolerance,
                       const py::object& bounds) {
  if (!PyCallable_Check(fun.ptr())) value_error("fun: must be callable");
  if (!jac.is_none() && !PyCallable_Check(jac.ptr())) value_error("jac: must be callable or None");
  const Array x0 = as_float64(x0_obj, "x0");
  if (x0.ndim() != 1) value_error("x0: expected shape (n,), got " + badet::python::shape_of(x0));
  const int n = static_cast<int>(x0.shape(0));
  if (n == 0) value_error("x0: must not be empty");
  std::vector<double> x(x0.data(), x0.data() + n);
  for (double v : x) {
    if (!std::isfinite(v)) value_error("x0: must be finite");
  }
  const Array r0 = as_float64(fun(Array(x0)), "fun(x0)");
  if (r0.ndim() != 1 || r0.shape(0) == 0) value_error("fun(x0): must return a non-empty 1-D array");
  const int m = static_cast<int>(r0.shape(0));
  const bs::Options options = make_options(linear_solver, max_iterations, function_tolerance, gradient_tolerance,
                                           parameter_tolerance);
  bs::Problem problem;
  problem.add_dynamic_residual(PythonResidual{fun, jac, m, n}, make_loss(loss, loss_scale), m, {x.data()}, {n}, true);
  if (!bounds.is_none()) {
    const auto pair = bounds.cast<py::sequence>();
    if (pair.size() != 2) value_error("bounds: expected (lower, upper)");
    const Array lo = as_float64(pair[0], "bounds[0]");
    const Array hi = as_float64(pair[1], "bounds[1]");
    check_shape(lo, "bounds[0]", {n}, 0, "(n,)");
    check_shape(hi, "bounds[1]", {n}, 0, "(n,)");
    for (int i = 0; i < n; ++i) {
      if (!(lo.data()[i] <= hi.data()[i])) value_error("bounds: need lower <= upper");
      problem.set_bounds(x.data(), i, lo.data()[i], hi.data()[i]);
    }
  }
  const bs::Summary s = bs::solve(options, problem);
  py::dict d = summary_dict(s);
  Array out({static_cast<py::ssize_t>(n)});
  std::copy(x.begin(), x.end(), out.mutable_data());
  d["x"] = out;
  return d;
}

py::dict solve_bal(const std::string& path, const std::string& linear_solver, const std::string& loss,
                   double loss_scale, int max_iterations) {
  const bs::Options options = make_options(linear_solver, max_iterations, 1e-6, 1e-10, 1e-8);
  const bs::Loss l = make_loss(loss, loss_scale);
  bs::BalProblem bal = bs::read_bal(path);
  bs::Summary s;
  {
    py::gil_scoped_release release;
    bs::Problem problem;
    bs::add_bal_residuals(bal, problem, l);
    s = bs::solve(options, problem);
  }
  py::dict d = summary_dict(s);
  Array cams({static_cast<py::ssize_t>(bal.num_cameras()), py::ssize_t{9}});
  Array pts({static_cast<py::ssize_t>(bal.num_points()), py::ssize_t{3}});
  std::copy(bal.cameras.begin(), bal.cameras.end(), cams.mutable_data());
  std::copy(bal.points.begin(), bal.points.end(), pts.mutable_data());
  d["cameras"] = cams;
  d["points"] = pts;
  d["observations"] = bal.observations.size();
  return d;
}

}  // namespace

namespace badet::python {

void bind_solver(py::module_& m) {
  auto s = m.def_submodule("solver", "Levenberg-Marquardt least squares (badet::solver).");
  s.def("least_squares", &least_squares, py::arg("fun"), py::arg("x0"), py::arg("jac") = py::none(), py::kw_only(),
        py::arg("loss") = "trivial", py::arg("loss_scale") = 1.0, py::arg("linear_solver") = "dense_qr",
        py::arg("max_iterations") = 200, py::arg("function_tolerance") = 1e-6, py::arg("gradient_tolerance") = 1e-10,
        py::arg("parameter_tolerance") = 1e-8, py::arg("bounds") = py::none(),
        "Minimise 1/2 sum_i rho(r_i(x)^2) for r = fun(x) (a (m,) float64 array) from x0 ((n,)); the loss acts on "
        "each residual, as in scipy.optimize.least_squares. jac(x), when given, "
        "returns the (m, n) Jacobian; otherwise central differences are used. Returns a dict with x, cost, "
        "initial_cost, status, message, success, converged, iterations.");
  s.def("solve_bal", &solve_bal, py::arg("path"), py::kw_only(), py::arg("linear_solver") = "schur_dense",
        py::arg("loss") = "trivial", py::arg("loss_scale") = 1.0, py::arg("max_iterations") = 200,
        "Solve a BAL bundle-adjustment file natively; returns the summary dict with the refined cameras (N, 9) "
        "and points (M, 3).");
}

}  // namespace badet::python
