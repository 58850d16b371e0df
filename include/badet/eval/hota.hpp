// HOTA, Higher Order Tracking Accuracy (Luiten et al., "HOTA: A Higher Order Metric for
// Evaluating Multi-Object Tracking", IJCV 2021), computed as the paper's reference code
// (TrackEval, metrics/hota.py) computes it:
//   - per sequence, the alignment of every (ground-truth id, tracker id) pair over the whole
//     sequence, A(g, t) = sum_f S'(g, t) / (n_g + n_t - sum_f S'(g, t)) with the per-frame
//     similarity S normalised as S' = S / (row sum + column sum - S);
//   - per frame one optimal assignment maximising A(g, t) S(g, t); at each localisation threshold
//     alpha = 0.05, 0.10, ..., 0.95 its pairs with S >= alpha are the true positives;
//   - DetA = TP / (TP + FN + FP), AssA = sum over TPs of |TPA| / (|TPA| + |FNA| + |FPA|) / TP,
//     HOTA = sqrt(DetA AssA) per alpha, and the reported figures their mean over the 19 alphas.
// Sequences combine as in TrackEval: TP, FN and FP summed, AssA, AssRe, AssPr and LocA averaged
// with weights TP per alpha.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <limits>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "badet/common/error.hpp"
#include "badet/tracking/assignment.hpp"

namespace badet::eval {

/// The localisation thresholds alpha = 0.05 k, k = 1..19.
inline constexpr int kHotaAlphas = 19;

inline double hota_alpha(int k) { return 0.05 * static_cast<double>(k + 1); }

/// One frame: dense ids (0 <= id < the sequence's id counts) and the similarity (overlap in
/// [0, 1]) of every ground-truth box (rows) with every tracker box (columns).
struct HotaFrame {
  std::vector<int> gt_ids;
  std::vector<int> tracker_ids;
  Eigen::MatrixXd similarity;
};

struct HotaSequence {
  int num_gt_ids{0};
  int num_tracker_ids{0};
  std::vector<HotaFrame> frames;
};

/// HOTA and its parts, each the mean over the alphas, and per alpha.
struct HotaResult {
  double hota{0}, deta{0}, assa{0}, detre{0}, detpr{0}, assre{0}, asspr{0}, loca{0};
  std::array<double, kHotaAlphas> hota_alpha{}, deta_alpha{}, assa_alpha{};
  std::array<long, kHotaAlphas> tp{}, fn{}, fp{};
};

/// Accumulates sequences; result() combines them.
class HotaAccumulator {
 public:
  /// Adds one sequence. Throws std::invalid_argument for ids out of range, a similarity of the
  /// wrong shape, or one that is not finite in [0, 1].
  void add(const HotaSequence& seq) {
    validate(seq);
    const auto ng = static_cast<Eigen::Index>(seq.num_gt_ids);
    const auto nt = static_cast<Eigen::Index>(seq.num_tracker_ids);
    Eigen::VectorXd gt_count = Eigen::VectorXd::Zero(ng), tracker_count = Eigen::VectorXd::Zero(nt);
    Eigen::MatrixXd potential = Eigen::MatrixXd::Zero(ng, nt);
    for (const auto& f : seq.frames) {
      const Eigen::MatrixXd& S = f.similarity;
      const Eigen::VectorXd row_sum = S.rowwise().sum();
      const Eigen::RowVectorXd col_sum = S.colwise().sum();
      for (Eigen::Index i = 0; i < S.rows(); ++i) {
        for (Eigen::Index j = 0; j < S.cols(); ++j) {
          const double denom = row_sum[i] + col_sum[j] - S(i, j);
          if (denom > std::numeric_limits<double>::epsilon()) {
            potential(f.gt_ids[static_cast<std::size_t>(i)], f.tracker_ids[static_cast<std::size_t>(j)]) += S(i, j) / denom;
          }
        }
      }
      for (int g : f.gt_ids) gt_count[g] += 1;
      for (int t : f.tracker_ids) tracker_count[t] += 1;
    }
    Eigen::MatrixXd alignment(ng, nt);
    for (Eigen::Index g = 0; g < ng; ++g) {
      for (Eigen::Index t = 0; t < nt; ++t) {
        const double denom = gt_count[g] + tracker_count[t] - potential(g, t);
        alignment(g, t) = denom > 0 ? potential(g, t) / denom : 0;
      }
    }

    Sums s;
    std::vector<Eigen::MatrixXd> matches(kHotaAlphas, Eigen::MatrixXd::Zero(ng, nt));
    Eigen::MatrixXd cost;
    for (const auto& f : seq.frames) {
      const auto nfg = static_cast<long>(f.gt_ids.size());
      const auto nft = static_cast<long>(f.tracker_ids.size());
      if (nfg == 0 || nft == 0) {
        for (int a = 0; a < kHotaAlphas; ++a) {
          s.fn[a] += nfg;
          s.fp[a] += nft;
        }
        continue;
      }
      cost.resize(f.similarity.rows(), f.similarity.cols());
      for (Eigen::Index i = 0; i < cost.rows(); ++i) {
        for (Eigen::Index j = 0; j < cost.cols(); ++j) {
          cost(i, j) = -alignment(f.gt_ids[static_cast<std::size_t>(i)], f.tracker_ids[static_cast<std::size_t>(j)]) *
                       f.similarity(i, j);
        }
      }
      solver_.solve(cost, 0.0, tracking::AssignmentMethod::optimal, pairs_);
      for (int a = 0; a < kHotaAlphas; ++a) {
        const double alpha = hota_alpha(a) - std::numeric_limits<double>::epsilon();
        long n = 0;
        for (const auto& p : pairs_) {
          const double sim = f.similarity(p.row, p.col);
          if (sim < alpha) continue;
          ++n;
          s.loc[a] += sim;
          matches[static_cast<std::size_t>(a)](f.gt_ids[static_cast<std::size_t>(p.row)],
                                               f.tracker_ids[static_cast<std::size_t>(p.col)]) += 1;
        }
        s.tp[a] += n;
        s.fn[a] += nfg - n;
        s.fp[a] += nft - n;
      }
    }
    for (int a = 0; a < kHotaAlphas; ++a) {
      const Eigen::MatrixXd& m = matches[static_cast<std::size_t>(a)];
      double ass = 0, re = 0, pr = 0;
      for (Eigen::Index g = 0; g < ng; ++g) {
        for (Eigen::Index t = 0; t < nt; ++t) {
          const double c = m(g, t);
          if (c == 0) continue;
          ass += c * c / std::max(1.0, gt_count[g] + tracker_count[t] - c);
          re += c * c / std::max(1.0, gt_count[g]);
          pr += c * c / std::max(1.0, tracker_count[t]);
        }
      }
      // TrackEval combines sequences by weighting each one's AssA = ass / max(1, TP) (and AssRe,
      // AssPr, LocA = loc / TP) with its TP: the weighted sum is the sum of `ass` (a sequence
      // without TP has none), so the sums carry over as they are.
      total_.tp[a] += s.tp[a];
      total_.fn[a] += s.fn[a];
      total_.fp[a] += s.fp[a];
      total_.ass[a] += ass;
      total_.re[a] += re;
      total_.pr[a] += pr;
      total_.loc[a] += s.loc[a];
    }
  }

  HotaResult result() const {
    HotaResult r;
    for (int a = 0; a < kHotaAlphas; ++a) {
      const double tp = static_cast<double>(total_.tp[a]);
      const double fn = static_cast<double>(total_.fn[a]);
      const double fp = static_cast<double>(total_.fp[a]);
      const double deta = tp / std::max(1.0, tp + fn + fp);
      const double assa = total_.ass[a] / std::max(1.0, tp);
      const double loca = std::max(1e-10, total_.loc[a]) / std::max(1e-10, tp);
      r.tp[a] = total_.tp[a];
      r.fn[a] = total_.fn[a];
      r.fp[a] = total_.fp[a];
      r.deta_alpha[a] = deta;
      r.assa_alpha[a] = assa;
      r.hota_alpha[a] = std::sqrt(deta * assa);
      r.hota += r.hota_alpha[a] / kHotaAlphas;
      r.deta += deta / kHotaAlphas;
      r.assa += assa / kHotaAlphas;
      r.detre += tp / std::max(1.0, tp + fn) / kHotaAlphas;
      r.detpr += tp / std::max(1.0, tp + fp) / kHotaAlphas;
      r.assre += total_.re[a] / std::max(1.0, tp) / kHotaAlphas;
      r.asspr += total_.pr[a] / std::max(1.0, tp) / kHotaAlphas;
      r.loca += loca / kHotaAlphas;
    }
    return r;
  }

 private:
  struct Sums {
    std::array<long, kHotaAlphas> tp{}, fn{}, fp{};
    std::array<double, kHotaAlphas> loc{}, ass{}, re{}, pr{};
  };

  static void validate(const HotaSequence& seq) {
    constexpr std::string_view where = "HotaAccumulator::add";
    badet::detail::require(seq.num_gt_ids >= 0 && seq.num_tracker_ids >= 0, where, "id counts must be >= 0");
    for (std::size_t k = 0; k < seq.frames.size(); ++k) {
      const auto& f = seq.frames[k];
      const std::string p = "frames[" + std::to_string(k) + "].";
      for (int g : f.gt_ids) badet::detail::require(g >= 0 && g < seq.num_gt_ids, where, p + "gt_ids out of range");
      for (int t : f.tracker_ids) {
        badet::detail::require(t >= 0 && t < seq.num_tracker_ids, where, p + "tracker_ids out of range");
      }
      badet::detail::require(f.similarity.rows() == static_cast<Eigen::Index>(f.gt_ids.size()) &&
                                 f.similarity.cols() == static_cast<Eigen::Index>(f.tracker_ids.size()),
                             where, p + "similarity must be gt_ids x tracker_ids");
      const bool in_range = (f.similarity.array() >= 0).all() && (f.similarity.array() <= 1).all();
      badet::detail::require(in_range, where, p + "similarity must be in [0, 1] (and not NaN)");
    }
  }

  Sums total_;
  tracking::LinearAssignment<double> solver_;
  std::vector<tracking::AssignmentPair> pairs_;
};

/// HOTA of one sequence.
inline HotaResult evaluate_hota(const HotaSequence& seq) {
  HotaAccumulator acc;
  acc.add(seq);
  return acc.result();
}

}  // namespace badet::eval
