// Linear solvers for the damped normal equations of one LM iteration,
//   (J^T J + diag(D) / mu) d = -g,  g = J^T r,
// on the block-sparse Jacobian laid out by JacobianLayout. All buffers are sized in setup(); build()
// and solve() allocate nothing (the sparse LDLT's scratch vectors live on the stack up to Eigen's
// stack-allocation limit, about 5000 reduced unknowns).
//
// The Schur variants order the step as [c-blocks (cameras, poses); e-blocks (3D points)] and use
//   S = H_cc - H_ce H_ee^-1 H_ec,   S d_c = -g_c + H_ce H_ee^-1 g_e,   d_e = H_ee^-1 (-g_e - H_ec d_c),
// (Triggs et al. 2000, section 6.1), which needs every residual block to touch at most one e-block.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <type_traits>
#include <unordered_map>
#include <vector>

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <Eigen/OrderingMethods>
#include <Eigen/QR>
#include <Eigen/SparseCholesky>
#include <Eigen/SparseCore>

#include "badet/solver/conjugate_gradients.hpp"
#include "badet/solver/options.hpp"
#include "badet/solver/problem.hpp"

namespace badet::solver {

/// Where each Jacobian block lives: one entry per (residual block, free parameter block).
struct JacobianLayout {
  struct Entry {
    int param{0};  ///< parameter block index
    int col{0};    ///< first column (tangent offset in the step)
    int cols{0};
    int value{0};  ///< offset of the row-major rows x cols block in the value buffer
  };
  std::vector<int> row;          ///< per residual block: first row
  std::vector<int> rows;         ///< per residual block: number of rows
  std::vector<int> entry_begin;  ///< per residual block (+1): its entries
  std::vector<Entry> entries;
  int num_rows{0};
  int num_cols{0};
  int num_values{0};
  int num_cols_c{0};             ///< columns of non-eliminated blocks; e-block columns follow

  int num_residual_blocks() const { return static_cast<int>(row.size()); }
};

namespace detail {

/// Eigen's simplicial LDLT on a matrix already in fill-reducing order and stored as its upper
/// triangle. Its factorize() builds an empty temporary matrix (which allocates) even when it does not
/// need one; refactorize() runs the numeric factorisation directly into the buffers analyzePattern()
/// sized, so that repeated factorisations allocate nothing.
class PreorderedLDLT
    : public Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>, Eigen::Upper, Eigen::NaturalOrdering<int>> {
 public:
  void refactorize(const Eigen::SparseMatrix<double>& a) { this->template factorize_preordered<true>(a); }
};

/// Calls f(std::integral_constant<int, N>) with N = n for the common block sizes (3, 4, 6, 9:
/// points, yaw-only and SE3 poses, BAL cameras), N = Eigen::Dynamic otherwise: the products below
/// are then unrolled at compile time instead of running Eigen's dynamic-size loops.
template <class F>
void with_block_size(int n, F&& f) {
  switch (n) {
    case 3: return f(std::integral_constant<int, 3>{});
    case 4: return f(std::integral_constant<int, 4>{});
    case 6: return f(std::integral_constant<int, 6>{});
    case 9: return f(std::integral_constant<int, 9>{});
    default: return f(std::integral_constant<int, Eigen::Dynamic>{});
  }
}

/// Calls f(R, C) with a Jacobian block's rows and cols as compile-time constants for 2-row blocks
/// of the common widths (reprojection residuals), Eigen::Dynamic otherwise.
template <class F>
void with_block_shape(int rows, int cols, F&& f) {
  if (rows == 2) return with_block_size(cols, [&](auto C) { f(std::integral_constant<int, 2>{}, C); });
  return f(std::integral_constant<int, Eigen::Dynamic>{}, std::integral_constant<int, Eigen::Dynamic>{});
}

/// g += J^T r for one Jacobian block J (first residual row `row`, first column `col`).
template <class Block>
void add_block_gradient(const Block& J, const double* r, int row, int col, Eigen::VectorXd& g) {
  constexpr int R = Block::RowsAtCompileTime;
  constexpr int C = Block::ColsAtCompileTime;
  g.template segment<C>(col, J.cols()).noalias() += J.transpose().lazyProduct(Eigen::Map<const Eigen::Matrix<double, R, 1>>(r + row, J.rows()));
}

/// One Jacobian block J (first residual row `row`, first column `col`) in LM's pass over the
/// Jacobian: adds its column norms to D (before scaling), scales its columns by `scale`, and adds
/// its (scaled) part of the gradient J^T r to g, each when asked.
template <bool kNorms, bool kScale, bool kGradient, class Block>
void column_pass(Block& J, const double* r, int row, int col, const Eigen::VectorXd& scale, Eigen::VectorXd& D,
                 Eigen::VectorXd& g) {
  constexpr int C = Block::ColsAtCompileTime;
  if constexpr (kNorms) D.template segment<C>(col, J.cols()) += J.colwise().squaredNorm().transpose();
  if constexpr (kScale) J.array().rowwise() *= scale.template segment<C>(col, J.cols()).transpose().array();
  if constexpr (kGradient) add_block_gradient(J, r, row, col, g);
}

/// dst (ca x cb, row-major) += A^T B, A (rows x ca) and B (rows x cb) row-major; 2-row blocks
/// (reprojection residuals) of the common sizes at compile time. lazyProduct: Eigen sends fixed
/// products with rows + cols + depth > 20 (9 x 9 blocks) to its GEMM kernel, whose packing costs
/// more than the product at these sizes.
inline void add_at_b(double* dst, const double* a, const double* b, int rows, int ca, int cb) {
  auto product = [&](auto R, auto CA, auto CB) {
    using MA = Eigen::Matrix<double, decltype(R)::value, decltype(CA)::value, Eigen::RowMajor>;
    using MB = Eigen::Matrix<double, decltype(R)::value, decltype(CB)::value, Eigen::RowMajor>;
    using MD = Eigen::Matrix<double, decltype(CA)::value, decltype(CB)::value, Eigen::RowMajor>;
    Eigen::Map<MD>(dst, ca, cb).noalias() +=
        Eigen::Map<const MA>(a, rows, ca).transpose().lazyProduct(Eigen::Map<const MB>(b, rows, cb));
  };
  const std::integral_constant<int, Eigen::Dynamic> dynamic{};
  if (rows != 2) return product(dynamic, dynamic, dynamic);
  with_block_size(ca, [&](auto CA) { with_block_size(cb, [&](auto CB) { product(std::integral_constant<int, 2>{}, CA, CB); }); });
}

/// dst (na x nb, row-major) -= A^T B, A (3 x na) and B (3 x nb) column-major: one block pair of
/// F^T (H_ee^-1 F) in the Schur complement, at compile-time sizes for the common blocks.
inline void sub_ft_hf(double* dst, const double* a, const double* b, int na, int nb) {
  with_block_size(na, [&](auto NA) {
    with_block_size(nb, [&](auto NB) {
      using MD = Eigen::Matrix<double, decltype(NA)::value, decltype(NB)::value, Eigen::RowMajor>;
      Eigen::Map<MD>(dst, na, nb).noalias() -= Eigen::Map<const Eigen::Matrix<double, 3, decltype(NA)::value>>(a, 3, na)
                                                   .transpose()
                                                   .lazyProduct(Eigen::Map<const Eigen::Matrix<double, 3, decltype(NB)::value>>(b, 3, nb));
    });
  });
}

/// Cholesky factorisation A = L L^T of a dense symmetric positive definite matrix from its lower
/// triangle, into a buffer of its own: the caller's matrix is never written, so a caller that
/// refreshes only some blocks of A between factorisations (the Schur complement's blocks of
/// camera pairs that share a point) keeps the zeros of the others. Eigen's LLT factors in panels
/// of max(8, 16 floor(n / 128)) columns, and below a few hundred columns the rank-8 updates of
/// those panels through its matrix kernel cost more than they save: there a left-looking
/// factorisation (one matrix-vector product per column) is used, and Eigen's from kMaxUnblocked on.
class DenseCholesky {
 public:
  static constexpr Eigen::Index kMaxUnblocked = 256;

  /// Sizes the buffers for n x n matrices.
  void reserve(Eigen::Index n) {
    n_ = n;
    if (n > kMaxUnblocked) {
      llt_.compute(Eigen::MatrixXd::Identity(n, n));
    } else {
      L_.setZero(n, n);
    }
  }

  /// Factors A (n x n, lower triangle read). False when A is not positive definite.
  bool compute(const Eigen::MatrixXd& A) {
    if (n_ > kMaxUnblocked) {
      llt_.compute(A);
      return llt_.info() == Eigen::Success && llt_.matrixLLT().diagonal().allFinite();
    }
    L_.triangularView<Eigen::Lower>() = A.triangularView<Eigen::Lower>();
    for (Eigen::Index j = 0; j < n_; ++j) {
      const double d2 = L_(j, j) - L_.row(j).head(j).squaredNorm();
      if (!(d2 > 0.0) || !std::isfinite(d2)) return false;
      const double d = std::sqrt(d2);
      L_(j, j) = d;
      if (const Eigen::Index m = n_ - j - 1; m > 0) {
        L_.col(j).tail(m).noalias() -= L_.bottomLeftCorner(m, j) * L_.row(j).head(j).transpose();
        L_.col(j).tail(m) /= d;
      }
    }
    return true;
  }

  /// x <- A^-1 x with the last factorisation.
  void solve_in_place(Eigen::VectorXd& x) const {
    if (n_ > kMaxUnblocked) {
      llt_.solveInPlace(x);
      return;
    }
    L_.triangularView<Eigen::Lower>().solveInPlace(x);
    L_.triangularView<Eigen::Lower>().adjoint().solveInPlace(x);
  }

 private:
  Eigen::Index n_{0};
  Eigen::MatrixXd L_;  // the factor below kMaxUnblocked (lower triangle)
  Eigen::LLT<Eigen::MatrixXd> llt_;
};

}  // namespace detail

class LinearSolver {
 public:
  using RowMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  using ConstBlock = Eigen::Map<const RowMat>;
  using FMap = Eigen::Map<Eigen::Matrix<double, 3, Eigen::Dynamic>>;
  using ConstFMap = Eigen::Map<const Eigen::Matrix<double, 3, Eigen::Dynamic>>;

  /// Sizes every buffer. `e_index[p]` is the e-block number of parameter block p or -1.
  void setup(LinearSolverType type, const JacobianLayout& layout, const std::vector<int>& e_index,
             const Options& options) {
    type_ = type;
    L_ = &layout;
    options_ = &options;
    const int n = layout.num_cols;
    if (type == LinearSolverType::dense_normal) {
      H_.setZero(n, n);
      A_.setZero(n, n);
      // Factorise once here so that every member of the decomposition is initialised (copying a
      // size-constructed one reads its uninitialised status) and its buffers are sized.
      llt_.compute(Eigen::MatrixXd::Identity(n, n));
      return;
    }
    if (type == LinearSolverType::dense_qr) {
      Aqr_.setZero(layout.num_rows + n, n);
      bqr_.setZero(layout.num_rows + n);
      rqr_.setZero(layout.num_rows);
      qr_.compute(Aqr_);
      workspace_.setZero(n);
      return;
    }
    setup_schur(layout, e_index);
  }

  /// The mu-independent part: J^T J (dense) or its Schur blocks, from the scaled Jacobian J
  /// (value buffer), residuals r and gradient g.
  void build(const double* J, const double* r, const Eigen::VectorXd& g) {
    const JacobianLayout& L = *L_;
    g_ = &g;
    if (type_ == LinearSolverType::dense_normal) {
      H_.setZero();
      for (int b = 0; b < L.num_residual_blocks(); ++b) {
        const int rows = L.rows[static_cast<std::size_t>(b)];
        for (int i = L.entry_begin[static_cast<std::size_t>(b)]; i < L.entry_begin[static_cast<std::size_t>(b) + 1]; ++i) {
          const auto& ei = L.entries[static_cast<std::size_t>(i)];
          const ConstBlock Ji(J + ei.value, rows, ei.cols);
          for (int j = L.entry_begin[static_cast<std::size_t>(b)]; j <= i; ++j) {
            const auto& ej = L.entries[static_cast<std::size_t>(j)];
            const ConstBlock Jj(J + ej.value, rows, ej.cols);
            // The Cholesky factorisation reads the lower triangle: put each block below the diagonal.
            if (ei.col >= ej.col) {
              H_.block(ei.col, ej.col, ei.cols, ej.cols).noalias() += Ji.transpose().lazyProduct(Jj);
            } else {
              H_.block(ej.col, ei.col, ej.cols, ei.cols).noalias() += Jj.transpose().lazyProduct(Ji);
            }
          }
        }
      }
      return;
    }
    if (type_ == LinearSolverType::dense_qr) {
      Aqr_.topRows(L.num_rows).setZero();
      for (int b = 0; b < L.num_residual_blocks(); ++b) {
        const int rows = L.rows[static_cast<std::size_t>(b)];
        const int row = L.row[static_cast<std::size_t>(b)];
        for (int i = L.entry_begin[static_cast<std::size_t>(b)]; i < L.entry_begin[static_cast<std::size_t>(b) + 1]; ++i) {
          const auto& e = L.entries[static_cast<std::size_t>(i)];
          Aqr_.block(row, e.col, rows, e.cols) = ConstBlock(J + e.value, rows, e.cols);
        }
      }
      rqr_ = -Eigen::Map<const Eigen::VectorXd>(r, L.num_rows);
      return;
    }
    build_schur(J, r);
  }

  /// build() for the Schur solvers with the Jacobi scaling known, in one pass over the blocks:
  /// each block's column norms are added to D (before scaling), its columns scaled by `scale`,
  /// its part of the gradient added to g, and its Schur products taken. The same arithmetic as
  /// LM's own pass followed by build().
  void build_scaled(double* J, const double* r, const Eigen::VectorXd& scale, Eigen::VectorXd& D, Eigen::VectorXd& g) {
    build_blocks<true>(J, r, &scale, &D, &g);
    g_ = &g;
  }

  /// Solves for the step d with damping diag(D) / mu. Returns false when the factorisation
  /// fails or the step is not finite.
  bool solve(const Eigen::VectorXd& D, double mu, Eigen::VectorXd& d, int& iterations) {
    iterations = 0;
    const double inv_mu = 1.0 / mu;
    switch (type_) {
      case LinearSolverType::dense_normal: {
        A_ = H_;
        A_.diagonal() += D * inv_mu;
        llt_.compute(A_);
        if (llt_.info() != Eigen::Success) return false;
        d = -*g_;
        llt_.solveInPlace(d);
        return d.allFinite();
      }
      case LinearSolverType::dense_qr: {
        const int m = L_->num_rows;
        const int n = L_->num_cols;
        Aqr_.bottomRows(n).setZero();
        Aqr_.bottomRows(n).diagonal() = (D * inv_mu).cwiseSqrt();
        bqr_.head(m) = rqr_;
        bqr_.tail(n).setZero();
        qr_.compute(Aqr_);
        if (qr_.info() != Eigen::Success) return false;
        // d = P R^-1 (Q^T b)_n, applied in place so that nothing is allocated.
        qr_.householderQ().adjoint().applyThisOnTheLeft(bqr_, workspace_);
        qr_.matrixQR().topLeftCorner(n, n).triangularView<Eigen::Upper>().solveInPlace(bqr_.head(n));
        for (int i = 0; i < n; ++i) d[qr_.colsPermutation().indices()[i]] = bqr_[i];
        return d.allFinite();
      }
      default:
        return solve_schur(D, inv_mu, d, iterations);
    }
  }

  /// Solves the system of the last successful solve() (same Jacobian, D and mu, its factorisation
  /// reused) for another residual vector r2 with gradient g2 = J^T r2: d = -(J^T J + D / mu)^-1 g2.
  /// Used for the geodesic acceleration. Returns false when the step is not finite.
  bool resolve(const Eigen::VectorXd& r2, const Eigen::VectorXd& g2, Eigen::VectorXd& d, int& iterations) {
    iterations = 0;
    switch (type_) {
      case LinearSolverType::dense_normal: {
        d = -g2;
        llt_.solveInPlace(d);
        return d.allFinite();
      }
      case LinearSolverType::dense_qr: {
        const int m = L_->num_rows;
        const int n = L_->num_cols;
        bqr_.head(m) = -r2;
        bqr_.tail(n).setZero();
        qr_.householderQ().adjoint().applyThisOnTheLeft(bqr_, workspace_);
        qr_.matrixQR().topLeftCorner(n, n).triangularView<Eigen::Upper>().solveInPlace(bqr_.head(n));
        for (int i = 0; i < n; ++i) d[qr_.colsPermutation().indices()[i]] = bqr_[i];
        return d.allFinite();
      }
      default:
        return resolve_schur(g2, d, iterations);
    }
  }

 private:
  struct Strip {
    int col{0}, width{0};  ///< the columns [col, col + width) of the reduced system
    int rank{0};           ///< 3 per e-block on the strip
    int value{0};          ///< offset of the width x rank column-major G^T in strip_values_
  };

  struct Slot {
    int row_block{0}, col_block{0};  ///< c-block indices, row_block >= col_block
    int value{0};                    ///< offset of the dense rows x cols block in slot_values_
  };

  /// A 2-row residual block on one c-block and one e-block (a reprojection): where build_schur
  /// reads and writes, found once by setup_schur. cols == 0 for blocks on the general path.
  struct Reprojection {
    int je{0}, jc{0};  ///< value offsets of J_e (2 x 3) and J_c (2 x cols)
    int row{0};        ///< first residual row
    int e{0};          ///< e-block
    int cols{0};       ///< width of the c-block
    int f{0};          ///< offset of its F^T block (cols x 3) in f_values_
    int hcc{0};        ///< offset of the c-block's diagonal slot in hcc_values_
    int ecol{0}, ccol{0};  ///< first columns of the e-block and the c-block
  };

  void setup_schur(const JacobianLayout& L, const std::vector<int>& e_index) {
    const int nb = L.num_residual_blocks();
    int num_e = 0;
    for (int e : e_index) num_e = std::max(num_e, e + 1);
    num_e_ = num_e;
    nc_ = L.num_cols_c;
    // c-blocks, identified by their first column.
    std::vector<int> c_of_col(static_cast<std::size_t>(L.num_cols_c), -1);
    std::vector<std::pair<int, int>> cblocks;  // (col, cols)
    for (const auto& e : L.entries) {
      if (e_index[static_cast<std::size_t>(e.param)] < 0) cblocks.emplace_back(e.col, e.cols);
    }
    std::sort(cblocks.begin(), cblocks.end());
    cblocks.erase(std::unique(cblocks.begin(), cblocks.end()), cblocks.end());
    c_col_.clear();
    c_cols_.clear();
    for (std::size_t i = 0; i < cblocks.size(); ++i) {
      c_of_col[static_cast<std::size_t>(cblocks[i].first)] = static_cast<int>(i);
      c_col_.push_back(cblocks[i].first);
      c_cols_.push_back(cblocks[i].second);
    }
    const int num_c = static_cast<int>(cblocks.size());

    // Per residual block: its e-block entry (or -1) and its c entries.
    entry_e_.assign(static_cast<std::size_t>(nb), -1);
    entry_cblock_.assign(L.entries.size(), -1);
    e_col_.assign(static_cast<std::size_t>(num_e), 0);
    std::vector<std::vector<int>> e_cblocks(static_cast<std::size_t>(num_e));
    for (int b = 0; b < nb; ++b) {
      for (int i = L.entry_begin[static_cast<std::size_t>(b)]; i < L.entry_begin[static_cast<std::size_t>(b) + 1]; ++i) {
        const auto& e = L.entries[static_cast<std::size_t>(i)];
        const int ei = e_index[static_cast<std::size_t>(e.param)];
        if (ei >= 0) {
          entry_e_[static_cast<std::size_t>(b)] = i;
          e_col_[static_cast<std::size_t>(ei)] = e.col;
        } else {
          entry_cblock_[static_cast<std::size_t>(i)] = c_of_col[static_cast<std::size_t>(e.col)];
        }
      }
      const int ee = entry_e_[static_cast<std::size_t>(b)];
      if (ee >= 0) {
        const int ei = e_index[static_cast<std::size_t>(L.entries[static_cast<std::size_t>(ee)].param)];
        for (int i = L.entry_begin[static_cast<std::size_t>(b)]; i < L.entry_begin[static_cast<std::size_t>(b) + 1]; ++i) {
          const int c = entry_cblock_[static_cast<std::size_t>(i)];
          if (c >= 0) e_cblocks[static_cast<std::size_t>(ei)].push_back(c);
        }
      }
    }
    // F blocks (3 x cols) per (e-block, c-block), in CSR.
    f_begin_.assign(static_cast<std::size_t>(num_e) + 1, 0);
    f_cblock_.clear();
    f_value_.clear();
    f_cblock_.reserve(L.entries.size());
    f_value_.reserve(L.entries.size());
    int fv = 0;
    for (int k = 0; k < num_e; ++k) {
      auto& list = e_cblocks[static_cast<std::size_t>(k)];
      std::sort(list.begin(), list.end());
      list.erase(std::unique(list.begin(), list.end()), list.end());
      f_begin_[static_cast<std::size_t>(k)] = static_cast<int>(f_cblock_.size());
      for (int c : list) {
        f_cblock_.push_back(c);
        f_value_.push_back(fv);
        fv += 3 * c_cols_[static_cast<std::size_t>(c)];
      }
    }
    f_begin_[static_cast<std::size_t>(num_e)] = static_cast<int>(f_cblock_.size());
    f_values_.setZero(fv);
    hinv_f_.setZero(fv);
    e_width_.assign(static_cast<std::size_t>(num_e), 0);
    int max_width = 0;
    for (int k = 0; k < num_e; ++k) {
      for (int s = f_begin_[static_cast<std::size_t>(k)]; s < f_begin_[static_cast<std::size_t>(k) + 1]; ++s) {
        e_width_[static_cast<std::size_t>(k)] += c_cols_[static_cast<std::size_t>(f_cblock_[static_cast<std::size_t>(s)])];
      }
      max_width = std::max(max_width, e_width_[static_cast<std::size_t>(k)]);
    }
    // E-blocks whose c-blocks occupy one contiguous column range (a feature track over
    // consecutive frames, or a point seen by every camera) are candidates for the strip update
    // below.
    std::vector<char> contiguous_wide(static_cast<std::size_t>(num_e), 0);
    for (int k = 0; k < num_e; ++k) {
      const int b = f_begin_[static_cast<std::size_t>(k)], e = f_begin_[static_cast<std::size_t>(k) + 1];
      bool contiguous = b < e;
      for (int t = b + 1; t < e && contiguous; ++t) {
        const auto prev = static_cast<std::size_t>(f_cblock_[static_cast<std::size_t>(t) - 1]);
        const auto cur = static_cast<std::size_t>(f_cblock_[static_cast<std::size_t>(t)]);
        contiguous = c_col_[cur] == c_col_[prev] + c_cols_[prev];
      }
      // The blocked rank update only pays for itself on wide strips: on narrow ones its packing
      // costs more than the block-by-block products it replaces.
      const bool wide = e_width_[static_cast<std::size_t>(k)] >= kMinRankUpdateWidth;
      contiguous_wide[static_cast<std::size_t>(k)] = contiguous && wide && type_ == LinearSolverType::schur_dense ? 1 : 0;
    }
    // E-blocks on the same strip share one update S -= G G^T with their G^T = F^T L^-T side by
    // side (width x 3 count, column-major). Eigen's matrix kernel pays for itself only on many
    // e-blocks at once: a long strip (an OBA-shaped problem, every point in every frame) is
    // faster this way than block pair by block pair, a strip of one or two points (BAL's
    // Dubrovnik) slower. Strips of fewer than kMinStripBlocks e-blocks take the block-pair path.
    strips_.clear();
    e_strip_value_.assign(static_cast<std::size_t>(num_e), -1);
    {
      std::vector<int> order;
      for (int k = 0; k < num_e; ++k)
        if (contiguous_wide[static_cast<std::size_t>(k)]) order.push_back(k);
      auto first_col = [&](int k) {
        return c_col_[static_cast<std::size_t>(f_cblock_[static_cast<std::size_t>(f_begin_[static_cast<std::size_t>(k)])])];
      };
      auto same_strip = [&](int a, int b) {
        return first_col(a) == first_col(b) && e_width_[static_cast<std::size_t>(a)] == e_width_[static_cast<std::size_t>(b)];
      };
      std::stable_sort(order.begin(), order.end(), [&](int a, int b) {
        const int ca = first_col(a), cb = first_col(b);
        return ca != cb ? ca < cb : e_width_[static_cast<std::size_t>(a)] < e_width_[static_cast<std::size_t>(b)];
      });
      int gv = 0;
      for (std::size_t i = 0; i < order.size();) {
        std::size_t j = i + 1;
        while (j < order.size() && same_strip(order[i], order[j])) ++j;
        if (j - i >= static_cast<std::size_t>(kMinStripBlocks)) {
          const int width = e_width_[static_cast<std::size_t>(order[i])];
          strips_.push_back({first_col(order[i]), width, 3 * static_cast<int>(j - i), gv});
          for (std::size_t u = i; u < j; ++u) {
            e_strip_value_[static_cast<std::size_t>(order[u])] = gv;
            gv += 3 * width;
          }
        }
        i = j;
      }
      strip_values_.setZero(gv);
    }
    local_rhs_.setZero(max_width);
    // Which F each c entry of a residual block feeds.
    entry_f_.assign(L.entries.size(), -1);
    for (int b = 0; b < nb; ++b) {
      const int ee = entry_e_[static_cast<std::size_t>(b)];
      if (ee < 0) continue;
      const int ei = e_index[static_cast<std::size_t>(L.entries[static_cast<std::size_t>(ee)].param)];
      for (int i = L.entry_begin[static_cast<std::size_t>(b)]; i < L.entry_begin[static_cast<std::size_t>(b) + 1]; ++i) {
        const int c = entry_cblock_[static_cast<std::size_t>(i)];
        if (c < 0) continue;
        // The c-blocks of an e-block are sorted: its F block for c by binary search.
        const auto first = f_cblock_.begin() + f_begin_[static_cast<std::size_t>(ei)];
        const auto last = f_cblock_.begin() + f_begin_[static_cast<std::size_t>(ei) + 1];
        entry_f_[static_cast<std::size_t>(i)] = static_cast<int>(std::lower_bound(first, last, c) - f_cblock_.begin());
      }
    }

    // Reduced-system slots (lower block triangle): diagonals, c pairs within a residual block,
    // and c pairs sharing an e-block.
    std::unordered_map<std::uint64_t, int> slot_of;
    slots_.clear();
    int sv = 0;
    auto slot = [&](int i, int j) {
      if (i < j) std::swap(i, j);
      const std::uint64_t key = (static_cast<std::uint64_t>(i) << 32) | static_cast<std::uint32_t>(j);
      auto it = slot_of.find(key);
      if (it != slot_of.end()) return it->second;
      slots_.push_back({i, j, sv});
      sv += c_cols_[static_cast<std::size_t>(i)] * c_cols_[static_cast<std::size_t>(j)];
      slot_of.emplace(key, static_cast<int>(slots_.size()) - 1);
      return static_cast<int>(slots_.size()) - 1;
    };
    diag_slot_.assign(static_cast<std::size_t>(num_c), 0);
    for (int c = 0; c < num_c; ++c) diag_slot_[static_cast<std::size_t>(c)] = slot(c, c);
    entry_pair_begin_.assign(static_cast<std::size_t>(nb) + 1, 0);
    entry_pair_slot_.clear();
    for (int b = 0; b < nb; ++b) {
      entry_pair_begin_[static_cast<std::size_t>(b)] = static_cast<int>(entry_pair_slot_.size());
      for (int i = L.entry_begin[static_cast<std::size_t>(b)]; i < L.entry_begin[static_cast<std::size_t>(b) + 1]; ++i) {
        const int ci = entry_cblock_[static_cast<std::size_t>(i)];
        if (ci < 0) continue;
        for (int j = L.entry_begin[static_cast<std::size_t>(b)]; j <= i; ++j) {
          const int cj = entry_cblock_[static_cast<std::size_t>(j)];
          if (cj >= 0) entry_pair_slot_.push_back(slot(ci, cj));
        }
      }
    }
    entry_pair_begin_[static_cast<std::size_t>(nb)] = static_cast<int>(entry_pair_slot_.size());
    e_pair_begin_.assign(static_cast<std::size_t>(num_e) + 1, 0);
    e_pair_slot_.clear();
    std::size_t num_e_pairs = 0;
    for (int k = 0; k < num_e; ++k) {
      const auto n = static_cast<std::size_t>(f_begin_[static_cast<std::size_t>(k) + 1] - f_begin_[static_cast<std::size_t>(k)]);
      num_e_pairs += n * (n + 1) / 2;
    }
    e_pair_slot_.reserve(num_e_pairs);
    for (int k = 0; k < num_e; ++k) {
      e_pair_begin_[static_cast<std::size_t>(k)] = static_cast<int>(e_pair_slot_.size());
      // A point seen by the same c-blocks as the one before (an object's keypoints over the same
      // frames) has the same slots: copied instead of looked up pair by pair.
      if (k > 0 && std::equal(f_cblock_.begin() + f_begin_[static_cast<std::size_t>(k) - 1], f_cblock_.begin() + f_begin_[static_cast<std::size_t>(k)],
                              f_cblock_.begin() + f_begin_[static_cast<std::size_t>(k)], f_cblock_.begin() + f_begin_[static_cast<std::size_t>(k) + 1])) {
        const auto prev = static_cast<std::size_t>(e_pair_begin_[static_cast<std::size_t>(k) - 1]);
        const auto count = e_pair_slot_.size() - prev;
        for (std::size_t n = 0; n < count; ++n) e_pair_slot_.push_back(e_pair_slot_[prev + n]);
        continue;
      }
      for (int s = f_begin_[static_cast<std::size_t>(k)]; s < f_begin_[static_cast<std::size_t>(k) + 1]; ++s) {
        for (int t = f_begin_[static_cast<std::size_t>(k)]; t <= s; ++t) {
          e_pair_slot_.push_back(slot(f_cblock_[static_cast<std::size_t>(s)], f_cblock_[static_cast<std::size_t>(t)]));
        }
      }
    }
    e_pair_begin_[static_cast<std::size_t>(num_e)] = static_cast<int>(e_pair_slot_.size());
    reprojection_.assign(static_cast<std::size_t>(nb), Reprojection{});
    for (int b = 0; b < nb; ++b) {
      const auto ub = static_cast<std::size_t>(b);
      const int ee = entry_e_[ub];
      const int begin = L.entry_begin[ub];
      if (ee < 0 || L.rows[ub] != 2 || L.entry_begin[ub + 1] - begin != 2) continue;
      const int ic = ee == begin ? begin + 1 : begin;
      if (entry_cblock_[static_cast<std::size_t>(ic)] < 0) continue;
      const auto& e = L.entries[static_cast<std::size_t>(ee)];
      const auto& ec = L.entries[static_cast<std::size_t>(ic)];
      reprojection_[ub] = {e.value,
                           ec.value,
                           L.row[ub],
                           (e.col - nc_) / 3,
                           ec.cols,
                           f_value_[static_cast<std::size_t>(entry_f_[static_cast<std::size_t>(ic)])],
                           slots_[static_cast<std::size_t>(entry_pair_slot_[static_cast<std::size_t>(entry_pair_begin_[ub])])].value,
                           e.col,
                           ec.col};
    }
    hcc_values_.setZero(sv);
    s_values_.setZero(sv);
    Hee_.assign(static_cast<std::size_t>(num_e), Eigen::Matrix3d::Zero());
    Hee_inv_.assign(static_cast<std::size_t>(num_e), Eigen::Matrix3d::Zero());
    ge_.assign(static_cast<std::size_t>(num_e), Eigen::Vector3d::Zero());
    rhs_.setZero(nc_);
    dc_.setZero(nc_);

    if (type_ == LinearSolverType::schur_dense) {
      S_dense_.setZero(nc_, nc_);
      reduced_cholesky_.reserve(nc_);
      return;
    }
    // Sparse pattern of the reduced system, stored as its upper triangle in AMD order for the LDLT.
    std::vector<Eigen::Triplet<double>> pattern;
    for (const auto& sl : slots_) {
      for (int r = 0; r < c_cols_[static_cast<std::size_t>(sl.row_block)]; ++r) {
        for (int c = 0; c < c_cols_[static_cast<std::size_t>(sl.col_block)]; ++c) {
          const int gr = c_col_[static_cast<std::size_t>(sl.row_block)] + r;
          const int gc = c_col_[static_cast<std::size_t>(sl.col_block)] + c;
          if (gr >= gc) pattern.emplace_back(gr, gc, 1.0);
        }
      }
    }
    Eigen::SparseMatrix<double> natural(nc_, nc_);
    natural.setFromTriplets(pattern.begin(), pattern.end());
    perm_.setIdentity(nc_);
    if (type_ == LinearSolverType::schur_sparse) {
      Eigen::AMDOrdering<int> amd;
      Eigen::PermutationMatrix<Eigen::Dynamic, Eigen::Dynamic, int> p;
      amd(natural.selfadjointView<Eigen::Lower>(), p);
      perm_ = p.inverse();  // perm_.indices()[old] = new
    }
    std::vector<Eigen::Triplet<double>> permuted;
    permuted.reserve(pattern.size());
    for (const auto& t : pattern) {
      int r = perm_.indices()[t.row()];
      int c = perm_.indices()[t.col()];
      if (r > c) std::swap(r, c);  // upper triangle, which the LDLT reads without copying
      permuted.emplace_back(r, c, 1.0);
    }
    S_sparse_.resize(nc_, nc_);
    S_sparse_.setFromTriplets(permuted.begin(), permuted.end());
    S_sparse_.makeCompressed();
    // Where each slot element lands in the compressed value array.
    scatter_.assign(static_cast<std::size_t>(sv), -1);
    for (const auto& sl : slots_) {
      const int rows = c_cols_[static_cast<std::size_t>(sl.row_block)];
      const int cols = c_cols_[static_cast<std::size_t>(sl.col_block)];
      for (int r = 0; r < rows; ++r) {
        for (int c = 0; c < cols; ++c) {
          const int gr = c_col_[static_cast<std::size_t>(sl.row_block)] + r;
          const int gc = c_col_[static_cast<std::size_t>(sl.col_block)] + c;
          if (gr < gc) continue;  // upper part of a diagonal block
          int pr = perm_.indices()[gr];
          int pc = perm_.indices()[gc];
          if (pr > pc) std::swap(pr, pc);
          const int* inner = S_sparse_.innerIndexPtr();
          const int begin = S_sparse_.outerIndexPtr()[pc];
          const int end = S_sparse_.outerIndexPtr()[pc + 1];
          const int* it = std::lower_bound(inner + begin, inner + end, pr);
          scatter_[static_cast<std::size_t>(sl.value + r * cols + c)] = static_cast<int>(it - inner);
        }
      }
    }
    if (type_ == LinearSolverType::schur_sparse) {
      sparse_ldlt_.analyzePattern(S_sparse_);
      rhs_perm_.setZero(nc_);
      sol_perm_.setZero(nc_);
    } else {
      // Conjugate gradients: block-Jacobi factors and work vectors.
      int pv = 0;
      precond_offset_.assign(static_cast<std::size_t>(num_c), 0);
      for (int c = 0; c < num_c; ++c) {
        precond_offset_[static_cast<std::size_t>(c)] = pv;
        pv += c_cols_[static_cast<std::size_t>(c)] * c_cols_[static_cast<std::size_t>(c)];
      }
      precond_.setZero(pv);
      cg_r_.setZero(nc_);
      cg_z_.setZero(nc_);
      cg_p_.setZero(nc_);
      cg_q_.setZero(nc_);
    }
  }

  void clear_schur() {
    hcc_values_.setZero();
    f_values_.setZero();
    for (auto& H : Hee_) H.setZero();
    for (auto& g : ge_) g.setZero();
  }

  void build_schur(const double* J, const double* r) { build_blocks<false>(J, r, nullptr, nullptr, nullptr); }

  // The Schur products of every block; with kScale each block is first scaled, and its column
  // norms and gradient taken, as LM's pass does (build_scaled).
  template <bool kScale>
  void build_blocks(std::conditional_t<kScale, double*, const double*> J, const double* r, const Eigen::VectorXd* scale,
                    Eigen::VectorXd* D, Eigen::VectorXd* g) {
    const JacobianLayout& L = *L_;
    clear_schur();
    for (int b = 0; b < L.num_residual_blocks(); ++b) {
      const auto ub = static_cast<std::size_t>(b);
      if (const Reprojection& q = reprojection_[ub]; q.cols > 0) {
        // The common reprojection block, one c-block and the point: all four products at
        // compile-time sizes under one dispatch.
        detail::with_block_size(q.cols, [&](auto C) {
          constexpr int kC = decltype(C)::value;
          if constexpr (kScale && kC != Eigen::Dynamic) {
            add_scaled_reprojection<kC>(q, J, r, *scale, *D, *g);
          } else {
            if constexpr (kScale) {
              Eigen::Map<Eigen::Matrix<double, 2, 3, Eigen::RowMajor>> Je(J + q.je);
              Eigen::Map<Eigen::Matrix<double, 2, kC, Eigen::RowMajor>> Jc(J + q.jc, 2, q.cols);
              detail::column_pass<true, true, true>(Je, r, q.row, q.ecol, *scale, *D, *g);
              detail::column_pass<true, true, true>(Jc, r, q.row, q.ccol, *scale, *D, *g);
            }
            const Eigen::Map<const Eigen::Matrix<double, 2, 3, Eigen::RowMajor>> Je(J + q.je);
            const Eigen::Map<const Eigen::Matrix<double, 2, kC, Eigen::RowMajor>> Jc(J + q.jc, 2, q.cols);
            add_reprojection(q, Je, Jc, r);
          }
        });
        continue;
      }
      if constexpr (kScale) {
        const int rows = L.rows[ub];
        for (int i = L.entry_begin[ub]; i < L.entry_begin[ub + 1]; ++i) {
          const auto& e = L.entries[static_cast<std::size_t>(i)];
          detail::with_block_shape(rows, e.cols, [&](auto R, auto C) {
            Eigen::Map<Eigen::Matrix<double, decltype(R)::value, decltype(C)::value, Eigen::RowMajor>> Jb(J + e.value, rows, e.cols);
            detail::column_pass<true, true, true>(Jb, r, L.row[ub], e.col, *scale, *D, *g);
          });
        }
      }
      add_general_block(b, J, r);
    }
  }

  // The Schur products of residual block b off the reprojection path.
  void add_general_block(int b, const double* J, const double* r) {
    const JacobianLayout& L = *L_;
    const auto ub = static_cast<std::size_t>(b);
    const int rows = L.rows[ub];
    const Eigen::Map<const Eigen::VectorXd> rb(r + L.row[ub], rows);
    const int ee = entry_e_[ub];
    if (ee >= 0) {
      const auto& e = L.entries[static_cast<std::size_t>(ee)];
      const Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>> Je(J + e.value, rows, 3);
      const int k = (e.col - nc_) / 3;
      detail::add_at_b(Hee_[static_cast<std::size_t>(k)].data(), J + e.value, J + e.value, rows, 3, 3);  // symmetric
      ge_[static_cast<std::size_t>(k)].noalias() += Je.transpose().lazyProduct(rb);
      for (int i = L.entry_begin[ub]; i < L.entry_begin[ub + 1]; ++i) {
        const int f = entry_f_[static_cast<std::size_t>(i)];
        if (f < 0) continue;
        const auto& ec = L.entries[static_cast<std::size_t>(i)];
        // F (3 x cols, column-major) is F^T (cols x 3) row-major: F^T += J_c^T J_e.
        detail::add_at_b(f_values_.data() + f_value_[static_cast<std::size_t>(f)], J + ec.value, J + e.value, rows,
                         ec.cols, 3);
      }
    }
    int p = entry_pair_begin_[ub];
    for (int i = L.entry_begin[ub]; i < L.entry_begin[ub + 1]; ++i) {
      if (entry_cblock_[static_cast<std::size_t>(i)] < 0) continue;
      const auto& ei = L.entries[static_cast<std::size_t>(i)];
      for (int j = L.entry_begin[ub]; j <= i; ++j) {
        if (entry_cblock_[static_cast<std::size_t>(j)] < 0) continue;
        const auto& ej = L.entries[static_cast<std::size_t>(j)];
        const Slot& sl = slots_[static_cast<std::size_t>(entry_pair_slot_[static_cast<std::size_t>(p++)])];
        // The slot is (max block, min block); entries i >= j within the block may be either way.
        double* dst = hcc_values_.data() + sl.value;
        if (entry_cblock_[static_cast<std::size_t>(i)] >= entry_cblock_[static_cast<std::size_t>(j)]) {
          detail::add_at_b(dst, J + ei.value, J + ej.value, rows, ei.cols, ej.cols);
        } else {
          detail::add_at_b(dst, J + ej.value, J + ei.value, rows, ej.cols, ei.cols);
        }
      }
    }
  }

  // H_ee += J_e^T J_e, g_e += J_e^T r, F^T += J_c^T J_e and H_cc += J_c^T J_c for one
  // reprojection block, kC its c-block's width (a function of its own, small enough that the
  // compiler inlines the fixed-size products).
  template <class Je_t, class Jc_t>
  void add_reprojection(const Reprojection& q, const Je_t& Je, const Jc_t& Jc, const double* r) {
    constexpr int kC = Jc_t::ColsAtCompileTime;
    Eigen::Matrix3d& Hee = Hee_[static_cast<std::size_t>(q.e)];
    const Eigen::Map<const Eigen::Vector2d> r2(r + q.row);
    Hee.noalias() += Je.transpose().lazyProduct(Je);
    ge_[static_cast<std::size_t>(q.e)].noalias() += Je.transpose().lazyProduct(r2);
    Eigen::Map<Eigen::Matrix<double, kC, 3, Eigen::RowMajor>>(f_values_.data() + q.f, q.cols, 3).noalias() += Jc.transpose().lazyProduct(Je);
    Eigen::Map<Eigen::Matrix<double, kC, kC, Eigen::RowMajor>>(hcc_values_.data() + q.hcc, q.cols, q.cols).noalias() +=
        Jc.transpose().lazyProduct(Jc);
  }

  // LM's pass (column norms into D, columns scaled, g += J^T r) and the products of one
  // reprojection block of fixed width, on the block's two rows held in registers: the same
  // arithmetic as column_pass followed by add_reprojection, term for term, but row by row (a row
  // of each product is a broadcast times a row of J, no horizontal sums) and without loading the
  // just-scaled values back from the Jacobian buffer (such a load stalls on the stores just
  // before it).
  template <int kC>
  void add_scaled_reprojection(const Reprojection& q, double* J, const double* r, const Eigen::VectorXd& scale,
                               Eigen::VectorXd& D, Eigen::VectorXd& g) {
    using RowE = Eigen::Matrix<double, 1, 3>;
    using RowC = Eigen::Matrix<double, 1, kC>;
    double* je = J + q.je;
    double* jc = J + q.jc;
    RowE e0 = Eigen::Map<const RowE>(je), e1 = Eigen::Map<const RowE>(je + 3);
    RowC c0 = Eigen::Map<const RowC>(jc), c1 = Eigen::Map<const RowC>(jc + kC);
    D.segment<3>(q.ecol) += (e0.array().square() + e1.array().square()).matrix().transpose();
    D.template segment<kC>(q.ccol) += (c0.array().square() + c1.array().square()).matrix().transpose();
    const RowE se = scale.segment<3>(q.ecol).transpose();
    const RowC sc = scale.template segment<kC>(q.ccol).transpose();
    e0 = e0.cwiseProduct(se);
    e1 = e1.cwiseProduct(se);
    c0 = c0.cwiseProduct(sc);
    c1 = c1.cwiseProduct(sc);
    Eigen::Map<RowE>{je} = e0;
    Eigen::Map<RowE>{je + 3} = e1;
    Eigen::Map<RowC>{jc} = c0;
    Eigen::Map<RowC>{jc + kC} = c1;
    const double r0 = r[q.row], r1 = r[q.row + 1];
    const Eigen::Vector3d ge = (e0 * r0 + e1 * r1).transpose();
    g.segment<3>(q.ecol) += ge;
    ge_[static_cast<std::size_t>(q.e)] += ge;
    g.template segment<kC>(q.ccol) += (c0 * r0 + c1 * r1).transpose();
    Eigen::Matrix3d& Hee = Hee_[static_cast<std::size_t>(q.e)];  // symmetric: column a is row a
    for (int a = 0; a < 3; ++a) Hee.col(a) += (e0 * e0[a] + e1 * e1[a]).transpose();
    double* f = f_values_.data() + q.f;      // F^T, kC x 3 row-major
    double* h = hcc_values_.data() + q.hcc;  // kC x kC row-major
    for (int a = 0; a < kC; ++a) {
      Eigen::Map<RowE>(f + 3 * a) += e0 * c0[a] + e1 * c1[a];
      Eigen::Map<RowC>(h + kC * a) += c0 * c0[a] + c1 * c1[a];
    }
  }

  Eigen::Map<RowMat> slot_map(Eigen::VectorXd& values, const Slot& sl) {
    return Eigen::Map<RowMat>(values.data() + sl.value, c_cols_[static_cast<std::size_t>(sl.row_block)],
                              c_cols_[static_cast<std::size_t>(sl.col_block)]);
  }

  bool solve_schur(const Eigen::VectorXd& D, double inv_mu, Eigen::VectorXd& d, int& iterations) {
    const Eigen::VectorXd& g = *g_;
    s_values_ = hcc_values_;
    const int num_c = static_cast<int>(c_col_.size());
    for (int c = 0; c < num_c; ++c) {
      auto S = slot_map(s_values_, slots_[static_cast<std::size_t>(diag_slot_[static_cast<std::size_t>(c)])]);
      S.diagonal() += D.segment(c_col_[static_cast<std::size_t>(c)], c_cols_[static_cast<std::size_t>(c)]) * inv_mu;
    }
    rhs_ = -g.head(nc_);
    for (int k = 0; k < num_e_; ++k) {
      const auto uk = static_cast<std::size_t>(k);
      Eigen::Matrix3d H = Hee_[uk];
      H.diagonal() += D.segment<3>(e_col_[uk]) * inv_mu;
      // Cholesky, not the cofactor inverse: a point seen from far away has a badly conditioned
      // H_ee whose determinant is tiny though it is safely positive definite once damped.
      const Eigen::LLT<Eigen::Matrix3d> llt(H);
      if (llt.info() != Eigen::Success) return false;
      const Eigen::Matrix3d Hinv = llt.solve(Eigen::Matrix3d::Identity());
      Hee_inv_[uk] = Hinv;
      // The F blocks of one e-block are stored column-major one after the other, so together they
      // are F = [F_1 ... F_k] (3 x sum of widths): S -= F^T (H_ee^-1 F) is one product, scattered
      // into the slots of the block pairs afterwards.
      const int begin = f_begin_[uk], end = f_begin_[uk + 1];
      if (begin == end) continue;
      const int off0 = f_value_[static_cast<std::size_t>(begin)];
      const int width = e_width_[uk];
      const ConstFMap F(f_values_.data() + off0, 3, width);
      FMap HF(hinv_f_.data() + off0, 3, width);
      if (e_strip_value_[uk] >= 0) {
        // Keep G^T = F^T U^-1 (H_ee = U^T U), so that F^T H_ee^-1 F = G^T G, for the strip update
        // in solve_reduced; the right-hand side's F^T H_ee^-1 g_e is G^T w with w = U^-T g_e. U^-1
        // is upper triangular: column by column of F, 6 products for G^T's row and 3 for the
        // right-hand side. (Eigen's triangular solve with a run-time width costs more.)
        const Eigen::Matrix3d U_inv = llt.matrixU().solve(Eigen::Matrix3d::Identity());
        const Eigen::Vector3d w = U_inv.transpose() * ge_[uk];
        double* Gt = strip_values_.data() + e_strip_value_[uk];  // width x 3, column-major
        double* rhs = rhs_.data() + c_col_[static_cast<std::size_t>(f_cblock_[static_cast<std::size_t>(begin)])];
        const double* f = F.data();
        for (int j = 0; j < width; ++j, f += 3) {
          const double g0 = f[0] * U_inv(0, 0);
          const double g1 = f[0] * U_inv(0, 1) + f[1] * U_inv(1, 1);
          const double g2 = f[0] * U_inv(0, 2) + f[1] * U_inv(1, 2) + f[2] * U_inv(2, 2);
          Gt[j] = g0;
          Gt[width + j] = g1;
          Gt[2 * width + j] = g2;
          rhs[j] += g0 * w[0] + g1 * w[1] + g2 * w[2];
        }
        continue;
      }
      const Eigen::Vector3d Hg = Hinv * ge_[uk];
      Eigen::Map<Eigen::VectorXd> local_rhs(local_rhs_.data(), width);
      local_rhs.noalias() = F.transpose().lazyProduct(Hg);
      HF.noalias() = Hinv.lazyProduct(F);  // coefficient-wise: a GEMM call costs more than 3 rows
      // Block pair by block pair, the lower triangle only: the c-blocks of an e-block are sorted,
      // so t <= s is the slot (c_s, c_t) with c_s >= c_t.
      int p = e_pair_begin_[uk];
      for (int s = begin; s < end; ++s) {
        const int cs = f_cblock_[static_cast<std::size_t>(s)];
        const int ns = c_cols_[static_cast<std::size_t>(cs)];
        const int os = (f_value_[static_cast<std::size_t>(s)] - off0) / 3;
        rhs_.segment(c_col_[static_cast<std::size_t>(cs)], ns) += local_rhs.segment(os, ns);
        for (int t = begin; t <= s; ++t) {
          const int ct = f_cblock_[static_cast<std::size_t>(t)];
          const int nt = c_cols_[static_cast<std::size_t>(ct)];
          const Slot& sl = slots_[static_cast<std::size_t>(e_pair_slot_[static_cast<std::size_t>(p++)])];
          detail::sub_ft_hf(s_values_.data() + sl.value, f_values_.data() + f_value_[static_cast<std::size_t>(s)],
                            hinv_f_.data() + f_value_[static_cast<std::size_t>(t)], ns, nt);
        }
      }
    }
    if (!solve_reduced(iterations)) return false;
    back_substitute([&](std::size_t k) -> Eigen::Vector3d { return ge_[k]; }, d);
    return d.allFinite();
  }

  // d = [dc; d_e] with d_e = H_ee^-1 (-g_e - F dc) for every e-block, g_e from ge(k).
  template <class Ge>
  void back_substitute(Ge&& ge, Eigen::VectorXd& d) const {
    d.head(nc_) = dc_;
    for (int k = 0; k < num_e_; ++k) {
      const auto uk = static_cast<std::size_t>(k);
      Eigen::Vector3d v = -ge(uk);
      for (int s = f_begin_[uk]; s < f_begin_[uk + 1]; ++s) {
        const int cs = f_cblock_[static_cast<std::size_t>(s)];
        const int n = c_cols_[static_cast<std::size_t>(cs)];
        const double* f = f_values_.data() + f_value_[static_cast<std::size_t>(s)];
        const double* x = dc_.data() + c_col_[static_cast<std::size_t>(cs)];
        detail::with_block_size(n, [&](auto N) {
          constexpr int kN = decltype(N)::value;
          v.noalias() -= Eigen::Map<const Eigen::Matrix<double, 3, kN>>(f, 3, n).lazyProduct(Eigen::Map<const Eigen::Matrix<double, kN, 1>>(x, n));
        });
      }
      d.segment<3>(e_col_[uk]).noalias() = Hee_inv_[uk] * v;
    }
  }

  // The reduced right-hand side and the back-substitution for gradient g2, with the damped H_ee
  // inverses, F blocks and reduced factorisation of the last solve_schur().
  bool resolve_schur(const Eigen::VectorXd& g2, Eigen::VectorXd& d, int& iterations) {
    rhs_ = -g2.head(nc_);
    for (int k = 0; k < num_e_; ++k) {
      const auto uk = static_cast<std::size_t>(k);
      const int begin = f_begin_[uk], end = f_begin_[uk + 1];
      if (begin == end) continue;
      const Eigen::Vector3d Hg = Hee_inv_[uk] * g2.segment<3>(e_col_[uk]);
      for (int s = begin; s < end; ++s) {
        const int cs = f_cblock_[static_cast<std::size_t>(s)];
        const int ns = c_cols_[static_cast<std::size_t>(cs)];
        const ConstFMap Fs(f_values_.data() + f_value_[static_cast<std::size_t>(s)], 3, ns);
        rhs_.segment(c_col_[static_cast<std::size_t>(cs)], ns).noalias() += Fs.transpose() * Hg;
      }
    }
    if (nc_ > 0) {
      if (type_ == LinearSolverType::schur_dense) {
        dc_ = rhs_;
        reduced_cholesky_.solve_in_place(dc_);
      } else if (type_ == LinearSolverType::schur_sparse) {
        for (int i = 0; i < nc_; ++i) rhs_perm_[perm_.indices()[i]] = rhs_[i];
        sparse_ldlt_._solve_impl(rhs_perm_, sol_perm_);
        for (int i = 0; i < nc_; ++i) dc_[i] = sol_perm_[perm_.indices()[i]];
      } else if (!conjugate_gradients(iterations)) {
        return false;
      }
    }
    back_substitute([&](std::size_t k) -> Eigen::Vector3d { return g2.segment<3>(e_col_[k]); }, d);
    return d.allFinite();
  }

  bool solve_reduced(int& iterations) {
    if (nc_ == 0) return true;
    if (type_ == LinearSolverType::schur_dense) {
      for (const auto& sl : slots_) {
        S_dense_.block(c_col_[static_cast<std::size_t>(sl.row_block)], c_col_[static_cast<std::size_t>(sl.col_block)],
                       c_cols_[static_cast<std::size_t>(sl.row_block)], c_cols_[static_cast<std::size_t>(sl.col_block)]) =
            slot_map(s_values_, sl);
      }
      for (const Strip& st : strips_) {
        const Eigen::Map<const Eigen::MatrixXd> Gt(strip_values_.data() + st.value, st.width, st.rank);
        S_dense_.block(st.col, st.col, st.width, st.width).selfadjointView<Eigen::Lower>().rankUpdate(Gt, -1.0);
      }
      if (!reduced_cholesky_.compute(S_dense_)) return false;
      dc_ = rhs_;
      reduced_cholesky_.solve_in_place(dc_);
      return dc_.allFinite();
    }
    double* values = S_sparse_.valuePtr();
    for (Eigen::Index i = 0; i < s_values_.size(); ++i) {
      const int at = scatter_[static_cast<std::size_t>(i)];
      if (at >= 0) values[at] = s_values_[i];
    }
    if (type_ == LinearSolverType::schur_sparse) {
      sparse_ldlt_.refactorize(S_sparse_);
      if (sparse_ldlt_.info() != Eigen::Success) return false;
      for (int i = 0; i < nc_; ++i) rhs_perm_[perm_.indices()[i]] = rhs_[i];
      sparse_ldlt_._solve_impl(rhs_perm_, sol_perm_);
      for (int i = 0; i < nc_; ++i) dc_[i] = sol_perm_[perm_.indices()[i]];
      return dc_.allFinite();
    }
    return conjugate_gradients(iterations);
  }

  // y = S x with S stored as one triangle (natural order).
  void symmetric_product(const Eigen::VectorXd& x, Eigen::VectorXd& y) const {
    y.setZero();
    const int* outer = S_sparse_.outerIndexPtr();
    const int* inner = S_sparse_.innerIndexPtr();
    const double* v = S_sparse_.valuePtr();
    for (int c = 0; c < nc_; ++c) {
      for (int k = outer[c]; k < outer[c + 1]; ++k) {
        const int r = inner[k];
        y[r] += v[k] * x[c];
        if (r != c) y[c] += v[k] * x[r];
      }
    }
  }

  void apply_preconditioner(const Eigen::VectorXd& r, Eigen::VectorXd& z) {
    const int num_c = static_cast<int>(c_col_.size());
    for (int c = 0; c < num_c; ++c) {
      const auto uc = static_cast<std::size_t>(c);
      const int n = c_cols_[uc];
      Eigen::Map<Eigen::MatrixXd> Lc(precond_.data() + precond_offset_[uc], n, n);
      auto zc = z.segment(c_col_[uc], n);
      zc = r.segment(c_col_[uc], n);
      Lc.triangularView<Eigen::Lower>().solveInPlace(zc);
      Lc.triangularView<Eigen::Lower>().transpose().solveInPlace(zc);
    }
  }

  // Preconditioned conjugate gradients on S dc = rhs with block-Jacobi preconditioning.
  bool conjugate_gradients(int& iterations) {
    const int num_c = static_cast<int>(c_col_.size());
    for (int c = 0; c < num_c; ++c) {
      const auto uc = static_cast<std::size_t>(c);
      const int n = c_cols_[uc];
      Eigen::Map<Eigen::MatrixXd> Lc(precond_.data() + precond_offset_[uc], n, n);
      Lc = slot_map(s_values_, slots_[static_cast<std::size_t>(diag_slot_[uc])]);
      Eigen::LLT<Eigen::Ref<Eigen::MatrixXd>> llt(Lc);
      if (llt.info() != Eigen::Success) return false;
    }
    const CgSettings settings{options_->max_linear_iterations, options_->linear_residual_tolerance,
                              options_->linear_model_tolerance};
    return solver::conjugate_gradients([this](const Eigen::VectorXd& p, Eigen::VectorXd& q) { symmetric_product(p, q); },
                                       [this](const Eigen::VectorXd& r, Eigen::VectorXd& z) { apply_preconditioner(r, z); },
                                       rhs_, dc_, cg_r_, cg_z_, cg_p_, cg_q_, settings, iterations);
  }

  static constexpr int kMinRankUpdateWidth = 64;
  static constexpr int kMinStripBlocks = 8;

  LinearSolverType type_{LinearSolverType::dense_normal};
  const JacobianLayout* L_{nullptr};
  const Options* options_{nullptr};
  const Eigen::VectorXd* g_{nullptr};

  // dense_normal
  Eigen::MatrixXd H_, A_;
  Eigen::LLT<Eigen::MatrixXd> llt_;
  detail::DenseCholesky reduced_cholesky_;  // schur_dense's factor of S_dense_
  // dense_qr
  Eigen::MatrixXd Aqr_;
  Eigen::VectorXd bqr_, rqr_, workspace_;
  Eigen::ColPivHouseholderQR<Eigen::MatrixXd> qr_;
  // Schur
  int num_e_{0}, nc_{0};
  std::vector<int> c_col_, c_cols_, e_col_;
  std::vector<int> entry_e_, entry_cblock_, entry_f_;
  std::vector<int> f_begin_, f_cblock_, f_value_;
  Eigen::VectorXd f_values_, hinv_f_, local_rhs_;
  std::vector<int> e_width_;
  std::vector<Strip> strips_;
  std::vector<int> e_strip_value_;  ///< per e-block: offset of its G^T in strip_values_, -1 off strips
  Eigen::VectorXd strip_values_;
  std::vector<Slot> slots_;
  std::vector<Reprojection> reprojection_;
  std::vector<int> diag_slot_, entry_pair_begin_, entry_pair_slot_, e_pair_begin_, e_pair_slot_;
  Eigen::VectorXd hcc_values_, s_values_;
  std::vector<Eigen::Matrix3d> Hee_, Hee_inv_;
  std::vector<Eigen::Vector3d> ge_;
  Eigen::VectorXd rhs_, dc_;
  Eigen::MatrixXd S_dense_;
  Eigen::SparseMatrix<double> S_sparse_;
  std::vector<int> scatter_;
  Eigen::PermutationMatrix<Eigen::Dynamic, Eigen::Dynamic, int> perm_;
  detail::PreorderedLDLT sparse_ldlt_;
  Eigen::VectorXd rhs_perm_, sol_perm_;
  std::vector<int> precond_offset_;
  Eigen::VectorXd precond_, cg_r_, cg_z_, cg_p_, cg_q_;
};

}  // namespace badet::solver
