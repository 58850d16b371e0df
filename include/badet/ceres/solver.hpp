// The Ceres backend (target badet::ceres): the same badet::solver::Problem solved by Ceres 2.1,
// for side-by-side measurements. Parameter memory is shared; the residuals are evaluated by
// badet's functors (their own autodiff) through one ceres::CostFunction per residual block, so a
// comparison measures the two solvers' linear algebra and iteration logic on identical derivatives.
#pragma once

#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <ceres/ceres.h>

#include "badet/ceres/manifold.hpp"
#include "badet/solver/options.hpp"
#include "badet/solver/problem.hpp"

namespace badet::ceres_backend {

/// One badet residual block as a Ceres cost function.
class GroupCostFunction final : public ceres::CostFunction {
 public:
  GroupCostFunction(const solver::ResidualGroupBase& group, std::size_t k) : group_(group), k_(k) {
    set_num_residuals(group.num_residuals());
    for (int i = 0; i < group.num_parameters(); ++i) mutable_parameter_block_sizes()->push_back(group.parameter_size(i));
  }
  bool Evaluate(const double* const* parameters, double* residuals, double** jacobians) const override {
    return group_.evaluate_raw(k_, parameters, residuals, jacobians);
  }

 private:
  const solver::ResidualGroupBase& group_;
  std::size_t k_;
};

/// badet's loss as a Ceres loss (same scale conventions); nullptr for the trivial loss.
inline ceres::LossFunction* to_ceres(const solver::Loss& loss) {
  switch (loss.kind) {
    case solver::LossKind::trivial: return nullptr;
    case solver::LossKind::huber: return new ceres::HuberLoss(loss.a);
    case solver::LossKind::cauchy: return new ceres::CauchyLoss(loss.a);
    case solver::LossKind::tukey: return new ceres::TukeyLoss(loss.a);
    case solver::LossKind::soft_l1: return new ceres::SoftLOneLoss(loss.a);
    case solver::LossKind::arctan: return new ceres::ArctanLoss(loss.a);
  }
  return nullptr;
}

/// Ceres options matching badet's: tolerances, trust region, Jacobi scaling, one thread by
/// default, and the corresponding linear solver (Schur variants eliminate the same blocks).
inline ceres::Solver::Options to_ceres(const solver::Options& o) {
  ceres::Solver::Options c;
  c.minimizer_type = ceres::TRUST_REGION;
  c.trust_region_strategy_type = ceres::LEVENBERG_MARQUARDT;
  c.max_num_iterations = o.max_iterations;
  c.function_tolerance = o.function_tolerance;
  c.gradient_tolerance = o.gradient_tolerance;
  c.parameter_tolerance = o.parameter_tolerance;
  c.initial_trust_region_radius = o.initial_trust_region_radius;
  c.max_trust_region_radius = o.max_trust_region_radius;
  c.min_trust_region_radius = o.min_trust_region_radius;
  c.min_relative_decrease = o.min_relative_decrease;
  c.min_lm_diagonal = o.min_lm_diagonal;
  c.max_lm_diagonal = o.max_lm_diagonal;
  c.jacobi_scaling = o.jacobi_scaling;
  c.num_threads = o.num_threads;
  c.max_linear_solver_iterations = o.max_linear_iterations;
  c.max_num_consecutive_invalid_steps = o.max_consecutive_invalid_steps;
  // Ceres's LEVENBERG_MARQUARDT strategy stops its CG by eta alone (Options::linear_model_tolerance);
  // badet's exact-by-default residual test has no Ceres counterpart.
  if (o.linear_model_tolerance > 0) c.eta = o.linear_model_tolerance;
  c.logging_type = ceres::SILENT;
  switch (o.linear_solver) {
    case solver::LinearSolverType::dense_normal: c.linear_solver_type = ceres::DENSE_NORMAL_CHOLESKY; break;
    case solver::LinearSolverType::dense_qr: c.linear_solver_type = ceres::DENSE_QR; break;
    case solver::LinearSolverType::schur_dense: c.linear_solver_type = ceres::DENSE_SCHUR; break;
    case solver::LinearSolverType::schur_sparse: c.linear_solver_type = ceres::SPARSE_SCHUR; break;
    case solver::LinearSolverType::schur_pcg:
      c.linear_solver_type = ceres::ITERATIVE_SCHUR;
      c.preconditioner_type = ceres::SCHUR_JACOBI;
      break;
  }
  return c;
}

/// The badet problem as a ceres::Problem over the same parameter memory.
inline std::unique_ptr<ceres::Problem> to_ceres(solver::Problem& problem, const solver::Options& options,
                                                ceres::Solver::Options* ceres_options) {
  ceres::Problem::Options po;
  po.manifold_ownership = ceres::TAKE_OWNERSHIP;
  auto out = std::make_unique<ceres::Problem>(po);
  auto& blocks = problem.parameter_blocks();
  for (auto& b : blocks) {
    out->AddParameterBlock(b.user, b.size);
    if (b.manifold.kind == solver::ManifoldKind::so3) out->SetManifold(b.user, new SO3Manifold);
    if (b.manifold.kind == solver::ManifoldKind::se3) out->SetManifold(b.user, new SE3Manifold);
    if (b.has_bounds()) {
      for (int i = 0; i < b.size; ++i) {
        const auto ui = static_cast<std::size_t>(i);
        if (std::isfinite(b.lower[ui])) out->SetParameterLowerBound(b.user, i, b.lower[ui]);
        if (std::isfinite(b.upper[ui])) out->SetParameterUpperBound(b.user, i, b.upper[ui]);
      }
    }
  }
  for (const auto& g : problem.groups()) {
    const auto P = static_cast<std::size_t>(g->num_parameters());
    std::vector<double*> ptrs(P);
    for (std::size_t k = 0; k < g->size(); ++k) {
      for (std::size_t i = 0; i < P; ++i) ptrs[i] = blocks[static_cast<std::size_t>(g->parameter_index[k * P + i])].user;
      out->AddResidualBlock(new GroupCostFunction(*g, k), to_ceres(g->losses[k]), ptrs);
    }
  }
  for (auto& b : blocks) {
    if (b.constant) out->SetParameterBlockConstant(b.user);
  }
  if (ceres_options != nullptr) {
    *ceres_options = to_ceres(options);
    const bool schur = solver::is_schur(options.linear_solver);
    bool marked = false;
    for (const auto& b : blocks) marked = marked || (b.eliminate && !b.constant);
    if (schur && marked) {
      auto ordering = std::make_shared<ceres::ParameterBlockOrdering>();
      for (auto& b : blocks) {
        if (!b.constant) ordering->AddElementToGroup(b.user, b.eliminate ? 0 : 1);
      }
      ceres_options->linear_solver_ordering = ordering;
    }
  }
  return out;
}

/// badet's status for a Ceres termination.
inline solver::Status to_status(const ceres::Solver::Summary& s) {
  switch (s.termination_type) {
    case ceres::CONVERGENCE: {
      const std::string& m = s.message;
      if (m.find("Function tolerance") != std::string::npos) return solver::Status::converged_function;
      if (m.find("Gradient tolerance") != std::string::npos) return solver::Status::converged_gradient;
      if (m.find("Parameter tolerance") != std::string::npos) return solver::Status::converged_parameter;
      return solver::Status::trust_region_too_small;
    }
    case ceres::NO_CONVERGENCE: return solver::Status::max_iterations;
    case ceres::USER_SUCCESS: return solver::Status::user_abort;
    case ceres::USER_FAILURE: return solver::Status::user_failure;
    case ceres::FAILURE: return solver::Status::numerical_failure;
  }
  return solver::Status::numerical_failure;
}

/// Solves `problem` with Ceres under badet's options; the summary is in badet's terms.
inline solver::Summary solve_with_ceres(const solver::Options& options, solver::Problem& problem,
                                        ceres::Solver::Summary* ceres_summary = nullptr) {
  solver::Summary s;
  s.linear_solver = options.linear_solver;
  std::string why;
  if (!options.is_valid(&why)) {
    s.status = solver::Status::invalid_problem;
    s.message = "invalid options: " + why;
    return s;
  }
  ceres::Solver::Options co;
  auto cp = to_ceres(problem, options, &co);
  if (std::string err; !co.IsValid(&err)) {
    s.status = solver::Status::invalid_problem;
    s.message = "Ceres rejects the options: " + err;
    return s;
  }
  ceres::Solver::Summary cs;
  ceres::Solve(co, cp.get(), &cs);
  s.status = to_status(cs);
  s.message = "ceres: " + cs.message;
  s.initial_cost = cs.initial_cost;
  s.final_cost = cs.final_cost;
  s.iterations = static_cast<int>(cs.iterations.size()) > 0 ? static_cast<int>(cs.iterations.size()) - 1 : 0;
  s.successful_steps = cs.num_successful_steps;
  s.unsuccessful_steps = cs.num_unsuccessful_steps;
  s.residual_evaluations = cs.num_residual_evaluations;
  s.jacobian_evaluations = cs.num_jacobian_evaluations;
  s.linear_iterations = cs.num_linear_solves;
  s.num_parameter_blocks = cs.num_parameter_blocks;
  s.num_parameters = cs.num_effective_parameters;
  s.num_residuals = cs.num_residuals;
  s.total_time_s = cs.total_time_in_seconds;
  s.evaluation_time_s = cs.residual_evaluation_time_in_seconds + cs.jacobian_evaluation_time_in_seconds;
  s.linear_solver_time_s = cs.linear_solver_time_in_seconds;
  if (ceres_summary != nullptr) *ceres_summary = cs;
  return s;
}

}  // namespace badet::ceres_backend
