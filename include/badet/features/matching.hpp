// Dense matching of two RoI feature matrices (paper Sec. 4.2 and Sec. 4.4 "Dense feature matching"): the correspondence
// map C = A B^T of inner products of the features (paper Eq. 5, one Eigen matrix product), its
// softmax over the target cells (paper Eq. 6), mutual nearest neighbours, and the top-k pairs;
// then RANSAC outlier filtering with the essential matrix (intrinsics known), the fundamental
// matrix as a fallback (badet/ransac/).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <span>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "badet/common/error.hpp"
#include "badet/features/roi.hpp"
#include "badet/geometry/camera.hpp"
#include "badet/ransac/essential.hpp"
#include "badet/ransac/fundamental.hpp"
#include "badet/ransac/upright_essential.hpp"

namespace badet::features {

/// One correspondence between cell `cell_a` of the first RoI and `cell_b` of the second.
struct FeatureMatch {
  int cell_a = 0;
  int cell_b = 0;
  float similarity = 0;   ///< C[a, b], the inner product of the two features
  float probability = 0;  ///< softmax over the second RoI's cells, exp(C[a, b] / T) / sum_b' exp(C[a, b'] / T)
  /// Sub-cell displacement o_b - o_a in cells (x: columns, y: rows) of the point the match stands
  /// for, where o is its offset from the cell centre in each RoI; zero unless set by
  /// `subcell_offsets`.
  Eigen::Vector2f offset = Eigen::Vector2f::Zero();
};

/// Options of `match_features`. `is_valid` says what is wrong with them, if anything.
struct MatchOptions {
  int k = 50;                 ///< keep the k most similar pairs (0: all)
  bool mutual = true;         ///< keep only mutual nearest neighbours
  float min_similarity = 0;   ///< drop pairs less similar than this
  /// Lowe's ratio test on feature distances: drop a pair whose distance to the best target is
  /// more than max_ratio times the distance to the second best (1: off). For unit features
  /// |a - b|^2 = 2 - 2 C[a, b].
  float max_ratio = 1;
  float temperature = 0.1f;   ///< T of the softmax over C / T (badet's; the paper's Eq. 6 has none)
  /// Set each match's softmax `probability` (paper Eq. 6): a pass over its row of C with an exp
  /// per cell. False leaves it 0, for callers that use the similarity only (the pipeline).
  bool probabilities = true;

  bool is_valid(std::string* why = nullptr) const {
    auto fail = [&](const char* msg) {
      if (why != nullptr) *why = msg;
      return false;
    };
    if (k < 0) return fail("k must be >= 0");
    if (!std::isfinite(min_similarity)) return fail("min_similarity must be finite");
    if (!(max_ratio > 0 && max_ratio <= 1)) return fail("max_ratio must be in (0, 1]");
    if (!(std::isfinite(temperature) && temperature > 0)) return fail("temperature must be finite and positive");
    return true;
  }
};

/// Matches RoI features; holds the similarity matrix and the other scratch buffers, so that
/// repeated calls on RoIs of the same sizes allocate nothing but the returned matches. Not
/// thread-safe (use one per thread).
class Matcher {
 public:
  explicit Matcher(const MatchOptions& options = {}) : opt_(options) {
    std::string why;
    const bool valid = opt_.is_valid(&why);
    badet::detail::require(valid, "Matcher", why);
  }

  const MatchOptions& options() const { return opt_; }

  /// The matches of the rows of `a` (Na x C) to the rows of `b` (Nb x C), most similar first.
  /// Rows are expected to be L2-normalised (the inner product is then the cosine similarity).
  /// Throws std::invalid_argument on empty inputs, different channel counts or non-finite values.
  void match(const FeatureMatrix& a, const FeatureMatrix& b, std::vector<FeatureMatch>& out) {
    constexpr std::string_view where = "Matcher::match";
    badet::detail::require(a.rows() > 0 && b.rows() > 0 && a.cols() > 0, where, "a and b must not be empty");
    badet::detail::require(a.cols() == b.cols(), where,
                           "a and b must have the same number of channels, got " + std::to_string(a.cols()) +
                               " and " + std::to_string(b.cols()));
    badet::detail::require(a.rows() < (Eigen::Index{1} << 24), where, "a must have fewer than 2^24 rows");
    const auto na = static_cast<int>(a.rows()), nb = static_cast<int>(b.rows());
    S_.resize(na, nb);
    S_.noalias() = a * b.transpose();  // paper Eq. 5
    // A NaN or infinite feature makes its whole row (column) of C non-finite (inf * 0 is NaN,
    // and no sum with a NaN or an inf is finite), so one check on C covers a and b; they are
    // searched only to name the culprit.
    if (!all_finite(S_)) {
      badet::detail::require(all_finite(a), where, "a must be finite");
      badet::detail::require(all_finite(b), where, "b must be finite");
      badet::detail::require(false, where, "the inner products of a and b overflow float");
    }
    // Row and column maxima by Eigen's vectorised reductions; a row's nearest neighbour is the
    // first column holding its maximum, a column's the first row holding its maximum.
    row_max_ = S_.rowwise().maxCoeff();
    if (opt_.mutual) {
      col_max_ = S_.colwise().maxCoeff();
      // The first row at each column's maximum, by one streaming pass from the last row up (a
      // strided search down each column would miss the cache on large grids). Row numbers are
      // held as floats (exact below 2^24, checked above) so that the select is one vectorised
      // blend.
      col_arg_.setConstant(nb, 0.0f);
      float* first = col_arg_.data();
      const float* cm = col_max_.data();
      for (int i = na - 1; i >= 0; --i) {
        const float* s = S_.row(i).data();
        const auto fi = static_cast<float>(i);
        for (int j = 0; j < nb; ++j) first[j] = s[j] == cm[j] ? fi : first[j];
      }
    }
    out.clear();
    const float r2 = opt_.max_ratio * opt_.max_ratio;
    for (int i = 0; i < na; ++i) {
      const float* s = S_.row(i).data();
      const float b1 = row_max_(i);
      int j = 0;
      while (s[j] != b1) ++j;
      if (opt_.mutual && col_arg_(j) != static_cast<float>(i)) continue;
      if (b1 < opt_.min_similarity) continue;
      if (opt_.max_ratio < 1 && nb > 1) {
        float b2 = -std::numeric_limits<float>::infinity();  // the best of the other columns
        for (int c = 0; c < nb; ++c)
          if (c != j) b2 = std::max(b2, s[c]);
        const float d1 = std::max(0.0f, 2 - 2 * b1), d2 = std::max(0.0f, 2 - 2 * b2);
        if (d1 > r2 * d2) continue;
      }
      out.push_back({i, j, b1, 0.0f});
    }
    std::stable_sort(out.begin(), out.end(),
                     [](const FeatureMatch& x, const FeatureMatch& y) { return x.similarity > y.similarity; });
    if (opt_.k > 0 && static_cast<int>(out.size()) > opt_.k) out.resize(static_cast<std::size_t>(opt_.k));
    // Paper Eq. 6 for the kept rows: the softmax of C[a, :] / T at the match, max-shifted so that
    // every term is in (0, 1] and the sum in [1, nb]: float (Eigen's vectorised exp) is enough.
    if (!opt_.probabilities) return;
    const float inv_t = 1.0f / opt_.temperature;
    for (auto& m : out) {
      const float mx = S_(m.cell_a, m.cell_b);  // the row's maximum: cell_b is its nearest neighbour
      m.probability = 1.0f / ((S_.row(m.cell_a).array() - mx) * inv_t).exp().sum();
    }
  }

  std::vector<FeatureMatch> match(const FeatureMatrix& a, const FeatureMatrix& b) {
    std::vector<FeatureMatch> out;
    match(a, b, out);
    return out;
  }

  /// The correspondence map C of the last call (Na x Nb).
  const FeatureMatrix& similarity() const { return S_; }

 private:
  /// Whether every entry is finite, by one vectorised reduction: the largest magnitude with NaN
  /// propagated (Eigen's allFinite runs element by element, as long as the product here).
  static bool all_finite(const FeatureMatrix& x) {
    return x.array().abs().template maxCoeff<Eigen::PropagateNaN>() <= std::numeric_limits<float>::max();
  }

  MatchOptions opt_;
  FeatureMatrix S_;
  Eigen::VectorXf row_max_;
  Eigen::RowVectorXf col_max_;
  Eigen::RowVectorXf col_arg_;  ///< the first row at each column's maximum, as a float
};

namespace detail {

/// The vertex of the parabola through (-1, l), (0, c), (1, r), for a centre c >= l, r: in
/// [-1/2, 1/2]; 0 when the three are flat.
inline float parabola_peak(float l, float c, float r) {
  const float curvature = l - 2 * c + r;
  if (!(curvature < 0)) return 0.0f;
  return std::clamp(0.5f * (l - r) / curvature, -0.5f, 0.5f);
}

/// The sub-cell peak, in cells, of `score(cell)` over an H x W grid around its maximum at `cell`
/// (a parabola along each axis through the cell and its two neighbours; 0 on a grid edge).
template <class Score>
Eigen::Vector2f grid_peak(int cell, int rows, int cols, Score&& score) {
  const int r = cell / cols, c = cell % cols;
  const float s0 = score(cell);
  Eigen::Vector2f d = Eigen::Vector2f::Zero();
  if (c > 0 && c + 1 < cols) d.x() = parabola_peak(score(cell - 1), s0, score(cell + 1));
  if (r > 0 && r + 1 < rows) d.y() = parabola_peak(score(cell - cols), s0, score(cell + cols));
  return d;
}

/// subcell_offsets with the similarity of cells (i, j) from `score(i, j)`.
template <class Score>
void subcell_offsets_from(Score&& score, const RoiGrid& grid_a, const RoiGrid& grid_b, std::span<FeatureMatch> matches,
                          std::string_view where) {
  for (auto& m : matches) {
    badet::detail::require(m.cell_a >= 0 && m.cell_a < grid_a.size() && m.cell_b >= 0 && m.cell_b < grid_b.size(),
                           where, "a match is outside the grids");
    const Eigen::Vector2f d_b = grid_peak(m.cell_b, grid_b.rows, grid_b.cols, [&](int j) { return score(m.cell_a, j); });
    const Eigen::Vector2f d_a = grid_peak(m.cell_a, grid_a.rows, grid_a.cols, [&](int i) { return score(i, m.cell_b); });
    m.offset = 0.5f * (d_b - d_a);
  }
}

}  // namespace detail

/// Sets the sub-cell `offset` of mutual nearest-neighbour matches from their correspondence map
/// S (grid_a.size() x grid_b.size(), Matcher::similarity()). The feature of cell_a peaks in the
/// second RoI at cell_b + d_b (a parabola through cell_b and its neighbours along each axis of
/// row cell_a of S), and that of cell_b in the first RoI at cell_a + d_a (column cell_b): the
/// point at cell_a's centre sits d_b off cell_b's, the point at cell_b's centre d_a off cell_a's,
/// so the match estimates o_b - o_a = (d_b - d_a) / 2 for one point seen in both. Descriptors
/// that vary smoothly across cells (RoIAlign samples bilinearly) make the peak meaningful below
/// the cell size; the cell centres alone quantise positions by up to half a cell. Throws
/// std::invalid_argument when S does not fit the grids or a match is outside them.
inline void subcell_offsets(const FeatureMatrix& S, const RoiGrid& grid_a, const RoiGrid& grid_b,
                            std::span<FeatureMatch> matches) {
  constexpr std::string_view where = "subcell_offsets";
  badet::detail::require(S.rows() == grid_a.size() && S.cols() == grid_b.size(), where,
                         "S must be grid_a.size() x grid_b.size()");
  detail::subcell_offsets_from([&](int i, int j) { return S(i, j); }, grid_a, grid_b, matches, where);
}

/// The same from the features themselves (`a`: grid_a.size() x C, `b`: grid_b.size() x C), each
/// similarity a.row(i) . b.row(j) computed when needed: for callers that matched a subset of the
/// cells, so that no full S exists. Throws std::invalid_argument when the features do not fit
/// the grids or a match is outside them.
inline void subcell_offsets(const FeatureMatrix& a, const FeatureMatrix& b, const RoiGrid& grid_a,
                            const RoiGrid& grid_b, std::span<FeatureMatch> matches) {
  constexpr std::string_view where = "subcell_offsets";
  badet::detail::require(a.rows() == grid_a.size() && b.rows() == grid_b.size() && a.cols() == b.cols(), where,
                         "a and b must have grid_a.size() and grid_b.size() rows and the same channels");
  detail::subcell_offsets_from([&](int i, int j) { return a.row(i).dot(b.row(j)); }, grid_a, grid_b, matches, where);
}

/// One-shot matching with fresh buffers; see Matcher::match.
inline std::vector<FeatureMatch> match_features(const FeatureMatrix& a, const FeatureMatrix& b,
                                                const MatchOptions& options = {}) {
  Matcher m(options);
  return m.match(a, b);
}

/// Options of the RANSAC filter. `is_valid` says what is wrong with them, if anything.
struct MatchFilterOptions {
  /// RANSAC options; `threshold` is the Sampson distance in pixels for both models.
  ransac::RansacOptions ransac{};
  /// The relative rotation of the object between the two frames is about the camera's y axis
  /// (yaw-only object and ego motion seen by a level camera; OBA's default yaw_only pose model):
  /// RANSAC with the 3-point upright essential matrix (ransac/upright_essential.hpp), and the
  /// 5-point one only when that finds no model. False: the 5-point solver for any rotation.
  bool upright = true;
  /// Fall back to the fundamental matrix (7-point, needs 8 matches) when the essential matrix
  /// finds no model.
  bool fundamental_fallback = true;
  /// Use the similarity of the matches as PROSAC's quality order.
  bool prosac = true;
  /// Reject a model (accept nothing) whose inliers are fewer than this fraction of the matches:
  /// a 5-parameter model fitted to the matches of a small RoI explains a share of random
  /// matches too, so a low inlier ratio means the model explains mostly chance.
  double min_inlier_ratio = 0.2;

  MatchFilterOptions() { ransac.threshold = 2.0; }

  bool is_valid(std::string* why = nullptr) const {
    if (!(min_inlier_ratio >= 0 && min_inlier_ratio <= 1)) {
      if (why != nullptr) *why = "min_inlier_ratio must be in [0, 1]";
      return false;
    }
    return ransac.is_valid(why);
  }
};

/// Which model accepted the matches.
enum class MatchModel { none, essential, fundamental };

/// The outcome of the RANSAC filter.
struct MatchFilterResult {
  std::vector<FeatureMatch> inliers;       ///< the accepted matches, in input order
  std::vector<std::uint8_t> inlier_mask;   ///< one entry per input match
  MatchModel model = MatchModel::none;
  ransac::RelativePose pose{};             ///< when model == essential: p_b = R p_a + t, |t| = 1
  Eigen::Matrix3d F = Eigen::Matrix3d::Zero();  ///< px_b^T F px_a = 0 (both models)
  ransac::RansacStats stats{};             ///< the last RANSAC run's
  int ransac_runs = 0;                     ///< RANSAC runs tried (upright, 5-point, fundamental)
  long ransac_iterations = 0;              ///< samples drawn over those runs
  long ransac_refinements = 0;             ///< local optimisations over those runs
  bool ok() const { return model != MatchModel::none; }
};

/// Filters matches with RANSAC: the essential matrix of the pixel positions px_a[cell_a] and
/// px_b[cell_b] (the cells' pixel positions of the two RoIs, for example RoiGrid::cell_center)
/// for the intrinsics `camera` (at least 5 matches: 3-point upright when `upright`, 5-point
/// otherwise or when that finds no model), else the fundamental matrix when
/// `fundamental_fallback` (at least 8). No model: every match rejected. Throws
/// std::invalid_argument on a cell index outside px_a / px_b, non-finite positions, a bad camera
/// or bad options.
inline MatchFilterResult filter_matches_essential(std::span<const FeatureMatch> matches,
                                                  std::span<const Eigen::Vector2d> px_a,
                                                  std::span<const Eigen::Vector2d> px_b,
                                                  const PinholeCamera<double>& camera,
                                                  const MatchFilterOptions& options = {}) {
  constexpr std::string_view where = "filter_matches_essential";
  std::string why;
  const bool valid = options.is_valid(&why);
  badet::detail::require(valid, where, "options: " + why);
  camera.validate(where);
  const std::size_t n = matches.size();
  std::vector<Eigen::Vector2d> x1(n), x2(n);
  std::vector<double> quality(options.prosac ? n : 0);
  for (std::size_t i = 0; i < n; ++i) {
    const auto& m = matches[i];
    badet::detail::require(m.cell_a >= 0 && static_cast<std::size_t>(m.cell_a) < px_a.size(), where,
                           "matches[" + std::to_string(i) + "].cell_a is outside px_a");
    badet::detail::require(m.cell_b >= 0 && static_cast<std::size_t>(m.cell_b) < px_b.size(), where,
                           "matches[" + std::to_string(i) + "].cell_b is outside px_b");
    x1[i] = px_a[static_cast<std::size_t>(m.cell_a)];
    x2[i] = px_b[static_cast<std::size_t>(m.cell_b)];
    if (options.prosac) quality[i] = m.similarity;
  }
  MatchFilterResult out;
  out.inlier_mask.assign(n, 0);
  auto count_run = [&](const ransac::RansacStats& st) {
    out.stats = st;
    ++out.ransac_runs;
    out.ransac_iterations += st.iterations;
    out.ransac_refinements += st.refinements;
  };
  auto take_essential = [&](const ransac::TwoViewResult<ransac::RelativePose>& r) {
    count_run(r.stats);
    if (!r.ok()) return;
    out.model = MatchModel::essential;
    out.pose = r.model;
    const Eigen::Matrix3d Kinv = camera.K().inverse();
    out.F = Kinv.transpose() * r.model.E * Kinv;
    out.inlier_mask = r.inlier_mask;
  };
  // At least 5 matches for either model: fewer leave the upright model (3-point samples) too
  // little support beyond its sample to accept anything.
  if (options.upright && n >= 5) {
    take_essential(ransac::find_upright_essential(x1, x2, camera, camera, options.ransac, quality));
  }
  if (!out.ok() && n >= 5) take_essential(ransac::find_essential(x1, x2, camera, camera, options.ransac, quality));
  if (!out.ok() && options.fundamental_fallback && n >= 8) {
    const auto r = ransac::find_fundamental(x1, x2, options.ransac, quality);
    count_run(r.stats);
    if (r.ok()) {
      out.model = MatchModel::fundamental;
      out.F = r.model;
      out.inlier_mask = r.inlier_mask;
    }
  }
  const auto kept = static_cast<double>(std::count(out.inlier_mask.begin(), out.inlier_mask.end(), std::uint8_t{1}));
  if (out.ok() && kept < options.min_inlier_ratio * static_cast<double>(n)) {
    out.model = MatchModel::none;
    out.inlier_mask.assign(n, 0);
  }
  for (std::size_t i = 0; i < n; ++i) {
    if (out.inlier_mask[i] != 0) out.inliers.push_back(matches[i]);
  }
  return out;
}

/// The symmetric epipolar distance (pixels) of a correspondence under F (x_b^T F x_a = 0): the
/// mean of the distances of each point to the other's epipolar line. Infinity when a line is
/// undefined.
inline double epipolar_distance(const Eigen::Matrix3d& F, const Eigen::Vector2d& x_a, const Eigen::Vector2d& x_b) {
  const Eigen::Vector3d la = F * x_a.homogeneous();               // line in image b
  const Eigen::Vector3d lb = F.transpose() * x_b.homogeneous();   // line in image a
  const double e = x_b.homogeneous().dot(la);
  const double na = la.head<2>().norm(), nb = lb.head<2>().norm();
  if (!(na > 0) || !(nb > 0)) return std::numeric_limits<double>::infinity();
  return 0.5 * (std::abs(e) / na + std::abs(e) / nb);
}

}  // namespace badet::features
