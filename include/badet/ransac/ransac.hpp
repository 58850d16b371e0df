// Generic robust model fitting: RANSAC with MSAC or MAGSAC++-style scoring, local optimisation
// (LO-RANSAC), PROSAC ordering, adaptive termination and degeneracy checks, for any model whose
// estimator satisfies the `Estimator` concept below. BA-Det filters its feature matches this way
// before building feature tracks.
//
// The loop allocates nothing: every buffer lives in the `Ransac` object and is sized once per
// data size (tests/test_ransac_no_alloc.cpp proves it).
#pragma once

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <concepts>
#include <cstdint>
#include <limits>
#include <numbers>
#include <span>
#include <string>
#include <vector>

#include "badet/common/error.hpp"

namespace badet::ransac {

/// What RANSAC needs from an estimator `E` (data are indexed 0 .. num_data() - 1):
///  - `E::Model`: a copyable model type;
///  - `E::sample_size`: the minimal sample size m; `E::max_models`: most models one sample gives;
///  - `num_data()`: the number of data;
///  - `minimal_solve(sample, models)`: writes up to max_models models fitted to the m data in
///    `sample` into the caller-owned buffer `models`, returns how many (0 for a degenerate sample);
///  - `squared_residual(model, i)`: the squared residual of datum i, in squared threshold units.
/// Optional members, used when present:
///  - `sample_is_degenerate(sample)`: a cheap check run before the minimal solver;
///  - `refit(indices, weights, model)`: a weighted non-minimal least-squares fit to the data in
///    `indices` (model in: the current fit; out: the new one), false when it fails; used by the
///    local optimisation;
///  - `polish(indices, weights, model)`: a costlier final refinement on the inliers (for example
///    a nonlinear least-squares fit of the geometric error), same contract as refit;
///  - `static constexpr bool fits_depend_only_on_inliers`: true when refit and polish with unit
///    weights give (up to rounding) the same model for the same data whatever model they start
///    from, so that refitting a set again is useless (a plain DLT: yes; a fit reweighted by the
///    current model's Sampson denominators: no). False when absent.
template <class E>
concept Estimator = requires(const E& e, std::span<const int> sample, typename E::Model* models,
                             const typename E::Model& model, int i) {
  requires std::copyable<typename E::Model>;
  { E::sample_size } -> std::convertible_to<int>;
  { E::max_models } -> std::convertible_to<int>;
  { e.num_data() } -> std::convertible_to<int>;
  { e.minimal_solve(sample, models) } -> std::convertible_to<int>;
  { e.squared_residual(model, i) } -> std::convertible_to<double>;
};

/// An estimator with the optional non-minimal fit `refit`.
template <class E>
concept RefittingEstimator = Estimator<E> && requires(const E& e, std::span<const int> idx, std::span<const double> w,
                                                      typename E::Model& model) {
  { e.refit(idx, w, model) } -> std::convertible_to<bool>;
};

/// An estimator with the optional final refinement `polish`.
template <class E>
concept PolishingEstimator = Estimator<E> && requires(const E& e, std::span<const int> idx, std::span<const double> w,
                                                      typename E::Model& model) {
  { e.polish(idx, w, model) } -> std::convertible_to<bool>;
};

/// An estimator with the optional sample check `sample_is_degenerate`.
template <class E>
concept SampleCheckingEstimator = Estimator<E> && requires(const E& e, std::span<const int> sample) {
  { e.sample_is_degenerate(sample) } -> std::convertible_to<bool>;
};

/// An estimator with the optional data check `data_is_degenerate`: true when no sample of the
/// data can determine a model (for the two-view estimators: fewer distinct points than a sample,
/// or every point of an image on one line). RANSAC then stops before drawing any sample, instead
/// of drawing max_iterations degenerate ones.
template <class E>
concept DataCheckingEstimator = Estimator<E> && requires(const E& e) {
  { e.data_is_degenerate() } -> std::convertible_to<bool>;
};

namespace detail {
template <class E>
constexpr bool fits_depend_only_on_inliers() {
  if constexpr (requires { E::fits_depend_only_on_inliers; }) return static_cast<bool>(E::fits_depend_only_on_inliers);
  else return false;
}
}  // namespace detail

/// How a model's support is scored (lower cost is better).
enum class Scoring {
  automatic,  ///< the estimator's choice: E::default_scoring when it declares one, else msac
  msac,       ///< truncated quadratic: sum of min(r^2, t^2) (Torr and Zisserman 2000)
  magsac,     ///< MAGSAC++-style sigma-consensus: the loss marginalised over noise scales up to t / k
};

/// The scoring a run of estimator E uses for `requested`: `automatic` resolves to
/// E::default_scoring when E declares one (a `static constexpr Scoring`), else to msac.
template <class E>
constexpr Scoring resolve_scoring(Scoring requested) {
  if (requested != Scoring::automatic) return requested;
  if constexpr (requires { E::default_scoring; }) {
    static_assert(E::default_scoring != Scoring::automatic, "E::default_scoring must name msac or magsac");
    return E::default_scoring;
  } else {
    return Scoring::msac;
  }
}

/// Options of a RANSAC run. `is_valid` says what is wrong with them, if anything.
struct RansacOptions {
  /// Inlier threshold t on the residual sqrt(squared_residual), in the estimator's units (pixels
  /// for the two-view estimators). Datum i is an inlier when r_i <= t.
  double threshold = 3.0;
  /// Probability of having drawn at least one all-inlier sample when the loop stops early: it
  /// stops after k = log(1 - confidence) / log(1 - w^m) iterations, w the best inlier ratio so far.
  double confidence = 0.999;
  /// Iterations run whatever the adaptive bound says (at most C(n, m) when the samples are
  /// enumerated, RansacStats::exhaustive).
  int min_iterations = 0;
  /// Hard bound on the iterations (samples drawn). When the n data have at most this many
  /// distinct minimal samples C(n, m), they are enumerated, each drawn once.
  int max_iterations = 10000;
  /// `automatic`: each estimator's own default (MAGSAC++ for the fundamental matrix, MSAC for
  /// the others; see docs/ransac.md for the measurements behind them).
  Scoring scoring = Scoring::automatic;
  /// Local optimisation (LO-RANSAC, Chum et al. 2003; Lebeda et al. 2012), run on every sample
  /// model that beats the best sample model so far: `lo_inner_samples` non-minimal samples of min(lo_sample_factor * m, inliers / 2)
  /// inliers, each refitted and then refined by `lo_refit_iterations` rounds of refitting on its
  /// inliers. Needs an estimator with `refit`.
  bool local_optimization = true;
  int lo_inner_samples = 10;
  int lo_sample_factor = 7;
  int lo_refit_iterations = 4;
  /// Final refinement on the best model's inliers with `polish` (else `refit`), kept only when it
  /// does not worsen the score.
  bool final_refinement = true;
  /// PROSAC (Chum and Matas 2005): with a quality order given, samples are drawn from the best
  /// points first, growing to all of them after `prosac_max_samples` samples (T_N in the paper).
  int prosac_max_samples = 200000;
  std::uint64_t seed = 0;  ///< the sampler's seed; equal seeds give equal results

  bool is_valid(std::string* why = nullptr) const {
    auto fail = [&](const char* msg) {
      if (why != nullptr) *why = msg;
      return false;
    };
    if (!(std::isfinite(threshold) && threshold > 0)) return fail("threshold must be finite and positive");
    if (!(confidence > 0 && confidence < 1)) return fail("confidence must be in (0, 1)");
    if (min_iterations < 0) return fail("min_iterations must be >= 0");
    if (max_iterations < 1) return fail("max_iterations must be >= 1");
    if (min_iterations > max_iterations) return fail("min_iterations must be <= max_iterations");
    if (lo_inner_samples < 0 || lo_refit_iterations < 0) return fail("lo_inner_samples and lo_refit_iterations must be >= 0");
    if (lo_sample_factor < 1) return fail("lo_sample_factor must be >= 1");
    if (prosac_max_samples < 1) return fail("prosac_max_samples must be >= 1");
    return true;
  }
};

/// Outcome of a run.
enum class RansacStatus {
  success,       ///< a model with at least sample_size inliers was found
  too_few_data,    ///< fewer data than the minimal sample size
  no_model,        ///< every sample was degenerate, or no model had sample_size inliers
  degenerate_data, ///< the data determine no model (E::data_is_degenerate), so no sample was drawn
};

inline const char* to_string(RansacStatus s) {
  switch (s) {
    case RansacStatus::success: return "success";
    case RansacStatus::too_few_data: return "too_few_data";
    case RansacStatus::no_model: return "no_model";
    case RansacStatus::degenerate_data: return "degenerate_data";
  }
  return "unknown";
}

/// What a run did.
struct RansacStats {
  RansacStatus status = RansacStatus::no_model;
  Scoring scoring = Scoring::msac;  ///< the scoring used (RansacOptions::scoring resolved)
  int iterations = 0;          ///< samples drawn
  int models = 0;              ///< models scored (a sample can give several)
  int degenerate_samples = 0;  ///< samples rejected by the check or the solver
  int refinements = 0;         ///< local optimisations run (one per new best model)
  /// The data have at most max_iterations distinct minimal samples, C(n, m): each was drawn at
  /// most once, in PROSAC's order (the quality order given) or a seeded random order of the data.
  bool exhaustive = false;
  int num_inliers = 0;         ///< inliers of the returned model (r <= threshold)
  double inlier_ratio = 0;     ///< num_inliers / num_data
  double cost = std::numeric_limits<double>::infinity();  ///< score of the returned model
  double seconds = 0;          ///< wall time of the run
};

/// A model and how it was found; `model` is meaningful only when `stats.status == success`.
template <class Model>
struct RansacResult {
  Model model{};
  RansacStats stats{};
  bool ok() const { return stats.status == RansacStatus::success; }
};

namespace detail {

/// SplitMix64 (Steele et al. 2014): a small, fast generator whose output is the same on every
/// platform, unlike the standard distributions.
struct SplitMix64 {
  std::uint64_t state = 0;
  std::uint64_t next() {
    std::uint64_t z = (state += 0x9e3779b97f4a7c15ULL);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
    return z ^ (z >> 31);
  }
  /// Uniform in [0, n) without bias (Lemire 2019, with 32-bit halves), n < 2^31.
  int below(int n) {
    const auto bound = static_cast<std::uint32_t>(n);
    const std::uint32_t reject_below = static_cast<std::uint32_t>(-bound) % bound;
    for (;;) {
      const std::uint64_t m = (next() >> 32) * bound;
      if (static_cast<std::uint32_t>(m) >= reject_below) return static_cast<int>(m >> 32);
    }
  }
};

/// Upper incomplete gamma Gamma(3/2, x) = sqrt(pi)/2 erfc(sqrt(x)) + sqrt(x) e^-x.
inline double upper_gamma_1_5(double x) {
  const double s = std::sqrt(x);
  return 0.5 * std::sqrt(std::numbers::pi) * std::erfc(s) + s * std::exp(-x);
}

/// Lower incomplete gamma gamma(5/2, x) = Gamma(5/2) - (3/2 Gamma(3/2, x) + x^(3/2) e^-x).
inline double lower_gamma_2_5(double x) {
  return 0.75 * std::sqrt(std::numbers::pi) - (1.5 * upper_gamma_1_5(x) + x * std::sqrt(x) * std::exp(-x));
}

}  // namespace detail

/// The MAGSAC++ quality function (Barath et al., CVPR 2020) for nu = 4 residual degrees of
/// freedom, as MAGSAC++ uses for two-view models. Noise scales sigma are marginalised uniformly
/// over [0, sigma_max], sigma_max = t / k with k = 3.64 the 0.99 quantile of the chi distribution
/// with 4 DoF, so that the threshold t keeps its MSAC meaning. The IRLS weight is
/// w(r) = Gamma(3/2, r^2 / (2 sigma_max^2)) - Gamma(3/2, k^2 / 2) for r < t, 0 beyond, and the
/// loss rho satisfies rho'(r) = r w(r) (so IRLS with w minimises sum rho):
/// rho = sigma_max^2 [X Gamma(3/2, X) + gamma(5/2, X) - X Gamma(3/2, k^2/2)], X = r^2 / (2 sigma_max^2),
/// constant beyond t.
class MagsacLoss {
 public:
  static constexpr double k = 3.6437;  // sqrt(chi2_4^-1(0.99)) = sqrt(13.2767)

  explicit MagsacLoss(double threshold)
      : sigma_max_sq_((threshold / k) * (threshold / k)), threshold_sq_(threshold * threshold),
        gamma_k_(detail::upper_gamma_1_5(0.5 * k * k)), outlier_loss_(loss_below(threshold_sq_)) {}

  /// The loss of a squared residual r^2.
  double loss(double r_sq) const { return r_sq < threshold_sq_ ? loss_below(r_sq) : outlier_loss_; }
  /// The IRLS weight of a squared residual (0 at and beyond the threshold).
  double weight(double r_sq) const {
    return r_sq < threshold_sq_ ? std::max(0.0, detail::upper_gamma_1_5(0.5 * r_sq / sigma_max_sq_) - gamma_k_) : 0.0;
  }
  double outlier_loss() const { return outlier_loss_; }

 private:
  double loss_below(double r_sq) const {
    const double X = 0.5 * r_sq / sigma_max_sq_;
    return sigma_max_sq_ * (X * detail::upper_gamma_1_5(X) + detail::lower_gamma_2_5(X) - X * gamma_k_);
  }
  double sigma_max_sq_, threshold_sq_, gamma_k_, outlier_loss_;
};

/// RANSAC for an estimator E. Holds the work buffers, so that repeated runs on data of the same
/// size allocate nothing; not thread-safe (use one object per thread).
template <class E>
class Ransac {
  static_assert(Estimator<E>,
                "badet::ransac::Ransac<E>: E must model badet::ransac::Estimator (see the concept in "
                "badet/ransac/ransac.hpp): a copyable E::Model, int E::sample_size and E::max_models, "
                "num_data(), minimal_solve(std::span<const int>, Model*) -> int and "
                "squared_residual(const Model&, int) -> double");

 public:
  using Model = typename E::Model;
  static constexpr int m = E::sample_size;

  /// Throws std::invalid_argument when the options are not valid.
  explicit Ransac(const RansacOptions& options = {})
      : opt_(options), scoring_(resolve_scoring<E>(options.scoring)), magsac_(options.threshold) {
    std::string why;
    const bool valid = opt_.is_valid(&why);
    badet::detail::require(valid, "Ransac", why);
  }

  const RansacOptions& options() const { return opt_; }
  /// The scoring the runs use (`options().scoring` with `automatic` resolved).
  Scoring scoring() const { return scoring_; }

  /// Runs RANSAC. `quality_order`, when not empty, lists the data from best to worst match
  /// quality and switches on PROSAC sampling; it must be a permutation of 0 .. num_data() - 1
  /// (std::invalid_argument otherwise).
  RansacResult<Model> run(const E& est, std::span<const int> quality_order = {}) {
    const auto t0 = std::chrono::steady_clock::now();
    RansacResult<Model> result;
    RansacStats& st = result.stats;
    st.scoring = scoring_;
    n_ = est.num_data();
    prepare(quality_order);
    if (n_ < m) {
      st.status = RansacStatus::too_few_data;
      st.seconds = seconds_since(t0);
      return result;
    }
    if constexpr (DataCheckingEstimator<E>) {
      if (est.data_is_degenerate()) {
        st.status = RansacStatus::degenerate_data;
        st.seconds = seconds_since(t0);
        return result;
      }
    }
    rng_.state = opt_.seed;
    prosac_reset();
    // Few data (for instance the handful of matches of a small RoI pair) have fewer distinct
    // minimal samples than the iteration bound: random draws would repeat samples up to the
    // bound whenever no model is found, so the samples are enumerated instead, each once.
    const long long distinct = distinct_samples(n_, opt_.max_iterations);
    exhaustive_ = distinct <= opt_.max_iterations;
    st.exhaustive = exhaustive_;
    if (exhaustive_) start_enumeration();
    const long long limit = exhaustive_ ? distinct : opt_.max_iterations;
    Cost best{};
    // The best minimal-sample model's cost, before local optimisation. A sample's model is
    // optimised when it beats this cost, not the optimised best's: a sample whose basin holds a
    // lower optimum than the best one found so far starts above that optimum, and would
    // otherwise never be optimised (PoseLib's LO-RANSAC triggers its refinement the same way).
    Cost best_sample{};
    long long needed = opt_.max_iterations;
    for (int it = 0; it < limit && (it < opt_.min_iterations || it < needed); ++it) {
      ++st.iterations;
      if (exhaustive_) next_enumerated(it);
      else draw_sample(it);
      if constexpr (SampleCheckingEstimator<E>) {
        if (est.sample_is_degenerate(std::span<const int>(sample_))) {
          ++st.degenerate_samples;
          continue;
        }
      }
      const int k = std::min(static_cast<int>(est.minimal_solve(std::span<const int>(sample_), models_.data())),
                             static_cast<int>(E::max_models));
      if (k <= 0) {
        ++st.degenerate_samples;
        continue;
      }
      for (int j = 0; j < k; ++j) {
        ++st.models;
        Model& model = models_[static_cast<std::size_t>(j)];
        Cost c = score(est, model, best_sample.cost);
        if (!(c.cost < best_sample.cost) || c.inliers < m) continue;
        best_sample = c;
        if constexpr (RefittingEstimator<E>) {
          if (opt_.local_optimization) {
            ++st.refinements;
            c = local_optimize(est, model, c);
          }
        }
        if (!(c.cost < best.cost)) continue;
        best = c;
        best_model_ = model;
        needed = std::max<long long>(opt_.min_iterations, iterations_needed(best.inliers));
      }
    }
    if (best.inliers < m) {
      st.status = RansacStatus::no_model;
      st.seconds = seconds_since(t0);
      return result;
    }
    if (opt_.final_refinement) best = final_refine(est, best);
    collect_inliers(est, best_model_, inliers_, nullptr);
    st.status = RansacStatus::success;
    st.num_inliers = static_cast<int>(inliers_.size());
    st.inlier_ratio = static_cast<double>(st.num_inliers) / n_;
    st.cost = best.cost;
    result.model = best_model_;
    st.seconds = seconds_since(t0);
    return result;
  }

  /// The inliers (r <= threshold) of the last successful run's model, in increasing order.
  std::span<const int> inliers() const { return inliers_; }

 private:
  struct Cost {
    double cost = std::numeric_limits<double>::infinity();
    int inliers = 0;
  };

  static double seconds_since(std::chrono::steady_clock::time_point t0) {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  }

  void prepare(std::span<const int> quality_order) {
    badet::detail::require(n_ >= 0, "Ransac::run", "num_data() must be >= 0");
    order_.resize(static_cast<std::size_t>(n_));
    if (quality_order.empty()) {
      for (int i = 0; i < n_; ++i) order_[static_cast<std::size_t>(i)] = i;
      prosac_ = false;
    } else {
      badet::detail::require(static_cast<int>(quality_order.size()) == n_, "Ransac::run",
                             "quality_order must list every datum once (size num_data())");
      seen_.assign(static_cast<std::size_t>(n_), 0);
      for (std::size_t i = 0; i < quality_order.size(); ++i) {
        const int q = quality_order[i];
        badet::detail::require(q >= 0 && q < n_ && seen_[static_cast<std::size_t>(q)] == 0, "Ransac::run",
                               "quality_order must be a permutation of 0 .. num_data() - 1");
        seen_[static_cast<std::size_t>(q)] = 1;
        order_[i] = q;
      }
      prosac_ = true;
    }
    const auto cap = static_cast<std::size_t>(std::max(n_, 0));
    inliers_.reserve(cap);
    work_.reserve(cap);
    fitted_.reserve(cap);
    best_work_.reserve(cap);
    lo_sample_.reserve(cap);
    weights_.reserve(cap);
    inliers_.clear();
  }

  // C(n, m), or cap + 1 once it exceeds cap.
  static long long distinct_samples(int n, int cap) {
    long long c = 1;
    for (int i = 0; i < m; ++i) {
      c = c * (n - i) / (i + 1);  // exact: the product of i + 1 consecutive integers over (i + 1)!
      if (c > cap) return static_cast<long long>(cap) + 1;
    }
    return c;
  }

  // The enumeration visits the samples by their worst-ranked member k = m-1, ..., n-1 (in
  // order_), and for each k the (m-1)-subsets of the better-ranked data lexicographically: the
  // order PROSAC's sampler converges to. Without a quality order, order_ is first shuffled
  // (Fisher-Yates, seeded) so that early samples are not biased to the first data.
  void start_enumeration() {
    if (!prosac_) {
      for (int i = n_ - 1; i > 0; --i) std::swap(order_[static_cast<std::size_t>(i)], order_[static_cast<std::size_t>(rng_.below(i + 1))]);
    }
    for (int j = 0; j < m; ++j) comb_[static_cast<std::size_t>(j)] = j;
  }

  void next_enumerated(int it) {
    if (it > 0) {
      const int k = comb_[static_cast<std::size_t>(m - 1)];
      int i = m - 2;
      while (i >= 0 && comb_[static_cast<std::size_t>(i)] >= k - (m - 1) + i) --i;
      if (i >= 0) {
        ++comb_[static_cast<std::size_t>(i)];
        for (int j = i + 1; j < m - 1; ++j) comb_[static_cast<std::size_t>(j)] = comb_[static_cast<std::size_t>(j - 1)] + 1;
      } else {
        for (int j = 0; j < m - 1; ++j) comb_[static_cast<std::size_t>(j)] = j;
        comb_[static_cast<std::size_t>(m - 1)] = k + 1;
      }
    }
    for (int j = 0; j < m; ++j) sample_[static_cast<std::size_t>(j)] = order_[static_cast<std::size_t>(comb_[static_cast<std::size_t>(j)])];
  }

  // PROSAC's growth function (Chum and Matas 2005, Sec. 2.2): T_n, the expected number of the
  // T_N samples drawn from the n best points only, and T'_n, the iteration at which n grows.
  void prosac_reset() {
    prosac_n_ = m;
    double tn = opt_.prosac_max_samples;
    for (int i = 0; i < m; ++i) tn *= static_cast<double>(m - i) / (n_ - i);
    prosac_tn_ = tn;
    prosac_tn_prime_ = 1;
  }

  void draw_sample(int it) {
    if (!prosac_) {
      draw_distinct(0, n_, m);
      return;
    }
    const double t = it + 1;
    if (t > prosac_tn_prime_ && prosac_n_ < n_) {
      const double tn_next = prosac_tn_ * (prosac_n_ + 1) / (prosac_n_ + 1 - m);
      prosac_tn_prime_ += std::ceil(tn_next - prosac_tn_);
      prosac_tn_ = tn_next;
      ++prosac_n_;
    }
    // Chum and Matas's Algorithm 1, step 2: while t <= T'_n the sample is the n-th best datum
    // plus m - 1 of the n - 1 better ones (so each sample's worst-ranked member is the n-th);
    // after T'_N, m of all the data (plain RANSAC).
    if (t <= prosac_tn_prime_) {
      draw_distinct(0, prosac_n_ - 1, m - 1);
      sample_[static_cast<std::size_t>(m - 1)] = order_[static_cast<std::size_t>(prosac_n_ - 1)];
    } else {
      draw_distinct(0, prosac_n_, m);
    }
  }

  // Writes `count` distinct data, drawn uniformly from order_[lo .. hi), into sample_[0 .. count).
  void draw_distinct(int lo, int hi, int count) {
    for (int j = 0; j < count; ++j) {
      int pick = 0;
      bool fresh = false;
      while (!fresh) {
        pick = order_[static_cast<std::size_t>(lo + rng_.below(hi - lo))];
        fresh = std::find(sample_.begin(), sample_.begin() + j, pick) == sample_.begin() + j;
      }
      sample_[static_cast<std::size_t>(j)] = pick;
    }
  }

  long long iterations_needed(int inliers) const {
    const double w = static_cast<double>(inliers) / n_;
    const double p_good = std::pow(w, m);
    if (p_good >= 1) return 1;
    if (p_good <= 0) return opt_.max_iterations;
    const double k = std::log(1 - opt_.confidence) / std::log1p(-p_good);
    return k >= opt_.max_iterations ? opt_.max_iterations : static_cast<long long>(std::ceil(k));
  }

  double datum_cost(double r_sq) const {
    const double t_sq = opt_.threshold * opt_.threshold;
    if (scoring_ == Scoring::magsac) return magsac_.loss(r_sq);
    return r_sq < t_sq ? r_sq : t_sq;
  }

  // The model's cost; stops early (returning a cost >= bound) once it cannot beat `bound`.
  Cost score(const E& est, const Model& model, double bound) const {
    const double t_sq = opt_.threshold * opt_.threshold;
    Cost c{0.0, 0};
    for (int i = 0; i < n_; ++i) {
      const double r_sq = static_cast<double>(est.squared_residual(model, i));
      const double r = std::isnan(r_sq) ? std::numeric_limits<double>::infinity() : r_sq;
      c.inliers += r <= t_sq ? 1 : 0;
      c.cost += datum_cost(r);
      if (c.cost >= bound) return c;
    }
    return c;
  }

  // The inliers of `model` into `out`, their refit weights into `weights` when not null, and the
  // model's cost (the same as score's), in one pass. Stops early, returning a cost >= bound with
  // `out` and `weights` incomplete, once the model cannot beat `bound`.
  Cost collect_inliers(const E& est, const Model& model, std::vector<int>& out, std::vector<double>* weights,
                       double bound = std::numeric_limits<double>::infinity()) const {
    const double t_sq = opt_.threshold * opt_.threshold;
    const bool magsac = scoring_ == Scoring::magsac;
    out.resize(static_cast<std::size_t>(n_));
    if (weights != nullptr) weights->resize(static_cast<std::size_t>(n_));
    int* const inl = out.data();
    double* const wts = weights != nullptr ? weights->data() : nullptr;
    Cost c{0.0, 0};
    for (int i = 0; i < n_; ++i) {
      const double r_sq = static_cast<double>(est.squared_residual(model, i));
      const double r = std::isnan(r_sq) ? std::numeric_limits<double>::infinity() : r_sq;
      c.cost += datum_cost(r);
      if (c.cost >= bound) break;
      if (!(r <= t_sq)) continue;
      inl[c.inliers] = i;
      if (wts != nullptr) wts[c.inliers] = magsac ? magsac_.weight(r) : 1.0;
      ++c.inliers;
    }
    out.resize(static_cast<std::size_t>(c.inliers));
    if (weights != nullptr) weights->resize(static_cast<std::size_t>(c.inliers));
    return c;
  }

  // Refits `model` on its inliers up to `rounds` times while the cost improves. `work_` and
  // `weights_` hold the inliers of `model` (cost `cost`) on entry; on return they are scratch.
  // When the estimator's fits depend only on the data (`fits_depend_only_on_inliers`), under
  // MSAC (unit weights) a fit that keeps the set it was fitted to ends the rounds: another round
  // would fit the same set again (on 9 of the 10 homography pairs of docs/ransac.md, 30-45 % fewer
  // refits).
  template <bool use_polish>
  Cost refine_collected(const E& est, Model& model, Cost cost, int rounds) {
    for (int r = 0; r < rounds; ++r) {
      if (static_cast<int>(work_.size()) < m) break;
      Model candidate = model;
      bool fitted = false;
      if constexpr (use_polish) fitted = est.polish(std::span<const int>(work_), std::span<const double>(weights_), candidate);
      else fitted = est.refit(std::span<const int>(work_), std::span<const double>(weights_), candidate);
      if (!fitted) break;
      std::swap(work_, fitted_);  // both hold capacity n_: no allocation
      const Cost c = collect_inliers(est, candidate, work_, &weights_, cost.cost);
      if (!(c.cost < cost.cost)) break;
      model = candidate;
      cost = c;
      if (detail::fits_depend_only_on_inliers<E>() && scoring_ == Scoring::msac && work_ == fitted_) break;
    }
    return cost;
  }

  // refine_collected, collecting the inliers of `model` first.
  template <bool use_polish>
  Cost refine(const E& est, Model& model, Cost cost, int rounds) {
    if (rounds <= 0) return cost;
    collect_inliers(est, model, work_, &weights_);
    return refine_collected<use_polish>(est, model, cost, rounds);
  }

  // LO-RANSAC on a new best sample model (`model`, cost `best`; on return the optimised model and
  // its cost): refinement by refitting on the inliers, then inner RANSAC on non-minimal samples
  // of the inliers.
  Cost local_optimize(const E& est, Model& model, Cost best) {
    best = refine<false>(est, model, best, opt_.lo_refit_iterations);
    collect_inliers(est, model, best_work_, nullptr);
    const int pool = static_cast<int>(best_work_.size());
    const int size = std::min(opt_.lo_sample_factor * m, pool / 2);
    if (size <= m) return best;
    for (int s = 0; s < opt_.lo_inner_samples; ++s) {
      // A partial Fisher-Yates shuffle of the best inliers picks the sample.
      for (int j = 0; j < size; ++j) {
        const int r = j + rng_.below(pool - j);
        std::swap(best_work_[static_cast<std::size_t>(j)], best_work_[static_cast<std::size_t>(r)]);
      }
      lo_sample_.assign(best_work_.begin(), best_work_.begin() + size);
      weights_.assign(static_cast<std::size_t>(size), 1.0);
      Model candidate = model;
      if (!est.refit(std::span<const int>(lo_sample_), std::span<const double>(weights_), candidate)) continue;
      Cost c = collect_inliers(est, candidate, work_, &weights_);
      if (c.inliers < m) continue;
      c = refine_collected<false>(est, candidate, c, opt_.lo_refit_iterations);
      if (c.cost < best.cost) {
        best = c;
        model = candidate;
      }
    }
    return best;
  }

  Cost final_refine(const E& est, Cost best) {
    Model model = best_model_;
    if constexpr (PolishingEstimator<E>) {
      best = refine<true>(est, model, best, 2);
    } else if constexpr (RefittingEstimator<E>) {
      best = refine<false>(est, model, best, opt_.lo_refit_iterations);
    }
    best_model_ = model;
    return best;
  }

  RansacOptions opt_;
  Scoring scoring_;
  MagsacLoss magsac_;
  detail::SplitMix64 rng_{};
  int n_ = 0;
  bool prosac_ = false;
  int prosac_n_ = 0;
  double prosac_tn_ = 0;
  double prosac_tn_prime_ = 0;
  std::array<int, static_cast<std::size_t>(m)> sample_{};
  std::array<int, static_cast<std::size_t>(m)> comb_{};  ///< positions in order_ of the enumerated sample
  bool exhaustive_ = false;
  std::array<Model, static_cast<std::size_t>(E::max_models)> models_{};
  Model best_model_{};
  std::vector<int> order_, inliers_, work_, fitted_, best_work_, lo_sample_;
  std::vector<unsigned char> seen_;
  std::vector<double> weights_;
};

/// One RANSAC run with fresh buffers; see Ransac::run. The inliers are returned through
/// `inliers` when it is not null.
template <class E>
RansacResult<typename E::Model> ransac(const E& est, const RansacOptions& options = {},
                                       std::span<const int> quality_order = {}, std::vector<int>* inliers = nullptr) {
  Ransac<E> r(options);
  auto result = r.run(est, quality_order);
  if (inliers != nullptr) inliers->assign(r.inliers().begin(), r.inliers().end());
  return result;
}

/// The indices 0 .. n-1 sorted by decreasing quality (ties by index): PROSAC's order.
inline std::vector<int> order_by_quality(std::span<const double> quality) {
  std::vector<int> order(quality.size());
  for (std::size_t i = 0; i < order.size(); ++i) order[i] = static_cast<int>(i);
  std::stable_sort(order.begin(), order.end(), [&](int a, int b) {
    return quality[static_cast<std::size_t>(a)] > quality[static_cast<std::size_t>(b)];
  });
  return order;
}

}  // namespace badet::ransac
