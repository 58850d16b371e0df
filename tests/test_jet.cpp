#include <cmath>

#include <doctest/doctest.h>

#include "badet/autodiff/jet.hpp"
#include "test_util.hpp"

using badet::Jet;
using J2 = Jet<double, 2>;

namespace {

// Checks a unary function's Jet derivative against a central difference.
template <class F>
void check_unary(F f, double x) {
  const J2 jx(x, 0);
  const J2 y = f(jx);
  const double h = 1e-6;
  const double numeric = (f(J2(x + h)).a - f(J2(x - h)).a) / (2 * h);
  CHECK(y.a == doctest::Approx(f(J2(x)).a));
  CHECK(y.v[0] == doctest::Approx(numeric).epsilon(1e-7));
  CHECK(y.v[1] == 0.0);
}

}  // namespace

TEST_CASE("Jet arithmetic follows the product and quotient rules") {
  const J2 x(3.0, 0), y(2.0, 1);
  const J2 p = x * y;
  CHECK(p.a == 6.0);
  CHECK(p.v[0] == 2.0);
  CHECK(p.v[1] == 3.0);
  const J2 q = x / y;
  CHECK(q.a == doctest::Approx(1.5));
  CHECK(q.v[0] == doctest::Approx(0.5));
  CHECK(q.v[1] == doctest::Approx(-0.75));
  const J2 r = 1.0 / y;
  CHECK(r.v[1] == doctest::Approx(-0.25));
  const J2 s = 2.0 - x + y * 4.0 - 1.0;
  CHECK(s.a == doctest::Approx(6.0));
  CHECK(s.v[0] == -1.0);
  CHECK(s.v[1] == 4.0);
  CHECK(x > y);
  CHECK(x > 2.5);
  CHECK(1.0 < y);
}

TEST_CASE("Jet elementary functions match central differences") {
  using std::abs;
  check_unary([](const J2& x) { return sqrt(x); }, 2.3);
  check_unary([](const J2& x) { return exp(x); }, 0.7);
  check_unary([](const J2& x) { return log(x); }, 1.9);
  check_unary([](const J2& x) { return sin(x); }, 0.4);
  check_unary([](const J2& x) { return cos(x); }, 0.4);
  check_unary([](const J2& x) { return tan(x); }, 0.4);
  check_unary([](const J2& x) { return asin(x); }, 0.3);
  check_unary([](const J2& x) { return acos(x); }, 0.3);
  check_unary([](const J2& x) { return atan(x); }, -1.3);
  check_unary([](const J2& x) { return abs(x); }, -1.3);
  check_unary([](const J2& x) { return pow(x, 2.5); }, 1.7);
  check_unary([](const J2& x) { return pow(x, J2(-0.4)); }, 1.7);
  check_unary([](const J2& x) { return pow(J2(1.3), x); }, 0.6);
  check_unary([](const J2& x) { return pow(2.0, x); }, 0.6);
  check_unary([](const J2& x) { return atan2(x, J2(0.5)); }, -0.8);
  check_unary([](const J2& x) { return atan2(J2(0.5), x); }, -0.8);
  check_unary([](const J2& x) { return hypot(x, J2(0.5)); }, 1.1);
}

TEST_CASE("Jet works inside Eigen expressions") {
  Eigen::Matrix<J2, 2, 2> A;
  A << J2(1.0, 0), J2(2.0), J2(3.0), J2(4.0, 1);
  const Eigen::Matrix<J2, 2, 1> x(J2(1.0), J2(1.0));
  const Eigen::Matrix<J2, 2, 1> y = A * x * 2.0;
  CHECK(y[0].a == 6.0);
  CHECK(y[0].v[0] == 2.0);
  CHECK(y[1].v[1] == 2.0);
  const J2 n = y.squaredNorm();
  CHECK(n.a == doctest::Approx(36.0 + 196.0));
  CHECK(badet::isfinite(n));
  CHECK_FALSE(badet::isfinite(J2(std::nan(""))));
  CHECK(badet::scalar_value(n) == doctest::Approx(232.0));
}
