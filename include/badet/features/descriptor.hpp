// A classical dense descriptor on RoI grids, the default feature source when no network is
// plugged in: DAISY-style (Tola, Lepetit and Fua 2010) histograms of oriented gradients.
//
// Once per image, `GradientPyramid::build` computes O rectified oriented-gradient maps
// G_o = max(0, cos(theta_o) gx + sin(theta_o) gy) (theta_o = 2 pi o / O) and an octave pyramid
// of their Gaussian blurs: level l holds the maps blurred by sigma_l = 2^l px, subsampled by 2^l.
// Per RoI, `dense_descriptor` samples at each cell centre p the O-vector of blurred maps at p
// (blur R / (2 Q)) and at Q rings of `ring_points` points at radii R q / Q, blur R q / (2 Q)
// (q = 1..Q), R the support radius in pixels (proportional to the cell size unless given): the
// pyramid is interpolated bilinearly in space and linearly between octaves. Each point's
// histogram is L2-normalised (with a floor, so flat regions stay small), then the whole
// descriptor; rows of the result are unit vectors.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <numbers>
#include <string>
#include <type_traits>
#include <vector>

#include <Eigen/Core>

#include "badet/common/error.hpp"
#include "badet/common/image.hpp"
#include "badet/features/roi.hpp"

namespace badet::features {

/// How the histograms of one descriptor are normalised.
enum class DescriptorNormalization {
  per_point,  ///< each point's histogram to unit length (floored), then the whole (DAISY)
  global,     ///< the whole descriptor only, SIFT-like: unit length, clipped at 0.2, unit length again
};

/// Options of the dense descriptor. `is_valid` says what is wrong with them, if anything.
struct DenseDescriptorOptions {
  int orientations = 8;   ///< O, the gradient orientation bins (must match the pyramid's)
  int rings = 2;          ///< Q, rings of sample points around the cell centre
  int ring_points = 8;    ///< points per ring
  /// Support radius R in cells (times RoiGrid::cell_size()); used when `radius_px` is 0.
  double radius_cells = 2.5;
  /// Support radius R in pixels when positive (for example from the object's distance), else
  /// radius_cells cells.
  double radius_px = 0;
  DescriptorNormalization normalization = DescriptorNormalization::per_point;
  /// Floor of a point's histogram norm in per_point normalisation, in gradient units (image
  /// intensities in [0, 1] per pixel): histograms weaker than this are scaled, not normalised.
  double norm_floor = 0.02;

  /// Descriptor length C = O (1 + Q P).
  int dimension() const { return orientations * (1 + rings * ring_points); }

  bool is_valid(std::string* why = nullptr) const {
    auto fail = [&](const char* msg) {
      if (why != nullptr) *why = msg;
      return false;
    };
    if (orientations < 2 || orientations > 32) return fail("orientations must be in [2, 32]");
    if (rings < 0 || rings > 8) return fail("rings must be in [0, 8]");
    if (ring_points < 1 || ring_points > 32) return fail("ring_points must be in [1, 32]");
    if (!(std::isfinite(radius_cells) && radius_cells > 0)) return fail("radius_cells must be finite and positive");
    if (!(std::isfinite(radius_px) && radius_px >= 0)) return fail("radius_px must be finite and >= 0");
    if (!(std::isfinite(norm_floor) && norm_floor > 0)) return fail("norm_floor must be finite and positive");
    return true;
  }
};

/// The oriented-gradient octave pyramid of one image, built once per frame and shared by every
/// RoI of that frame. Buffers are reused when `build` is called again on an image of the same size.
class GradientPyramid {
 public:
  GradientPyramid() = default;
  explicit GradientPyramid(const ImageF& image, int orientations = 8, int max_levels = 6) {
    build(image, orientations, max_levels);
  }

  /// Computes the pyramid of `image` (grey, values in [0, 1], at least 2 x 2, finite). Throws
  /// std::invalid_argument on a bad image or arguments.
  void build(const ImageF& image, int orientations = 8, int max_levels = 6) {
    constexpr std::string_view where = "GradientPyramid::build";
    badet::detail::require(image.rows() >= 2 && image.cols() >= 2, where, "image must be at least 2 x 2");
    badet::detail::require(image.allFinite(), where, "image must be finite");
    badet::detail::require(orientations >= 2 && orientations <= 32, where, "orientations must be in [2, 32]");
    badet::detail::require(max_levels >= 1 && max_levels <= 12, where, "max_levels must be in [1, 12]");
    O_ = orientations;
    const int H = static_cast<int>(image.rows()), W = static_cast<int>(image.cols());
    int n_levels = 1;
    while (n_levels < max_levels && (H >> n_levels) >= 4 && (W >> n_levels) >= 4) ++n_levels;
    levels_.resize(static_cast<std::size_t>(n_levels));
    // Level 0: oriented gradients by central differences, blurred by sigma 1.
    Level& l0 = levels_[0];
    l0.resize(H, W, O_);
    l0.scale = 1;
    std::vector<float> cs(static_cast<std::size_t>(O_)), sn(static_cast<std::size_t>(O_));
    for (int o = 0; o < O_; ++o) {
      const double a = 2 * std::numbers::pi * o / O_;
      cs[static_cast<std::size_t>(o)] = static_cast<float>(std::cos(a));
      sn[static_cast<std::size_t>(o)] = static_cast<float>(std::sin(a));
    }
    for (int v = 0; v < H; ++v) {
      const int vm = std::max(v - 1, 0), vp = std::min(v + 1, H - 1);
      const float sy = vp - vm == 2 ? 0.5f : 1.0f;
      for (int u = 0; u < W; ++u) {
        const int um = std::max(u - 1, 0), up = std::min(u + 1, W - 1);
        const float sx = up - um == 2 ? 0.5f : 1.0f;
        const float gx = sx * (image(v, up) - image(v, um));
        const float gy = sy * (image(vp, u) - image(vm, u));
        float* dst = l0.at(v, u);
        for (int o = 0; o < O_; ++o) {
          dst[o] = std::max(0.0f, cs[static_cast<std::size_t>(o)] * gx + sn[static_cast<std::size_t>(o)] * gy);
        }
      }
    }
    blur(l0, 1.0);
    // Level l + 1 (blur sigma 1 in its own pixels, 2 sigma_l in level l's): the 2 x 2 means of
    // level l (blur 1/2, plus the box's variance 1/16, in the new pixels), blurred by the rest,
    // sqrt(1 - 1/4 - 1/16).
    for (int l = 1; l < n_levels; ++l) {
      const Level& prev = levels_[static_cast<std::size_t>(l - 1)];
      Level& cur = levels_[static_cast<std::size_t>(l)];
      cur.resize(prev.h / 2, prev.w / 2, O_);
      cur.scale = 0.5 * prev.scale;
      for (int v = 0; v < cur.h; ++v) {
        for (int u = 0; u < cur.w; ++u) {
          const float* a = prev.at(2 * v, 2 * u);
          const float* b = prev.at(2 * v, 2 * u + 1);
          const float* c = prev.at(2 * v + 1, 2 * u);
          const float* d = prev.at(2 * v + 1, 2 * u + 1);
          float* dst = cur.at(v, u);
          for (int o = 0; o < O_; ++o) dst[o] = 0.25f * (a[o] + b[o] + c[o] + d[o]);
        }
      }
      blur(cur, std::sqrt(1.0 - 0.25 - 0.0625));
    }
    width_ = W;
    height_ = H;
  }

  int orientations() const { return O_; }
  int levels() const { return static_cast<int>(levels_.size()); }
  int width() const { return width_; }
  int height() const { return height_; }
  bool empty() const { return levels_.empty(); }

  /// Where `sample` reads for a blur sigma: octave level and weight of the next level.
  struct Scale {
    int level = 0;
    float t = 0;
  };
  Scale scale_of(double sigma) const {
    const double lf = std::clamp(std::log2(std::max(sigma, 1.0)), 0.0, static_cast<double>(levels() - 1));
    const int l0 = std::min(static_cast<int>(lf), levels() - 1);
    return {l0, l0 + 1 < levels() ? static_cast<float>(lf - l0) : 0.0f};
  }

  /// Adds `weight` times the O blurred gradient maps at image position (x, y) (pixels) and blur
  /// sigma (pixels; clamped to the pyramid's range) to out[0 .. O).
  void sample(double x, double y, double sigma, float weight, float* out) const { sample(x, y, scale_of(sigma), weight, out); }
  void sample(double x, double y, Scale s, float weight, float* out) const {
    sample_level(s.level, x, y, (1 - s.t) * weight, out);
    if (s.t > 1e-6f) sample_level(s.level + 1, x, y, s.t * weight, out);
  }

 private:
  struct Level {
    int h = 0, w = 0, o = 0;
    double scale = 1;  ///< level pixels per image pixel, 2^-l
    std::vector<float> data;
    void resize(int h_, int w_, int o_) {
      h = h_;
      w = w_;
      o = o_;
      data.resize(static_cast<std::size_t>(h) * w * o);
    }
    float* at(int v, int u) { return data.data() + (static_cast<std::size_t>(v) * w + u) * o; }
    const float* at(int v, int u) const { return data.data() + (static_cast<std::size_t>(v) * w + u) * o; }
  };

  // Separable Gaussian blur with replicated borders, in place.
  void blur(Level& L, double sigma) {
    const int r = std::max(1, static_cast<int>(std::ceil(3 * sigma)));
    kernel_.resize(static_cast<std::size_t>(2 * r + 1));
    double sum = 0;
    for (int k = -r; k <= r; ++k) sum += kernel_[static_cast<std::size_t>(k + r)] = static_cast<float>(std::exp(-0.5 * k * k / (sigma * sigma)));
    for (auto& k : kernel_) k = static_cast<float>(k / sum);
    line_.resize(static_cast<std::size_t>(std::max(L.w, L.h) + 2 * r) * L.o);
    const int O = L.o;
    // Horizontal.
    for (int v = 0; v < L.h; ++v) {
      for (int u = -r; u < L.w + r; ++u) {
        const float* src = L.at(v, std::clamp(u, 0, L.w - 1));
        std::copy(src, src + O, line_.begin() + static_cast<std::ptrdiff_t>((u + r) * O));
      }
      auto pass = [&](auto n) {
        for (int u = 0; u < L.w; ++u) {
          float acc[32] = {};
          for (int k = 0; k <= 2 * r; ++k) {
            const float kv = kernel_[static_cast<std::size_t>(k)];
            const float* src = line_.data() + static_cast<std::size_t>(u + k) * O;
            for (int o = 0; o < n; ++o) acc[o] += kv * src[o];
          }
          std::copy(acc, acc + O, L.at(v, u));
        }
      };
      if (O == 8) pass(std::integral_constant<int, 8>{});  // the default, unrolled
      else pass(O);
    }
    // Vertical: whole rows at a time (contiguous), through a rolling copy of the input rows.
    col_.assign(L.data.begin(), L.data.end());
    const std::size_t row = static_cast<std::size_t>(L.w) * O;
    for (int v = 0; v < L.h; ++v) {
      float* dst = L.at(v, 0);
      std::fill(dst, dst + row, 0.0f);
      for (int k = -r; k <= r; ++k) {
        const float kv = kernel_[static_cast<std::size_t>(k + r)];
        const float* src = col_.data() + static_cast<std::size_t>(std::clamp(v + k, 0, L.h - 1)) * row;
        for (std::size_t i = 0; i < row; ++i) dst[i] += kv * src[i];
      }
    }
  }

  void sample_level(int l, double x, double y, float weight, float* out) const {
    const Level& L = levels_[static_cast<std::size_t>(l)];
    const double s = L.scale;
    const double fx = std::clamp(x * s - 0.5, 0.0, L.w - 1.0), fy = std::clamp(y * s - 0.5, 0.0, L.h - 1.0);
    const int u0 = std::min(static_cast<int>(fx), L.w - 1), v0 = std::min(static_cast<int>(fy), L.h - 1);
    const int u1 = std::min(u0 + 1, L.w - 1), v1 = std::min(v0 + 1, L.h - 1);
    const auto ax = static_cast<float>(fx - u0), ay = static_cast<float>(fy - v0);
    const float w00 = (1 - ax) * (1 - ay) * weight, w01 = ax * (1 - ay) * weight;
    const float w10 = (1 - ax) * ay * weight, w11 = ax * ay * weight;
    const float *a = L.at(v0, u0), *b = L.at(v0, u1), *c = L.at(v1, u0), *d = L.at(v1, u1);
    auto blend = [&](auto n) {
      // Into a local first: `out` may alias nothing here, but the compiler cannot know that.
      float acc[32];
      for (int o = 0; o < n; ++o) acc[o] = w00 * a[o] + w01 * b[o] + w10 * c[o] + w11 * d[o];
      for (int o = 0; o < n; ++o) out[o] += acc[o];
    };
    if (L.o == 8) blend(std::integral_constant<int, 8>{});  // the default, unrolled
    else blend(L.o);
  }

  int O_ = 0, width_ = 0, height_ = 0;
  std::vector<Level> levels_;
  std::vector<float> kernel_, line_, col_;
};

/// The dense descriptors of the cells of `grid` from a pyramid (HW x C rows of unit length; a
/// cell with no gradient at all gets a zero row). `out` is resized as needed, so reusing it
/// across calls allocates nothing. Throws std::invalid_argument on bad options, an empty pyramid
/// or an orientation count different from the pyramid's.
inline void dense_descriptor(const GradientPyramid& pyramid, const RoiGrid& grid, const DenseDescriptorOptions& options,
                             FeatureMatrix& out) {
  constexpr std::string_view where = "dense_descriptor";
  std::string why;
  const bool valid = options.is_valid(&why);
  badet::detail::require(valid, where, why);
  badet::detail::require(!pyramid.empty(), where, "pyramid must be built");
  badet::detail::require(pyramid.orientations() == options.orientations, where,
                         "options.orientations must equal the pyramid's orientations");
  grid.validate(where);
  const int O = options.orientations, Q = options.rings, P = options.ring_points;
  const int C = options.dimension();
  const double R = options.radius_px > 0 ? options.radius_px : options.radius_cells * grid.cell_size();
  // The sample points' offsets and scales, the same for every cell.
  const int n_points = 1 + Q * P;
  struct Point {
    double dx, dy;
    GradientPyramid::Scale scale;
  };
  std::array<Point, 1 + 8 * 32> pts{};
  pts[0] = {0, 0, pyramid.scale_of(Q > 0 ? R / (2 * Q) : R / 2)};
  for (int q = 1; q <= Q; ++q) {
    const double rq = R * q / Q;
    const auto sc = pyramid.scale_of(R * q / (2.0 * Q));
    for (int k = 0; k < P; ++k) {
      const double a = 2 * std::numbers::pi * k / P;
      pts[static_cast<std::size_t>(1 + (q - 1) * P + k)] = {rq * std::cos(a), rq * std::sin(a), sc};
    }
  }
  out.resize(grid.size(), C);
  for (int cell = 0; cell < grid.size(); ++cell) {
    const Eigen::Vector2d p = grid.cell_center(cell);
    float* row = out.row(cell).data();
    std::fill(row, row + C, 0.0f);
    for (int k = 0; k < n_points; ++k) {
      const Point& q = pts[static_cast<std::size_t>(k)];
      pyramid.sample(p.x() + q.dx, p.y() + q.dy, q.scale, 1.0f, row + O * k);
    }
    if (options.normalization == DescriptorNormalization::per_point) {
      const auto floor = static_cast<float>(options.norm_floor);
      for (int k = 0; k < 1 + Q * P; ++k) {
        Eigen::Map<Eigen::VectorXf> h(row + O * k, O);
        h /= std::max(h.norm(), floor);
      }
    }
    Eigen::Map<Eigen::VectorXf> d(row, C);
    float n = d.norm();
    if (n > 0) d /= n;
    if (options.normalization == DescriptorNormalization::global && n > 0) {
      d = d.cwiseMin(0.2f);
      n = d.norm();
      if (n > 0) d /= n;
    }
  }
}

/// The dense descriptors of one RoI of `image`, building a pyramid for it (use a GradientPyramid
/// and the overload above for several boxes of one image).
inline FeatureMatrix dense_descriptor(const ImageF& image, const RoiGrid& grid,
                                      const DenseDescriptorOptions& options = {}) {
  const GradientPyramid pyramid(image, options.orientations);
  FeatureMatrix out;
  dense_descriptor(pyramid, grid, options, out);
  return out;
}

}  // namespace badet::features
