// Cost functors and how they are differentiated.
//
// A residual block has kNumResiduals residuals and parameter blocks of compile-time ambient
// sizes kSizes... Two kinds of functor are accepted, each written down as a concept:
//
//   AutoDiffFunctor: `template <class T> bool operator()(const T* p0, ..., const T* pk, T* r) const`
//     evaluated with T = double and T = Jet<double, sum(kSizes)> (forward-mode autodiff);
//   AnalyticFunctor: `bool operator()(const double* const* p, double* r, double** J) const`
//     with J == nullptr or J[i] == nullptr when that Jacobian is not wanted; J[i] is row-major
//     kNumResiduals x kSizes_i, with respect to the ambient parameters.
//
// Returning false reports a failed evaluation: the solver rejects the step (or, at the start,
// stops with Status::user_failure); it never reads what the functor wrote.
#pragma once

#include <array>
#include <concepts>
#include <cstddef>
#include <utility>

#include <Eigen/Core>

#include "badet/autodiff/jet.hpp"

namespace badet::solver {

namespace detail {

template <int... kSizes>
constexpr int sum_of() {
  return (0 + ... + kSizes);
}

template <int... kSizes>
constexpr std::array<int, sizeof...(kSizes)> offsets_of() {
  std::array<int, sizeof...(kSizes)> out{};
  int acc = 0;
  std::size_t i = 0;
  ((out[i++] = acc, acc += kSizes), ...);
  return out;
}

template <class T, int>
using PointerTo = const T*;

template <class F, class T, int... kSizes>
concept CallableWith = requires(const F& f, T* r) {
  { f(std::declval<PointerTo<T, kSizes>>()..., r) } -> std::convertible_to<bool>;
};

}  // namespace detail

/// Functors differentiated by forward-mode autodiff; see the file comment.
template <class F, int kNumResiduals, int... kSizes>
concept AutoDiffFunctor =
    kNumResiduals > 0 && sizeof...(kSizes) > 0 && ((kSizes > 0) && ...) &&
    detail::CallableWith<F, double, kSizes...> &&
    detail::CallableWith<F, Jet<double, detail::sum_of<kSizes...>()>, kSizes...>;

/// Functors that supply their own Jacobians; see the file comment.
template <class F>
concept AnalyticFunctor = requires(const F& f, const double* const* p, double* r, double** J) {
  { f(p, r, J) } -> std::convertible_to<bool>;
};

/// Tag types choosing the differentiation of a residual group.
struct AutoDiff {};
struct Analytic {};

}  // namespace badet::solver
