// Features bindings of badet._core (submodule `features`): the dense descriptor on a RoI grid,
// dense matching (paper Eq. 5-6), the feature-track graph, the ground-truth correspondences and
// the featuremetric OBA loss (paper Eq. 12) with its gradient, over numpy arrays.
#include <cmath>
#include <span>
#include <string>
#include <vector>

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include "badet/features/descriptor.hpp"
#include "badet/features/featuremetric_loss.hpp"
#include "badet/features/matching.hpp"
#include "badet/features/tracks.hpp"
#include "badet/pipeline/reference_detector.hpp"
#include "bindings.hpp"

namespace py = pybind11;

namespace {

namespace bf = badet::features;
using badet::python::Array;
using badet::python::as_float64;
using badet::python::check_shape;
using badet::python::image_from;
using badet::python::value_error;
using IntArray = py::array_t<long long, py::array::c_style>;

// Reraises std::invalid_argument from the library as ValueError with the argument's name.
template <class F>
auto checked(const char* name, F&& f) {
  try {
    return f();
  } catch (const std::invalid_argument& e) {
    value_error(std::string(name) + ": " + e.what());
  }
}

bf::FeatureMatrix features_from(const py::handle& obj, const char* name) {
  const Array a = as_float64(obj, name);
  if (a.ndim() != 2 || a.shape(0) < 1 || a.shape(1) < 1) {
    value_error(std::string(name) + ": expected shape (N, C) with N, C >= 1, got " + badet::python::shape_of(a));
  }
  Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>> m(a.data(), a.shape(0),
                                                                                            a.shape(1));
  if (!m.allFinite()) value_error(std::string(name) + ": must be finite");
  return m.cast<float>();
}

bf::RoiGrid grid_from(const py::handle& box, int rows, int cols, const char* name) {
  const Array b = as_float64(box, name);
  check_shape(b, name, {4}, 0, "(4,) = (x1, y1, x2, y2)");
  return checked(name, [&] { return bf::RoiGrid(badet::Box2D<double>{b.at(0), b.at(1), b.at(2), b.at(3)}, rows, cols); });
}

bf::DenseDescriptorOptions descriptor_options(double radius_cells, double radius_px, const std::string& normalization) {
  bf::DenseDescriptorOptions o;
  o.radius_cells = radius_cells;
  o.radius_px = radius_px;
  if (normalization == "global") o.normalization = bf::DescriptorNormalization::global;
  else if (normalization != "per_point") value_error("normalization: expected 'per_point' or 'global'");
  std::string why;
  if (!o.is_valid(&why)) value_error("options: " + why);
  return o;
}

badet::PinholeCamera<double> camera_from(const py::handle& obj, const char* name) {
  const Array a = as_float64(obj, name);
  check_shape(a, name, {3, 3}, 0, "(3, 3)");
  const double* k = a.data();
  if (k[1] != 0 || k[3] != 0 || k[6] != 0 || k[7] != 0 || k[8] != 1) {
    value_error(std::string(name) + ": expected [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]");
  }
  return checked(name, [&] { return badet::PinholeCamera<double>(k[0], k[4], k[2], k[5]); });
}

badet::SE3<double> se3_from(const py::handle& obj, const char* name) {
  const Array a = as_float64(obj, name);
  check_shape(a, name, {4, 4}, 0, "(4, 4)");
  Eigen::Map<const Eigen::Matrix<double, 4, 4, Eigen::RowMajor>> T(a.data());
  if (!T.allFinite()) value_error(std::string(name) + ": must be finite");
  if ((T.row(3) - Eigen::RowVector4d(0, 0, 0, 1)).norm() > 1e-9) value_error(std::string(name) + ": last row must be (0, 0, 0, 1)");
  const Eigen::Matrix3d R = T.topLeftCorner<3, 3>();
  if ((R.transpose() * R - Eigen::Matrix3d::Identity()).norm() > 1e-6 || R.determinant() < 0) {
    value_error(std::string(name) + ": rotation block must be orthonormal with determinant +1");
  }
  return badet::SE3<double>::from_matrix(T);
}

py::array_t<double> to_numpy(const Eigen::Ref<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>& m) {
  py::array_t<double> out({m.rows(), m.cols()});
  std::copy(m.data(), m.data() + m.size(), out.mutable_data());
  return out;
}

py::dict match(const py::handle& a, const py::handle& b, int k, bool mutual, float min_similarity, float max_ratio,
               float temperature) {
  const auto fa = features_from(a, "a"), fb = features_from(b, "b");
  if (fa.cols() != fb.cols()) value_error("b: expected as many columns as a");
  bf::MatchOptions o;
  o.k = k;
  o.mutual = mutual;
  o.min_similarity = min_similarity;
  o.max_ratio = max_ratio;
  o.temperature = temperature;
  std::string why;
  if (!o.is_valid(&why)) value_error("options: " + why);
  std::vector<bf::FeatureMatch> m;
  {
    py::gil_scoped_release release;
    bf::Matcher matcher(o);
    matcher.match(fa, fb, m);
  }
  const auto n = static_cast<py::ssize_t>(m.size());
  IntArray ca(n), cb(n);
  py::array_t<double> sim(n), prob(n);
  for (py::ssize_t i = 0; i < n; ++i) {
    const auto& x = m[static_cast<std::size_t>(i)];
    ca.mutable_at(i) = x.cell_a;
    cb.mutable_at(i) = x.cell_b;
    sim.mutable_at(i) = x.similarity;
    prob.mutable_at(i) = x.probability;
  }
  py::dict d;
  d["cell_a"] = ca;
  d["cell_b"] = cb;
  d["similarity"] = sim;
  d["probability"] = prob;
  return d;
}

py::dict build_tracks(const std::vector<int>& num_cells, const py::handle& edges, const py::handle& weights, int min_length) {
  const auto e = IntArray::ensure(edges);
  if (!e || e.ndim() != 2 || e.shape(1) != 4) value_error("edges: expected an integer array of shape (E, 4) = (frame_a, cell_a, frame_b, cell_b)");
  const Array w = as_float64(weights, "weights");
  if (w.ndim() != 1 || w.shape(0) != e.shape(0)) value_error("weights: expected shape (E,) with E = len(edges)");
  if (min_length < 1) value_error("min_length: must be >= 1");
  bf::FeatureTrackBuilder b;
  for (std::size_t f = 0; f < num_cells.size(); ++f) {
    checked("num_cells", [&] { return b.add_frame(num_cells[f]); });
  }
  for (py::ssize_t i = 0; i < e.shape(0); ++i) {
    checked("edges", [&] {
      b.add_edge(static_cast<int>(e.at(i, 0)), static_cast<int>(e.at(i, 1)), static_cast<int>(e.at(i, 2)),
                 static_cast<int>(e.at(i, 3)), w.at(i));
      return 0;
    });
  }
  bf::FeatureTracks t;
  {
    py::gil_scoped_release release;
    t = b.build(min_length);
  }
  py::list tracks;
  for (const auto& tr : t.tracks) {
    IntArray a({static_cast<py::ssize_t>(tr.size()), py::ssize_t{2}});
    for (std::size_t i = 0; i < tr.size(); ++i) {
      a.mutable_at(static_cast<py::ssize_t>(i), 0) = tr[i].frame;
      a.mutable_at(static_cast<py::ssize_t>(i), 1) = tr[i].cell;
    }
    tracks.append(a);
  }
  py::dict stats;
  stats["num_tracks"] = t.stats.num_tracks;
  stats["mean_length"] = t.stats.mean_length;
  stats["max_length"] = t.stats.max_length;
  stats["num_edges"] = t.stats.num_edges;
  stats["edges_merged"] = t.stats.edges_merged;
  stats["edges_conflicting"] = t.stats.edges_conflicting;
  stats["edges_redundant"] = t.stats.edges_redundant;
  py::dict d;
  d["tracks"] = tracks;
  d["stats"] = stats;
  return d;
}

}  // namespace

namespace badet::python {

void bind_features(py::module_& m) {
  py::module_ sub = m.def_submodule("features", "Dense RoI matching, feature tracks and the featuremetric OBA loss.");

  sub.def(
      "dense_descriptor",
      [](const py::handle& image, const py::handle& box, int rows, int cols, double radius_cells, double radius_px,
         const std::string& normalization) {
        const badet::ImageF img = image_from(image, "image");
        const auto grid = grid_from(box, rows, cols, "box");
        const auto o = descriptor_options(radius_cells, radius_px, normalization);
        bf::FeatureMatrix f;
        {
          py::gil_scoped_release release;
          const bf::GradientPyramid pyr(img, o.orientations);
          bf::dense_descriptor(pyr, grid, o, f);
        }
        return to_numpy(f.cast<double>());
      },
      py::arg("image"), py::arg("box"), py::arg("rows"), py::arg("cols"), py::kw_only(), py::arg("radius_cells") = 2.5,
      py::arg("radius_px") = 0.0, py::arg("normalization") = "per_point",
      "DAISY-style dense descriptors (rows * cols, 136) float64 of the RoI grid of `box` (x1, y1, x2, y2) in a\n"
      "grey (H, W) float32 or float64 image with values in [0, 1]; rows are unit vectors, row r * cols + c is\n"
      "cell (r, c). For the pipeline's detector interface use roi_features.");

  sub.def(
      "roi_features",
      [](const py::handle& image, const py::handle& boxes2d, int rows, int cols, double radius_cells,
         double radius_px, const std::string& normalization) {
        const badet::ImageF img = image_from(image, "image");
        const Array b = as_float64(boxes2d, "boxes2d");
        if (!(b.ndim() == 2 && b.shape(1) == 4)) {
          value_error("boxes2d: expected shape (M, 4) = (x1, y1, x2, y2), got " + badet::python::shape_of(b));
        }
        if (rows < 1 || cols < 1) value_error("rows and cols must be >= 1");
        const auto o = descriptor_options(radius_cells, radius_px, normalization);
        const auto M = b.shape(0);
        const double w = static_cast<double>(img.cols()), h = static_cast<double>(img.rows());
        std::vector<bf::RoiGrid> grids;
        for (py::ssize_t i = 0; i < M; ++i) {
          const badet::Box2D<double> box{b.at(i, 0), b.at(i, 1), b.at(i, 2), b.at(i, 3)};
          const std::string name = "boxes2d[" + std::to_string(i) + "]";
          checked(name.c_str(), [&] {
            box.validate("box", "");
            return 0;
          });
          grids.push_back(bf::RoiGrid(badet::clip_roi_box(box, w, h), rows, cols));
        }
        const py::ssize_t C = o.dimension(), H = rows, W = cols;
        py::array_t<float> features({M, C, H, W});
        Array pooled({M, py::ssize_t{4}});
        float* dst = features.mutable_data();
        {
          py::gil_scoped_release release;
          const bf::GradientPyramid pyr(img, o.orientations);
          bf::FeatureMatrix f;
          for (py::ssize_t i = 0; i < M; ++i) {
            bf::dense_descriptor(pyr, grids[static_cast<std::size_t>(i)], o, f);
            // (cells, C) -> (C, H, W): the layout a network's RoIAlign output has.
            for (py::ssize_t c = 0; c < C; ++c) {
              for (py::ssize_t p = 0; p < H * W; ++p) dst[(i * C + c) * H * W + p] = f(p, c);
            }
          }
        }
        for (py::ssize_t i = 0; i < M; ++i) {
          const auto& g = grids[static_cast<std::size_t>(i)].box;
          pooled.mutable_at(i, 0) = g.x1;
          pooled.mutable_at(i, 1) = g.y1;
          pooled.mutable_at(i, 2) = g.x2;
          pooled.mutable_at(i, 3) = g.y2;
        }
        py::dict d;
        d["features"] = features;
        d["boxes2d"] = pooled;
        return d;
      },
      py::arg("image"), py::arg("boxes2d"), py::arg("rows") = 12, py::arg("cols") = 16, py::kw_only(),
      py::arg("radius_cells") = 2.5, py::arg("radius_px") = 0.0, py::arg("normalization") = "per_point",
      "The reference detector's RoI features of every box of a grey (H, W) float32 or float64 image, in the\n"
      "shapes badet.Pipeline's detector interface takes: a dict with 'features' (M, 136, rows, cols) float32\n"
      "(the dense descriptor of each cell, channels first like a network's RoIAlign output) and 'boxes2d'\n"
      "(M, 4), the boxes the grids cover (each box clipped to the image, as the C++ ReferenceDetector does).\n"
      "The gradient pyramid is built once for all boxes. Return the dict from a detector's roi_features.");

  sub.def("cell_centers",
          [](const py::handle& box, int rows, int cols) {
            const auto g = grid_from(box, rows, cols, "box");
            py::array_t<double> out({static_cast<py::ssize_t>(g.size()), py::ssize_t{2}});
            for (int i = 0; i < g.size(); ++i) {
              const auto p = g.cell_center(i);
              out.mutable_at(i, 0) = p.x();
              out.mutable_at(i, 1) = p.y();
            }
            return out;
          },
          py::arg("box"), py::arg("rows"), py::arg("cols"),
          "Pixel centres (rows * cols, 2) of the RoI grid cells of `box` (row-major cell order).");

  sub.def("match_features", &match, py::arg("a"), py::arg("b"), py::kw_only(), py::arg("k") = 50, py::arg("mutual") = true,
          py::arg("min_similarity") = 0.0f, py::arg("max_ratio") = 1.0f, py::arg("temperature") = 0.1f,
          "Matches the rows of a (Na, C) to the rows of b (Nb, C) by inner product (paper Eq. 5): mutual\n"
          "nearest neighbours, the k most similar (0: all), softmax probability over b (paper Eq. 6; the temperature is badet's).\n"
          "Returns a dict of arrays cell_a, cell_b (int64), similarity, probability, most similar first.");

  sub.def("build_feature_tracks", &build_tracks, py::arg("num_cells"), py::arg("edges"), py::arg("weights"),
          py::kw_only(), py::arg("min_length") = 2,
          "Greedy feature tracks (Dusmanu et al. 2020): num_cells per frame, edges (E, 4) int =\n"
          "(frame_a, cell_a, frame_b, cell_b), weights (E,) (higher first). No track holds two features of a\n"
          "frame. Returns {'tracks': list of (L, 2) int64 (frame, cell) arrays, 'stats': dict}.");

  sub.def(
      "ground_truth_correspondences",
      [](const py::handle& box_a, int rows_a, int cols_a, const py::handle& box_b, int rows_b, int cols_b,
         const py::handle& K, const py::handle& T_cam_obj_a, const py::handle& T_cam_obj_b, const py::handle& depth_a) {
        const auto ga = grid_from(box_a, rows_a, cols_a, "box_a");
        const auto gb = grid_from(box_b, rows_b, cols_b, "box_b");
        const auto cam = camera_from(K, "K");
        const auto Ta = se3_from(T_cam_obj_a, "T_cam_obj_a");
        const auto Tb = se3_from(T_cam_obj_b, "T_cam_obj_b");
        const Array d = as_float64(depth_a, "depth_a");
        if (d.ndim() != 1 || d.shape(0) != ga.size()) value_error("depth_a: expected shape (rows_a * cols_a,)");
        const auto t = bf::ground_truth_correspondences(ga, gb, cam, Ta, Tb, std::span<const double>(d.data(), static_cast<std::size_t>(d.shape(0))));
        IntArray out(static_cast<py::ssize_t>(t.size()));
        for (std::size_t i = 0; i < t.size(); ++i) out.mutable_at(static_cast<py::ssize_t>(i)) = t[i];
        return out;
      },
      py::arg("box_a"), py::arg("rows_a"), py::arg("cols_a"), py::arg("box_b"), py::arg("rows_b"), py::arg("cols_b"),
      py::arg("K"), py::arg("T_cam_obj_a"), py::arg("T_cam_obj_b"), py::arg("depth_a"),
      "The ground-truth partner cell in grid b of each cell of grid a (-1: no depth (NaN or <= 0), behind\n"
      "the camera or outside box b): lift with depth, move through the object frame, project, take the cell.");

  sub.def(
      "correspondence_loss",
      [](const py::handle& C, const py::handle& target) {
        const Array c = as_float64(C, "C");
        if (c.ndim() != 2 || c.shape(1) < 1) value_error("C: expected shape (N, M) with M >= 1");
        const auto t = IntArray::ensure(target);
        if (!t || t.ndim() != 1 || t.shape(0) != c.shape(0)) value_error("target: expected an integer array of shape (N,)");
        Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>> Cm(c.data(), c.shape(0), c.shape(1));
        std::vector<int> tv(static_cast<std::size_t>(t.shape(0)));
        for (std::size_t i = 0; i < tv.size(); ++i) tv[i] = static_cast<int>(t.at(static_cast<py::ssize_t>(i)));
        Eigen::MatrixXd grad;
        double loss = 0;
        int valid = 0;
        checked("C", [&] {
          py::gil_scoped_release release;
          loss = bf::correspondence_loss(Cm, tv, &grad, &valid);
          return 0;
        });
        const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> g = grad;
        return py::make_tuple(loss, to_numpy(g), valid);
      },
      py::arg("C"), py::arg("target"),
      "The featuremetric OBA loss of one pair (paper Eq. 12): -sum over rows i with target[i] >= 0 of\n"
      "log softmax(C[i, :])[target[i]]. Returns (loss, dloss/dC (N, M), number of valid rows).");
}

}  // namespace badet::python
