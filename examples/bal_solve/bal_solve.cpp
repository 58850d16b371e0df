// Solves a BAL problem with the native LM variants and with Ceres 2.1 side by side:
//   bal_solve FILE --solver NAME [--loss huber --loss-scale S] [--cameras K --point-stride S] [--json]
// NAME is a native linear solver (schur_dense, schur_sparse, schur_pcg, dense_normal, dense_qr),
// ceres_<same> (Ceres with badet's functor through the adapter), ceres_autodiff_<same> (Ceres with
// its own autodiff of the same templated functor, Ceres at its best), or `all`.
// Prints initial and final cost, iterations, time and termination per solver. --cameras K solves the
// sub-problem of the first K cameras (and every S-th point two of them see): bal_subproblem.
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "badet/ceres/solver.hpp"
#include "badet/solver/bal.hpp"
#include "badet/solver/levenberg_marquardt.hpp"

namespace bs = badet::solver;

namespace {

struct Run {
  std::string solver;
  bs::Summary summary;
};

const std::vector<std::string> kLinear = {"schur_dense", "schur_sparse", "schur_pcg", "dense_normal", "dense_qr"};

std::vector<std::string> all_solver_names() {
  std::vector<std::string> out;
  for (const auto& l : kLinear) out.push_back(l);
  for (const auto& l : kLinear) out.push_back("ceres_" + l);
  for (const auto& l : kLinear) out.push_back("ceres_autodiff_" + l);
  return out;
}

Run run(const std::string& name, const bs::BalProblem& original, const bs::Loss& loss, const bs::Options& base) {
  bs::BalProblem bal = original;  // every solver starts from the file's values
  bs::Options options = base;
  std::string linear = name;
  bool ceres = false, ceres_autodiff = false;
  if (linear.rfind("ceres_autodiff_", 0) == 0) {
    ceres_autodiff = true;
    linear = linear.substr(15);
  } else if (linear.rfind("ceres_", 0) == 0) {
    ceres = true;
    linear = linear.substr(6);
  }
  options.linear_solver = *bs::parse_linear_solver(linear);
  Run r{name, {}};
  if (ceres_autodiff) {
    ceres::Problem problem;
    for (const auto& o : bal.observations) {
      problem.AddResidualBlock(
          new ceres::AutoDiffCostFunction<bs::BalReprojection, 2, 9, 3>(new bs::BalReprojection{o.x, o.y}),
          badet::ceres_backend::to_ceres(loss), bal.camera(o.camera), bal.point(o.point));
    }
    auto co = badet::ceres_backend::to_ceres(options);
    auto ordering = std::make_shared<ceres::ParameterBlockOrdering>();
    for (int j = 0; j < bal.num_points(); ++j) ordering->AddElementToGroup(bal.point(j), 0);
    for (int i = 0; i < bal.num_cameras(); ++i) ordering->AddElementToGroup(bal.camera(i), 1);
    co.linear_solver_ordering = ordering;
    ceres::Solver::Summary cs;
    ceres::Solve(co, &problem, &cs);
    r.summary.status = badet::ceres_backend::to_status(cs);
    r.summary.message = "ceres: " + cs.message;
    r.summary.initial_cost = cs.initial_cost;
    r.summary.final_cost = cs.final_cost;
    r.summary.iterations = static_cast<int>(cs.iterations.size()) - 1;
    r.summary.total_time_s = cs.total_time_in_seconds;
    return r;
  }
  bs::Problem problem;
  bs::add_bal_residuals(bal, problem, loss);
  r.summary = ceres ? badet::ceres_backend::solve_with_ceres(options, problem) : bs::solve(options, problem);
  return r;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"Solve a BAL bundle-adjustment problem with badet's LM variants and with Ceres"};
  std::string file, solver = "schur_dense", loss_name = "trivial";
  double loss_scale = 1.0;
  int max_iterations = 200;
  int cameras = 0, point_stride = 1;
  bool json = false;
  std::string names;
  for (const auto& n : all_solver_names()) names += " " + n;
  app.add_option("file", file, "BAL problem file")->required();
  app.add_option("--solver", solver, "solver name, or `all`; one of:" + names);
  app.add_option("--loss", loss_name, "trivial, huber, cauchy, tukey, soft_l1, arctan");
  app.add_option("--loss-scale", loss_scale, "scale of the robust loss, in pixels");
  app.add_option("--max-iterations", max_iterations, "iteration limit");
  app.add_option("--cameras", cameras, "solve the sub-problem of the first K cameras (0: all)");
  app.add_option("--point-stride", point_stride, "with --cameras: keep every S-th point");
  app.add_flag("--json", json, "print one JSON object");
  CLI11_PARSE(app, argc, argv);

  if (!std::filesystem::exists(file)) {
    std::cerr << "no such file: " << file << "\n";
    return 2;
  }
  const auto loss = bs::parse_loss(loss_name, loss_scale);
  if (!loss) {
    std::cerr << "unknown loss: " << loss_name << "\n";
    return 1;
  }
  std::vector<std::string> solvers;
  if (solver == "all") {
    solvers = all_solver_names();
  } else {
    const auto all = all_solver_names();
    if (std::find(all.begin(), all.end(), solver) == all.end()) {
      std::cerr << "unknown solver: " << solver << " (see --help)\n";
      return 1;
    }
    solvers = {solver};
  }
  try {
    const bs::BalProblem bal =
        cameras > 0 ? bs::bal_subproblem(bs::read_bal(file), cameras, point_stride) : bs::read_bal(file);
    bs::Options options;
    options.max_iterations = max_iterations;
    std::vector<Run> runs;
    for (const auto& name : solvers) {
      std::cerr << "solving with " << name << "\n";
      runs.push_back(run(name, bal, *loss, options));
    }
    if (json) {
      nlohmann::json out;
      out["file"] = file;
      out["cameras"] = bal.num_cameras();
      out["points"] = bal.num_points();
      out["observations"] = bal.observations.size();
      for (const auto& r : runs) {
        out["runs"].push_back({{"solver", r.solver},
                               {"initial_cost", r.summary.initial_cost},
                               {"final_cost", r.summary.final_cost},
                               {"iterations", r.summary.iterations},
                               {"time_s", r.summary.total_time_s},
                               {"status", bs::to_string(r.summary.status)},
                               {"message", r.summary.message}});
      }
      std::cout << out.dump(2) << "\n";
      return 0;
    }
    std::printf("%s: %d cameras, %d points, %zu observations\n", file.c_str(), bal.num_cameras(), bal.num_points(),
                bal.observations.size());
    std::printf("%-30s %14s %14s %6s %10s  %s\n", "solver", "initial cost", "final cost", "iter", "time s", "termination");
    for (const auto& r : runs) {
      std::printf("%-30s %14.6e %14.6e %6d %10.4f  %s (%s)\n", r.solver.c_str(), r.summary.initial_cost,
                  r.summary.final_cost, r.summary.iterations, r.summary.total_time_s, bs::to_string(r.summary.status),
                  r.summary.message.c_str());
    }
  } catch (const std::exception& e) {
    std::cerr << "error: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
