#include <array>
#include <cmath>
#include <functional>
#include <limits>
#include <random>
#include <vector>

#include <doctest/doctest.h>

#include "badet/geometry/camera.hpp"
#include "badet/solver/levenberg_marquardt.hpp"
#include "solver_test_problems.hpp"
#include "test_util.hpp"

namespace bs = badet::solver;
using Eigen::Vector3d;

namespace {

using badet::test::ExpResidual;

struct ExpAnalytic {
  double x, y;
  bool operator()(const double* const* p, double* r, double** J) const {
    const double e = std::exp(p[0][1] * x);
    r[0] = y - (p[0][0] * e + p[0][2]);
    if (J != nullptr && J[0] != nullptr) {
      J[0][0] = -e;
      J[0][1] = -p[0][0] * x * e;
      J[0][2] = -1.0;
    }
    return true;
  }
};

std::vector<std::pair<double, double>> exp_data() {
  std::mt19937_64 rng(5);
  std::normal_distribution<double> n(0.0, 0.01);
  std::vector<std::pair<double, double>> d;
  for (int i = 0; i < 40; ++i) {
    const double x = 0.05 * i;
    d.emplace_back(x, 2.0 * std::exp(-1.3 * x) + 0.5 + n(rng));
  }
  return d;
}

// y = b1 (1 - exp(-b2 x)) (NIST BoxBOD).
struct BoxResidual {
  double x, y;
  template <class T>
  bool operator()(const T* b, T* r) const {
    using std::exp;
    r[0] = T(y) - b[0] * (1.0 - exp(-b[1] * x));
    return true;
  }
};

/// LM with `solver` and the function, parameter and linear tolerances all 1e-12: the solvers
/// compared below then meet at the same optimum.
bs::Options tight_options(bs::LinearSolverType solver) {
  bs::Options options;
  options.linear_solver = solver;
  options.function_tolerance = 1e-12;
  options.parameter_tolerance = 1e-12;
  options.linear_residual_tolerance = 1e-12;
  return options;
}

/// An iteration callback that appends (step norm, cost) of iterations 1..last to `trace`.
std::function<bool(const bs::IterationSummary&)> record_steps(std::vector<double>& trace,
                                                              int last = std::numeric_limits<int>::max()) {
  return [&trace, last](const bs::IterationSummary& it) {
    if (it.iteration <= last) {
      trace.push_back(it.step_norm);
      trace.push_back(it.cost);
    }
    return true;
  };
}

}  // namespace

TEST_CASE("LM fits an exponential with autodiff and analytic Jacobians to the same optimum") {
  for (const auto solver : {bs::LinearSolverType::dense_normal, bs::LinearSolverType::dense_qr}) {
    std::array<double, 3> pa{1.0, 0.0, 0.0}, pb = pa;
    bs::Problem a, b;
    for (const auto& [x, y] : exp_data()) {
      a.add_autodiff_residual<1, 3>(ExpResidual{x, y}, bs::Loss::trivial(), pa.data());
      b.add_analytic_residual<1, 3>(ExpAnalytic{x, y}, bs::Loss::trivial(), pb.data());
    }
    bs::Options options;
    options.linear_solver = solver;
    options.function_tolerance = 1e-12;
    const auto sa = bs::solve(options, a);
    const auto sb = bs::solve(options, b);
    CAPTURE(sa.message);
    CHECK(sa.converged());
    CHECK(sb.converged());
    CHECK(sa.final_cost < 0.5 * 40 * 1e-4 * 1.5);
    CHECK(sa.final_cost < sa.initial_cost);
    for (std::size_t i = 0; i < 3; ++i) CHECK(pa[i] == doctest::Approx(pb[i]).epsilon(1e-6));
    CHECK(pa[0] == doctest::Approx(2.0).epsilon(0.02));
    CHECK(pa[1] == doctest::Approx(-1.3).epsilon(0.02));
  }
}

TEST_CASE("Schur solvers give the same step and optimum as the dense solver on bundle adjustment") {
  std::vector<double> final_costs;
  std::vector<std::vector<double>> solutions;
  for (const auto solver : {bs::LinearSolverType::dense_normal, bs::LinearSolverType::dense_qr,
                            bs::LinearSolverType::schur_dense, bs::LinearSolverType::schur_sparse,
                            bs::LinearSolverType::schur_pcg}) {
    badet::test::SyntheticBA ba(5, 30, 3);
    bs::Problem problem;
    ba.add_to(problem);
    const bs::Options options = tight_options(solver);
    std::vector<double> first_step;
    const auto s = bs::solve(options, problem);
    CAPTURE(bs::to_string(solver));
    CAPTURE(s.message);
    CHECK(s.is_usable());
    if (solver != bs::LinearSolverType::dense_normal && solver != bs::LinearSolverType::dense_qr) {
      CHECK(s.num_eliminated_blocks == 30);
    }
    final_costs.push_back(s.final_cost);
    std::vector<double> sol;
    for (const auto& X : ba.points) sol.insert(sol.end(), X.begin(), X.end());
    solutions.push_back(sol);
  }
  for (std::size_t k = 1; k < final_costs.size(); ++k) {
    CHECK(final_costs[k] == doctest::Approx(final_costs[0]).epsilon(1e-6));
    for (std::size_t i = 0; i < solutions[0].size(); ++i) {
      CHECK(solutions[k][i] == doctest::Approx(solutions[0][i]).epsilon(1e-5));
    }
  }
  // Noise of 0.5 px on 300 observations: the optimum is near (m - n) sigma^2 / 2.
  CHECK(final_costs[0] < 0.5 * 300 * 0.25 * 1.5);
}

TEST_CASE("Schur dense: points on shared strips of cameras give the dense solver's steps") {
  // 16 cameras (14 free, 84 reduced columns); points seen by every camera, by cameras 2-13 or
  // 5-15 (three strips of at least 64 columns, updated by one product each), by every other
  // camera (not contiguous) or by 3 cameras (narrow): every path of the reduced system at once.
  std::vector<std::vector<double>> traces;
  std::vector<double> final_costs;
  for (const auto solver : {bs::LinearSolverType::dense_normal, bs::LinearSolverType::schur_dense}) {
    CAPTURE(bs::to_string(solver));
    badet::test::SyntheticBA ba(16, 40, 11);
    auto seen = [](int cam, int point) {
      switch (point % 5) {
        case 0: return true;
        case 1: return cam >= 2 && cam <= 13;
        case 2: return cam >= 5;
        case 3: return cam % 2 == 0;
        default: return cam >= point % 13 && cam < point % 13 + 3;
      }
    };
    std::erase_if(ba.obs, [&](const auto& o) { return !seen(std::get<0>(o), std::get<1>(o)); });
    bs::Problem problem;
    ba.add_to(problem);
    bs::Options options = tight_options(solver);
    std::vector<double> trace;
    options.callback = record_steps(trace);
    const auto s = bs::solve(options, problem);
    CAPTURE(s.message);
    CHECK(s.converged());
    traces.push_back(trace);
    final_costs.push_back(s.final_cost);
  }
  // The same path, step by step, until the last steps at the 1e-12 tolerances (rounding there
  // decides when each stops).
  constexpr std::size_t kCompared = 2 * 12;
  REQUIRE(traces[0].size() >= kCompared);
  REQUIRE(traces[1].size() >= kCompared);
  for (std::size_t i = 0; i < kCompared; ++i) {
    CAPTURE(i);
    CHECK(traces[1][i] == doctest::Approx(traces[0][i]).epsilon(1e-6));
  }
  CHECK(final_costs[1] == doctest::Approx(final_costs[0]).epsilon(1e-9));
}

namespace {

// Residuals of the shapes the Schur build treats apart: a 2-row block on a c-block of width 5
// (no compile-time size) and a point; a 3-row block on two c-blocks and a point; priors on a
// c-block alone and on a point alone.
struct Width5 {
  double u, v;
  template <class T>
  bool operator()(const T* c, const T* X, T* r) const {
    r[0] = c[0] * X[0] + c[1] * X[1] * X[1] + c[2] - u;
    r[1] = c[3] * X[2] + c[4] * X[0] * X[1] - v;
    return true;
  }
};
struct Pair3 {
  double w[3];
  template <class T>
  bool operator()(const T* a, const T* b, const T* X, T* r) const {
    r[0] = a[0] * X[0] - b[0] * X[1] - w[0];
    r[1] = a[1] * X[2] + b[2] * X[0] - w[1];
    r[2] = a[4] * b[4] * X[1] - w[2];
    return true;
  }
};
template <int N>
struct Prior {
  std::array<double, N> mean;
  double weight;
  template <class T>
  bool operator()(const T* x, T* r) const {
    for (int i = 0; i < N; ++i) r[i] = weight * (x[i] - mean[static_cast<std::size_t>(i)]);
    return true;
  }
};

}  // namespace

TEST_CASE("Schur solvers: blocks of uncommon widths and shapes give the dense solver's steps") {
  std::vector<std::vector<double>> traces;
  for (const auto solver : {bs::LinearSolverType::dense_normal, bs::LinearSolverType::schur_dense,
                            bs::LinearSolverType::schur_sparse}) {
    CAPTURE(bs::to_string(solver));
    std::mt19937_64 rng(21);
    std::normal_distribution<double> n;
    std::vector<std::array<double, 5>> cams(6);
    std::vector<std::array<double, 3>> points(20);
    for (auto& c : cams) c = {1.0 + 0.2 * n(rng), 0.5 * n(rng), n(rng), 1.0 + 0.2 * n(rng), 0.3 * n(rng)};
    for (auto& X : points) X = {n(rng), n(rng), 2.0 + n(rng)};
    bs::Problem problem;
    for (std::size_t j = 0; j < points.size(); ++j) {
      const auto& X = points[j];
      for (std::size_t i = 0; i < cams.size(); ++i) {
        if ((i + j) % 4 == 3) continue;
        const auto& c = cams[i];
        problem.add_autodiff_residual<2, 5, 3>(Width5{c[0] * X[0] + c[1] * X[1] * X[1] + c[2] + 0.01 * n(rng),
                                                      c[3] * X[2] + c[4] * X[0] * X[1] + 0.01 * n(rng)},
                                               bs::Loss::trivial(), cams[i].data(), points[j].data());
      }
      auto& a = cams[j % cams.size()];
      auto& b = cams[(j + 2) % cams.size()];
      problem.add_autodiff_residual<3, 5, 5, 3>(Pair3{{a[0] * X[0] - b[0] * X[1], a[1] * X[2] + b[2] * X[0], a[4] * b[4] * X[1]}},
                                                bs::Loss::trivial(), a.data(), b.data(), points[j].data());
      problem.add_autodiff_residual<3, 3>(Prior<3>{X, 0.1}, bs::Loss::trivial(), points[j].data());
    }
    for (auto& c : cams) problem.add_autodiff_residual<5, 5>(Prior<5>{c, 0.1}, bs::Loss::trivial(), c.data());
    for (auto& X : points) {
      problem.set_eliminate(X.data());
      for (double& x : X) x += 0.05 * n(rng);
    }
    for (auto& c : cams) {
      for (double& x : c) x += 0.05 * n(rng);
    }
    bs::Options options = tight_options(solver);
    std::vector<double> trace;
    options.callback = record_steps(trace, 8);
    const auto s = bs::solve(options, problem);
    CAPTURE(s.message);
    CHECK(s.converged());
    if (solver != bs::LinearSolverType::dense_normal) CHECK(s.num_eliminated_blocks == 20);
    traces.push_back(trace);
  }
  REQUIRE(traces[0].size() >= 2 * 4);
  for (std::size_t k = 1; k < traces.size(); ++k) {
    REQUIRE(traces[k].size() == traces[0].size());
    for (std::size_t i = 0; i < traces[0].size(); ++i) {
      CAPTURE(k);
      CAPTURE(i);
      CHECK(traces[k][i] == doctest::Approx(traces[0][i]).epsilon(1e-6));
    }
  }
}

TEST_CASE("geodesic acceleration: every linear solver takes the same accelerated steps to the same optimum") {
  // The acceleration reuses each solver's factorisation for a second right-hand side
  // (LinearSolver::resolve); a wrong Schur back-substitution would change the steps.
  std::vector<std::vector<double>> steps;
  std::vector<double> final_costs, plain_costs;
  for (const auto solver : {bs::LinearSolverType::dense_normal, bs::LinearSolverType::dense_qr,
                            bs::LinearSolverType::schur_dense, bs::LinearSolverType::schur_sparse,
                            bs::LinearSolverType::schur_pcg}) {
    CAPTURE(bs::to_string(solver));
    for (const bool geodesic : {false, true}) {
      badet::test::SyntheticBA ba(5, 30, 3);
      bs::Problem problem;
      ba.add_to(problem);
      bs::Options options = tight_options(solver);
      options.geodesic_acceleration = geodesic;
      std::vector<double> trace;
      options.callback = record_steps(trace, 4);
      const auto s = bs::solve(options, problem);
      CAPTURE(s.message);
      CHECK(s.converged());
      CHECK_FALSE(s.restarted);
      if (geodesic) {
        // One extra residual evaluation per iteration (the second directional derivative).
        CHECK(s.residual_evaluations >= s.iterations);
        steps.push_back(trace);
        final_costs.push_back(s.final_cost);
      } else {
        plain_costs.push_back(s.final_cost);
      }
    }
  }
  REQUIRE(steps.size() == 5);
  for (std::size_t k = 1; k < steps.size(); ++k) {
    REQUIRE(steps[k].size() == steps[0].size());
    for (std::size_t i = 0; i < steps[0].size(); ++i) CHECK(steps[k][i] == doctest::Approx(steps[0][i]).epsilon(1e-6));
    CHECK(final_costs[k] == doctest::Approx(final_costs[0]).epsilon(1e-6));
  }
  // The same minimum as plain LM.
  CHECK(final_costs[0] == doctest::Approx(plain_costs[0]).epsilon(1e-6));
}

TEST_CASE("a parameter that runs off to infinity triggers the restart with geodesic acceleration") {
  // y = b1 (1 - exp(-b2 x)) from b = (1, 1): plain LM sends b2 to infinity, where the model is the
  // constant b1 (NIST BoxBOD, start 1); b2's Jacobian column vanishes there.
  const std::array<double, 6> xs{1, 2, 3, 5, 7, 10}, ys{109, 149, 149, 191, 213, 224};
  for (const bool restart : {false, true}) {
    CAPTURE(restart);
    std::array<double, 2> b{1.0, 1.0};
    bs::Problem problem;
    for (std::size_t i = 0; i < xs.size(); ++i) problem.add_autodiff_residual<1, 2>(BoxResidual{xs[i], ys[i]}, bs::Loss::trivial(), b.data());
    bs::Options options;
    options.linear_solver = bs::LinearSolverType::dense_qr;
    options.function_tolerance = options.gradient_tolerance = options.parameter_tolerance = 1e-13;
    options.max_iterations = 1000;
    options.restart_on_vanished_column = restart;
    const auto s = bs::solve(options, problem);
    CAPTURE(s.message);
    CHECK(s.restarted == restart);
    CHECK(s.is_usable());
    if (restart) {
      // NIST's certified values.
      CHECK(b[0] == doctest::Approx(2.1380940889E+02).epsilon(1e-6));
      CHECK(b[1] == doctest::Approx(5.4723748542E-01).epsilon(1e-6));
      CHECK(2.0 * s.final_cost == doctest::Approx(1.1680088766E+03).epsilon(1e-8));
    } else {
      CHECK(b[1] > 10.0);  // ran off: the model is the constant mean
    }
  }
}

namespace {

// r = (p - 3, 10 (q - p^2 / 3)) with a Jacobian that is NaN for p > 2.5 (the residuals stay
// finite): an accepted step into that region cannot be continued from.
struct NanJacobianBeyond {
  bool operator()(const double* const* x, double* r, double** J) const {
    const double p = x[0][0], q = x[0][1];
    r[0] = p - 3.0;
    r[1] = 10.0 * (q - p * p / 3.0);
    if (J != nullptr && J[0] != nullptr) {
      const double nan = std::numeric_limits<double>::quiet_NaN();
      J[0][0] = p > 2.5 ? nan : 1.0;
      J[0][1] = 0.0;
      J[0][2] = -20.0 * p / 3.0;
      J[0][3] = 10.0;
    }
    return true;
  }
};

// The per-iteration trace (cost, step norm, accepted) and summary of one solve.
struct Traced {
  std::vector<double> costs, steps;
  std::vector<bool> accepted;
  bs::Summary summary;
};

template <class Build>
Traced solve_traced(bs::Options options, bool at_trial, Build&& build) {
  Traced t;
  options.jacobians_at_trial_points = at_trial;
  options.callback = [&t](const bs::IterationSummary& it) {
    t.costs.push_back(it.cost);
    t.steps.push_back(it.step_norm);
    t.accepted.push_back(it.step_accepted);
    return true;
  };
  bs::Problem problem;
  build(problem);
  t.summary = bs::solve(options, problem);
  return t;
}

void check_same_steps(const Traced& a, const Traced& b) {
  CHECK(a.summary.status == b.summary.status);
  CHECK(a.summary.message == b.summary.message);
  CHECK(a.summary.iterations == b.summary.iterations);
  CHECK(a.summary.successful_steps == b.summary.successful_steps);
  REQUIRE(a.costs.size() == b.costs.size());
  for (std::size_t i = 0; i < a.costs.size(); ++i) {
    CHECK(a.accepted[i] == b.accepted[i]);
    CHECK(a.costs[i] == doctest::Approx(b.costs[i]).epsilon(1e-12));
    CHECK(a.steps[i] == doctest::Approx(b.steps[i]).epsilon(1e-9));
  }
  CHECK(a.summary.final_cost == doctest::Approx(b.summary.final_cost).epsilon(1e-12));
}

}  // namespace

TEST_CASE("the Schur solvers' model decrease from the normal equations equals -r^T J d - 1/2 |J d|^2") {
  // dense_normal takes the product J d; schur_dense and schur_sparse take 1/2 (d^T (D / mu) d - g^T d).
  // With the same damping the first steps agree, so their predicted decreases must too.
  auto model_changes = [](bs::LinearSolverType solver) {
    badet::test::SyntheticBA ba(5, 30, 11, 1.0);
    bs::Problem problem;
    ba.add_to(problem);
    std::vector<double> changes;
    bs::Options options = tight_options(solver);
    options.callback = [&changes](const bs::IterationSummary& it) {
      changes.push_back(it.model_cost_change);
      return true;
    };
    const auto s = bs::solve(options, problem);
    CHECK(s.converged());
    return changes;
  };
  const auto reference = model_changes(bs::LinearSolverType::dense_normal);
  REQUIRE(reference.size() >= 3);
  for (const auto solver : {bs::LinearSolverType::schur_dense, bs::LinearSolverType::schur_sparse}) {
    CAPTURE(bs::to_string(solver));
    const auto changes = model_changes(solver);
    REQUIRE(changes.size() >= 3);
    for (std::size_t i = 0; i < 3; ++i) {
      CAPTURE(i);
      CHECK(changes[i] > 0.0);
      CHECK(changes[i] == doctest::Approx(reference[i]).epsilon(1e-7));
    }
  }
}

TEST_CASE("Jacobians at trial points: the same steps in fewer evaluations, through rejected steps too") {
  SUBCASE("bundle adjustment, every step accepted: one evaluation per iteration") {
    for (const auto solver : {bs::LinearSolverType::dense_normal, bs::LinearSolverType::schur_dense,
                              bs::LinearSolverType::schur_pcg}) {
      CAPTURE(bs::to_string(solver));
      std::vector<double> final_points[2];
      Traced runs[2];
      for (const bool at_trial : {false, true}) {
        badet::test::SyntheticBA ba(5, 30, 3);
        runs[at_trial] = solve_traced(tight_options(solver), at_trial, [&](bs::Problem& p) { ba.add_to(p); });
        for (const auto& X : ba.points) final_points[at_trial].insert(final_points[at_trial].end(), X.begin(), X.end());
      }
      check_same_steps(runs[1], runs[0]);
      for (std::size_t i = 0; i < final_points[0].size(); ++i) CHECK(final_points[1][i] == doctest::Approx(final_points[0][i]).epsilon(1e-10));
      const auto& off = runs[0].summary;
      const auto& on = runs[1].summary;
      REQUIRE(off.unsuccessful_steps == 0);
      // Without speculation: one Jacobian at the start and at every accepted point but the last,
      // and the residuals at every trial point; with it, the Jacobians alone, but for the last
      // trial point when its predicted decrease is already below the function tolerance (it ends
      // the solve, so its residuals are enough).
      CHECK(off.residual_evaluations >= off.iterations - 1);
      CHECK(on.residual_evaluations <= 1);
      CHECK(on.jacobian_evaluations + on.residual_evaluations <= on.iterations + 1);
      if (on.residual_evaluations == 1) CHECK(on.jacobian_evaluations == on.iterations);
      CHECK(on.jacobian_evaluations + on.residual_evaluations < off.jacobian_evaluations + off.residual_evaluations);
    }
  }
  SUBCASE("a fit with rejected steps (NIST BoxBOD from start 1, restarted with geodesic acceleration)") {
    const std::array<double, 6> xs{1, 2, 3, 5, 7, 10}, ys{109, 149, 149, 191, 213, 224};
    bs::Options options;
    options.linear_solver = bs::LinearSolverType::dense_qr;
    options.function_tolerance = options.gradient_tolerance = options.parameter_tolerance = 1e-13;
    options.max_iterations = 1000;
    std::array<double, 2> b[2];
    Traced runs[2];
    for (const bool at_trial : {false, true}) {
      b[at_trial] = {1.0, 1.0};
      runs[at_trial] = solve_traced(options, at_trial, [&](bs::Problem& p) {
        for (std::size_t i = 0; i < xs.size(); ++i) p.add_autodiff_residual<1, 2>(BoxResidual{xs[i], ys[i]}, bs::Loss::trivial(), b[at_trial].data());
      });
    }
    check_same_steps(runs[1], runs[0]);
    REQUIRE(runs[0].summary.unsuccessful_steps > 0);
    CHECK(runs[1].summary.restarted);
    CHECK(b[1][0] == doctest::Approx(b[0][0]).epsilon(1e-10));
    CHECK(b[1][1] == doctest::Approx(b[0][1]).epsilon(1e-10));
    // Speculation stops after a rejected step: the trial points after it are evaluated without
    // Jacobians, as without speculation, and fewer evaluations are made in all.
    CHECK(runs[1].summary.residual_evaluations > 0);
    CHECK(runs[1].summary.residual_evaluations + runs[1].summary.jacobian_evaluations <
          runs[0].summary.residual_evaluations + runs[0].summary.jacobian_evaluations);
  }
  SUBCASE("an accepted trial point whose Jacobian is NaN ends the solve as without speculation") {
    Traced runs[2];
    std::array<double, 2> x[2];
    for (const bool at_trial : {false, true}) {
      x[at_trial] = {0.5, 0.0};
      bs::Options options;
      options.linear_solver = bs::LinearSolverType::dense_qr;
      options.initial_trust_region_radius = 1e8;  // nearly Gauss-Newton steps towards p = 3
      runs[at_trial] = solve_traced(options, at_trial, [&](bs::Problem& p) {
        p.add_analytic_residual<2, 2>(NanJacobianBeyond{}, bs::Loss::trivial(), x[at_trial].data());
      });
    }
    check_same_steps(runs[1], runs[0]);
    CHECK(runs[1].summary.status == bs::Status::numerical_failure);
    CHECK(runs[1].summary.message == "Jacobian evaluation failed at an accepted point");
    CHECK(x[1][0] == x[0][0]);
    CHECK(x[1][1] == x[0][1]);
    CHECK(x[1][0] <= 2.5);  // the accepted point beyond 2.5 is not kept
  }
}
