// The confidence of a box the pipeline outputs after OBA. A refined box is not the box the
// detector scored: the first-stage score ranks the first-stage box's quality, while OBA moved the
// box by what the keypoints say. The confidence is a small logistic model of the probability that
// the box overlaps its object by IoU >= 0.7 (the AP70 criterion), fitted on training sequences
// only (scripts/fit_confidence.py), from evidence the pipeline has for every box. See
// docs/pipeline.md, "Box confidence".
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <string>

namespace badet {

/// What the pipeline knows about one box of the OBA stage.
struct BoxEvidence {
  double score{0};         ///< the detector's first-stage score, in (0, 1)
  bool accepted{false};    ///< its tracklet was refined by OBA and passed the acceptance test
  int observations{0};     ///< OBA keypoint observations in its frame
  int tracklet_frames{1};  ///< frames of its tracklet
  /// The depth standard deviation of OBA's prior on this box (the detection's own, else OBA's
  /// default at its depth), metres: how strongly the detection held the refined depth.
  double sigma_z{1};
  /// |z_refined - z_first_stage| / sigma_z: how far OBA moved the box in depth, in those
  /// standard deviations.
  double depth_shift{0};
};

/// p = sigmoid(w . phi), phi = (1, logit s, a, a logit s, a log(1 + observations), a depth_shift,
/// a log(tracklet_frames), a log(sigma_z)) with s the first-stage score and a = 1 for an accepted
/// OBA box, else 0. So the boxes OBA did not replace are ranked by their score alone (a monotone recalibration
/// of it), and the replaced ones by their score and the OBA evidence. `enabled` false returns the
/// first-stage score unchanged.
struct ConfidenceModel {
  static constexpr int num_features = 8;
  using Weights = std::array<double, num_features>;
  bool enabled{true};
  /// The OBA stage's: s is the box's own first-stage score.
  Weights weights{};
  /// The rescoring stage's (and interpolation's): s is the rescored first-stage score (the
  /// tracklet rule of RescoreOptions), a less noisy input than one frame's score, so it has its
  /// own fit.
  Weights rescored_weights{};

  /// The first-stage score unchanged (the pipeline before the confidence existed).
  static ConfidenceModel none() {
    ConfidenceModel m;
    m.enabled = false;
    return m;
  }

  static std::array<double, num_features> features(const BoxEvidence& e) {
    // Scores at 0 or 1 would give an infinite logit; a network's sigmoid output is never there,
    // and the clamp keeps a hand-made one finite.
    const double s = std::min(std::max(e.score, 1e-6), 1 - 1e-6);
    const double l = std::log(s / (1 - s));
    const double a = e.accepted ? 1.0 : 0.0;
    return {1.0,
            l,
            a,
            a * l,
            a * std::log1p(std::max(e.observations, 0)),
            a * e.depth_shift,
            a * std::log(std::max(e.tracklet_frames, 1)),
            a * std::log(std::max(e.sigma_z, 1e-6))};
  }

  /// The OBA stage's confidence (e.score: the first-stage score).
  double confidence(const BoxEvidence& e) const { return enabled ? logistic(weights, e) : e.score; }
  /// The rescoring stage's confidence (e.score: the rescored first-stage score).
  double rescored_confidence(const BoxEvidence& e) const { return enabled ? logistic(rescored_weights, e) : e.score; }

  bool is_valid(std::string* why = nullptr) const {
    for (const auto* ws : {&weights, &rescored_weights}) {
      for (const double w : *ws) {
        if (!std::isfinite(w)) {
          if (why != nullptr) *why = "confidence weights must be finite";
          return false;
        }
      }
    }
    return true;
  }

 private:
  static double logistic(const Weights& w, const BoxEvidence& e) {
    const auto phi = features(e);
    double z = 0;
    for (std::size_t k = 0; k < phi.size(); ++k) z += w[k] * phi[k];
    // A probability strictly inside (0, 1): beyond |z| of about 37 the logistic rounds to 1 (and
    // beyond 745 to 0) in double; those boxes keep the nearest value inside, tied as they were.
    const double p = 1 / (1 + std::exp(-z));
    return std::clamp(p, std::numeric_limits<double>::min(), std::nextafter(1.0, 0.0));
  }
};

/// The model fitted by scripts/fit_confidence.py on seeds 100-139 of the simulated benchmark
/// (badet_demo's defaults, run with --confidence none --dump-boxes), disjoint from the
/// benchmark's seeds 0-19 and the held-out 20-39. It describes the simulated detector's score and
/// sigma; refit it for another detector (docs/pipeline.md, "Box confidence").
inline ConfidenceModel default_confidence_model() {
  ConfidenceModel m;
  m.weights = {-2.62348, 1.67944, 0.450588, -0.799445, 0.0574721, 0.227068, 0.233693, -1.01213};
  m.rescored_weights = {-2.29673, 1.77853, 0.405665, 1.26561, -0.213539, 0.116882, 0.0615524, -0.0814809};
  return m;
}

}  // namespace badet
