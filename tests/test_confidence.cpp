// The box confidence of the OBA stage (pipeline/confidence.hpp) against its formula, its
// pass-through and monotonicity properties, and bad weights.
#include <doctest/doctest.h>

#include <cmath>
#include <limits>
#include <random>
#include <string>

#include "badet/pipeline/confidence.hpp"
#include "badet/pipeline/pipeline.hpp"

using badet::BoxEvidence;
using badet::ConfidenceModel;

namespace {

BoxEvidence random_evidence(std::mt19937_64& rng, bool accepted) {
  std::uniform_real_distribution<double> u(0.01, 0.99);
  BoxEvidence e;
  e.score = u(rng);
  e.accepted = accepted;
  e.observations = static_cast<int>(100 * u(rng));
  e.tracklet_frames = 1 + static_cast<int>(100 * u(rng));
  e.sigma_z = 0.1 + 5 * u(rng);
  e.depth_shift = 4 * u(rng);
  return e;
}

}  // namespace

TEST_CASE("confidence: none() returns the first-stage score whatever the evidence") {
  std::mt19937_64 rng(1);
  const auto m = ConfidenceModel::none();
  for (int k = 0; k < 100; ++k) {
    const auto e = random_evidence(rng, k % 2 == 0);
    CHECK(m.confidence(e) == e.score);
    CHECK(m.rescored_confidence(e) == e.score);
  }
}

TEST_CASE("confidence: the default model is the logistic function of its documented features") {
  std::mt19937_64 rng(2);
  const auto m = badet::default_confidence_model();
  REQUIRE(m.is_valid());
  for (int k = 0; k < 100; ++k) {
    const auto e = random_evidence(rng, k % 2 == 0);
    const double a = e.accepted ? 1 : 0, l = std::log(e.score / (1 - e.score));
    const double phi[8] = {1, l, a, a * l, a * std::log1p(e.observations), a * e.depth_shift,
                           a * std::log(e.tracklet_frames), a * std::log(e.sigma_z)};
    double z = 0, zr = 0;
    for (int j = 0; j < 8; ++j) {
      z += m.weights[static_cast<std::size_t>(j)] * phi[j];
      zr += m.rescored_weights[static_cast<std::size_t>(j)] * phi[j];
    }
    CHECK(m.confidence(e) == doctest::Approx(1 / (1 + std::exp(-z))).epsilon(1e-12));
    CHECK(m.rescored_confidence(e) == doctest::Approx(1 / (1 + std::exp(-zr))).epsilon(1e-12));
  }
}

TEST_CASE("confidence: a box OBA did not replace is ranked by its score alone") {
  std::mt19937_64 rng(3);
  const auto m = badet::default_confidence_model();
  for (int k = 0; k < 100; ++k) {
    auto lo = random_evidence(rng, false), hi = random_evidence(rng, false);
    if (lo.score > hi.score) std::swap(lo, hi);
    if (lo.score == hi.score) continue;
    // Different OBA fields, same order as the scores.
    CHECK(m.confidence(lo) < m.confidence(hi));
    CHECK(m.rescored_confidence(lo) < m.rescored_confidence(hi));
    auto same = lo;
    same.observations += 50;
    same.depth_shift += 3;
    same.sigma_z *= 2;
    CHECK(m.confidence(same) == m.confidence(lo));
    CHECK(m.rescored_confidence(same) == m.rescored_confidence(lo));
  }
}

TEST_CASE("confidence: scores at 0 and 1 stay finite and inside (0, 1)") {
  const auto m = badet::default_confidence_model();
  for (const bool accepted : {false, true}) {
    for (const double s : {0.0, 1.0}) {
      BoxEvidence e;
      e.score = s;
      e.accepted = accepted;
      for (const double c : {m.confidence(e), m.rescored_confidence(e)}) {
        CHECK(std::isfinite(c));
        CHECK(c > 0);
        CHECK(c < 1);
      }
    }
  }
}

TEST_CASE("confidence: non-finite weights are rejected, by the model and by the pipeline options") {
  auto m = badet::default_confidence_model();
  m.rescored_weights[3] = std::numeric_limits<double>::quiet_NaN();
  std::string why;
  CHECK_FALSE(m.is_valid(&why));
  CHECK(why.find("finite") != std::string::npos);
  badet::PipelineOptions o;
  o.confidence = m;
  CHECK_FALSE(o.is_valid(&why));
  CHECK(why.find("confidence") != std::string::npos);
}
