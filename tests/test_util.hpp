// Helpers shared by the tests: seeded random elements, numeric differentiation, data location,
// messages of thrown std::invalid_argument.
#pragma once

#include <cstdlib>
#include <filesystem>
#include <optional>
#include <random>
#include <stdexcept>
#include <string>

#include <Eigen/Core>

namespace badet::test {

/// The reference data folder: $BADET_DATA_DIR, else the one CMake saw at configure time.
inline std::optional<std::filesystem::path> data_dir() {
  for (const char* var : {"BADET_DATA_DIR", "BADET_DATA_DIR_DEFAULT"}) {
    if (const char* p = std::getenv(var); p != nullptr && std::filesystem::is_directory(p)) {
      return std::filesystem::path(p);
    }
  }
  return std::nullopt;
}

/// A vector of N draws of f(), filled from the last coordinate to the first. C++ leaves the order
/// of function arguments unspecified (GCC evaluates them right to left, Clang left to right), so
/// Eigen::Vector3d(f(), f(), f()) differs between compilers; this is the order GCC used, so the
/// random test cases stay the ones the tests were written against. Other draws of several values
/// in one expression are split into statements in the same order, each marked "see test_util.hpp".
template <int N, class F>
Eigen::Matrix<double, N, 1> draw(F&& f) {
  Eigen::Matrix<double, N, 1> v;
  for (int k = N - 1; k >= 0; --k) v[k] = f();
  return v;
}

/// Number of random cases: `base`, times 10 when BADET_STRESS is set.
inline int num_cases(int base) { return std::getenv("BADET_STRESS") != nullptr ? 10 * base : base; }

/// Central-difference Jacobian of f: R^N -> R^M at x, with step h.
template <int M, int N, class F>
Eigen::Matrix<double, M, N> numeric_jacobian(F&& f, const Eigen::Matrix<double, N, 1>& x, double h = 1e-6) {
  Eigen::Matrix<double, M, N> J;
  for (int i = 0; i < N; ++i) {
    Eigen::Matrix<double, N, 1> xp = x, xm = x;
    xp[i] += h;
    xm[i] -= h;
    J.col(i) = (f(xp) - f(xm)) / (2 * h);
  }
  return J;
}

/// The message of the std::invalid_argument that f throws, or "" when it throws nothing.
template <class F>
std::string invalid_argument_message(F&& f) {
  try {
    f();
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return {};
}

}  // namespace badet::test
