// The nonlinear least-squares problem: parameter blocks (with a manifold, a constant flag and
// optional bounds) and residual blocks from cost functors, minimising
//   F(x) = 1/2 sum_b rho_b(|r_b(x)|^2).
// The paper's OBA (Eq. 7) and classic BA (Eq. 2) are both of this form.
//
// Residual blocks of one functor type are stored together in a typed group, so evaluating them
// is a loop with static dispatch; the only virtual call is one per group per evaluation.
// Parameters are referred to by the caller's memory (as in Ceres); the solver works on its own
// copy and writes the result back when it finishes.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <limits>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <typeindex>
#include <unordered_map>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "badet/autodiff/jet.hpp"
#include "badet/common/error.hpp"
#include "badet/solver/cost.hpp"
#include "badet/solver/loss.hpp"
#include "badet/solver/manifold.hpp"

namespace badet::solver {

/// One parameter block: the caller's memory and how the solver may move it.
struct ParameterBlock {
  double* user{nullptr};
  int size{0};                 ///< ambient size
  int tangent{0};              ///< tangent size
  Manifold manifold{};
  bool constant{false};
  bool eliminate{false};       ///< a Schur e-block (a point); set by the caller or chosen automatically
  int state_offset{0};         ///< offset of the ambient values in the solver's state vector
  int tangent_offset{-1};      ///< offset in the step vector; -1 while constant
  std::vector<double> lower;   ///< empty, or one lower bound per ambient coordinate (Euclidean, yaw_pose)
  std::vector<double> upper;
  bool has_bounds() const { return !lower.empty(); }
};

/// What a group's evaluation reads and writes. Jacobians are written in the tangent space,
/// row-major, at `jacobian_offset` of each (residual block, parameter) pair; -1 skips a pair.
struct EvaluationContext {
  const double* state{nullptr};               ///< ambient values of every block
  const std::vector<ParameterBlock>* blocks{nullptr};
  const double* plus_jacobians{nullptr};      ///< per block, ambient x tangent (non-identity manifolds)
  const int* plus_jacobian_offset{nullptr};   ///< per block; -1 for identity manifolds
  double* residuals{nullptr};                 ///< corrected residuals of this group's first block on
  double* jacobians{nullptr};                 ///< nullptr: residuals only
};

/// Outcome of evaluating residual blocks.
enum class EvalResult { ok, functor_failed, not_finite };

/// A group of residual blocks sharing one functor type.
class ResidualGroupBase {
 public:
  virtual ~ResidualGroupBase() = default;
  virtual int num_residuals() const = 0;
  virtual int num_parameters() const = 0;
  virtual std::size_t size() const = 0;
  /// Evaluates blocks [begin, end): writes corrected residuals (and Jacobians when asked) and adds
  /// 1/2 rho(|r|^2) of each to `cost`. Stops at the first functor failure or non-finite value.
  virtual EvalResult evaluate(std::size_t begin, std::size_t end, const EvaluationContext& ctx,
                              double& cost) const = 0;

  /// Evaluates block k's functor alone at `parameters` (no loss): residuals, and ambient
  /// Jacobians into J[i] (row-major num_residuals x block size) where J and J[i] are non-null.
  /// For adapters such as the Ceres backend.
  virtual bool evaluate_raw(std::size_t k, const double* const* parameters, double* residuals, double** J) const = 0;
  /// Ambient size of the i-th parameter block of every residual block in the group.
  virtual int parameter_size(int i) const = 0;

  std::vector<int> parameter_index;  ///< size() x num_parameters() block indices
  std::vector<Loss> losses;          ///< one per residual block
  std::vector<int> jacobian_offset;  ///< size() x num_parameters(), filled by the solver
};

namespace detail {

// Applies the loss (Triggs correction) to a block's residual and tangent Jacobians in place,
// returning 1/2 rho(|r|^2).
template <int kNumResiduals>
double apply_robust_loss(const Loss& loss, double s, Eigen::Matrix<double, kNumResiduals, 1>& r, double* const* J,
                         const int* cols, int num_parameters) {
  double rho[3] = {s, 1.0, 0.0};
  loss.evaluate(s, rho);
  const Corrector c(s, rho);
  if (J != nullptr) {
    for (int i = 0; i < num_parameters; ++i) {
      if (J[i] == nullptr) continue;
      Eigen::Map<Eigen::Matrix<double, kNumResiduals, Eigen::Dynamic, Eigen::RowMajor>> Ji(J[i], r.size(), cols[i]);
      if (c.alpha_sq_norm == 0.0) {
        Ji *= c.sqrt_rho1;
      } else {
        // J <- sqrt(rho') (J - alpha/s r (r^T J)), one column at a time so that nothing is allocated.
        for (Eigen::Index col = 0; col < Ji.cols(); ++col) {
          const double rtj = r.dot(Ji.col(col));
          Ji.col(col) = c.sqrt_rho1 * (Ji.col(col) - c.alpha_sq_norm * rtj * r);
        }
      }
    }
  }
  r *= c.residual_scale;
  return 0.5 * rho[0];
}

// The trivial loss is the common case and stays inline.
template <int kNumResiduals>
double apply_loss(const Loss& loss, Eigen::Matrix<double, kNumResiduals, 1>& r, double* const* J, const int* cols,
                  int num_parameters) {
  const double s = r.squaredNorm();
  if (loss.kind == LossKind::trivial) return 0.5 * s;
  return apply_robust_loss<kNumResiduals>(loss, s, r, J, cols, num_parameters);
}

}  // namespace detail

/// The typed group for functor F with kNumResiduals residuals over blocks of sizes kSizes...
template <class Diff, class F, int kNumResiduals, int... kSizes>
class ResidualGroup final : public ResidualGroupBase {
 public:
  static constexpr int kNumParameters = static_cast<int>(sizeof...(kSizes));
  static constexpr std::array<int, sizeof...(kSizes)> kBlockSizes{kSizes...};
  static constexpr std::array<int, sizeof...(kSizes)> kOffsets = detail::offsets_of<kSizes...>();
  static constexpr int kTotal = detail::sum_of<kSizes...>();
  using JetT = Jet<double, kTotal>;
  using Residual = Eigen::Matrix<double, kNumResiduals, 1>;

  int num_residuals() const override { return kNumResiduals; }
  int num_parameters() const override { return kNumParameters; }
  std::size_t size() const override { return functors.size(); }

  EvalResult evaluate(std::size_t begin, std::size_t end, const EvaluationContext& ctx, double& cost) const override {
    const auto& blocks = *ctx.blocks;
    // The ambient Jacobian of every parameter, then the tangent one it maps to.
    std::array<double, kNumResiduals * kTotal> J_ambient{};
    Seeds x = seeded_jets();
    for (std::size_t k = begin; k < end; ++k) {
      std::array<const double*, kNumParameters> p{};
      const int* idx = &parameter_index[k * kNumParameters];
      for (int i = 0; i < kNumParameters; ++i) p[static_cast<std::size_t>(i)] = ctx.state + blocks[static_cast<std::size_t>(idx[i])].state_offset;
      Residual r;
      const bool want_J = ctx.jacobians != nullptr;
      if (!evaluate_one(functors[k], p, r, want_J ? J_ambient.data() : nullptr, x)) return EvalResult::functor_failed;
      if (!r.allFinite()) return EvalResult::not_finite;

      std::array<double*, kNumParameters> J{};
      std::array<int, kNumParameters> cols{};
      if (want_J) {
        for_each_parameter([&](auto I) {
          constexpr std::size_t i = decltype(I)::value;
          const int off = jacobian_offset[k * kNumParameters + i];
          if (off < 0) return;
          const auto& blk = blocks[static_cast<std::size_t>(idx[i])];
          J[i] = ctx.jacobians + off;
          cols[i] = blk.tangent;
          to_tangent<kBlockSizes[i]>(J_ambient.data() + kNumResiduals * kOffsets[i], blk, idx[i], ctx, J[i]);
        });
      }
      cost += detail::apply_loss<kNumResiduals>(losses[k], r, want_J ? J.data() : nullptr, cols.data(), kNumParameters);
      Eigen::Map<Residual>{ctx.residuals + static_cast<std::ptrdiff_t>(k) * kNumResiduals} = r;
      if (want_J) {
        bool finite = true;
        for_each_parameter([&](auto I) {
          constexpr std::size_t i = decltype(I)::value;
          constexpr int kAmbient = kNumResiduals * kBlockSizes[i];
          if (J[i] == nullptr || !finite) return;
          finite = cols[i] == kBlockSizes[i] ? Eigen::Map<const Eigen::Matrix<double, kAmbient, 1>>(J[i]).allFinite()
                                             : Eigen::Map<const Eigen::VectorXd>(J[i], kNumResiduals * cols[i]).allFinite();
        });
        if (!finite) return EvalResult::not_finite;
      }
    }
    return EvalResult::ok;
  }

  bool evaluate_raw(std::size_t k, const double* const* parameters, double* residuals, double** J) const override {
    std::array<const double*, kNumParameters> p{};
    for (std::size_t i = 0; i < p.size(); ++i) p[i] = parameters[i];
    Residual r;
    std::array<double, kNumResiduals * kTotal> J_ambient{};
    const bool want_J = J != nullptr;
    Seeds x = seeded_jets();
    if (!evaluate_one(functors[k], p, r, want_J ? J_ambient.data() : nullptr, x)) return false;
    Eigen::Map<Residual>{residuals} = r;
    if (want_J) {
      for (int i = 0; i < kNumParameters; ++i) {
        const auto ui = static_cast<std::size_t>(i);
        if (J[ui] == nullptr) continue;
        const double* src = J_ambient.data() + kNumResiduals * kOffsets[ui];
        std::copy(src, src + kNumResiduals * kBlockSizes[ui], J[ui]);
      }
    }
    return true;
  }
  int parameter_size(int i) const override { return kBlockSizes[static_cast<std::size_t>(i)]; }

  std::vector<F> functors;

 private:
  using Seeds = std::array<JetT, kTotal>;

  // g(std::integral_constant<std::size_t, i>) for every parameter block i, unrolled.
  template <class G>
  static void for_each_parameter(G&& g) {
    [&]<std::size_t... I>(std::index_sequence<I...>) {
      (g(std::integral_constant<std::size_t, I>{}), ...);
    }(std::make_index_sequence<kNumParameters>{});
  }

  // The independent variables with zero values: x[i].v is the i-th unit vector. A call to
  // evaluate() seeds them once and then writes only the values, block after block: building each
  // Jet afresh stored its derivative part in 8-byte pieces that the functor read back 16 bytes at a
  // time, a stall on every load (a fifth of the OBA-shaped solve).
  static Seeds seeded_jets() {
    Seeds x;
    if constexpr (std::is_same_v<Diff, AutoDiff>) {
      for (int i = 0; i < kTotal; ++i) x[static_cast<std::size_t>(i)].v[i] = 1.0;
    }
    return x;
  }

  // J_ambient is stored column block after column block: parameter i occupies kNumResiduals x
  // kSizes_i, row-major, at kNumResiduals * kOffsets[i]. x comes from seeded_jets().
  static bool evaluate_one(const F& f, const std::array<const double*, kNumParameters>& p, Residual& r, double* J_ambient,
                           Seeds& x) {
    if constexpr (std::is_same_v<Diff, AutoDiff>) {
      if (J_ambient == nullptr) {
        return call(f, p, r.data(), std::make_index_sequence<kNumParameters>{});
      }
      for (int i = 0; i < kNumParameters; ++i) {
        const auto ui = static_cast<std::size_t>(i);
        for (int j = 0; j < kBlockSizes[ui]; ++j) x[static_cast<std::size_t>(kOffsets[ui] + j)].a = p[ui][j];
      }
      std::array<JetT, kNumResiduals> rj;
      if (!call_jet(f, x, rj.data(), std::make_index_sequence<kNumParameters>{})) return false;
      for (int row = 0; row < kNumResiduals; ++row) {
        const auto& jr = rj[static_cast<std::size_t>(row)];
        r[row] = jr.a;
        for_each_parameter([&](auto I) {
          constexpr std::size_t i = decltype(I)::value;
          using Row = Eigen::Matrix<double, kBlockSizes[i], 1>;
          Eigen::Map<Row>{J_ambient + kNumResiduals * kOffsets[i] + row * kBlockSizes[i]} = jr.v.template segment<kBlockSizes[i]>(kOffsets[i]);
        });
      }
      return true;
    } else {
      std::array<double*, kNumParameters> J{};
      if (J_ambient != nullptr) {
        for (int i = 0; i < kNumParameters; ++i) {
          J[static_cast<std::size_t>(i)] = J_ambient + kNumResiduals * kOffsets[static_cast<std::size_t>(i)];
        }
      }
      return f(p.data(), r.data(), J_ambient != nullptr ? J.data() : nullptr);
    }
  }

  template <std::size_t... I>
  static bool call(const F& f, const std::array<const double*, kNumParameters>& p, double* r, std::index_sequence<I...>) {
    return f(p[I]..., r);
  }
  template <std::size_t... I>
  static bool call_jet(const F& f, const std::array<JetT, kTotal>& x, JetT* r, std::index_sequence<I...>) {
    return f((x.data() + kOffsets[I])..., r);
  }

  // Maps an ambient Jacobian block (rows x ambient) to the tangent space through the manifold's
  // plus Jacobian; a copy for identity manifolds.
  template <int ambient>
  static void to_tangent(const double* J_amb, const ParameterBlock& blk, int block_index, const EvaluationContext& ctx,
                         double* J_tan) {
    const int pj = ctx.plus_jacobian_offset[block_index];
    if (pj < 0) {
      using Block = Eigen::Matrix<double, kNumResiduals * ambient, 1>;
      Eigen::Map<Block>{J_tan} = Eigen::Map<const Block>{J_amb};
      return;
    }
    using RowMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
    Eigen::Map<const RowMat> A(J_amb, kNumResiduals, ambient);
    Eigen::Map<const RowMat> P(ctx.plus_jacobians + pj, ambient, blk.tangent);
    Eigen::Map<RowMat>(J_tan, kNumResiduals, blk.tangent).noalias() = A * P;
  }
};

/// A residual block whose sizes are known only at run time (for example a Python function), with
/// an AnalyticFunctor. Each such block is its own group; use the compile-time groups for speed.
template <class F>
class DynamicResidualGroup final : public ResidualGroupBase {
 public:
  DynamicResidualGroup(F f, int num_residuals, std::vector<int> sizes, bool componentwise_loss)
      : functor_(std::move(f)), num_residuals_(num_residuals), sizes_(std::move(sizes)),
        componentwise_loss_(componentwise_loss) {
    int total = 0;
    for (int n : sizes_) {
      offsets_.push_back(total);
      total += n;
    }
    r_.resize(num_residuals_);
    J_ambient_.resize(static_cast<std::size_t>(num_residuals_) * static_cast<std::size_t>(total));
    J_tangent_ptr_.resize(sizes_.size());
    J_ambient_ptr_.resize(sizes_.size());
    p_.resize(sizes_.size());
    cols_.resize(sizes_.size());
  }
  int num_residuals() const override { return num_residuals_; }
  int num_parameters() const override { return static_cast<int>(sizes_.size()); }
  std::size_t size() const override { return 1; }
  int parameter_size(int i) const override { return sizes_[static_cast<std::size_t>(i)]; }

  EvalResult evaluate(std::size_t, std::size_t, const EvaluationContext& ctx, double& cost) const override {
    const auto& blocks = *ctx.blocks;
    const auto P = sizes_.size();
    for (std::size_t i = 0; i < P; ++i) {
      p_[i] = ctx.state + blocks[static_cast<std::size_t>(parameter_index[i])].state_offset;
      J_ambient_ptr_[i] = J_ambient_.data() + static_cast<std::ptrdiff_t>(num_residuals_) * offsets_[i];
    }
    const bool want_J = ctx.jacobians != nullptr;
    if (!functor_(p_.data(), r_.data(), want_J ? J_ambient_ptr_.data() : nullptr)) return EvalResult::functor_failed;
    if (!r_.allFinite()) return EvalResult::not_finite;
    if (want_J) {
      using RowMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
      for (std::size_t i = 0; i < P; ++i) {
        J_tangent_ptr_[i] = nullptr;
        const int off = jacobian_offset[i];
        if (off < 0) continue;
        const auto bi = static_cast<std::size_t>(parameter_index[i]);
        const auto& blk = blocks[bi];
        J_tangent_ptr_[i] = ctx.jacobians + off;
        cols_[i] = blk.tangent;
        Eigen::Map<const RowMat> A(J_ambient_ptr_[i], num_residuals_, sizes_[i]);
        Eigen::Map<RowMat> T(J_tangent_ptr_[i], num_residuals_, blk.tangent);
        const int pj = ctx.plus_jacobian_offset[bi];
        if (pj < 0) {
          T = A;
        } else {
          T.noalias() = A * Eigen::Map<const RowMat>(ctx.plus_jacobians + pj, sizes_[i], blk.tangent);
        }
        if (!T.allFinite()) return EvalResult::not_finite;
      }
    }
    if (componentwise_loss_) {
      // The loss on every residual separately (as scipy.optimize.least_squares does): for one
      // row the Triggs correction reduces to scaling the row by sqrt(rho') (1 - alpha).
      for (int i = 0; i < num_residuals_; ++i) {
        const double si = r_[i] * r_[i];
        double rho[3] = {si, 1.0, 0.0};
        losses[0].evaluate(si, rho);
        const Corrector c(si, rho);
        const double row_scale = c.sqrt_rho1 * (1.0 - c.alpha_sq_norm * si);
        if (want_J) {
          for (std::size_t k = 0; k < P; ++k) {
            if (J_tangent_ptr_[k] == nullptr) continue;
            Eigen::Map<Eigen::VectorXd>(J_tangent_ptr_[k] + static_cast<std::ptrdiff_t>(i) * cols_[k], cols_[k]) *= row_scale;
          }
        }
        r_[i] *= c.residual_scale;
        cost += 0.5 * rho[0];
      }
    } else {
      cost += detail::apply_loss<Eigen::Dynamic>(losses[0], r_, want_J ? J_tangent_ptr_.data() : nullptr, cols_.data(),
                                                static_cast<int>(P));
    }
    Eigen::Map<Eigen::VectorXd>(ctx.residuals, num_residuals_) = r_;
    return EvalResult::ok;
  }

  bool evaluate_raw(std::size_t, const double* const* parameters, double* residuals, double** J) const override {
    Eigen::Map<Eigen::VectorXd> r(residuals, num_residuals_);
    return functor_(parameters, residuals, J) && r.allFinite();
  }

 private:
  F functor_;
  int num_residuals_;
  std::vector<int> sizes_, offsets_;
  bool componentwise_loss_;
  // Scratch, sized once; evaluate() is const for the solver but the functor writes here.
  mutable Eigen::VectorXd r_;
  mutable std::vector<double> J_ambient_;
  mutable std::vector<double*> J_tangent_ptr_, J_ambient_ptr_;
  mutable std::vector<const double*> p_;
  mutable std::vector<int> cols_;
};

/// The problem: parameter blocks and residual groups.
class Problem {
 public:
  Problem() = default;
  Problem(const Problem&) = delete;
  Problem& operator=(const Problem&) = delete;
  Problem(Problem&&) = default;
  Problem& operator=(Problem&&) = default;

  /// Adds (or re-declares) a parameter block of `size` numbers at `x`. The manifold's ambient
  /// size must equal `size` (4 for so3 and yaw_pose, 7 for se3).
  int add_parameter_block(double* x, int size, Manifold manifold = Manifold::euclidean()) {
    constexpr std::string_view where = "Problem::add_parameter_block";
    badet::detail::require(x != nullptr, where, "x must not be null");
    badet::detail::require(size > 0, where, "size must be positive");
    if (manifold.ambient_size(size) != size) {
      badet::detail::require(false, where,
                             "size " + std::to_string(size) + " does not match the manifold's ambient size " +
                                 std::to_string(manifold.ambient_size(size)));
    }
    if (const auto it = index_.find(x); it != index_.end()) {
      auto& b = blocks_[static_cast<std::size_t>(it->second)];
      badet::detail::require(b.size == size, where, "block re-declared with another size");
      b.manifold = manifold;
      b.tangent = manifold.tangent_size(size);
      return it->second;
    }
    ParameterBlock b;
    b.user = x;
    b.size = size;
    b.state_offset = state_size_;
    state_size_ += size;
    b.manifold = manifold;
    b.tangent = manifold.tangent_size(size);
    blocks_.push_back(std::move(b));
    const int id = static_cast<int>(blocks_.size()) - 1;
    index_.emplace(x, id);
    return id;
  }

  /// Holds a block fixed (or frees it again).
  void set_constant(double* x, bool constant = true) { block(x, "Problem::set_constant").constant = constant; }

  /// Marks a block for elimination by the Schur solvers (typically a 3D point).
  void set_eliminate(double* x, bool eliminate = true) { block(x, "Problem::set_eliminate").eliminate = eliminate; }

  /// Bounds lower <= x[i] <= upper on one coordinate of a Euclidean or yaw_pose block.
  void set_bounds(double* x, int i, double lower, double upper) {
    constexpr std::string_view where = "Problem::set_bounds";
    auto& b = block(x, where);
    badet::detail::require(b.manifold.is_identity_jacobian(), where, "bounds need a Euclidean or yaw_pose block");
    badet::detail::require(i >= 0 && i < b.size, where, "index out of range");
    badet::detail::require(!(lower > upper) && !std::isnan(lower) && !std::isnan(upper), where, "need lower <= upper");
    if (!b.has_bounds()) {
      b.lower.assign(static_cast<std::size_t>(b.size), -std::numeric_limits<double>::infinity());
      b.upper.assign(static_cast<std::size_t>(b.size), std::numeric_limits<double>::infinity());
    }
    b.lower[static_cast<std::size_t>(i)] = lower;
    b.upper[static_cast<std::size_t>(i)] = upper;
  }

  /// Adds a residual block differentiated by forward-mode autodiff. Parameter blocks not yet
  /// declared are added as Euclidean blocks of the given sizes. Returns the block's index.
  template <int kNumResiduals, int... kSizes, class F, class... Ptrs>
  std::size_t add_autodiff_residual(F functor, Loss loss, Ptrs... parameters) {
    static_assert(sizeof...(kSizes) == sizeof...(Ptrs), "one parameter pointer per block size");
    static_assert(AutoDiffFunctor<F, kNumResiduals, kSizes...>,
                  "the functor must provide `template <class T> bool operator()(const T* p0, ..., T* residuals) const` "
                  "for each parameter block size given");
    return add<ResidualGroup<AutoDiff, F, kNumResiduals, kSizes...>>(std::move(functor), loss, parameters...);
  }

  /// Adds a residual block whose functor supplies ambient Jacobians (see cost.hpp).
  template <int kNumResiduals, int... kSizes, class F, class... Ptrs>
  std::size_t add_analytic_residual(F functor, Loss loss, Ptrs... parameters) {
    static_assert(sizeof...(kSizes) == sizeof...(Ptrs), "one parameter pointer per block size");
    static_assert(AnalyticFunctor<F>,
                  "the functor must provide `bool operator()(const double* const* parameters, double* residuals, "
                  "double** jacobians) const`");
    return add<ResidualGroup<Analytic, F, kNumResiduals, kSizes...>>(std::move(functor), loss, parameters...);
  }

  /// Adds a residual block with run-time sizes: `num_residuals` residuals over the blocks at
  /// `parameters` (sizes from their declarations, or `sizes` for new Euclidean blocks). The functor
  /// is an AnalyticFunctor. With `componentwise_loss` the loss acts on every residual separately
  /// instead of on the block's squared norm.
  template <class F>
  std::size_t add_dynamic_residual(F functor, Loss loss, int num_residuals, const std::vector<double*>& parameters,
                                   const std::vector<int>& sizes, bool componentwise_loss = false) {
    static_assert(AnalyticFunctor<F>,
                  "the functor must provide `bool operator()(const double* const* parameters, double* residuals, "
                  "double** jacobians) const`");
    constexpr std::string_view where = "Problem::add_dynamic_residual";
    badet::detail::require(num_residuals > 0, where, "num_residuals must be positive");
    badet::detail::require(!parameters.empty() && parameters.size() == sizes.size(), where,
                           "need one size per parameter block");
    std::vector<int> ids;
    for (std::size_t i = 0; i < parameters.size(); ++i) {
      if (parameters[i] == nullptr) badet::detail::require(false, where, "parameter block " + std::to_string(i) + " is null");
      int id = find(parameters[i]);
      if (id < 0) id = add_parameter_block(parameters[i], sizes[i]);
      if (blocks_[static_cast<std::size_t>(id)].size != sizes[i]) {
        badet::detail::require(false, where, "parameter block " + std::to_string(i) + " has another size");
      }
      for (int seen : ids) badet::detail::require(seen != id, where, "the same parameter block appears twice");
      ids.push_back(id);
    }
    auto g = std::make_unique<DynamicResidualGroup<F>>(std::move(functor), num_residuals, sizes, componentwise_loss);
    g->losses.push_back(loss);
    g->parameter_index = ids;
    groups_.push_back(std::move(g));
    return num_residual_blocks() - 1;
  }

  const std::vector<ParameterBlock>& parameter_blocks() const { return blocks_; }
  std::vector<ParameterBlock>& parameter_blocks() { return blocks_; }
  const std::vector<std::unique_ptr<ResidualGroupBase>>& groups() const { return groups_; }
  std::vector<std::unique_ptr<ResidualGroupBase>>& groups() { return groups_; }

  std::size_t num_residual_blocks() const {
    std::size_t n = 0;
    for (const auto& g : groups_) n += g->size();
    return n;
  }
  int num_residuals() const {
    int n = 0;
    for (const auto& g : groups_) n += g->num_residuals() * static_cast<int>(g->size());
    return n;
  }
  /// Index of the block at x, or -1.
  int find(const double* x) const {
    const auto it = index_.find(x);
    return it == index_.end() ? -1 : it->second;
  }

  /// Cost F(x) = 1/2 sum rho(|r|^2) at the caller's current parameter values; nullopt when a
  /// functor fails or a residual is not finite.
  std::optional<double> evaluate_cost() const {
    std::vector<double> state(static_cast<std::size_t>(state_size_));
    for (const auto& b : blocks_) std::copy(b.user, b.user + b.size, state.begin() + b.state_offset);
    const std::vector<int> no_plus(blocks_.size(), -1);
    std::vector<double> residuals(static_cast<std::size_t>(num_residuals()));
    double cost = 0;
    double* r = residuals.data();
    for (const auto& g : groups_) {
      const EvaluationContext ctx{state.data(), &blocks_, nullptr, no_plus.data(), r, nullptr};
      if (g->evaluate(0, g->size(), ctx, cost) != EvalResult::ok) return std::nullopt;
      r += g->num_residuals() * static_cast<std::ptrdiff_t>(g->size());
    }
    return cost;
  }

  /// Total ambient size of all blocks (the solver's state vector).
  int state_size() const { return state_size_; }

 private:
  ParameterBlock& block(const double* x, std::string_view where) {
    const auto it = index_.find(x);
    badet::detail::require(it != index_.end(), where, "unknown parameter block (add it first)");
    return blocks_[static_cast<std::size_t>(it->second)];
  }

  template <class Group, class F, class... Ptrs>
  std::size_t add(F functor, Loss loss, Ptrs... parameters) {
    constexpr std::string_view where = "Problem::add_residual";
    const std::array<double*, sizeof...(Ptrs)> ptrs{parameters...};
    std::array<int, sizeof...(Ptrs)> ids{};
    // Messages are built only on failure: this runs once per residual block.
    for (std::size_t i = 0; i < ptrs.size(); ++i) {
      if (ptrs[i] == nullptr) badet::detail::require(false, where, "parameter block " + std::to_string(i) + " is null");
      const int size = Group::kBlockSizes[i];
      const int id = find(ptrs[i]);
      if (id < 0) {
        ids[i] = add_parameter_block(ptrs[i], size);
      } else {
        const int declared = blocks_[static_cast<std::size_t>(id)].size;
        if (declared != size) {
          badet::detail::require(false, where,
                                 "parameter block " + std::to_string(i) + " was added with size " +
                                     std::to_string(declared) + ", the functor uses " + std::to_string(size));
        }
        ids[i] = id;
      }
      for (std::size_t j = 0; j < i; ++j) {
        badet::detail::require(ids[j] != ids[i], where, "the same parameter block appears twice in one residual block");
      }
    }
    const std::type_index key(typeid(Group));
    auto it = group_index_.find(key);
    if (it == group_index_.end()) {
      groups_.push_back(std::make_unique<Group>());
      it = group_index_.emplace(key, groups_.size() - 1).first;
    }
    auto& g = static_cast<Group&>(*groups_[it->second]);
    g.functors.push_back(std::move(functor));
    g.losses.push_back(loss);
    g.parameter_index.insert(g.parameter_index.end(), ids.begin(), ids.end());
    return num_residual_blocks() - 1;
  }

  std::vector<ParameterBlock> blocks_;
  int state_size_{0};
  std::unordered_map<const double*, int> index_;
  std::vector<std::unique_ptr<ResidualGroupBase>> groups_;
  std::unordered_map<std::type_index, std::size_t> group_index_;
};

}  // namespace badet::solver
