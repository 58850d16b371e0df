// Forward-mode automatic differentiation: a dual number with a fixed-size derivative part.
//
// Written here rather than taken from a library because the core headers depend on Eigen alone:
// Ceres's Jet would pull Ceres into them, and Eigen's AutoDiffScalar (unsupported/) returns
// expression types from its operators, which dangle when captured with `auto` in templated code.
// The semantics follow Ceres's Jet: `a` is the value, `v` the derivative along N directions.
#pragma once

#include <cmath>
#include <limits>
#include <ostream>

#include <Eigen/Core>

#include "badet/common/scalar.hpp"

namespace badet {

/// Dual number a + v^T eps with eps_i eps_j = 0; N derivative directions known at compile time.
template <class T, int N>
struct Jet {
  using Vector = Eigen::Matrix<T, N, 1>;
  T a{0};
  Vector v{Vector::Zero()};

  Jet() = default;
  /// A constant: zero derivative. Implicit so that literals mix with Jets.
  Jet(const T& value) : a(value) {}  // NOLINT(google-explicit-constructor)
  /// The k-th independent variable with value `value`.
  Jet(const T& value, int k) : a(value) { v[k] = T(1); }
  Jet(const T& value, const Vector& derivative) : a(value), v(derivative) {}

  Jet& operator+=(const Jet& y) { a += y.a; v += y.v; return *this; }
  Jet& operator-=(const Jet& y) { a -= y.a; v -= y.v; return *this; }
  Jet& operator*=(const Jet& y) { v = v * y.a + y.v * a; a *= y.a; return *this; }
  Jet& operator/=(const Jet& y) {
    const T inv = T(1) / y.a;
    a *= inv;
    v = (v - a * y.v) * inv;
    return *this;
  }
};

template <class T, int N> Jet<T, N> operator+(const Jet<T, N>& x) { return x; }
template <class T, int N> Jet<T, N> operator-(const Jet<T, N>& x) { return {-x.a, -x.v}; }

template <class T, int N> Jet<T, N> operator+(Jet<T, N> x, const Jet<T, N>& y) { return x += y; }
template <class T, int N> Jet<T, N> operator-(Jet<T, N> x, const Jet<T, N>& y) { return x -= y; }
template <class T, int N> Jet<T, N> operator*(Jet<T, N> x, const Jet<T, N>& y) { return x *= y; }
template <class T, int N> Jet<T, N> operator/(Jet<T, N> x, const Jet<T, N>& y) { return x /= y; }

template <class T, int N> Jet<T, N> operator+(Jet<T, N> x, const T& s) { x.a += s; return x; }
template <class T, int N> Jet<T, N> operator+(const T& s, Jet<T, N> x) { x.a += s; return x; }
template <class T, int N> Jet<T, N> operator-(Jet<T, N> x, const T& s) { x.a -= s; return x; }
template <class T, int N> Jet<T, N> operator-(const T& s, const Jet<T, N>& x) { return {s - x.a, -x.v}; }
template <class T, int N> Jet<T, N> operator*(const Jet<T, N>& x, const T& s) { return {x.a * s, x.v * s}; }
template <class T, int N> Jet<T, N> operator*(const T& s, const Jet<T, N>& x) { return {x.a * s, x.v * s}; }
template <class T, int N> Jet<T, N> operator/(const Jet<T, N>& x, const T& s) {
  const T inv = T(1) / s;
  return {x.a * inv, x.v * inv};
}
template <class T, int N> Jet<T, N> operator/(const T& s, const Jet<T, N>& x) {
  const T inv = T(1) / x.a;
  return {s * inv, x.v * (-s * inv * inv)};
}

// Comparisons look at the value part only, as Ceres's Jet does.
template <class T, int N> bool operator<(const Jet<T, N>& x, const Jet<T, N>& y) { return x.a < y.a; }
template <class T, int N> bool operator>(const Jet<T, N>& x, const Jet<T, N>& y) { return x.a > y.a; }
template <class T, int N> bool operator<=(const Jet<T, N>& x, const Jet<T, N>& y) { return x.a <= y.a; }
template <class T, int N> bool operator>=(const Jet<T, N>& x, const Jet<T, N>& y) { return x.a >= y.a; }
template <class T, int N> bool operator==(const Jet<T, N>& x, const Jet<T, N>& y) { return x.a == y.a; }
template <class T, int N> bool operator!=(const Jet<T, N>& x, const Jet<T, N>& y) { return x.a != y.a; }
template <class T, int N> bool operator<(const Jet<T, N>& x, const T& s) { return x.a < s; }
template <class T, int N> bool operator>(const Jet<T, N>& x, const T& s) { return x.a > s; }
template <class T, int N> bool operator<=(const Jet<T, N>& x, const T& s) { return x.a <= s; }
template <class T, int N> bool operator>=(const Jet<T, N>& x, const T& s) { return x.a >= s; }
template <class T, int N> bool operator<(const T& s, const Jet<T, N>& x) { return s < x.a; }
template <class T, int N> bool operator>(const T& s, const Jet<T, N>& x) { return s > x.a; }
template <class T, int N> bool operator<=(const T& s, const Jet<T, N>& x) { return s <= x.a; }
template <class T, int N> bool operator>=(const T& s, const Jet<T, N>& x) { return s >= x.a; }

// Elementary functions, found by argument-dependent lookup (`using std::sin; sin(x)`).
// Each applies the chain rule f(a + v eps) = f(a) + f'(a) v eps.
template <class T, int N> Jet<T, N> abs(const Jet<T, N>& x) { return x.a < T(0) ? -x : x; }
template <class T, int N> Jet<T, N> sqrt(const Jet<T, N>& x) {
  using std::sqrt;
  const T s = sqrt(x.a);
  return {s, x.v * (T(0.5) / s)};
}
template <class T, int N> Jet<T, N> exp(const Jet<T, N>& x) {
  using std::exp;
  const T e = exp(x.a);
  return {e, x.v * e};
}
template <class T, int N> Jet<T, N> log(const Jet<T, N>& x) {
  using std::log;
  return {log(x.a), x.v / x.a};
}
template <class T, int N> Jet<T, N> sin(const Jet<T, N>& x) {
  using std::cos;
  using std::sin;
  return {sin(x.a), x.v * cos(x.a)};
}
template <class T, int N> Jet<T, N> cos(const Jet<T, N>& x) {
  using std::cos;
  using std::sin;
  return {cos(x.a), x.v * -sin(x.a)};
}
template <class T, int N> Jet<T, N> tan(const Jet<T, N>& x) {
  using std::tan;
  const T t = tan(x.a);
  return {t, x.v * (T(1) + t * t)};
}
template <class T, int N> Jet<T, N> asin(const Jet<T, N>& x) {
  using std::asin;
  using std::sqrt;
  return {asin(x.a), x.v / sqrt(T(1) - x.a * x.a)};
}
template <class T, int N> Jet<T, N> acos(const Jet<T, N>& x) {
  using std::acos;
  using std::sqrt;
  return {acos(x.a), x.v * (T(-1) / sqrt(T(1) - x.a * x.a))};
}
template <class T, int N> Jet<T, N> atan(const Jet<T, N>& x) {
  using std::atan;
  return {atan(x.a), x.v / (T(1) + x.a * x.a)};
}
/// atan2(y, x) with d = (x dy - y dx) / (x^2 + y^2).
template <class T, int N> Jet<T, N> atan2(const Jet<T, N>& y, const Jet<T, N>& x) {
  using std::atan2;
  const T inv = T(1) / (x.a * x.a + y.a * y.a);
  return {atan2(y.a, x.a), (y.v * x.a - x.v * y.a) * inv};
}
template <class T, int N> Jet<T, N> hypot(const Jet<T, N>& x, const Jet<T, N>& y) {
  using std::hypot;
  const T r = hypot(x.a, y.a);
  return {r, (x.v * x.a + y.v * y.a) / r};
}
template <class T, int N> Jet<T, N> pow(const Jet<T, N>& x, const T& p) {
  using std::pow;
  return {pow(x.a, p), x.v * (p * pow(x.a, p - T(1)))};
}
/// x^y for a Jet exponent: d = y x^(y-1) dx + x^y log(x) dy (x > 0).
template <class T, int N> Jet<T, N> pow(const Jet<T, N>& x, const Jet<T, N>& y) {
  using std::log;
  using std::pow;
  const T v = pow(x.a, y.a);
  return {v, x.v * (y.a * pow(x.a, y.a - T(1))) + y.v * (v * log(x.a))};
}
/// s^y for a constant base s > 0.
template <class T, int N> Jet<T, N> pow(const T& s, const Jet<T, N>& y) {
  using std::log;
  using std::pow;
  const T v = pow(s, y.a);
  return {v, y.v * (v * log(s))};
}
template <class T, int N> Jet<T, N> floor(const Jet<T, N>& x) {
  using std::floor;
  return Jet<T, N>(floor(x.a));
}
template <class T, int N> Jet<T, N> fmod(const Jet<T, N>& x, const T& m) {
  using std::fmod;
  return {fmod(x.a, m), x.v};
}
/// Finite when the value and every derivative are finite.
template <class T, int N> bool isfinite(const Jet<T, N>& x) {
  using std::isfinite;
  return isfinite(x.a) && x.v.allFinite();
}
template <class T, int N> bool isnan(const Jet<T, N>& x) {
  using std::isnan;
  return isnan(x.a) || x.v.hasNaN();
}

template <class T, int N>
std::ostream& operator<<(std::ostream& os, const Jet<T, N>& x) {
  return os << "[" << x.a << " ; " << x.v.transpose() << "]";
}

template <class T, int N>
struct ScalarTraits<Jet<T, N>> {
  using Real = typename ScalarTraits<T>::Real;
  static Real value(const Jet<T, N>& x) { return ScalarTraits<T>::value(x.a); }
};

}  // namespace badet

namespace Eigen {

template <class T, int N>
struct NumTraits<badet::Jet<T, N>> {
  using Real = badet::Jet<T, N>;
  using NonInteger = badet::Jet<T, N>;
  using Nested = badet::Jet<T, N>;
  using Literal = badet::Jet<T, N>;
  enum {
    IsComplex = 0,
    IsInteger = 0,
    IsSigned = 1,
    RequireInitialization = 1,
    ReadCost = (N + 1) * NumTraits<T>::ReadCost,
    AddCost = (N + 1) * NumTraits<T>::AddCost,
    MulCost = (2 * N + 1) * NumTraits<T>::MulCost
  };
  static Real epsilon() { return Real(std::numeric_limits<T>::epsilon()); }
  static Real dummy_precision() { return Real(NumTraits<T>::dummy_precision()); }
  static Real highest() { return Real(std::numeric_limits<T>::max()); }
  static Real lowest() { return Real(std::numeric_limits<T>::lowest()); }
  static Real infinity() { return Real(std::numeric_limits<T>::infinity()); }
  static Real quiet_NaN() { return Real(std::numeric_limits<T>::quiet_NaN()); }
  static int digits10() { return NumTraits<T>::digits10(); }
};

// Jet op T and T op Jet give a Jet inside Eigen expressions.
template <class T, int N, typename BinaryOp>
struct ScalarBinaryOpTraits<badet::Jet<T, N>, T, BinaryOp> {
  using ReturnType = badet::Jet<T, N>;
};
template <class T, int N, typename BinaryOp>
struct ScalarBinaryOpTraits<T, badet::Jet<T, N>, BinaryOp> {
  using ReturnType = badet::Jet<T, N>;
};

}  // namespace Eigen
