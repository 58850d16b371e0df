// Shared pieces of the Lie-group property tests: the scalar types every suite runs on, their
// tolerances, and the element families (identity, tiny, random, near pi).
#pragma once

#include <cmath>
#include <random>
#include <vector>

#include <Eigen/Core>

#include "badet/autodiff/jet.hpp"
#include "test_util.hpp"

namespace badet::test {

using Jet3 = Jet<double, 3>;
using Jet6 = Jet<double, 6>;

/// Tolerance for identities computed in Scalar: a few thousand epsilons of its real type.
template <class Scalar>
double tolerance() {
  return 2e3 * static_cast<double>(real_epsilon<Scalar>());
}

/// Rotation vectors: zero, tiny (|w| = 1e-8), the series/closed-form boundary, random with
/// angles in (0, pi), and angles just below pi. Seeded, so every run sees the same elements.
inline std::vector<Eigen::Vector3d> rotation_vectors(int num_random, unsigned seed = 7) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> normal;
  std::uniform_real_distribution<double> angle(0.05, 3.0);
  auto direction = [&] {
    const Eigen::Vector3d d = badet::test::draw<3>([&] { return normal(rng); });
    return Eigen::Vector3d(d.normalized());
  };
  std::vector<Eigen::Vector3d> out{Eigen::Vector3d::Zero(), 1e-8 * direction(), 1e-8 * Eigen::Vector3d::UnitY()};
  for (double t : {1e-6, 1.2e-4, 1.3e-4, 1e-3, 1.9e-2, 2e-2, 0.2, 0.21}) out.push_back(t * direction());
  for (int i = 0; i < num_random; ++i) out.push_back(angle(rng) * direction());
  for (double t : {3.1, 3.14}) out.push_back(t * direction());
  return out;
}

/// Translations paired with the rotation vectors: zero for the first, then random in [-10, 10]^3
/// (tiny for the tiny rotations).
inline Eigen::Vector3d translation_for(std::size_t i, unsigned seed = 11) {
  if (i == 0) return Eigen::Vector3d::Zero();
  std::mt19937_64 rng(seed + i);
  std::uniform_real_distribution<double> u(-10.0, 10.0);
  const double scale = i < 3 ? 1e-8 : 1.0;
  return scale * badet::test::draw<3>([&] { return u(rng); });
}

/// Cast a double vector or matrix to Scalar (Jets get zero derivatives).
template <class Scalar, class Derived>
auto to(const Eigen::MatrixBase<Derived>& m) {
  return m.template cast<Scalar>().eval();
}

/// The real value of a Scalar matrix as double.
template <class Derived>
Eigen::MatrixXd value_of(const Eigen::MatrixBase<Derived>& m) {
  Eigen::MatrixXd out(m.rows(), m.cols());
  for (Eigen::Index r = 0; r < m.rows(); ++r) {
    for (Eigen::Index c = 0; c < m.cols(); ++c) out(r, c) = static_cast<double>(scalar_value(m(r, c)));
  }
  return out;
}

}  // namespace badet::test
