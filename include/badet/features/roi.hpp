// RoI grids: the H x W cells that RoIAlign (paper Eq. 3) samples inside a 2D box, their pixel
// positions and the cell of a pixel, and a CPU RoIAlign with aligned sampling (Detectron2's
// `aligned=True`: a half-pixel offset so that a box edge falls on a pixel edge).
//
// Pixel coordinates follow common/image.hpp: pixel (u, v) covers [u, u + 1) x [v, v + 1), its
// centre at (u + 0.5, v + 0.5). Cell (r, c) of a box (x1, y1, x2, y2) covers
// [x1 + c w, x1 + (c + 1) w) x [y1 + r h, y1 + (r + 1) h) with w = (x2 - x1) / W, h = (y2 - y1) / H;
// its index is r W + c (row-major, as the rows of a feature matrix).
#pragma once

#include <cmath>
#include <limits>
#include <optional>
#include <span>
#include <string>

#include <Eigen/Core>

#include "badet/common/error.hpp"
#include "badet/common/feature_grid.hpp"
#include "badet/geometry/box3d.hpp"

namespace badet::features {

/// Dense RoI features: one row per grid cell (index r W + c), one column per channel.
using FeatureMatrix = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

/// Scales every row of `f` to unit L2 norm, so that inner products are cosine similarities
/// (paper Eq. 5), and says whether every value was finite. Zero rows stay zero; a row already of
/// unit norm to float rounding (|n^2 - 1| <= 2e-6, as the dense descriptor's rows are) is left
/// bit for bit, so that normalising twice changes nothing; a row holding a NaN or an infinity is
/// left as it is and makes the result false. One vectorised squared norm per row; only a row
/// whose squares overflow or underflow float takes Eigen's stableNorm.
[[nodiscard]] inline bool normalise_rows(FeatureMatrix& f) {
  bool finite = true;
  for (Eigen::Index i = 0; i < f.rows(); ++i) {
    auto row = f.row(i);
    const float n2 = row.squaredNorm();
    float n = std::sqrt(n2);
    if (!std::isfinite(n2) || n2 < std::numeric_limits<float>::min()) {
      n = row.stableNorm();
      if (!std::isfinite(n)) {
        finite = false;
        continue;
      }
      if (n == 0) continue;
    } else if (std::abs(n2 - 1.0f) <= 2e-6f) {
      continue;
    }
    row /= n;
  }
  return finite;
}

/// The H x W grid of RoI cells inside a 2D box.
struct RoiGrid {
  Box2D<double> box;
  int rows = 1;  ///< H
  int cols = 1;  ///< W

  RoiGrid() = default;
  /// Throws std::invalid_argument unless the box is valid with positive width and height and
  /// rows, cols >= 1.
  RoiGrid(const Box2D<double>& box_, int rows_, int cols_) : box(box_), rows(rows_), cols(cols_) {
    validate("RoiGrid");
  }

  void validate(std::string_view where) const {
    box.validate(where, "box.");
    badet::detail::require(box.width() > 0 && box.height() > 0, where, "box must have a positive width and height");
    badet::detail::require(rows >= 1 && cols >= 1, where,
                    "rows and cols must be >= 1, got " + std::to_string(rows) + " x " + std::to_string(cols));
  }

  int size() const { return rows * cols; }
  double cell_width() const { return box.width() / cols; }
  double cell_height() const { return box.height() / rows; }
  /// The geometric mean of the cell width and height, pixels.
  double cell_size() const { return std::sqrt(cell_width() * cell_height()); }

  /// The centre of cell `cell` (index r W + c) in pixels. No range check (hot path).
  Eigen::Vector2d cell_center(int cell) const {
    const int r = cell / cols;
    const int c = cell - r * cols;
    return {box.x1 + (c + 0.5) * cell_width(), box.y1 + (r + 0.5) * cell_height()};
  }

  /// The pixel `offset` cells (x: columns, y: rows) off the centre of cell `cell`. No range check.
  Eigen::Vector2d cell_point(int cell, const Eigen::Vector2d& offset) const {
    return cell_center(cell) + Eigen::Vector2d(offset.x() * cell_width(), offset.y() * cell_height());
  }

  /// The continuous cell coordinates (column, row) of a pixel: cell centres at integers.
  Eigen::Vector2d cell_coordinates(const Eigen::Vector2d& px) const {
    return {(px.x() - box.x1) / cell_width() - 0.5, (px.y() - box.y1) / cell_height() - 0.5};
  }

  /// The cell containing pixel position `px`; nullopt outside the box or for a non-finite px.
  std::optional<int> cell_of(const Eigen::Vector2d& px) const {
    if (!px.allFinite()) return std::nullopt;
    const double c = std::floor((px.x() - box.x1) / cell_width());
    const double r = std::floor((px.y() - box.y1) / cell_height());
    if (!(c >= 0 && c < cols && r >= 0 && r < rows)) return std::nullopt;
    return static_cast<int>(r) * cols + static_cast<int>(c);
  }
};

/// The features of a RoI grid as the sampler of common/feature_grid.hpp reads them (a view:
/// `features` must outlive it). Throws std::invalid_argument when the rows are not one per cell.
inline FeatureGridView grid_view(const FeatureMatrix& features, const RoiGrid& grid) {
  badet::detail::require(features.rows() == grid.size() && features.cols() >= 1, "grid_view",
                         "features must have grid.rows * grid.cols rows and at least one column");
  return {std::span<const float>(features.data(), static_cast<std::size_t>(features.size())),
          grid.rows, grid.cols, static_cast<int>(features.cols()), grid.box.x1, grid.box.y1, grid.cell_width(),
          grid.cell_height()};
}

/// A read-only C x Hf x Wf feature map (channel-major, row-major within a channel, as a network
/// tensor), whose pixel (i, j) covers input pixels [j s, (j + 1) s) x [i s, (i + 1) s), s the stride.
struct FeatureMapView {
  std::span<const float> data;
  int channels = 0, height = 0, width = 0;
  double stride = 1;

  void validate(std::string_view where) const {
    badet::detail::require(channels >= 1 && height >= 1 && width >= 1, where, "feature map dimensions must be >= 1");
    badet::detail::require(data.size() == static_cast<std::size_t>(channels) * height * width, where,
                    "feature map data must hold channels * height * width values");
    badet::detail::require_positive(stride, where, "stride");
  }
  float at(int c, int i, int j) const {
    return data[(static_cast<std::size_t>(c) * height + i) * width + j];
  }
};

namespace detail {

/// Bilinear sample of every channel at feature-map coordinates (y, x) (pixel centres at integers)
/// with RoIAlign's border rule: zero beyond one pixel outside the map, clamped within.
inline void roi_bilinear_add(const FeatureMapView& f, double y, double x, float weight, float* out) {
  if (y < -1.0 || y > f.height || x < -1.0 || x > f.width) return;
  y = std::max(y, 0.0);
  x = std::max(x, 0.0);
  int y0 = static_cast<int>(y), x0 = static_cast<int>(x);
  int y1 = y0 + 1, x1 = x0 + 1;
  if (y0 >= f.height - 1) {
    y0 = y1 = f.height - 1;
    y = y0;
  }
  if (x0 >= f.width - 1) {
    x0 = x1 = f.width - 1;
    x = x0;
  }
  const double ly = y - y0, lx = x - x0;
  const auto w00 = static_cast<float>((1 - ly) * (1 - lx)) * weight, w01 = static_cast<float>((1 - ly) * lx) * weight;
  const auto w10 = static_cast<float>(ly * (1 - lx)) * weight, w11 = static_cast<float>(ly * lx) * weight;
  for (int c = 0; c < f.channels; ++c) {
    out[c] += w00 * f.at(c, y0, x0) + w01 * f.at(c, y0, x1) + w10 * f.at(c, y1, x0) + w11 * f.at(c, y1, x1);
  }
}

}  // namespace detail

/// RoIAlign (He et al. 2017) with aligned sampling: the features of the H x W cells of `box`
/// (input pixels) from a feature map of stride `stride`, each cell the mean of
/// sampling_ratio^2 bilinear samples on a regular grid inside it (sampling_ratio 0: adaptive,
/// ceil(cell size / stride) per axis). Returns an HW x C matrix (rows as RoiGrid indices) in
/// `out`, resized as needed. Throws std::invalid_argument on a bad map, box or grid.
inline void roi_align(const FeatureMapView& map, const Box2D<double>& box, int rows, int cols, int sampling_ratio,
                      FeatureMatrix& out) {
  constexpr std::string_view where = "roi_align";
  map.validate(where);
  const RoiGrid grid(box, rows, cols);
  badet::detail::require(sampling_ratio >= 0, where, "sampling_ratio must be >= 0");
  const double s = map.stride;
  const double bin_w = grid.cell_width() / s, bin_h = grid.cell_height() / s;
  const double x_start = box.x1 / s - 0.5, y_start = box.y1 / s - 0.5;
  const int ns_y = sampling_ratio > 0 ? sampling_ratio : std::max(1, static_cast<int>(std::ceil(bin_h)));
  const int ns_x = sampling_ratio > 0 ? sampling_ratio : std::max(1, static_cast<int>(std::ceil(bin_w)));
  const float weight = 1.0f / static_cast<float>(ns_x * ns_y);
  out.setZero(grid.size(), map.channels);
  for (int r = 0; r < rows; ++r) {
    for (int c = 0; c < cols; ++c) {
      float* dst = out.row(r * cols + c).data();
      for (int iy = 0; iy < ns_y; ++iy) {
        const double y = y_start + (r + (iy + 0.5) / ns_y) * bin_h;
        for (int ix = 0; ix < ns_x; ++ix) {
          const double x = x_start + (c + (ix + 0.5) / ns_x) * bin_w;
          detail::roi_bilinear_add(map, y, x, weight, dst);
        }
      }
    }
  }
}

/// RoIAlign returning a new matrix; see the overload above.
inline FeatureMatrix roi_align(const FeatureMapView& map, const Box2D<double>& box, int rows, int cols,
                               int sampling_ratio = 0) {
  FeatureMatrix out;
  roi_align(map, box, rows, cols, sampling_ratio, out);
  return out;
}

}  // namespace badet::features
