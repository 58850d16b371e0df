// Geometry bindings of badet._core: boxes, IoU, SE3 exp/log.
#include <cmath>
#include <span>
#include <string>
#include <vector>

#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include "badet/geometry/box3d.hpp"
#include "badet/geometry/iou.hpp"
#include "badet/geometry/se3.hpp"
#include "bindings.hpp"

namespace py = pybind11;

namespace {

using Box = badet::Box3D<double>;
using badet::python::Array;
using badet::python::as_float64;
using badet::python::check_shape;
using badet::python::value_error;

Box box_from_row(const double* r) {
  Box b;
  b.center = Eigen::Vector3d(r[0], r[1], r[2]);
  b.l = r[3];
  b.w = r[4];
  b.h = r[5];
  b.yaw = r[6];
  return b;
}

// An (N, 7) array of boxes (x, y, z, l, w, h, yaw); a single (7,) row is accepted as N = 1.
std::vector<Box> boxes_or_box_from(const py::handle& obj, const char* name) {
  const Array a = as_float64(obj, name);
  if (a.ndim() == 1) check_shape(a, name, {7}, 0, "(N, 7) or (7,)");
  else check_shape(a, name, {7}, 1, "(N, 7) or (7,)");
  const py::ssize_t n = a.ndim() == 1 ? 1 : a.shape(0);
  std::vector<Box> boxes;
  boxes.reserve(static_cast<std::size_t>(n));
  for (py::ssize_t i = 0; i < n; ++i) boxes.push_back(box_from_row(a.data() + 7 * i));
  return boxes;
}

Box one_box(const py::handle& obj, const char* name) {
  if (py::isinstance<Box>(obj)) return obj.cast<Box>();
  const Array a = as_float64(obj, name);
  check_shape(a, name, {7}, 0, "(7,)");
  return box_from_row(a.data());
}

badet::IouMetric metric_from(const std::string& name) {
  const auto m = badet::parse_iou_metric(name);
  if (!m) value_error("metric: unknown name '" + name + "', expected one of 'iou_bev', 'iou_3d', 'giou_3d'");
  return *m;
}

template <class F>
double pair_metric(const py::handle& a, const py::handle& b, F f) {
  const Box ba = one_box(a, "a");
  const Box bb = one_box(b, "b");
  return f(ba, bb);
}

// Checks a 4x4 rigid transform: finite, last row (0, 0, 0, 1), rotation block orthonormal.
badet::SE3<double> se3_from(const double* p, const char* name, py::ssize_t index) {
  Eigen::Map<const Eigen::Matrix<double, 4, 4, Eigen::RowMajor>> T(p);
  const std::string where = index < 0 ? std::string(name) : std::string(name) + "[" + std::to_string(index) + "]";
  if (!T.allFinite()) value_error(where + ": must be finite");
  if ((T.row(3) - Eigen::RowVector4d(0, 0, 0, 1)).norm() > 1e-9) value_error(where + ": last row must be (0, 0, 0, 1)");
  const Eigen::Matrix3d R = T.topLeftCorner<3, 3>();
  if ((R.transpose() * R - Eigen::Matrix3d::Identity()).norm() > 1e-6 || R.determinant() < 0) {
    value_error(where + ": rotation block must be orthonormal with determinant +1 (tolerance 1e-6)");
  }
  return badet::SE3<double>::from_matrix(T);
}

py::array se3_exp(const py::handle& obj) {
  const Array xi = as_float64(obj, "xi");
  const bool single = xi.ndim() == 1;
  if (single) check_shape(xi, "xi", {6}, 0, "(6,) or (N, 6)");
  else check_shape(xi, "xi", {6}, 1, "(6,) or (N, 6)");
  const py::ssize_t n = single ? 1 : xi.shape(0);
  std::vector<py::ssize_t> shape{n, 4, 4};
  if (single) shape = {4, 4};
  Array out(shape);
  const double* in = xi.data();
  double* o = out.mutable_data();
  for (py::ssize_t i = 0; i < n; ++i) {
    Eigen::Map<const Eigen::Matrix<double, 6, 1>> v(in + 6 * i);
    if (!v.allFinite()) value_error(single ? "xi: must be finite" : "xi[" + std::to_string(i) + "]: must be finite");
  }
  {
    py::gil_scoped_release release;
    for (py::ssize_t i = 0; i < n; ++i) {
      Eigen::Map<const Eigen::Matrix<double, 6, 1>> v(in + 6 * i);
      Eigen::Map<Eigen::Matrix<double, 4, 4, Eigen::RowMajor>>(o + 16 * i) = badet::SE3<double>::exp(v).matrix();
    }
  }
  return out;
}

py::array se3_log(const py::handle& obj) {
  const Array T = as_float64(obj, "T");
  const bool single = T.ndim() == 2;
  if (single) check_shape(T, "T", {4, 4}, 0, "(4, 4) or (N, 4, 4)");
  else check_shape(T, "T", {4, 4}, 1, "(4, 4) or (N, 4, 4)");
  const py::ssize_t n = single ? 1 : T.shape(0);
  std::vector<py::ssize_t> shape{n, 6};
  if (single) shape = {6};
  Array out(shape);
  double* o = out.mutable_data();
  for (py::ssize_t i = 0; i < n; ++i) {
    const auto X = se3_from(T.data() + 16 * i, "T", single ? -1 : i);
    Eigen::Map<Eigen::Matrix<double, 6, 1>>(o + 6 * i) = X.log();
  }
  return out;
}

}  // namespace

namespace badet::python {

void bind_geometry(py::module_& m) {
  py::class_<Box>(m, "Box3D", "3D box in the camera frame: geometric centre, size (l, w, h), yaw about the y axis.")
      .def(py::init([](double x, double y, double z, double l, double w, double h, double yaw) {
             Box b;
             b.center = Eigen::Vector3d(x, y, z);
             b.l = l;
             b.w = w;
             b.h = h;
             b.yaw = yaw;
             b.validate("Box3D");
             return b;
           }),
           py::arg("x"), py::arg("y"), py::arg("z"), py::arg("l"), py::arg("w"), py::arg("h"), py::arg("yaw"),
           "Box from its centre (x, y, z), size (l, w, h) and yaw; raises ValueError on bad values.")
      .def_static(
          "from_kitti",
          [](double h, double w, double l, double x, double y, double z, double ry) {
            Box b = Box::from_kitti(h, w, l, x, y, z, ry);
            b.validate("Box3D.from_kitti");
            return b;
          },
          py::arg("h"), py::arg("w"), py::arg("l"), py::arg("x"), py::arg("y"), py::arg("z"), py::arg("ry"),
          "Box from a KITTI label (h, w, l, bottom-centre x, y, z, rotation_y).")
      .def_static(
          "from_array", [](const py::handle& a) { return one_box(a, "array"); }, py::arg("array"),
          "Box from a (7,) array (x, y, z, l, w, h, yaw).")
      .def_property_readonly("center", [](const Box& b) { return Eigen::Vector3d(b.center); }, "Centre (3,).")
      .def_property_readonly("l", [](const Box& b) { return b.l; }, "Length, along the heading.")
      .def_property_readonly("w", [](const Box& b) { return b.w; }, "Width.")
      .def_property_readonly("h", [](const Box& b) { return b.h; }, "Height, along the camera y axis.")
      .def_property_readonly("yaw", [](const Box& b) { return b.yaw; }, "Yaw about the camera y axis.")
      .def("corners", [](const Box& b) { return Eigen::Matrix<double, 3, 8>(b.corners()); },
           "The 8 corners as a (3, 8) array, KITTI devkit order.")
      .def("to_array", [](const Box& b) { return Eigen::Matrix<double, 7, 1>(b.to_vector()); },
           "(x, y, z, l, w, h, yaw) as a (7,) array.")
      .def("volume", &Box::volume, "l * w * h.")
      .def("__repr__", [](const Box& b) {
        return "Box3D(x=" + std::to_string(b.center.x()) + ", y=" + std::to_string(b.center.y()) +
               ", z=" + std::to_string(b.center.z()) + ", l=" + std::to_string(b.l) + ", w=" + std::to_string(b.w) +
               ", h=" + std::to_string(b.h) + ", yaw=" + std::to_string(b.yaw) + ")";
      });

  m.def("iou_3d", [](const py::handle& a, const py::handle& b) { return pair_metric(a, b, badet::iou_3d<double>); },
        py::arg("a"), py::arg("b"), "3D IoU of two boxes (Box3D or (7,) arrays).");
  m.def("giou_3d", [](const py::handle& a, const py::handle& b) { return pair_metric(a, b, badet::giou_3d<double>); },
        py::arg("a"), py::arg("b"), "3D generalised IoU of two boxes (Box3D or (7,) arrays).");
  m.def("iou_bev", [](const py::handle& a, const py::handle& b) { return pair_metric(a, b, badet::iou_bev<double>); },
        py::arg("a"), py::arg("b"), "Bird's-eye-view (x-z plane) IoU of two boxes.");
  m.def(
      "pairwise_iou",
      [](const py::handle& a, const py::handle& b, const std::string& metric) {
        const auto m_kind = metric_from(metric);
        const auto ba = boxes_or_box_from(a, "a");
        const auto bb = boxes_or_box_from(b, "b");
        Eigen::MatrixXd out(static_cast<Eigen::Index>(ba.size()), static_cast<Eigen::Index>(bb.size()));
        {
          py::gil_scoped_release release;
          badet::pairwise_iou<double>(ba, bb, m_kind, out);
        }
        return out;
      },
      py::arg("a"), py::arg("b"), py::arg("metric") = "iou_3d",
      "The (N, M) matrix of a metric ('iou_bev', 'iou_3d' or 'giou_3d') between (N, 7) and (M, 7) boxes.");
  m.def("se3_exp", &se3_exp, py::arg("xi"),
        "SE3 exponential of xi = [rho, theta] ((6,) or (N, 6)) as (4, 4) or (N, 4, 4) matrices.");
  m.def("se3_log", &se3_log, py::arg("T"),
        "SE3 logarithm of (4, 4) or (N, 4, 4) rigid transforms as xi = [rho, theta], (6,) or (N, 6).");
}

}  // namespace badet::python
