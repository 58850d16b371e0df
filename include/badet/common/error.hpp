// Error reporting at the API boundary. Library code never prints or aborts: invalid arguments
// throw std::invalid_argument (pybind11 turns it into Python's ValueError) with a message that
// names the argument; hot-path functions return std::optional or a status instead.
#pragma once

#include <cmath>
#include <sstream>
#include <stdexcept>
#include <string>
#include <string_view>

#include "badet/common/scalar.hpp"

namespace badet::detail {

/// Throws std::invalid_argument("<where>: <what>") when `ok` is false.
inline void require(bool ok, std::string_view where, std::string_view what) {
  if (!ok) {
    std::string msg(where);
    msg += ": ";
    msg += what;
    throw std::invalid_argument(msg);
  }
}

/// Requires a finite value; the message names the argument and shows the value.
template <class Scalar>
void require_finite(const Scalar& x, std::string_view where, std::string_view name) {
  if (!is_finite(x)) {
    std::ostringstream os;
    os << name << " must be finite, got " << static_cast<double>(scalar_value(x));
    require(false, where, os.str());
  }
}

/// Requires a finite, strictly positive value that is a normal number: a subnormal one (below
/// about 2.2e-308 for double) is rejected too, since its reciprocal overflows to infinity.
template <class Scalar>
void require_positive(const Scalar& x, std::string_view where, std::string_view name) {
  require_finite(x, where, name);
  if (!(scalar_value(x) > 0)) {
    std::ostringstream os;
    os << name << " must be positive, got " << static_cast<double>(scalar_value(x));
    require(false, where, os.str());
  }
  if (!std::isnormal(scalar_value(x))) {
    std::ostringstream os;
    os << name << " must be a normal number (its reciprocal overflows), got " << static_cast<double>(scalar_value(x));
    require(false, where, os.str());
  }
}

}  // namespace badet::detail
