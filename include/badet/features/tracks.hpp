// Feature tracks from pairwise matches (paper "Inference: feature tracking", after Dusmanu et al.
// 2020): a graph whose vertices are the (frame, cell) features and whose edges are accepted
// matches weighted by similarity, partitioned greedily in descending weight with union-find so
// that no track holds two features of one frame.
//
// Cost: sorting the E edges, then near-constant union-find per edge plus a merge of the two
// tracks' sorted frame lists (at most the number of frames each), O(E log E + E F) worst case.
// Edges with sub-cell offsets add one small dense least-squares solve per track (its length
// cubed).
#pragma once

#include <algorithm>
#include <array>
#include <cstdint>
#include <numeric>
#include <string>
#include <vector>

#include <Eigen/Cholesky>
#include <Eigen/Core>

#include "badet/common/error.hpp"

namespace badet::features {

/// A feature: cell `cell` of frame `frame`, and the sub-cell offset (cells; x: columns, y: rows)
/// of the track's point from that cell's centre (zero unless the edges carry offsets). Two nodes
/// are equal when frame and cell are.
struct TrackNode {
  int frame = 0;
  int cell = 0;
  Eigen::Vector2d offset = Eigen::Vector2d::Zero();
  friend bool operator==(const TrackNode& x, const TrackNode& y) { return x.frame == y.frame && x.cell == y.cell; }
};

/// What a build did.
struct TrackStats {
  int num_tracks = 0;         ///< tracks of at least min_length features
  double mean_length = 0;     ///< their mean number of features (frames)
  int max_length = 0;
  int num_edges = 0;          ///< edges added
  int edges_merged = 0;       ///< edges that joined two tracks
  int edges_conflicting = 0;  ///< edges dropped: joining would put two features of a frame in a track
  int edges_redundant = 0;    ///< edges inside one track already
};

/// The tracks (each sorted by frame) and statistics of a build.
struct FeatureTracks {
  std::vector<std::vector<TrackNode>> tracks;
  TrackStats stats;
};

/// Builds feature tracks from weighted matches. Usage: add_frame for each frame (its number of
/// cells), add_edge for each match, build(min_length). Reusable: clear() keeps the buffers.
class FeatureTrackBuilder {
 public:
  /// Removes every frame and edge, keeping the buffers.
  void clear() {
    frame_offset_.assign(1, 0);
    edges_.clear();
    has_offsets_ = false;
  }

  /// Adds a frame with `num_cells` features; returns its index (0, 1, ...).
  int add_frame(int num_cells) {
    badet::detail::require(num_cells >= 0, "FeatureTrackBuilder::add_frame", "num_cells must be >= 0");
    if (frame_offset_.empty()) frame_offset_.push_back(0);
    frame_offset_.push_back(frame_offset_.back() + num_cells);
    return num_frames() - 1;
  }

  int num_frames() const { return frame_offset_.empty() ? 0 : static_cast<int>(frame_offset_.size()) - 1; }
  int num_edges() const { return static_cast<int>(edges_.size()); }

  /// Adds a match between (frame_a, cell_a) and (frame_b, cell_b) of weight `weight` (higher is
  /// more similar), with the match's estimate `offset` = o_b - o_a of the sub-cell offsets of its
  /// point (FeatureMatch::offset). Throws std::invalid_argument for an unknown frame or cell,
  /// frame_a == frame_b, or a non-finite weight or offset.
  void add_edge(int frame_a, int cell_a, int frame_b, int cell_b, double weight,
                const Eigen::Vector2f& offset = Eigen::Vector2f::Zero()) {
    constexpr std::string_view where = "FeatureTrackBuilder::add_edge";
    badet::detail::require(frame_a != frame_b, where, "frame_a and frame_b must differ");
    badet::detail::require_finite(weight, where, "weight");
    badet::detail::require(offset.allFinite(), where, "offset must be finite");
    const int a = node(frame_a, cell_a, where, "a");
    const int b = node(frame_b, cell_b, where, "b");
    edges_.push_back({a, b, weight, static_cast<int>(edges_.size()), offset});
    has_offsets_ = has_offsets_ || !offset.isZero();
  }

  /// Partitions the graph: edges in descending weight (ties in insertion order) join their two
  /// tracks unless both hold a feature of the same frame. Returns the tracks of at least
  /// `min_length` features (>= 1), ordered by their first frame and cell. When edges carry
  /// offsets, each track's node offsets o are the least-squares fit of o_b - o_a to the offsets
  /// of all edges inside the track (tree and redundant ones), with sum(o) = 0 fixing the
  /// translation the differences leave free: the track's point is the mean of the points its
  /// cells' centres stand for.
  FeatureTracks build(int min_length = 2) {
    badet::detail::require(min_length >= 1, "FeatureTrackBuilder::build", "min_length must be >= 1");
    FeatureTracks out;
    const int n = frame_offset_.empty() ? 0 : frame_offset_.back();
    parent_.resize(static_cast<std::size_t>(n));
    std::iota(parent_.begin(), parent_.end(), 0);
    frames_.resize(static_cast<std::size_t>(n));
    for (int f = 0; f < num_frames(); ++f) {
      for (int v = frame_offset_[static_cast<std::size_t>(f)]; v < frame_offset_[static_cast<std::size_t>(f) + 1]; ++v) {
        frames_[static_cast<std::size_t>(v)].assign(1, f);
      }
    }
    std::sort(edges_.begin(), edges_.end(), [](const Edge& x, const Edge& y) {
      return x.weight > y.weight || (x.weight == y.weight && x.order < y.order);
    });
    out.stats.num_edges = static_cast<int>(edges_.size());
    for (const Edge& e : edges_) {
      int ra = find(e.a), rb = find(e.b);
      if (ra == rb) {
        ++out.stats.edges_redundant;
        continue;
      }
      auto& fa = frames_[static_cast<std::size_t>(ra)];
      auto& fb = frames_[static_cast<std::size_t>(rb)];
      if (intersects(fa, fb)) {
        ++out.stats.edges_conflicting;
        continue;
      }
      if (fa.size() < fb.size()) std::swap(ra, rb);
      auto& big = frames_[static_cast<std::size_t>(ra)];
      auto& small = frames_[static_cast<std::size_t>(rb)];
      merged_.resize(big.size() + small.size());
      std::merge(big.begin(), big.end(), small.begin(), small.end(), merged_.begin());
      big.swap(merged_);
      small.clear();
      parent_[static_cast<std::size_t>(rb)] = ra;
      ++out.stats.edges_merged;
    }
    // Collect: the members of each root, in vertex order (so frame order, then cell).
    track_of_.assign(static_cast<std::size_t>(n), -1);
    for (int v = 0; v < n; ++v) {
      const int r = find(v);
      if (static_cast<int>(frames_[static_cast<std::size_t>(r)].size()) < min_length) continue;
      int& t = track_of_[static_cast<std::size_t>(r)];
      if (t < 0) {
        t = static_cast<int>(out.tracks.size());
        out.tracks.emplace_back();
      }
      out.tracks[static_cast<std::size_t>(t)].push_back(to_node(v));
    }
    std::sort(out.tracks.begin(), out.tracks.end(), [](const auto& x, const auto& y) {
      return x.front().frame < y.front().frame || (x.front().frame == y.front().frame && x.front().cell < y.front().cell);
    });
    out.stats.num_tracks = static_cast<int>(out.tracks.size());
    long long total = 0;
    for (const auto& t : out.tracks) {
      total += static_cast<long long>(t.size());
      out.stats.max_length = std::max(out.stats.max_length, static_cast<int>(t.size()));
    }
    out.stats.mean_length = out.tracks.empty() ? 0.0 : static_cast<double>(total) / static_cast<double>(out.tracks.size());
    if (has_offsets_) fit_offsets(out.tracks);
    return out;
  }

 private:
  struct Edge {
    int a, b;
    double weight;
    int order;
    Eigen::Vector2f offset;
  };

  /// Per track: minimise sum over its edges |o_b - o_a - offset|^2 + |sum o|^2, whose normal
  /// matrix is the track graph's Laplacian plus 1 1^T (positive definite: a track is connected).
  void fit_offsets(std::vector<std::vector<TrackNode>>& tracks) {
    const int n = frame_offset_.back();
    slot_.assign(static_cast<std::size_t>(n), {-1, -1});
    for (std::size_t t = 0; t < tracks.size(); ++t) {
      for (std::size_t i = 0; i < tracks[t].size(); ++i) {
        const auto& nd = tracks[t][i];
        slot_[static_cast<std::size_t>(frame_offset_[static_cast<std::size_t>(nd.frame)] + nd.cell)] = {
            static_cast<int>(t), static_cast<int>(i)};
      }
    }
    inner_.clear();
    for (std::size_t e = 0; e < edges_.size(); ++e) {
      const auto sa = slot_[static_cast<std::size_t>(edges_[e].a)];
      const auto sb = slot_[static_cast<std::size_t>(edges_[e].b)];
      if (sa[0] >= 0 && sa[0] == sb[0]) inner_.push_back({sa[0], static_cast<int>(e)});
    }
    std::sort(inner_.begin(), inner_.end());
    for (std::size_t k = 0; k < inner_.size();) {
      const int t = inner_[k][0];
      auto& track = tracks[static_cast<std::size_t>(t)];
      const auto m = static_cast<Eigen::Index>(track.size());
      normal_.setOnes(m, m);
      rhs_.setZero(m, 2);
      for (; k < inner_.size() && inner_[k][0] == t; ++k) {
        const Edge& e = edges_[static_cast<std::size_t>(inner_[k][1])];
        const int u = slot_[static_cast<std::size_t>(e.a)][1], v = slot_[static_cast<std::size_t>(e.b)][1];
        normal_(u, u) += 1;
        normal_(v, v) += 1;
        normal_(u, v) -= 1;
        normal_(v, u) -= 1;
        const Eigen::RowVector2d d = e.offset.cast<double>().transpose();
        rhs_.row(v) += d;
        rhs_.row(u) -= d;
      }
      ldlt_.compute(normal_);
      const Eigen::MatrixX2d o = ldlt_.solve(rhs_);
      for (Eigen::Index i = 0; i < m; ++i) track[static_cast<std::size_t>(i)].offset = o.row(i).transpose();
    }
  }

  int node(int frame, int cell, std::string_view where, const char* which) const {
    badet::detail::require(frame >= 0 && frame < num_frames(), where,
                           std::string("frame_") + which + " must be a known frame, got " + std::to_string(frame));
    const int lo = frame_offset_[static_cast<std::size_t>(frame)];
    const int hi = frame_offset_[static_cast<std::size_t>(frame) + 1];
    badet::detail::require(cell >= 0 && cell < hi - lo, where,
                           std::string("cell_") + which + " must be in [0, " + std::to_string(hi - lo) + "), got " +
                               std::to_string(cell));
    return lo + cell;
  }

  TrackNode to_node(int v) const {
    const auto it = std::upper_bound(frame_offset_.begin(), frame_offset_.end(), v);
    const int f = static_cast<int>(it - frame_offset_.begin()) - 1;
    return {f, v - frame_offset_[static_cast<std::size_t>(f)]};
  }

  int find(int v) {
    while (parent_[static_cast<std::size_t>(v)] != v) {
      const int p = parent_[static_cast<std::size_t>(v)];
      parent_[static_cast<std::size_t>(v)] = parent_[static_cast<std::size_t>(p)];  // path halving
      v = parent_[static_cast<std::size_t>(v)];
    }
    return v;
  }

  static bool intersects(const std::vector<int>& x, const std::vector<int>& y) {
    auto i = x.begin(), j = y.begin();
    while (i != x.end() && j != y.end()) {
      if (*i == *j) return true;
      if (*i < *j) ++i;
      else ++j;
    }
    return false;
  }

  std::vector<int> frame_offset_{0};
  std::vector<Edge> edges_;
  bool has_offsets_ = false;
  std::vector<std::array<int, 2>> slot_, inner_;  ///< (track, position) per vertex; (track, edge)
  Eigen::MatrixXd normal_;
  Eigen::MatrixX2d rhs_;
  Eigen::LDLT<Eigen::MatrixXd> ldlt_;
  std::vector<int> parent_, track_of_, merged_;
  std::vector<std::vector<int>> frames_;
};

}  // namespace badet::features
