// Dense features on a grid of cells over a pixel box, and their bilinear interpolation between
// the cell centres: the one sampler behind the featuremetric residual of paper Eq. 9 wherever it
// is evaluated (features/featuremetric_loss.hpp, the featuremetric OBA of oba/, its Ceres version).
// It sits in common/ because the RoI features (features/, layer 3) and OBA (oba/, layer 3) both
// read it.
//
// Cell (r, c) of a rows x cols grid over the box with corner (x1, y1) and cells of cell_width x
// cell_height pixels has its centre at (x1 + (c + 1/2) cell_width, y1 + (r + 1/2) cell_height);
// its features are row r cols + c of a row-major (cells x channels) float matrix. Between the
// centres the features are bilinear; beyond the outermost centres (also outside the box) they are
// extended as constants, so the sampled field is continuous everywhere and its gradient is zero
// along a clamped axis.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <span>
#include <type_traits>

#include <Eigen/Core>

#include "badet/common/scalar.hpp"

namespace badet {

/// A read-only view of dense features on a grid of cells; see the file comment.
struct FeatureGridView {
  std::span<const float> data;  ///< rows * cols * channels values, cell-major
  int rows{0}, cols{0}, channels{0};
  double x1{0}, y1{0};                        ///< the box's top-left corner, pixels
  double cell_width{1}, cell_height{1};       ///< pixels

  /// True when the dimensions are positive, the data has their size and the cells are positive.
  bool is_valid() const {
    return rows >= 1 && cols >= 1 && channels >= 1 &&
           data.size() == static_cast<std::size_t>(rows) * static_cast<std::size_t>(cols) * static_cast<std::size_t>(channels) &&
           std::isfinite(x1) && std::isfinite(y1) && std::isfinite(cell_width) && std::isfinite(cell_height) &&
           cell_width > 0 && cell_height > 0;
  }
  /// Whether pixel (u, v) lies inside the box [x1, x1 + cols cell_width) x [y1, y1 + rows cell_height).
  bool contains(double u, double v) const {
    const double c = (u - x1) / cell_width, r = (v - y1) / cell_height;
    return c >= 0 && c < cols && r >= 0 && r < rows;
  }
  /// The features of the cell holding pixel (u, v), the nearest cell for a pixel outside the box.
  const float* cell_at(double u, double v) const {
    const double c = std::floor((u - x1) / cell_width), r = std::floor((v - y1) / cell_height);
    return cell(static_cast<int>(std::clamp(r, 0.0, rows - 1.0)), static_cast<int>(std::clamp(c, 0.0, cols - 1.0)));
  }
  /// The features of cell (r, c). No range check.
  const float* cell(int r, int c) const {
    return data.data() + (static_cast<std::size_t>(r) * static_cast<std::size_t>(cols) + static_cast<std::size_t>(c)) *
                             static_cast<std::size_t>(channels);
  }
};

namespace detail {

/// The four cells around pixel (u, v) (cell_00, cell_01: the near row's near and far column;
/// cell_10, cell_11: the far row's) and the weights ax, ay in [0, 1) of the far column and row,
/// zero constants along a clamped axis (file comment).
template <class T>
struct BilinearCells {
  const float* cell[4];
  T ax, ay;
  bool clamped_x, clamped_y;
};

template <class T>
bool bilinear_cells(const FeatureGridView& g, const T& u, const T& v, BilinearCells<T>& out) {
  const double uv = static_cast<double>(scalar_value(u)), vv = static_cast<double>(scalar_value(v));
  if (!std::isfinite(uv) || !std::isfinite(vv)) return false;
  // Continuous cell coordinates, centres at integers, clamped to [0, n - 1].
  const double xr = (uv - g.x1) / g.cell_width - 0.5, yr = (vv - g.y1) / g.cell_height - 0.5;
  out.clamped_x = !(xr >= 0 && xr < g.cols - 1);
  out.clamped_y = !(yr >= 0 && yr < g.rows - 1);
  const int c0 = out.clamped_x ? (xr <= 0 ? 0 : g.cols - 1) : static_cast<int>(xr);
  const int r0 = out.clamped_y ? (yr <= 0 ? 0 : g.rows - 1) : static_cast<int>(yr);
  const int c1 = out.clamped_x ? c0 : c0 + 1, r1 = out.clamped_y ? r0 : r0 + 1;
  out.ax = out.clamped_x ? T(0) : (u - T(g.x1)) / T(g.cell_width) - T(0.5 + c0);
  out.ay = out.clamped_y ? T(0) : (v - T(g.y1)) / T(g.cell_height) - T(0.5 + r0);
  out.cell[0] = g.cell(r0, c0);
  out.cell[1] = g.cell(r0, c1);
  out.cell[2] = g.cell(r1, c0);
  out.cell[3] = g.cell(r1, c1);
  return true;
}

}  // namespace detail

/// The bilinear sample at a pixel as weights of its four cells: f = sum_i w[i] cell[i],
/// df/du = sum_i w_u[i] cell[i], df/dv = sum_i w_v[i] cell[i] (channel by channel), for callers
/// that fuse the sample into their own pass over the channels (the featuremetric OBA).
struct BilinearWeights {
  const float* cell[4]{};
  double w[4]{}, w_u[4]{}, w_v[4]{};
};

/// The weights of pixel (u, v) (file comment); false, writing nothing, for a non-finite pixel.
inline bool bilinear_weights(const FeatureGridView& g, double u, double v, BilinearWeights& out) {
  detail::BilinearCells<double> c;
  if (!detail::bilinear_cells(g, u, v, c)) return false;
  const double ax = c.ax, ay = c.ay;
  const double du = c.clamped_x ? 0.0 : 1.0 / g.cell_width, dv = c.clamped_y ? 0.0 : 1.0 / g.cell_height;
  for (int i = 0; i < 4; ++i) out.cell[i] = c.cell[i];
  out.w[0] = (1 - ay) * (1 - ax), out.w[1] = (1 - ay) * ax, out.w[2] = ay * (1 - ax), out.w[3] = ay * ax;
  out.w_u[0] = -(1 - ay) * du, out.w_u[1] = (1 - ay) * du, out.w_u[2] = -ay * du, out.w_u[3] = ay * du;
  out.w_v[0] = -(1 - ax) * dv, out.w_v[1] = -ax * dv, out.w_v[2] = (1 - ax) * dv, out.w_v[3] = ax * dv;
  return true;
}

/// The channels' inner products of the differences between the four cells of one bilinear quad
/// (BilinearWeights::cell) and a reference feature f: gram[a][b] = d_a . d_b, d_a = cell_a - f.
/// With F(px) = sum_a w[a] cell_a and the weights summing to 1 (their derivatives to 0),
/// f - F = -sum_a w[a] d_a and dF/du = sum_a w_u[a] d_a, so the squared distance |f - F|^2 and
/// its pixel derivatives are quadratic forms in the weights over these 10 numbers (distance()).
/// The C channels are read once per quad, not once per sample: a featuremetric solver keeps them
/// while a point's pixel moves inside one quad (the common case between iterations) and
/// recomputes them (compute()) only when it crosses into another. The products are float, the
/// features' own precision, at twice double's SIMD width: differences rather than the cells' own
/// products keep their rounding to that of |d_a|^2, not of |f|^2 + |cell_a|^2 (the distance
/// needs no |f|^2 - 2 f . F + |F|^2, which cancels when f is near the cells).
struct QuadProducts {
  const float* first{nullptr};  ///< the quad they hold: its cell[0] and cell[3]; null: none
  const float* last{nullptr};
  double gram[4][4]{};

  /// Whether these are the products of the quad of `b`.
  bool holds(const BilinearWeights& b) const { return first != nullptr && first == b.cell[0] && last == b.cell[3]; }

  /// The products of reference `f` (`channels` values) and the quad of `b`; `differences`
  /// (4 channels values) is scratch for the four d_a.
  void compute(const float* f, const BilinearWeights& b, int channels, std::span<float> differences) {
    Eigen::Map<Eigen::MatrixXf> X(differences.data(), channels, 4);
    const Eigen::Map<const Eigen::VectorXf> ref(f, channels);
    for (int a = 0; a < 4; ++a) X.col(a) = Eigen::Map<const Eigen::VectorXf>(b.cell[a], channels) - ref;
    // Dots rather than X^T X: a GEMM's packing costs more than these 10 products of one quad.
    for (int a = 0; a < 4; ++a) {
      for (int c = a; c < 4; ++c) gram[a][c] = gram[c][a] = static_cast<double>(X.col(a).dot(X.col(c)));
    }
    first = b.cell[0], last = b.cell[3];
  }

  /// At the sample of `b` (which holds() these products): s = |f - F|^2 (clamped at 0 against
  /// rounding), G = J^T J (G_uu, G_uv, G_vv) and g = J^T (f - F) with J = [dF/du dF/dv] (C x 2).
  struct Distance {
    double s, G_uu, G_uv, G_vv, g_u, g_v;
  };
  Distance distance(const BilinearWeights& b) const {
    double Kw[4], Ku[4], Kv[4];
    for (int a = 0; a < 4; ++a) {
      Kw[a] = Ku[a] = Kv[a] = 0;
      for (int c = 0; c < 4; ++c) {
        Kw[a] += gram[a][c] * b.w[c];
        Ku[a] += gram[a][c] * b.w_u[c];
        Kv[a] += gram[a][c] * b.w_v[c];
      }
    }
    Distance d{0, 0, 0, 0, 0, 0};
    for (int a = 0; a < 4; ++a) {
      d.s += b.w[a] * Kw[a];
      d.G_uu += b.w_u[a] * Ku[a];
      d.G_uv += b.w_u[a] * Kv[a];
      d.G_vv += b.w_v[a] * Kv[a];
      d.g_u -= b.w_u[a] * Kw[a];
      d.g_v -= b.w_v[a] * Kw[a];
    }
    d.s = std::max(d.s, 0.0);
    return d;
  }
};

/// The sample of weights `b` (bilinear_weights) into f[0 .. channels) and, with J not null, its
/// derivatives J[k] = df_k/du, J[channels + k] = df_k/dv.
template <class T>
void sample_features(const BilinearWeights& b, int channels, T* f, T* J = nullptr) {
  for (int k = 0; k < channels; ++k) {
    double fk = 0, fu = 0, fv = 0;
    for (int i = 0; i < 4; ++i) {
      const double a = b.cell[i][k];
      fk += b.w[i] * a;
      fu += b.w_u[i] * a;
      fv += b.w_v[i] * a;
    }
    f[k] = static_cast<T>(fk);
    if (J != nullptr) J[k] = static_cast<T>(fu), J[channels + k] = static_cast<T>(fv);
  }
}

/// The features at pixel (u, v), bilinear between the cell centres and constant beyond them (file
/// comment), into f[0 .. channels). With J not null and T a floating-point type, also their
/// derivatives: J[k] = df_k/du and J[channels + k] = df_k/dv (ignored for autodiff scalars). T
/// may be an autodiff scalar (Ceres's or badet's Jet): the weights carry the derivatives, the
/// cell indices come from the values. Returns false, writing nothing, for a non-finite pixel.
template <class T>
bool sample_features(const FeatureGridView& g, const T& u, const T& v, T* f, T* J = nullptr) {
  if constexpr (std::is_floating_point_v<T>) {
    BilinearWeights b;
    if (!bilinear_weights(g, static_cast<double>(u), static_cast<double>(v), b)) return false;
    sample_features(b, g.channels, f, J);
  } else {
    detail::BilinearCells<T> c;
    if (!detail::bilinear_cells(g, u, v, c)) return false;
    const T w00 = (T(1) - c.ay) * (T(1) - c.ax), w01 = (T(1) - c.ay) * c.ax, w10 = c.ay * (T(1) - c.ax), w11 = c.ay * c.ax;
    for (int k = 0; k < g.channels; ++k) {
      f[k] = w00 * T(c.cell[0][k]) + w01 * T(c.cell[1][k]) + w10 * T(c.cell[2][k]) + w11 * T(c.cell[3][k]);
    }
  }
  return true;
}

}  // namespace badet
