// Scalar traits shared by every templated header: the real value behind a scalar (a Jet's value
// part), finiteness, and the thresholds at which closed forms switch to their Taylor series.
#pragma once

#include <cmath>
#include <limits>
#include <type_traits>

namespace badet {

/// Traits of a scalar type. Specialised for autodiff types (see autodiff/jet.hpp).
template <class Scalar>
struct ScalarTraits {
  using Real = Scalar;
  static constexpr Real value(const Scalar& x) { return x; }
};

/// The real (value) part of a scalar: `x` for float/double, `x.a` for a Jet.
template <class Scalar>
constexpr auto scalar_value(const Scalar& x) {
  return ScalarTraits<Scalar>::value(x);
}

/// Machine epsilon of the scalar's real type.
template <class Scalar>
constexpr auto real_epsilon() {
  return std::numeric_limits<typename ScalarTraits<Scalar>::Real>::epsilon();
}

/// True when the scalar's value is neither NaN nor infinite.
template <class Scalar>
bool is_finite(const Scalar& x) {
  return std::isfinite(static_cast<double>(scalar_value(x)));
}

/// Squared angle below which rotation coefficients use their Taylor series: eps^(1/2), i.e. the
/// angle is below eps^(1/4) (1.2e-4 for double, 1.9e-2 for float). At that angle the closed forms
/// lose at most a relative 6 eps / theta^2 = 6 eps^(1/2) to cancellation in coefficients that are
/// themselves multiplied by theta^2, while the series (kept to theta^6) are exact to round-off.
template <class Scalar>
auto small_angle_sq_threshold() {
  using std::sqrt;
  using Real = typename ScalarTraits<Scalar>::Real;
  return static_cast<Real>(sqrt(real_epsilon<Scalar>()));
}

namespace detail {

/// 2^e as a double, at compile time (std::ldexp is not constexpr before C++23); exact for every e
/// whose power is a normal double.
constexpr double pow2(int e) {
  double v = 1.0;
  for (; e > 0; --e) v *= 2.0;
  for (; e < 0; ++e) v /= 2.0;
  return v;
}

}  // namespace detail

}  // namespace badet
