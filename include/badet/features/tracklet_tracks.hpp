// Feature tracks of one object tracklet (paper "Inference"): match the RoI features of frame
// pairs (t, t + 1) and (t, t + tau), filter each pair with RANSAC, and partition the accepted
// matches into tracks with at most one feature per frame.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "badet/common/error.hpp"
#include "badet/features/matching.hpp"
#include "badet/features/roi.hpp"
#include "badet/features/tracks.hpp"
#include "badet/geometry/camera.hpp"

namespace badet::features {

/// One frame of a tracklet: its RoI grid and features (grid.size() x C), not owned.
struct RoiFrame {
  int frame = 0;                          ///< the caller's frame number (reported back only)
  RoiGrid grid;                           ///< box and H x W
  const FeatureMatrix* features = nullptr;
};

/// Options of the tracklet feature tracks. `is_valid` says what is wrong with them, if anything.
struct TrackletTrackOptions {
  int tau = 5;  ///< also match (t, t + tau) besides (t, t + 1); tau <= 1 matches adjacent frames only
  /// Matching; with `top_k_after_ransac` its k is applied to the RANSAC inliers instead of the
  /// raw matches (RANSAC then sees every mutual match).
  MatchOptions match{};
  bool top_k_after_ransac = true;
  /// With top_k_after_ransac: the top k ranks first the inliers that continue a track (one or
  /// both of their cells already in an accepted match of an earlier pair), by how many of their
  /// cells do, then by similarity. The k only bounds the problem's size; spending it on cells the
  /// tracklet already follows lengthens tracks instead of starting new 2-frame pieces at every
  /// pair (docs/features.md, "Track continuation").
  bool continue_tracks = true;
  MatchFilterOptions filter{};
  /// When positive, RANSAC's threshold is max(filter.ransac.threshold, threshold_cells times the
  /// smaller cell size of the pair): the cell centres quantise positions by half a cell.
  double threshold_cells = 0.5;
  int min_track_length = 2;
  /// Place each track's features off their cell centres by the sub-cell peaks of the
  /// similarities (subcell_offsets, FeatureTrackBuilder::build; needs match.mutual); off, or
  /// without mutual matching: cell centres.
  bool subcell = true;
  bool keep_matches = false;  ///< report each pair's accepted matches in the statistics

  bool is_valid(std::string* why = nullptr) const {
    auto fail = [&](const char* msg) {
      if (why != nullptr) *why = msg;
      return false;
    };
    if (tau < 1) return fail("tau must be >= 1");
    if (!match.is_valid(why) || !filter.is_valid(why)) return false;
    if (!(std::isfinite(threshold_cells) && threshold_cells >= 0)) return fail("threshold_cells must be finite and >= 0");
    if (min_track_length < 1) return fail("min_track_length must be >= 1");
    return true;
  }
};

/// One feature of a track: cell `cell` of input frame `frame` (an index into the input list),
/// at pixel position `px` (the cell centre, moved by the track's sub-cell offset when
/// TrackletTrackOptions::subcell).
struct TrackObservation {
  int frame = 0;
  int cell = 0;
  Eigen::Vector2d px = Eigen::Vector2d::Zero();
};

/// What was matched for one frame pair.
struct FramePairStats {
  int frame_a = 0, frame_b = 0;  ///< indices into the input list
  int matches = 0;               ///< matches given to RANSAC
  int inliers = 0;               ///< accepted (after the top-k when top_k_after_ransac)
  int ransac_inliers = 0;        ///< RANSAC's inliers (before that top-k)
  MatchModel model = MatchModel::none;
  int ransac_runs = 0;           ///< RANSAC runs tried (MatchFilterResult)
  long ransac_iterations = 0;    ///< samples drawn over those runs
  long ransac_refinements = 0;   ///< local optimisations over those runs
  std::vector<FeatureMatch> accepted;  ///< the accepted matches, when options.keep_matches
};

struct TrackletTrackStats {
  int pairs = 0, matches = 0, inliers = 0;
  int num_tracks = 0;
  double mean_length = 0;
  std::vector<FramePairStats> per_pair;
};

/// The tracks of one tracklet.
struct TrackletTracks {
  std::vector<std::vector<TrackObservation>> tracks;
  TrackletTrackStats stats;
};

/// Computes tracklet feature tracks; keeps every scratch buffer (similarity matrices, matches,
/// the track graph) between calls. Not thread-safe.
class TrackletTrackBuilder {
 public:
  explicit TrackletTrackBuilder(const TrackletTrackOptions& options = {}) : opt_(options), matcher_(unlimited(options)) {
    std::string why;
    const bool valid = opt_.is_valid(&why);
    badet::detail::require(valid, "TrackletTrackBuilder", why);
  }

  const TrackletTrackOptions& options() const { return opt_; }

  /// The tracks of the frames of one tracklet under camera `camera`. Throws std::invalid_argument
  /// on a null feature matrix, one whose row count differs from its grid's size, or differing
  /// channel counts.
  TrackletTracks run(std::span<const RoiFrame> frames, const PinholeCamera<double>& camera) {
    constexpr std::string_view where = "TrackletTrackBuilder::run";
    camera.validate(where);
    const int n = static_cast<int>(frames.size());
    graph_.clear();
    px_.resize(frames.size());
    on_track_.resize(frames.size());
    for (int f = 0; f < n; ++f) {
      const auto& fr = frames[static_cast<std::size_t>(f)];
      const std::string name = "frames[" + std::to_string(f) + "]";
      badet::detail::require(fr.features != nullptr, where, name + ".features must not be null");
      fr.grid.validate(where);
      badet::detail::require(fr.features->rows() == fr.grid.size(), where,
                             name + ".features must have grid.rows * grid.cols rows");
      badet::detail::require(fr.features->cols() == frames[0].features->cols(), where,
                             name + ".features must have as many channels as frames[0]");
      auto& px = px_[static_cast<std::size_t>(f)];
      px.resize(static_cast<std::size_t>(fr.grid.size()));
      for (int c = 0; c < fr.grid.size(); ++c) px[static_cast<std::size_t>(c)] = fr.grid.cell_center(c);
      on_track_[static_cast<std::size_t>(f)].assign(static_cast<std::size_t>(fr.grid.size()), 0);
      graph_.add_frame(fr.grid.size());
    }
    TrackletTracks out;
    auto& st = out.stats;
    for (int a = 0; a < n; ++a) {
      if (a + 1 < n) match_pair(frames, a, a + 1, camera, st);
      if (opt_.tau > 1 && a + opt_.tau < n) match_pair(frames, a, a + opt_.tau, camera, st);
    }
    const auto ft = graph_.build(opt_.min_track_length);
    st.num_tracks = ft.stats.num_tracks;
    st.mean_length = ft.stats.mean_length;
    out.tracks.reserve(ft.tracks.size());
    for (const auto& t : ft.tracks) {
      auto& track = out.tracks.emplace_back();
      track.reserve(t.size());
      for (const auto& node : t) {
        const auto& grid = frames[static_cast<std::size_t>(node.frame)].grid;
        track.push_back({node.frame, node.cell, grid.cell_point(node.cell, node.offset)});
      }
    }
    return out;
  }

  /// Matches one pair of frames as run() does (similarity, mutual nearest neighbours, sub-cell
  /// offsets, RANSAC, top k): the accepted matches in `accepted`, statistics returned
  /// (frame_a = 0, frame_b = 1).
  /// For callers that match pairs as frames arrive (badet::Pipeline keeps only recent features).
  /// `valid_a` / `valid_b`, when not empty, hold one flag per cell: cells flagged 0 (known to be
  /// off the object) take no part in matching, so a valid cell's nearest neighbour is the most
  /// similar valid cell. `on_track_a` / `on_track_b`, when not empty, hold one flag per cell
  /// saying it is in an accepted match of an earlier pair (TrackletTrackOptions::continue_tracks
  /// ranks by them); the accepted matches' cells are flagged on return, so a caller passes each
  /// frame's flags to every pair it is in. Throws
  /// std::invalid_argument like run() on features that do not fit their grids, or masks or flags
  /// of the wrong length.
  FramePairStats match_frames(const RoiFrame& fa, const RoiFrame& fb, const PinholeCamera<double>& camera,
                              std::vector<FeatureMatch>& accepted, std::span<const std::uint8_t> valid_a = {},
                              std::span<const std::uint8_t> valid_b = {}, std::span<std::uint8_t> on_track_a = {},
                              std::span<std::uint8_t> on_track_b = {}) {
    constexpr std::string_view where = "TrackletTrackBuilder::match_frames";
    camera.validate(where);
    const RoiFrame* f2[2] = {&fa, &fb};
    for (int i = 0; i < 2; ++i) {
      const auto& fr = *f2[i];
      const std::string name = i == 0 ? "fa" : "fb";
      badet::detail::require(fr.features != nullptr, where, name + ".features must not be null");
      fr.grid.validate(where);
      badet::detail::require(fr.features->rows() == fr.grid.size(), where,
                             name + ".features must have grid.rows * grid.cols rows");
      auto& px = pair_px_[static_cast<std::size_t>(i)];
      px.resize(static_cast<std::size_t>(fr.grid.size()));
      for (int c = 0; c < fr.grid.size(); ++c) px[static_cast<std::size_t>(c)] = fr.grid.cell_center(c);
    }
    badet::detail::require(fa.features->cols() == fb.features->cols(), where,
                           "fa.features and fb.features must have the same number of channels");
    badet::detail::require(valid_a.empty() || static_cast<int>(valid_a.size()) == fa.grid.size(), where,
                           "valid_a must be empty or have one flag per cell of fa");
    badet::detail::require(valid_b.empty() || static_cast<int>(valid_b.size()) == fb.grid.size(), where,
                           "valid_b must be empty or have one flag per cell of fb");
    badet::detail::require(on_track_a.empty() || static_cast<int>(on_track_a.size()) == fa.grid.size(), where,
                           "on_track_a must be empty or have one flag per cell of fa");
    badet::detail::require(on_track_b.empty() || static_cast<int>(on_track_b.size()) == fb.grid.size(), where,
                           "on_track_b must be empty or have one flag per cell of fb");
    FramePairStats ps =
        match_frames(fa, fb, camera, accepted, pair_px_[0], pair_px_[1], valid_a, valid_b, on_track_a, on_track_b);
    ps.frame_a = 0;
    ps.frame_b = 1;
    return ps;
  }

 private:
  static MatchOptions unlimited(const TrackletTrackOptions& o) {
    MatchOptions m = o.match;
    if (o.top_k_after_ransac) m.k = 0;
    return m;
  }

  void match_pair(std::span<const RoiFrame> frames, int a, int b, const PinholeCamera<double>& camera,
                  TrackletTrackStats& st) {
    const auto ua = static_cast<std::size_t>(a), ub = static_cast<std::size_t>(b);
    FramePairStats ps = match_frames(frames[ua], frames[ub], camera, accepted_, px_[ua], px_[ub], {}, {}, on_track_[ua],
                                     on_track_[ub]);
    ps.frame_a = a;
    ps.frame_b = b;
    for (const auto& m : accepted_) graph_.add_edge(a, m.cell_a, b, m.cell_b, m.similarity, m.offset);
    ++st.pairs;
    st.matches += ps.matches;
    st.inliers += ps.inliers;
    if (opt_.keep_matches) ps.accepted = accepted_;
    st.per_pair.push_back(std::move(ps));
  }

  FramePairStats match_frames(const RoiFrame& fa, const RoiFrame& fb, const PinholeCamera<double>& camera,
                              std::vector<FeatureMatch>& accepted, std::span<const Eigen::Vector2d> px_a,
                              std::span<const Eigen::Vector2d> px_b, std::span<const std::uint8_t> valid_a,
                              std::span<const std::uint8_t> valid_b, std::span<std::uint8_t> on_track_a,
                              std::span<std::uint8_t> on_track_b) {
    // Cells flagged off the object take no part in matching at all: the similarities, nearest
    // neighbours and softmax are those of the valid cells only (cell_a / cell_b mapped back).
    const FeatureMatrix& A = valid_rows(*fa.features, valid_a, sub_[0], index_[0]);
    const FeatureMatrix& B = valid_rows(*fb.features, valid_b, sub_[1], index_[1]);
    matches_.clear();
    if (A.rows() > 0 && B.rows() > 0) matcher_.match(A, B, matches_);
    for (auto& m : matches_) {
      if (!valid_a.empty()) m.cell_a = index_[0][static_cast<std::size_t>(m.cell_a)];
      if (!valid_b.empty()) m.cell_b = index_[1][static_cast<std::size_t>(m.cell_b)];
    }
    MatchFilterOptions filter = opt_.filter;
    if (opt_.threshold_cells > 0) {
      const double cell = std::min(fa.grid.cell_size(), fb.grid.cell_size());
      filter.ransac.threshold = std::max(filter.ransac.threshold, opt_.threshold_cells * cell);
    }
    const auto r = filter_matches_essential(matches_, px_a, px_b, camera, filter);
    accepted = r.inliers;
    if (opt_.top_k_after_ransac && opt_.match.k > 0 && static_cast<int>(accepted.size()) > opt_.match.k) {
      // How many of a match's cells are on a track already (0 without continue_tracks or flags).
      const auto continued = [&](const FeatureMatch& m) {
        if (!opt_.continue_tracks) return 0;
        return (on_track_a.empty() ? 0 : int{on_track_a[static_cast<std::size_t>(m.cell_a)] != 0}) +
               (on_track_b.empty() ? 0 : int{on_track_b[static_cast<std::size_t>(m.cell_b)] != 0});
      };
      std::stable_sort(accepted.begin(), accepted.end(), [&](const FeatureMatch& x, const FeatureMatch& y) {
        const int cx = continued(x), cy = continued(y);
        return cx != cy ? cx > cy : x.similarity > y.similarity;
      });
      accepted.resize(static_cast<std::size_t>(opt_.match.k));
    }
    for (const auto& m : accepted) {
      if (!on_track_a.empty()) on_track_a[static_cast<std::size_t>(m.cell_a)] = 1;
      if (!on_track_b.empty()) on_track_b[static_cast<std::size_t>(m.cell_b)] = 1;
    }
    // Only the kept matches need offsets; RANSAC runs on the cell centres.
    if (opt_.subcell && opt_.match.mutual) subcell_offsets(*fa.features, *fb.features, fa.grid, fb.grid, accepted);
    FramePairStats ps;
    ps.matches = static_cast<int>(matches_.size());
    ps.inliers = static_cast<int>(accepted.size());
    ps.ransac_inliers = static_cast<int>(r.inliers.size());
    ps.model = r.model;
    ps.ransac_runs = r.ransac_runs;
    ps.ransac_iterations = r.ransac_iterations;
    ps.ransac_refinements = r.ransac_refinements;
    return ps;
  }

  /// `features` itself when `valid` is empty, else its rows flagged valid copied into `sub` and
  /// their row numbers into `index`.
  static const FeatureMatrix& valid_rows(const FeatureMatrix& features, std::span<const std::uint8_t> valid,
                                         FeatureMatrix& sub, std::vector<int>& index) {
    if (valid.empty()) return features;
    index.clear();
    for (std::size_t c = 0; c < valid.size(); ++c)
      if (valid[c] != 0) index.push_back(static_cast<int>(c));
    sub.resize(static_cast<Eigen::Index>(index.size()), features.cols());
    for (std::size_t k = 0; k < index.size(); ++k) sub.row(static_cast<Eigen::Index>(k)) = features.row(index[k]);
    return sub;
  }

  TrackletTrackOptions opt_;
  Matcher matcher_;
  std::array<FeatureMatrix, 2> sub_;
  std::array<std::vector<int>, 2> index_;
  FeatureTrackBuilder graph_;
  std::vector<FeatureMatch> matches_;
  std::vector<std::vector<Eigen::Vector2d>> px_;
  std::vector<std::vector<std::uint8_t>> on_track_;  ///< run(): per frame, cells in an accepted match
  std::array<std::vector<Eigen::Vector2d>, 2> pair_px_;
  std::vector<FeatureMatch> accepted_;
};

}  // namespace badet::features
