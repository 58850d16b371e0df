// RANSAC bindings of badet._core (submodule `ransac`): homography, fundamental and essential
// matrix estimation from (N, 2) float64 point arrays.
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include "badet/ransac/essential.hpp"
#include "badet/ransac/fundamental.hpp"
#include "badet/ransac/homography.hpp"
#include "badet/ransac/upright_essential.hpp"
#include "bindings.hpp"

namespace py = pybind11;

namespace {

using badet::python::Array;
using badet::python::as_float64;
using badet::python::check_shape;
using badet::python::value_error;
namespace rs = badet::ransac;

std::vector<Eigen::Vector2d> points_from(const py::handle& obj, const char* name) {
  const Array a = as_float64(obj, name);
  check_shape(a, name, {2}, 1, "(N, 2)");
  std::vector<Eigen::Vector2d> out(static_cast<std::size_t>(a.shape(0)));
  const double* p = a.data();
  for (std::size_t i = 0; i < out.size(); ++i) out[i] = Eigen::Vector2d(p[2 * i], p[2 * i + 1]);
  return out;
}

std::vector<double> quality_from(const py::handle& obj, std::size_t n) {
  if (obj.is_none()) return {};
  const Array a = as_float64(obj, "quality");
  if (a.ndim() != 1 || static_cast<std::size_t>(a.shape(0)) != n) {
    value_error("quality: expected shape (" + std::to_string(n) + ",), got " + badet::python::shape_of(a));
  }
  std::vector<double> q(a.data(), a.data() + n);
  for (std::size_t i = 0; i < n; ++i) {
    if (!std::isfinite(q[i])) value_error("quality[" + std::to_string(i) + "]: must be finite");
  }
  return q;
}

badet::PinholeCamera<double> camera_from(const py::handle& obj, const char* name) {
  const Array a = as_float64(obj, name);
  check_shape(a, name, {3, 3}, 0, "(3, 3)");
  const double* k = a.data();
  if (k[1] != 0 || k[3] != 0 || k[6] != 0 || k[7] != 0 || k[8] != 1) {
    value_error(std::string(name) + ": expected [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]");
  }
  try {
    return badet::PinholeCamera<double>(k[0], k[4], k[2], k[5]);
  } catch (const std::invalid_argument& e) {
    value_error(std::string(name) + ": " + e.what());
  }
}

rs::RansacOptions options_from(double threshold, double confidence, int min_iterations, int max_iterations,
                               const std::string& scoring, bool local_optimization, std::uint64_t seed) {
  rs::RansacOptions o;
  o.threshold = threshold;
  o.confidence = confidence;
  o.min_iterations = min_iterations;
  o.max_iterations = max_iterations;
  if (scoring == "auto") o.scoring = rs::Scoring::automatic;
  else if (scoring == "msac") o.scoring = rs::Scoring::msac;
  else if (scoring == "magsac") o.scoring = rs::Scoring::magsac;
  else value_error("scoring: unknown name '" + scoring + "', expected 'auto', 'msac' or 'magsac'");
  o.local_optimization = local_optimization;
  o.seed = seed;
  std::string why;
  if (!o.is_valid(&why)) value_error(why);
  return o;
}

py::dict stats_dict(const rs::RansacStats& s) {
  py::dict d;
  d["status"] = rs::to_string(s.status);
  d["scoring"] = s.scoring == rs::Scoring::magsac ? "magsac" : "msac";
  d["iterations"] = s.iterations;
  d["models"] = s.models;
  d["degenerate_samples"] = s.degenerate_samples;
  d["refinements"] = s.refinements;
  d["exhaustive"] = s.exhaustive;
  d["num_inliers"] = s.num_inliers;
  d["inlier_ratio"] = s.inlier_ratio;
  d["cost"] = s.cost;
  d["seconds"] = s.seconds;
  return d;
}

py::array_t<bool> mask_array(const std::vector<std::uint8_t>& m) {
  py::array_t<bool> out(static_cast<py::ssize_t>(m.size()));
  bool* o = out.mutable_data();
  for (std::size_t i = 0; i < m.size(); ++i) o[i] = m[i] != 0;
  return out;
}

py::object matrix_or_none(bool ok, const Eigen::Matrix3d& M) {
  return ok ? py::cast(M) : py::none();
}

// Runs `fit` (a two-view find_* call) without the GIL and packs (model, mask[, stats]).
template <class Fit>
py::tuple two_view(const py::handle& x1, const py::handle& x2, const py::handle& quality, bool return_stats,
                   const rs::RansacOptions& o, Fit fit) {
  const auto a = points_from(x1, "x1");
  const auto b = points_from(x2, "x2");
  if (a.size() != b.size()) {
    value_error("x1 and x2: must have the same number of rows, got " + std::to_string(a.size()) + " and " +
                std::to_string(b.size()));
  }
  const auto q = quality_from(quality, a.size());
  rs::TwoViewResult<Eigen::Matrix3d> r;
  {
    py::gil_scoped_release release;
    r = fit(a, b, o, q);
  }
  if (return_stats) return py::make_tuple(matrix_or_none(r.ok(), r.model), mask_array(r.inlier_mask), stats_dict(r.stats));
  return py::make_tuple(matrix_or_none(r.ok(), r.model), mask_array(r.inlier_mask));
}

constexpr const char* options_doc =
    "threshold: inlier threshold in pixels; confidence, min_iterations, max_iterations: adaptive termination "
    "bounds; scoring: 'auto' (the estimator's default: 'magsac' for the fundamental matrix, 'msac' for the others), "
    "'msac' or 'magsac' (MAGSAC++-style); local_optimization: LO-RANSAC on; seed: sampler seed; "
    "quality: optional (N,) match scores, higher is better (PROSAC); return_stats: also return a dict of run "
    "statistics. Returns (model or None, inlier mask (N,) bool[, stats]).";

}  // namespace

namespace badet::python {

void bind_ransac(py::module_& m) {
  py::module_ sub = m.def_submodule("ransac", "Robust two-view estimation (RANSAC with MSAC / MAGSAC++, LO, PROSAC).");
  sub.def(
      "find_homography",
      [](const py::handle& x1, const py::handle& x2, double threshold, double confidence, int min_iterations,
         int max_iterations, const std::string& scoring, bool local_optimization, std::uint64_t seed,
         const py::handle& quality, bool return_stats) {
        const auto o = options_from(threshold, confidence, min_iterations, max_iterations, scoring, local_optimization, seed);
        return two_view(x1, x2, quality, return_stats, o, [](const auto& a, const auto& b, const auto& opt, const auto& q) {
          return rs::find_homography(a, b, opt, q);
        });
      },
      py::arg("x1"), py::arg("x2"), py::kw_only(), py::arg("threshold") = 3.0, py::arg("confidence") = 0.999,
      py::arg("min_iterations") = 0, py::arg("max_iterations") = 10000, py::arg("scoring") = "auto",
      py::arg("local_optimization") = true, py::arg("seed") = 0, py::arg("quality") = py::none(),
      py::arg("return_stats") = false,
      (std::string("Homography H (3, 3) with x2 ~ H x1 from (N, 2) arrays; the threshold is on the forward transfer "
                   "error |x2 - H(x1)|. ") + options_doc).c_str());
  sub.def(
      "find_fundamental",
      [](const py::handle& x1, const py::handle& x2, double threshold, double confidence, int min_iterations,
         int max_iterations, const std::string& scoring, bool local_optimization, std::uint64_t seed,
         const py::handle& quality, bool return_stats) {
        const auto o = options_from(threshold, confidence, min_iterations, max_iterations, scoring, local_optimization, seed);
        return two_view(x1, x2, quality, return_stats, o, [](const auto& a, const auto& b, const auto& opt, const auto& q) {
          return rs::find_fundamental(a, b, opt, q);
        });
      },
      py::arg("x1"), py::arg("x2"), py::kw_only(), py::arg("threshold") = 3.0, py::arg("confidence") = 0.999,
      py::arg("min_iterations") = 0, py::arg("max_iterations") = 10000, py::arg("scoring") = "auto",
      py::arg("local_optimization") = true, py::arg("seed") = 0, py::arg("quality") = py::none(),
      py::arg("return_stats") = false,
      (std::string("Fundamental matrix F (3, 3, rank 2) with x2^T F x1 = 0 from (N, 2) arrays; the threshold is on "
                   "the Sampson distance. ") + options_doc).c_str());
  sub.def(
      "find_essential",
      [](const py::handle& x1, const py::handle& x2, const py::handle& K1, const py::handle& K2, double threshold,
         double confidence, int min_iterations, int max_iterations, const std::string& scoring,
         bool local_optimization, std::uint64_t seed, const py::handle& quality, bool return_stats,
         bool upright) -> py::tuple {
        const auto o = options_from(threshold, confidence, min_iterations, max_iterations, scoring, local_optimization, seed);
        const auto cam1 = camera_from(K1, "K1");
        const auto cam2 = K2.is_none() ? cam1 : camera_from(K2, "K2");
        const auto a = points_from(x1, "x1");
        const auto b = points_from(x2, "x2");
        if (a.size() != b.size()) {
          value_error("x1 and x2: must have the same number of rows, got " + std::to_string(a.size()) + " and " +
                      std::to_string(b.size()));
        }
        const auto q = quality_from(quality, a.size());
        rs::TwoViewResult<rs::RelativePose> r;
        {
          py::gil_scoped_release release;
          r = upright ? rs::find_upright_essential(a, b, cam1, cam2, o, q) : rs::find_essential(a, b, cam1, cam2, o, q);
        }
        const py::object E = matrix_or_none(r.ok(), r.model.E);
        const py::object R = matrix_or_none(r.ok(), r.model.R);
        const py::object t = r.ok() ? py::cast(Eigen::Vector3d(r.model.t)) : py::none();
        if (return_stats) return py::make_tuple(E, R, t, mask_array(r.inlier_mask), stats_dict(r.stats));
        return py::make_tuple(E, R, t, mask_array(r.inlier_mask));
      },
      py::arg("x1"), py::arg("x2"), py::arg("K1"), py::arg("K2") = py::none(), py::kw_only(),
      py::arg("threshold") = 1.0, py::arg("confidence") = 0.999, py::arg("min_iterations") = 0,
      py::arg("max_iterations") = 10000, py::arg("scoring") = "auto", py::arg("local_optimization") = true,
      py::arg("seed") = 0, py::arg("quality") = py::none(), py::arg("return_stats") = false, py::arg("upright") = false,
      "Relative pose of two calibrated views from (N, 2) pixel arrays and intrinsics K1 (and K2, default K1): "
      "returns (E, R, t, mask[, stats]) with p2 = R p1 + t, |t| = 1, E = [t]x R on normalised coordinates, or "
      "None for E, R, t when no model was found. The threshold (pixels) is divided by the mean focal length and "
      "applied to the Sampson distance in normalised coordinates. upright: the rotation is about the camera y axis "
      "(3-point solver; R = R_y(theta)). Other options as for find_homography.");
}

}  // namespace badet::python
