// The 54 NIST StRD runs (27 problems x 2 starts) solved side by side by badet's native
// Levenberg-Marquardt and by Ceres 2.1 (LM, DENSE_QR, AutoDiffCostFunction over the same residual
// functors), with the same tolerances (1e-13 by default, the setting of the Ceres
// reference) and iteration limit. Prints per run the LRE of each, then the counts of runs with
// LRE >= 4 and >= 6.
// Exit codes: 0 on a completed run, 2 when the data folder is missing.
// ctest: ../shared/data/nist --json
#include <algorithm>
#include <array>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <ceres/ceres.h>
#include <glog/logging.h>
#include <nlohmann/json.hpp>

#include "nist_strd.hpp"
#include "badet/solver/levenberg_marquardt.hpp"

namespace fs = std::filesystem;
namespace bs = badet::solver;
namespace nist = badet::nist;

namespace {

struct Result {
  double lre = 0;
  int iterations = 0;
  double time_s = 0;
  std::string status;
};

struct Run {
  std::string problem;
  int start = 0;
  Result native;
  Result ceres;
};

fs::path default_dir() {
  if (const char* env = std::getenv("BADET_DATA_DIR")) return fs::path(env) / "nist";
  return fs::path("..") / "shared" / "data" / "nist";
}

template <class Model>
Result solve_native(const nist::Dataset& d, int start, const bs::Options& options) {
  constexpr int P = Model::kNumParameters;
  const auto t0 = std::chrono::steady_clock::now();
  std::array<double, P> b{};
  std::copy(d.start(start).begin(), d.start(start).end(), b.begin());
  bs::Problem problem;
  for (std::size_t i = 0; i < d.y.size(); ++i) {
    problem.add_autodiff_residual<1, P>(nist::make_residual<Model>(d, i), bs::Loss::trivial(), b.data());
  }
  const bs::Summary summary = bs::solve(options, problem);
  const auto t1 = std::chrono::steady_clock::now();
  return {nist::log_relative_error(d, b.data()), summary.iterations, std::chrono::duration<double>(t1 - t0).count(),
          bs::to_string(summary.status)};
}

template <class Model>
Result solve_ceres(const nist::Dataset& d, int start, const ceres::Solver::Options& options) {
  constexpr int P = Model::kNumParameters;
  const auto t0 = std::chrono::steady_clock::now();
  std::array<double, P> b{};
  std::copy(d.start(start).begin(), d.start(start).end(), b.begin());
  ceres::Problem problem;
  for (std::size_t i = 0; i < d.y.size(); ++i) {
    using F = nist::NistResidual<Model>;
    problem.AddResidualBlock(new ceres::AutoDiffCostFunction<F, 1, P>(new F(nist::make_residual<Model>(d, i))),
                             nullptr, b.data());
  }
  ceres::Solver::Summary summary;
  ceres::Solve(options, &problem, &summary);
  const auto t1 = std::chrono::steady_clock::now();
  return {nist::log_relative_error(d, b.data()), static_cast<int>(summary.iterations.size()) - 1,
          std::chrono::duration<double>(t1 - t0).count(), ceres::TerminationTypeToString(summary.termination_type)};
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"NIST StRD: badet's Levenberg-Marquardt beside Ceres's, 27 problems x 2 starts"};
  fs::path dir = default_dir();
  bool json = false;
  double tolerance = 1e-13;
  int max_iterations = 1000;
  std::string solver_name = "dense_qr";
  app.add_option("dir", dir, "folder with the NIST .dat files")->capture_default_str();
  app.add_flag("--json", json, "print one JSON object instead of a table");
  app.add_option("--tolerance", tolerance, "function, gradient and parameter tolerance of both solvers")
      ->capture_default_str();
  app.add_option("--max-iterations", max_iterations, "iteration limit of both solvers")->capture_default_str();
  app.add_option("--solver", solver_name, "native linear solver: dense_qr, dense_normal, ...")->capture_default_str();
  CLI11_PARSE(app, argc, argv);
  const auto linear_solver = bs::parse_linear_solver(solver_name);
  if (!linear_solver) {
    std::cerr << "unknown --solver " << solver_name << "\n";
    return 1;
  }
  bs::Options options;
  options.linear_solver = *linear_solver;
  options.function_tolerance = tolerance;
  options.gradient_tolerance = tolerance;
  options.parameter_tolerance = tolerance;
  options.max_iterations = max_iterations;
  if (!fs::is_directory(dir)) {
    std::cerr << "NIST data folder not found: " << dir << " (give DIR or set BADET_DATA_DIR)\n";
    return 2;
  }

  FLAGS_minloglevel = google::GLOG_ERROR;  // Ceres warns on each non-finite trial residual
  ceres::Solver::Options copts;
  copts.linear_solver_type = ceres::DENSE_QR;
  copts.minimizer_type = ceres::TRUST_REGION;
  copts.trust_region_strategy_type = ceres::LEVENBERG_MARQUARDT;
  copts.function_tolerance = tolerance;
  copts.gradient_tolerance = tolerance;
  copts.parameter_tolerance = tolerance;
  copts.max_num_iterations = max_iterations;
  copts.num_threads = 1;
  copts.logging_type = ceres::SILENT;

  std::vector<Run> runs;
  nist::for_each_model([&]<class Model>() {
    const auto d = nist::read_dataset(dir / (std::string(Model::kName) + ".dat"));
    for (int start : {1, 2}) {
      runs.push_back(
          {Model::kName, start, solve_native<Model>(d, start, options), solve_ceres<Model>(d, start, copts)});
      const Run& r = runs.back();
      std::fprintf(stderr, "[%2zu/54] %-9s start %d  LRE native %5.2f  ceres %5.2f\n", runs.size(), r.problem.c_str(),
                   r.start, r.native.lre, r.ceres.lre);
    }
  });

  const auto count = [&](double lre, Result Run::*which) {
    return static_cast<int>(
        std::count_if(runs.begin(), runs.end(), [&](const Run& r) { return (r.*which).lre >= lre; }));
  };
  const auto totals = [&](Result Run::*which) {
    double t = 0;
    for (const auto& r : runs) t += (r.*which).time_s;
    return t;
  };
  if (json) {
    const auto result_json = [](const Result& r) {
      return nlohmann::json{{"lre", r.lre}, {"iterations", r.iterations}, {"time_s", r.time_s}, {"status", r.status}};
    };
    nlohmann::json out;
    out["native"] = {{"linear_solver", bs::to_string(options.linear_solver)},
                     {"max_iterations", options.max_iterations},
                     {"function_tolerance", options.function_tolerance},
                     {"gradient_tolerance", options.gradient_tolerance},
                     {"parameter_tolerance", options.parameter_tolerance},
                     {"lre_ge_4", count(4.0, &Run::native)},
                     {"lre_ge_6", count(6.0, &Run::native)},
                     {"total_time_s", totals(&Run::native)}};
    out["ceres"] = {{"version", CERES_VERSION_STRING},
                    {"linear_solver", "DENSE_QR"},
                    {"max_iterations", max_iterations},
                    {"tolerance", tolerance},
                    {"lre_ge_4", count(4.0, &Run::ceres)},
                    {"lre_ge_6", count(6.0, &Run::ceres)},
                    {"total_time_s", totals(&Run::ceres)}};
    out["runs"] = nlohmann::json::array();
    for (const auto& r : runs) {
      out["runs"].push_back({{"problem", r.problem},
                             {"start", r.start},
                             {"native", result_json(r.native)},
                             {"ceres", result_json(r.ceres)}});
    }
    std::cout << out.dump(2) << "\n";
  } else {
    std::printf("native: LM %s; Ceres %s: LM DENSE_QR; both: tolerances %g, at most %d iterations\n",
                bs::to_string(options.linear_solver), CERES_VERSION_STRING, tolerance, max_iterations);
    std::printf("%-9s %5s | %6s %5s %-22s | %6s %5s %s\n", "problem", "start", "LRE", "iter", "native status", "LRE",
                "iter", "ceres status");
    for (const auto& r : runs) {
      std::printf("%-9s %5d | %6.2f %5d %-22s | %6.2f %5d %s\n", r.problem.c_str(), r.start, r.native.lre,
                  r.native.iterations, r.native.status.c_str(), r.ceres.lre, r.ceres.iterations,
                  r.ceres.status.c_str());
    }
    std::printf("LRE >= 4: native %d, ceres %d; LRE >= 6: native %d, ceres %d (of %zu); "
                "time native %.3f s, ceres %.3f s\n",
                count(4.0, &Run::native), count(4.0, &Run::ceres), count(6.0, &Run::native), count(6.0, &Run::ceres),
                runs.size(), totals(&Run::native), totals(&Run::ceres));
  }
  return 0;
}
