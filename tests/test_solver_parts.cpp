// Robust losses, manifolds and failure handling of the solver.
#include <cmath>
#include <limits>
#include <random>

#include <doctest/doctest.h>

#include "badet/solver/levenberg_marquardt.hpp"
#include "badet/solver/trust_region.hpp"
#include "solver_test_problems.hpp"
#include "test_util.hpp"

namespace bs = badet::solver;
using Eigen::Vector3d;

TEST_CASE("robust losses: rho' and rho'' match central differences, rho(0) = 0, rho'(0) = 1") {
  for (const auto& loss : {bs::Loss::huber(1.3), bs::Loss::cauchy(0.7), bs::Loss::tukey(2.0), bs::Loss::soft_l1(0.9),
                           bs::Loss::arctan(1.1), bs::Loss::trivial()}) {
    CAPTURE(static_cast<int>(loss.kind));
    double rho0[3];
    loss.evaluate(0.0, rho0);
    CHECK(rho0[0] == doctest::Approx(0.0));
    CHECK(rho0[1] == doctest::Approx(1.0));
    for (double s : {0.01, 0.3, 0.8, 1.5, 3.0, 10.0}) {
      if (loss.kind == bs::LossKind::tukey && std::abs(s - 4.0) < 0.1) continue;  // kink at s = a^2
      if (loss.kind == bs::LossKind::huber && std::abs(s - 1.69) < 0.1) continue;
      double r[3]{}, rp[3]{}, rm[3]{};
      const double h = 1e-6;
      loss.evaluate(s, r);
      loss.evaluate(s + h, rp);
      loss.evaluate(s - h, rm);
      CHECK(r[1] == doctest::Approx((rp[0] - rm[0]) / (2 * h)).epsilon(1e-6));
      CHECK(r[2] == doctest::Approx((rp[1] - rm[1]) / (2 * h)).epsilon(1e-5).scale(1e-3));
      CHECK(r[1] >= 0.0);
      CHECK(r[0] <= s + 1e-12);  // robust losses never exceed the squared norm
    }
  }
  CHECK(bs::parse_loss("cauchy", 2.0).has_value());
  CHECK_FALSE(bs::parse_loss("cauchi", 2.0).has_value());
  CHECK_THROWS_AS(bs::Loss::huber(-1.0), std::invalid_argument);
  CHECK_THROWS_AS(bs::Loss::cauchy(std::nan("")), std::invalid_argument);
}

namespace {

struct Line {
  double x, y;
  template <class T>
  bool operator()(const T* p, T* r) const {
    r[0] = T(y) - (p[0] * x + p[1]);
    return true;
  }
};

}  // namespace

TEST_CASE("a robust loss rejects gross outliers that pull the least-squares line away") {
  std::mt19937_64 rng(2);
  std::normal_distribution<double> n(0.0, 0.05);
  std::vector<std::pair<double, double>> pts;
  for (int i = 0; i < 100; ++i) {
    const double x = 0.1 * i;
    double y = 1.5 * x - 2.0 + n(rng);
    if (i % 5 == 0) y += 30.0;  // 20% outliers
    pts.emplace_back(x, y);
  }
  auto fit = [&](bs::Loss loss) {
    std::array<double, 2> p{0.0, 0.0};
    bs::Problem problem;
    for (const auto& [x, y] : pts) problem.add_autodiff_residual<1, 2>(Line{x, y}, loss, p.data());
    bs::Options o;
    o.linear_solver = bs::LinearSolverType::dense_qr;
    const auto s = bs::solve(o, problem);
    CHECK(s.is_usable());
    return p;
  };
  const auto plain = fit(bs::Loss::trivial());
  for (const auto& loss : {bs::Loss::cauchy(0.2), bs::Loss::tukey(0.5), bs::Loss::huber(0.1), bs::Loss::soft_l1(0.1),
                           bs::Loss::arctan(0.5)}) {
    CAPTURE(static_cast<int>(loss.kind));
    const auto robust = fit(loss);
    CHECK(std::abs(plain[1] - (-2.0)) > 3.0);
    CHECK(std::abs(robust[0] - 1.5) < (loss.kind == bs::LossKind::huber || loss.kind == bs::LossKind::soft_l1 ? 0.1 : 0.02));
    CHECK(std::abs(robust[1] - (-2.0)) < (loss.kind == bs::LossKind::huber || loss.kind == bs::LossKind::soft_l1 ? 1.0 : 0.1));
  }
}

TEST_CASE("manifolds: x (+) (y (-) x) = y, (x (+) d) (-) x = d, plus Jacobian matches differences") {
  std::mt19937_64 rng(4);
  std::normal_distribution<double> n;
  for (const auto m : {bs::Manifold::so3(), bs::Manifold::se3(), bs::Manifold::yaw_pose(), bs::Manifold::euclidean()}) {
    const int size = m.ambient_size(5);
    const int tangent = m.tangent_size(5);
    for (int trial = 0; trial < 20; ++trial) {
      Eigen::VectorXd x(size), d(tangent), y(size), back(tangent);
      Eigen::VectorXd t0(tangent);
      for (int i = 0; i < tangent; ++i) t0[i] = n(rng);
      const Eigen::VectorXd zero = Eigen::VectorXd::Zero(size);
      // A random element: the identity (or zero) moved by a random tangent vector.
      Eigen::VectorXd origin = zero;
      if (m.kind == bs::ManifoldKind::so3 || m.kind == bs::ManifoldKind::se3) origin[3] = 1.0;
      m.plus(origin.data(), t0.data(), x.data(), size);
      for (int i = 0; i < tangent; ++i) d[i] = 0.3 * n(rng);
      m.plus(x.data(), d.data(), y.data(), size);
      m.minus(y.data(), x.data(), back.data(), size);
      CHECK((back - d).norm() <= 1e-10);
      Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> J(size, tangent), Jn(size, tangent);
      m.plus_jacobian(x.data(), J.data(), size);
      for (int k = 0; k < tangent; ++k) {
        Eigen::VectorXd e = Eigen::VectorXd::Zero(tangent), yp(size), ym(size);
        e[k] = 1e-6;
        m.plus(x.data(), e.data(), yp.data(), size);
        e[k] = -1e-6;
        m.plus(x.data(), e.data(), ym.data(), size);
        Jn.col(k) = (yp - ym) / 2e-6;
      }
      CHECK((J - Jn).norm() <= 1e-7);
    }
  }
}

namespace {

// Fails (or returns NaN) when p[0] leaves [lo, hi]; otherwise (p - 3)^2 in each coordinate.
struct Fragile {
  double lo, hi;
  bool nan_instead;
  template <class T>
  bool operator()(const T* p, T* r) const {
    if (!(p[0] > T(lo) && p[0] < T(hi))) {
      if (!nan_instead) return false;
      r[0] = T(std::numeric_limits<double>::quiet_NaN());
      r[1] = T(0.0);
      return true;
    }
    r[0] = p[0] - T(3.0);
    r[1] = T(10.0) * (p[1] - p[0] * p[0] / T(3.0));
    return true;
  }
};

}  // namespace

TEST_CASE("failed or NaN residuals at a trial point reject the step; at the start they stop with a status") {
  for (bool nan_instead : {false, true}) {
    std::array<double, 2> p{0.5, 0.0};
    bs::Problem problem;
    problem.add_autodiff_residual<2, 2>(Fragile{0.0, 3.5, nan_instead}, bs::Loss::trivial(), p.data());
    bs::Options o;
    o.initial_trust_region_radius = 1e8;  // the first full step overshoots into the failing region
    o.linear_solver = bs::LinearSolverType::dense_qr;
    o.function_tolerance = 1e-14;
    const auto s = bs::solve(o, problem);
    CAPTURE(s.message);
    CHECK(s.is_usable());
    CHECK(p[0] == doctest::Approx(3.0).epsilon(1e-6));

    std::array<double, 2> q{-1.0, 0.0};
    bs::Problem bad;
    bad.add_autodiff_residual<2, 2>(Fragile{0.0, 3.5, nan_instead}, bs::Loss::trivial(), q.data());
    const auto sb = bs::solve(o, bad);
    CHECK(sb.status == (nan_instead ? bs::Status::numerical_failure : bs::Status::user_failure));
    CHECK(q[0] == -1.0);  // untouched
  }
}

TEST_CASE("invalid problems and options give Status::invalid_problem with a message, never a crash") {
  std::array<double, 2> p{std::nan(""), 0.0};
  bs::Problem problem;
  problem.add_autodiff_residual<2, 2>(Fragile{-10.0, 10.0, false}, bs::Loss::trivial(), p.data());
  auto s = bs::solve(bs::Options{}, problem);
  CHECK(s.status == bs::Status::invalid_problem);
  CHECK(s.message.find("NaN") != std::string::npos);

  p = {1.0, 1.0};
  bs::Options bad;
  bad.max_iterations = -1;
  s = bs::solve(bad, problem);
  CHECK(s.status == bs::Status::invalid_problem);
  CHECK(s.message.find("max_iterations") != std::string::npos);

  problem.set_constant(p.data());
  s = bs::solve(bs::Options{}, problem);
  CHECK(s.status == bs::Status::invalid_problem);

  bs::Problem empty;
  CHECK(bs::solve(bs::Options{}, empty).status == bs::Status::invalid_problem);

  bs::Options schur;
  schur.linear_solver = bs::LinearSolverType::schur_dense;
  problem.set_constant(p.data(), false);
  s = bs::solve(schur, problem);
  CHECK(s.status == bs::Status::invalid_problem);  // nothing to eliminate

  std::array<double, 3> wrong{};
  const auto mismatched = [&] {
    problem.add_autodiff_residual<2, 3>(
        [](const auto* x, auto* r) {
          r[0] = x[0];
          r[1] = x[2];
          return true;
        },
        bs::Loss::trivial(), p.data());
  };
  CHECK_THROWS_AS(mismatched(), std::invalid_argument);
  CHECK_THROWS_AS(problem.add_parameter_block(wrong.data(), 3, bs::Manifold::se3()), std::invalid_argument);
  CHECK_THROWS_AS(problem.set_bounds(wrong.data(), 0, 0.0, 1.0), std::invalid_argument);
  CHECK(bs::parse_linear_solver("schur_dense").has_value());
  CHECK_FALSE(bs::parse_linear_solver("schur").has_value());
}

TEST_CASE("bounds are respected and active bounds end the solve at the constrained optimum") {
  std::array<double, 2> p{1.0, 0.0};
  bs::Problem problem;
  problem.add_autodiff_residual<2, 2>(Fragile{-10.0, 10.0, false}, bs::Loss::trivial(), p.data());
  problem.set_bounds(p.data(), 0, -5.0, 2.0);
  bs::Options o;
  o.linear_solver = bs::LinearSolverType::dense_qr;
  o.function_tolerance = 1e-15;
  o.parameter_tolerance = 1e-15;
  const auto s = bs::solve(o, problem);
  CAPTURE(s.message);
  CHECK(s.is_usable());
  CHECK(p[0] == doctest::Approx(2.0));
  CHECK(p[1] == doctest::Approx(4.0 / 3.0).epsilon(1e-6));
}

TEST_CASE("SE3 and yaw-pose manifolds in a pose solve converge to the true pose") {
  badet::test::SyntheticBA ba(4, 60, 8, 0.0);
  // Hold the points at the truth and solve the poses only.
  ba.points = ba.points_true;
  bs::Problem problem;
  ba.add_to(problem);
  for (auto& X : ba.points) problem.set_constant(X.data());
  bs::Options o;
  o.function_tolerance = 1e-14;
  o.parameter_tolerance = 1e-14;
  const auto s = bs::solve(o, problem);
  CHECK(s.is_usable());
  CHECK(s.final_cost < 1e-12);
  for (std::size_t i = 2; i < ba.poses.size(); ++i) {
    for (std::size_t k = 4; k < 7; ++k) CHECK(ba.poses[i][k] == doctest::Approx(ba.poses_true[i][k]).epsilon(1e-7));
  }
}

TEST_CASE("DenseCholesky: the same factor and solve as Eigen's LLT on both sides of kMaxUnblocked; not PD gives false") {
  std::mt19937 rng(7);
  std::normal_distribution<double> n01;
  constexpr int kLimit = static_cast<int>(bs::detail::DenseCholesky::kMaxUnblocked);
  for (const int n : {1, 2, 3, 7, 80, kLimit, kLimit + 1, 300}) {
    CAPTURE(n);
    Eigen::MatrixXd G(n, n + 5);
    for (Eigen::Index i = 0; i < G.size(); ++i) G.data()[i] = n01(rng);
    const Eigen::MatrixXd A = G * G.transpose() + 1e-3 * Eigen::MatrixXd::Identity(n, n);
    Eigen::VectorXd b(n);
    for (Eigen::Index i = 0; i < n; ++i) b[i] = n01(rng);
    Eigen::MatrixXd work = A;
    work.triangularView<Eigen::StrictlyUpper>().setConstant(std::numeric_limits<double>::quiet_NaN());  // lower triangle only
    bs::detail::DenseCholesky chol;
    chol.reserve(n);
    REQUIRE(chol.compute(work));
    Eigen::VectorXd x = b;
    chol.solve_in_place(x);
    const Eigen::VectorXd oracle = A.llt().solve(b);
    CHECK((x - oracle).norm() <= 1e-9 * oracle.norm());
    CHECK((A * x - b).norm() <= 1e-9 * b.norm() * A.norm());
  }
  for (const int n : {3, 80, 300}) {
    CAPTURE(n);
    Eigen::MatrixXd A = Eigen::MatrixXd::Identity(n, n);
    A(n - 1, n - 1) = -1.0;  // indefinite
    bs::detail::DenseCholesky chol;
    chol.reserve(n);
    CHECK_FALSE(chol.compute(A));
    Eigen::MatrixXd B = Eigen::MatrixXd::Identity(n, n);
    B(1, 1) = std::numeric_limits<double>::quiet_NaN();
    CHECK_FALSE(chol.compute(B));
  }
}

TEST_CASE("the trust region follows Nielsen's rule and counts invalid steps in a row") {
  badet::solver::TrustRegionSettings settings;
  settings.initial_radius = 100;
  settings.max_radius = 1000;
  settings.min_radius = 1e-3;
  settings.max_consecutive_invalid_steps = 3;
  badet::solver::TrustRegion region(settings);
  CHECK(region.radius() == 100);
  CHECK(region.accepts(0.5));
  CHECK_FALSE(region.accepts(settings.min_relative_decrease));
  region.rejected();  // mu / 2, nu = 4
  CHECK(region.radius() == 50);
  region.rejected();  // mu / 4, nu = 8
  CHECK(region.radius() == 12.5);
  region.accepted(1.0);  // 1 - (2 - 1)^3 = 0: mu x 3, nu = 2
  CHECK(region.radius() == doctest::Approx(37.5));
  region.accepted(0.5);  // factor 1: unchanged
  CHECK(region.radius() == doctest::Approx(37.5));
  region.accepted(0.0);  // factor 2: mu / 2
  CHECK(region.radius() == doctest::Approx(18.75));
  for (int i = 0; i < 5; ++i) region.accepted(1.0);
  CHECK(region.radius() == 1000);  // capped at max_radius
  CHECK_FALSE(region.invalid());
  CHECK_FALSE(region.invalid());
  region.evaluated();  // an evaluated step ends the run
  CHECK_FALSE(region.invalid());
  CHECK_FALSE(region.invalid());
  CHECK(region.invalid());
  while (!region.too_small()) region.rejected();
  CHECK(region.radius() < settings.min_radius);
  CHECK(badet::solver::parameter_converged(1e-9, 1.0, 1e-8));
  CHECK_FALSE(badet::solver::parameter_converged(1e-7, 1.0, 1e-8));
  CHECK(badet::solver::function_converged(-1e-7, 1.0, 1e-6));
  CHECK_FALSE(badet::solver::function_converged(2e-6, 1.0, 1e-6));
}

namespace {

// The smallest model of the trust-region loop: r(x) = x^2 - 2, J = 2 x, undamped diagonal J^2.
// A model of the generic problem shape, written out so that the loop is tested on its own.
struct SquareRootModel {
  double x{3}, x_trial{3}, step{0};
  int linearizations{0};
  double jacobian() const { return 2 * x; }
  double residual(double at) const { return at * at - 2; }
  bs::StepResult compute_step(double radius, bs::IterationSummary&, bs::Summary&) {
    const double J = jacobian();
    step = -J * residual(x) / (J * J + J * J / radius);
    return std::isfinite(step) ? bs::StepResult::ok : bs::StepResult::failed;
  }
  double step_norm() const { return std::abs(step); }
  double state_norm() const { return std::abs(x); }
  bs::ModelDecrease model_decrease(double radius) {
    x_trial = x + step;
    const double J = jacobian();
    const double Jd = J * step;
    bs::ModelDecrease out;
    out.damping = step * step * J * J / radius;
    out.total = -residual(x) * Jd - 0.5 * Jd * Jd;
    return out;
  }
  bs::TrialEvaluation evaluate_trial(bool, double& cost, bs::Summary& s) {
    ++s.residual_evaluations;
    cost = 0.5 * residual(x_trial) * residual(x_trial);
    return {std::isfinite(cost), false};
  }
  void accept_trial() { std::swap(x, x_trial); }
  void restore_point() { std::swap(x, x_trial); }
  bool linearize_accepted(bool, double&, bool&, bs::Summary& s, double& gradient_norm) {
    ++s.jacobian_evaluations;
    ++linearizations;
    gradient_norm = std::abs(jacobian() * residual(x));
    return true;
  }
};

struct NotAModel {
  double step_norm() const { return 0; }
};

}  // namespace

TEST_CASE("the trust-region loop runs any TrustRegionModel to its minimum, counting and stopping as documented") {
  static_assert(bs::TrustRegionModel<SquareRootModel>);
  static_assert(!bs::TrustRegionModel<NotAModel>);
  bs::Options options;
  options.function_tolerance = 1e-14;
  options.parameter_tolerance = 1e-14;
  int calls = 0;
  options.callback = [&](const bs::IterationSummary& it) {
    ++calls;
    CHECK(it.iteration == calls);
    return true;
  };
  SquareRootModel model;
  bs::Summary s;
  const double start_cost = 0.5 * model.residual(model.x) * model.residual(model.x);
  const auto out = bs::run_trust_region(model, options, s, 100, start_cost, std::abs(model.jacobian() * model.residual(model.x)));
  CHECK((out.status == bs::Status::converged_function || out.status == bs::Status::converged_gradient ||
         out.status == bs::Status::converged_parameter));
  CHECK(model.x == doctest::Approx(std::sqrt(2.0)).epsilon(1e-10));
  CHECK(out.cost < 1e-20);
  // The parameter test ends an iteration before its step is tried or reported.
  const int untried = out.status == bs::Status::converged_parameter ? 1 : 0;
  CHECK(s.iterations == s.successful_steps + s.unsuccessful_steps + untried);
  CHECK(s.residual_evaluations == s.successful_steps + s.unsuccessful_steps);
  CHECK(s.jacobian_evaluations == model.linearizations);
  CHECK(calls == s.iterations - untried);

  // The callback stops the loop after its first iteration.
  SquareRootModel again;
  bs::Summary s2;
  options.callback = [](const bs::IterationSummary&) { return false; };
  const auto stopped = bs::run_trust_region(again, options, s2, 100, start_cost, 1.0);
  CHECK(stopped.status == bs::Status::user_abort);
  CHECK(s2.iterations == 1);

  // A gradient already below the tolerance ends the loop before any step.
  SquareRootModel at_start;
  bs::Summary s3;
  options.callback = nullptr;
  const auto flat = bs::run_trust_region(at_start, options, s3, 100, start_cost, 0.0);
  CHECK(flat.status == bs::Status::converged_gradient);
  CHECK(s3.iterations == 0);
}
