// The 27 NIST StRD nonlinear regression problems from both starting points (54 runs), solved by
// badet's Levenberg-Marquardt with automatic derivatives. Prints per run the log relative error
// (LRE, minimum over the parameters) against NIST's certified values, the iterations, the time and
// the termination status, then the counts of runs with LRE >= 4 and >= 6. Progress goes to stderr
// (with --trace, every iteration too).
// Exit codes: 0 on a completed run (whatever the counts), 2 when the data folder is missing.
// ctest: ../shared/data/nist --json
#include <algorithm>
#include <array>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <optional>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "nist_strd.hpp"
#include "badet/solver/levenberg_marquardt.hpp"

namespace fs = std::filesystem;
namespace bs = badet::solver;
namespace nist = badet::nist;

namespace {

struct Run {
  std::string problem;
  int start = 0;
  double lre = 0;          // min over parameters of -log10(|b - b_cert| / |b_cert|)
  double rss = 0;          // residual sum of squares at the solution (2 x final cost)
  double certified_rss = 0;
  int iterations = 0;
  double time_s = 0;       // problem set-up and solve
  std::string status;
  std::string message;
  bool restarted = false;  // solved again with geodesic acceleration (Options::restart_on_vanished_column)
  std::vector<double> b;
};

fs::path default_dir() {
  if (const char* env = std::getenv("BADET_DATA_DIR")) return fs::path(env) / "nist";
  return fs::path("..") / "shared" / "data" / "nist";
}

template <class Model>
Run solve_native(const nist::Dataset& d, int start, const bs::Options& options) {
  constexpr int P = Model::kNumParameters;
  nist::require_matches<Model>(d);
  const auto t0 = std::chrono::steady_clock::now();
  std::array<double, P> b{};
  std::copy(d.start(start).begin(), d.start(start).end(), b.begin());
  bs::Problem problem;
  for (std::size_t i = 0; i < d.y.size(); ++i) {
    problem.add_autodiff_residual<1, P>(nist::make_residual<Model>(d, i), bs::Loss::trivial(), b.data());
  }
  const bs::Summary summary = bs::solve(options, problem);
  const auto t1 = std::chrono::steady_clock::now();
  Run run;
  run.problem = Model::kName;
  run.start = start;
  run.lre = nist::log_relative_error(d, b.data());
  run.rss = nist::residual_sum_of_squares<Model>(d, b.data());
  run.certified_rss = d.certified_rss;
  run.iterations = summary.iterations;
  run.time_s = std::chrono::duration<double>(t1 - t0).count();
  run.status = bs::to_string(summary.status);
  run.message = summary.message;
  run.restarted = summary.restarted;
  run.b.assign(b.begin(), b.end());
  return run;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"NIST StRD nonlinear regression: 27 problems x 2 starts with badet's Levenberg-Marquardt"};
  fs::path dir = default_dir();
  bool json = false;
  std::string solver_name = "dense_qr";
  std::vector<std::string> only;
  bs::Options options;
  app.add_option("dir", dir, "folder with the NIST .dat files")->capture_default_str();
  app.add_flag("--json", json, "print one JSON object instead of a table");
  app.add_option("--solver", solver_name,
                 "linear solver: dense_qr, dense_normal (the schur_* ones need a 3-parameter block to eliminate)")
      ->capture_default_str();
  app.add_option("--problem", only, "run only these problems (repeatable)");
  std::optional<double> tolerance;
  app.add_option("--tolerance", tolerance, "set the function, gradient and parameter tolerances at once");
  app.add_option("--max-iterations", options.max_iterations)->capture_default_str();
  app.add_option("--function-tolerance", options.function_tolerance)->capture_default_str();
  app.add_option("--gradient-tolerance", options.gradient_tolerance)->capture_default_str();
  app.add_option("--parameter-tolerance", options.parameter_tolerance)->capture_default_str();
  app.add_option("--initial-trust-region-radius", options.initial_trust_region_radius)->capture_default_str();
  app.add_option("--min-lm-diagonal", options.min_lm_diagonal)->capture_default_str();
  app.add_option("--max-consecutive-invalid-steps", options.max_consecutive_invalid_steps)->capture_default_str();
  app.add_option("--jacobi-scaling", options.jacobi_scaling)->capture_default_str();
  app.add_option("--geodesic-acceleration", options.geodesic_acceleration)->capture_default_str();
  app.add_option("--geodesic-step", options.geodesic_step)->capture_default_str();
  app.add_option("--max-acceleration-ratio", options.max_acceleration_ratio)->capture_default_str();
  app.add_option("--restart-on-vanished-column", options.restart_on_vanished_column)->capture_default_str();
  app.add_option("--jacobians-at-trial-points", options.jacobians_at_trial_points)->capture_default_str();
  bool trace = false;
  app.add_flag("--trace", trace, "print every iteration (cost, rho, step norm, radius) to stderr");
  CLI11_PARSE(app, argc, argv);

  if (tolerance) {
    options.function_tolerance = *tolerance;
    options.gradient_tolerance = *tolerance;
    options.parameter_tolerance = *tolerance;
  }
  const auto linear_solver = bs::parse_linear_solver(solver_name);
  if (!linear_solver) {
    std::cerr << "unknown --solver " << solver_name << "\n";
    return 1;
  }
  options.linear_solver = *linear_solver;
  if (trace) {
    options.callback = [](const bs::IterationSummary& it) {
      std::fprintf(stderr, "  it %4d cost %.10e rho %+.3e |d| %.3e |g| %.3e mu %.3e damping %.9f %s\n", it.iteration,
                   it.cost, it.relative_decrease, it.step_norm, it.gradient_max_norm, it.trust_region_radius,
                   it.damping_share, it.step_accepted ? "accepted" : "rejected");
      return true;
    };
  }
  if (!fs::is_directory(dir)) {
    std::cerr << "NIST data folder not found: " << dir << " (give DIR or set BADET_DATA_DIR)\n";
    return 2;
  }
  for (const auto& name : only) {
    if (!nist::visit_model(name, []<class Model>() {})) {
      std::cerr << "unknown --problem " << name << "\n";
      return 1;
    }
  }

  std::vector<Run> runs;
  const std::size_t total = 2 * (only.empty() ? nist::kNumModels : only.size());
  nist::for_each_model([&]<class Model>() {
    if (!only.empty() && std::find(only.begin(), only.end(), Model::kName) == only.end()) return;
    const auto d = nist::read_dataset(dir / (std::string(Model::kName) + ".dat"));
    for (int start : {1, 2}) {
      runs.push_back(solve_native<Model>(d, start, options));
      const Run& r = runs.back();
      std::fprintf(stderr, "[%2zu/%zu] %-9s start %d  LRE %5.2f  %3d it  %s\n", runs.size(), total, r.problem.c_str(),
                   r.start, r.lre, r.iterations, r.status.c_str());
    }
  });

  const auto count = [&](double lre) {
    return static_cast<int>(std::count_if(runs.begin(), runs.end(), [&](const Run& r) { return r.lre >= lre; }));
  };
  const int solved4 = count(4.0);
  const int solved6 = count(6.0);
  double total_time = 0;
  for (const auto& r : runs) total_time += r.time_s;

  if (json) {
    nlohmann::json out;
    out["solver"] = std::string("native LM, ") + bs::to_string(options.linear_solver);
    out["options"] = {{"max_iterations", options.max_iterations},
                      {"geodesic_acceleration", options.geodesic_acceleration},
                      {"restart_on_vanished_column", options.restart_on_vanished_column},
                      {"function_tolerance", options.function_tolerance},
                      {"gradient_tolerance", options.gradient_tolerance},
                      {"parameter_tolerance", options.parameter_tolerance}};
    out["runs"] = nlohmann::json::array();
    for (const auto& r : runs) {
      out["runs"].push_back({{"problem", r.problem},
                             {"start", r.start},
                             {"lre", r.lre},
                             {"rss", r.rss},
                             {"certified_rss", r.certified_rss},
                             {"iterations", r.iterations},
                             {"time_s", r.time_s},
                             {"status", r.status},
                             {"message", r.message},
                             {"restarted", r.restarted},
                             {"b", r.b}});
    }
    out["num_runs"] = runs.size();
    out["lre_ge_4"] = solved4;
    out["lre_ge_6"] = solved6;
    out["total_time_s"] = total_time;
    std::cout << out.dump(2) << "\n";
  } else {
    std::printf("native LM (%s), max_iterations %d, tolerances: function %g, gradient %g, parameter %g\n",
                bs::to_string(options.linear_solver), options.max_iterations, options.function_tolerance,
                options.gradient_tolerance, options.parameter_tolerance);
    std::printf("%-9s %5s %6s %12s %5s %9s  %s\n", "problem", "start", "LRE", "RSS/cert", "iter", "time_ms", "status");
    for (const auto& r : runs) {
      std::printf("%-9s %5d %6.2f %12.6g %5d %9.3f  %s%s\n", r.problem.c_str(), r.start, r.lre,
                  r.rss / r.certified_rss, r.iterations, 1e3 * r.time_s, r.status.c_str(),
                  r.restarted ? " (restarted)" : "");
    }
    std::printf("runs %zu: LRE >= 4: %d, LRE >= 6: %d; total %.3f s\n", runs.size(), solved4, solved6, total_time);
  }
  return 0;
}
