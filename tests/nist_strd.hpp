// The NIST StRD nonlinear regression problems (itl.nist.gov/div898/strd/nls): a reader for the
// .dat files and the 27 models, each written by hand from its file's header, as functors templated
// on the scalar (double or badet::Jet) for automatic differentiation.
//
// Format: a 60-line header whose lines 5-7 give "Starting Values (lines a to b)",
// "Certified Values (lines a to e)" and "Data (lines c to d)". Each parameter line is
// `bk = start1 start2 certified certified_sd`; the certified block also holds
// "Residual Sum of Squares:" and "Number of Observations:"; each data line is `y x` (or `y x1 x2`).
// Malformed input throws std::invalid_argument naming the file and line.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <limits>
#include <numbers>
#include <sstream>
#include <string>
#include <string_view>
#include <tuple>
#include <vector>

#include "badet/common/error.hpp"

namespace badet::nist {

/// One NIST StRD nonlinear regression problem as read from its .dat file.
struct Dataset {
  std::string name;                 ///< file stem, e.g. "Misra1a"
  int num_parameters{0};            ///< number of b's
  int num_predictors{0};            ///< 1, or 2 for Nelson
  std::vector<double> start1;       ///< "Start 1"
  std::vector<double> start2;       ///< "Start 2"
  std::vector<double> certified;    ///< certified parameter values
  std::vector<double> certified_sd; ///< certified standard deviations
  double certified_rss{0};          ///< certified residual sum of squares
  int num_observations{0};          ///< "Number of Observations" of the certified block
  std::vector<double> y;            ///< response, one per observation
  std::vector<double> x;            ///< predictors, row-major: num_predictors per observation

  /// Starting point 1 or 2.
  const std::vector<double>& start(int which) const {
    detail::require(which == 1 || which == 2, "nist::Dataset::start", "which must be 1 or 2");
    return which == 1 ? start1 : start2;
  }
  /// Predictor `k` (0-based) of observation `i`.
  double predictor(std::size_t i, int k = 0) const {
    return x[i * static_cast<std::size_t>(num_predictors) + static_cast<std::size_t>(k)];
  }
};

namespace detail {

using badet::detail::require;

inline std::string where(const std::filesystem::path& file, std::size_t line) {
  return file.string() + ":" + std::to_string(line);
}

inline std::string trim(std::string_view s) {
  const auto b = s.find_first_not_of(" \t\r");
  if (b == std::string_view::npos) return {};
  const auto e = s.find_last_not_of(" \t\r");
  return std::string(s.substr(b, e - b + 1));
}

/// All whitespace-separated fields of `s` parsed as doubles; false when any field is not a number.
inline bool parse_numbers(std::string_view s, std::vector<double>& out) {
  out.clear();
  std::istringstream is{std::string(s)};
  std::string tok;
  while (is >> tok) {
    char* end = nullptr;
    const double v = std::strtod(tok.c_str(), &end);
    if (end == tok.c_str() || *end != '\0' || !std::isfinite(v)) return false;
    out.push_back(v);
  }
  return true;
}

/// Reads "(lines a to b)" from the header line (within the first 60) on which `key` is followed
/// by "(lines", e.g. "Data              (lines 61 to 74)".
inline std::pair<std::size_t, std::size_t> line_range(const std::vector<std::string>& lines,
                                                      const std::filesystem::path& file, std::string_view key) {
  for (std::size_t n = 1; n <= std::min<std::size_t>(60, lines.size()); ++n) {
    const std::string& s = lines[n - 1];
    const auto at = s.find(key);
    if (at == std::string::npos) continue;
    const auto open = s.find_first_not_of(" \t", at + key.size());
    if (open == std::string::npos || s.compare(open, 6, "(lines") != 0) continue;
    unsigned long a = 0, b = 0;
    char close = 0;
    std::string to;
    std::istringstream is(s.substr(open + 6));
    if (!(is >> a >> to >> b >> close) || to != "to" || close != ')' || a == 0 || b < a) {
      require(false, where(file, n), "expected \"" + std::string(key) + " (lines a to b)\"");
    }
    require(b <= lines.size(), where(file, n), "line range ends past the end of the file");
    return {a, b};
  }
  require(false, file.string(), "no header line \"" + std::string(key) + " (lines a to b)\"");
  return {0, 0};
}

/// The number after the colon of the first line in [first, last] containing `key`.
inline double labelled_value(const std::vector<std::string>& lines, const std::filesystem::path& file,
                             std::string_view key, std::size_t first, std::size_t last) {
  for (std::size_t n = first; n <= last && n <= lines.size(); ++n) {
    const std::string& s = lines[n - 1];
    const auto at = s.find(key);
    if (at == std::string::npos) continue;
    const auto colon = s.find(':', at);
    std::vector<double> v;
    if (colon == std::string::npos || !parse_numbers(std::string_view(s).substr(colon + 1), v) || v.size() != 1) {
      require(false, where(file, n), "expected \"" + std::string(key) + ": <number>\"");
    }
    return v[0];
  }
  require(false, file.string(), "no \"" + std::string(key) + "\" line in lines " + std::to_string(first) + " to " +
                                    std::to_string(last));
  return 0;
}

}  // namespace detail

/// Parses the text of a NIST StRD .dat file; `file` names it in error messages.
inline Dataset parse_dataset(std::string_view text, const std::filesystem::path& file) {
  using detail::require;
  using detail::where;
  std::vector<std::string> lines;
  {
    std::size_t pos = 0;
    while (pos < text.size()) {
      auto nl = text.find('\n', pos);
      if (nl == std::string_view::npos) nl = text.size();
      std::string line(text.substr(pos, nl - pos));
      if (!line.empty() && line.back() == '\r') line.pop_back();
      lines.push_back(std::move(line));
      pos = nl + 1;
    }
  }
  Dataset d;
  d.name = file.stem().string();

  const auto [s_first, s_last] = detail::line_range(lines, file, "Starting Values");
  const auto [c_first, c_last] = detail::line_range(lines, file, "Certified Values");
  const auto [d_first, d_last] = detail::line_range(lines, file, "Data");
  require(c_first == s_first && c_last >= s_last, file.string(),
          "the certified values must start with the parameter lines");
  require(d_first > c_last, file.string(), "the data block must follow the certified values");

  // Parameter lines: "bk = start1 start2 certified sd".
  std::vector<double> v;
  for (std::size_t n = s_first; n <= s_last; ++n) {
    const std::string& s = lines[n - 1];
    // Appended rather than "b" + to_string(...): GCC 12 warns falsely on that (-Wrestrict, GCC bug 105329).
    std::string expected = "b";
    expected += std::to_string(n - s_first + 1);
    const auto eq = s.find('=');
    if (eq == std::string::npos || detail::trim(std::string_view(s).substr(0, eq)) != expected) {
      require(false, where(file, n), "expected \"" + expected + " = start1 start2 certified sd\"");
    }
    if (!detail::parse_numbers(std::string_view(s).substr(eq + 1), v) || v.size() != 4) {
      require(false, where(file, n), "expected 4 numbers after \"" + expected + " =\"");
    }
    d.start1.push_back(v[0]);
    d.start2.push_back(v[1]);
    d.certified.push_back(v[2]);
    d.certified_sd.push_back(v[3]);
  }
  d.num_parameters = static_cast<int>(d.start1.size());
  d.certified_rss = detail::labelled_value(lines, file, "Residual Sum of Squares", s_last + 1, c_last);
  const double n_obs = detail::labelled_value(lines, file, "Number of Observations", s_last + 1, c_last);
  require(n_obs == std::floor(n_obs) && n_obs >= 1, file.string(), "Number of Observations must be a positive integer");
  // Bounded by the data block before the cast to int: a count larger than the rows there is an
  // error whatever the rows hold.
  if (n_obs > static_cast<double>(d_last - d_first + 1)) {
    std::ostringstream count;
    count << n_obs;
    require(false, file.string(),
            "Number of Observations is " + count.str() + ", more than the " +
                std::to_string(d_last - d_first + 1) + " lines of the data block (lines " + std::to_string(d_first) +
                " to " + std::to_string(d_last) + ")");
  }
  d.num_observations = static_cast<int>(n_obs);

  // Data: "y x" or "y x1 x2"; the column count is fixed by the first row and held by every row.
  for (std::size_t n = d_first; n <= d_last; ++n) {
    const std::string& s = lines[n - 1];
    if (!detail::parse_numbers(s, v) || v.size() < 2 || v.size() > 3) {
      require(false, where(file, n), "expected a data row \"y x\" or \"y x1 x2\"");
    }
    if (d.num_predictors == 0) d.num_predictors = static_cast<int>(v.size()) - 1;
    if (static_cast<int>(v.size()) != d.num_predictors + 1) {
      require(false, where(file, n), "expected " + std::to_string(d.num_predictors + 1) + " numbers, as in line " +
                                         std::to_string(d_first));
    }
    d.y.push_back(v[0]);
    d.x.insert(d.x.end(), v.begin() + 1, v.end());
  }
  require(static_cast<int>(d.y.size()) == d.num_observations, file.string(),
          "data lines " + std::to_string(d_first) + " to " + std::to_string(d_last) + " hold " +
              std::to_string(d.y.size()) + " rows, but Number of Observations is " +
              std::to_string(d.num_observations));
  return d;
}

/// Reads a NIST StRD .dat file.
inline Dataset read_dataset(const std::filesystem::path& file) {
  std::ifstream in(file, std::ios::binary);
  detail::require(static_cast<bool>(in), "nist::read_dataset", "cannot open " + file.string());
  std::ostringstream os;
  os << in.rdbuf();
  return parse_dataset(os.str(), file);
}

/// Log relative error -log10(|b - c| / |c|) of one value, capped at `digits` (the certified values
/// carry 11); 0 for a non-finite b; the log absolute error when c is 0.
inline double log_relative_error(double b, double c, double digits = 11.0) {
  if (!std::isfinite(b)) return 0.0;
  const double err = c == 0.0 ? std::abs(b) : std::abs(b - c) / std::abs(c);
  if (err == 0.0) return digits;
  const double lre = -std::log10(err);
  return lre > 0.0 ? std::min(lre, digits) : 0.0;
}

/// Minimum LRE over the parameters `b` against the certified values of `d`.
inline double log_relative_error(const Dataset& d, const double* b) {
  double lre = std::numeric_limits<double>::infinity();
  for (int k = 0; k < d.num_parameters; ++k) {
    lre = std::min(lre, log_relative_error(b[k], d.certified[static_cast<std::size_t>(k)]));
  }
  return lre;
}

// ---------------------------------------------------------------------------------------------
// The models, one per file, as in each header ("y = ..." with parameters b1..bP = b[0]..b[P-1]).
// `model(b, x)` (or `model(b, x1, x2)` for Nelson) is the regression function; `response(y)` maps
// the data column to the quantity it predicts (identity except Nelson's log[y]).
// ---------------------------------------------------------------------------------------------

/// Defaults shared by the single-predictor models.
struct OnePredictorModel {
  static constexpr int kNumPredictors = 1;
  static double response(double y) { return y; }
};

/// y = b1 * (b2+x)**(-1/b3)
struct Bennett5 : OnePredictorModel {
  static constexpr int kNumParameters = 3;
  static constexpr const char* kName = "Bennett5";
  template <class T> static T model(const T* b, double x) {
    using std::pow;
    return b[0] * pow(b[1] + x, -1.0 / b[2]);
  }
};

/// y = b1*(1-exp[-b2*x])
struct BoxBOD : OnePredictorModel {
  static constexpr int kNumParameters = 2;
  static constexpr const char* kName = "BoxBOD";
  template <class T> static T model(const T* b, double x) {
    using std::exp;
    return b[0] * (1.0 - exp(-b[1] * x));
  }
};

/// y = exp[-b1*x]/(b2+b3*x)
struct Chwirut1 : OnePredictorModel {
  static constexpr int kNumParameters = 3;
  static constexpr const char* kName = "Chwirut1";
  template <class T> static T model(const T* b, double x) {
    using std::exp;
    return exp(-b[0] * x) / (b[1] + b[2] * x);
  }
};

/// y = exp(-b1*x)/(b2+b3*x)
struct Chwirut2 : OnePredictorModel {
  static constexpr int kNumParameters = 3;
  static constexpr const char* kName = "Chwirut2";
  template <class T> static T model(const T* b, double x) {
    using std::exp;
    return exp(-b[0] * x) / (b[1] + b[2] * x);
  }
};

/// y = b1*x**b2
struct DanWood : OnePredictorModel {
  static constexpr int kNumParameters = 2;
  static constexpr const char* kName = "DanWood";
  template <class T> static T model(const T* b, double x) {
    using std::pow;
    return b[0] * pow(x, b[1]);
  }
};

/// y = b1 + b2*cos(2*pi*x/12) + b3*sin(2*pi*x/12) + b5*cos(2*pi*x/b4) + b6*sin(2*pi*x/b4)
///        + b8*cos(2*pi*x/b7) + b9*sin(2*pi*x/b7)
struct ENSO : OnePredictorModel {
  static constexpr int kNumParameters = 9;
  static constexpr const char* kName = "ENSO";
  template <class T> static T model(const T* b, double x) {
    using std::cos;
    using std::sin;
    const double w = 2.0 * std::numbers::pi * x;
    return b[0] + b[1] * cos(w / 12.0) + b[2] * sin(w / 12.0) + b[4] * cos(w / b[3]) + b[5] * sin(w / b[3]) +
           b[7] * cos(w / b[6]) + b[8] * sin(w / b[6]);
  }
};

/// y = (b1/b2) * exp[-0.5*((x-b3)/b2)**2]
struct Eckerle4 : OnePredictorModel {
  static constexpr int kNumParameters = 3;
  static constexpr const char* kName = "Eckerle4";
  template <class T> static T model(const T* b, double x) {
    using std::exp;
    const T u = (x - b[2]) / b[1];
    return (b[0] / b[1]) * exp(-0.5 * (u * u));
  }
};

/// y = b1*exp(-b2*x) + b3*exp(-(x-b4)**2 / b5**2) + b6*exp(-(x-b7)**2 / b8**2), shared by Gauss1-3.
template <class T> T gauss_model(const T* b, double x) {
  using std::exp;
  const T u = x - b[3];
  const T v = x - b[6];
  return b[0] * exp(-b[1] * x) + b[2] * exp(-(u * u) / (b[4] * b[4])) + b[5] * exp(-(v * v) / (b[7] * b[7]));
}

/// Gauss1: y = b1*exp(-b2*x) + b3*exp(-(x-b4)**2 / b5**2) + b6*exp(-(x-b7)**2 / b8**2)
struct Gauss1 : OnePredictorModel {
  static constexpr int kNumParameters = 8;
  static constexpr const char* kName = "Gauss1";
  template <class T> static T model(const T* b, double x) { return gauss_model(b, x); }
};

/// Gauss2: the same model as Gauss1.
struct Gauss2 : OnePredictorModel {
  static constexpr int kNumParameters = 8;
  static constexpr const char* kName = "Gauss2";
  template <class T> static T model(const T* b, double x) { return gauss_model(b, x); }
};

/// Gauss3: the same model as Gauss1.
struct Gauss3 : OnePredictorModel {
  static constexpr int kNumParameters = 8;
  static constexpr const char* kName = "Gauss3";
  template <class T> static T model(const T* b, double x) { return gauss_model(b, x); }
};

/// y = (b1+b2*x+b3*x**2+b4*x**3) / (1+b5*x+b6*x**2+b7*x**3)
struct Hahn1 : OnePredictorModel {
  static constexpr int kNumParameters = 7;
  static constexpr const char* kName = "Hahn1";
  template <class T> static T model(const T* b, double x) {
    const double x2 = x * x;
    const double x3 = x2 * x;
    return (b[0] + b[1] * x + b[2] * x2 + b[3] * x3) / (1.0 + b[4] * x + b[5] * x2 + b[6] * x3);
  }
};

/// y = (b1 + b2*x + b3*x**2) / (1 + b4*x + b5*x**2)
struct Kirby2 : OnePredictorModel {
  static constexpr int kNumParameters = 5;
  static constexpr const char* kName = "Kirby2";
  template <class T> static T model(const T* b, double x) {
    const double x2 = x * x;
    return (b[0] + b[1] * x + b[2] * x2) / (1.0 + b[3] * x + b[4] * x2);
  }
};

/// y = b1*exp(-b2*x) + b3*exp(-b4*x) + b5*exp(-b6*x), shared by Lanczos1-3.
template <class T> T lanczos_model(const T* b, double x) {
  using std::exp;
  return b[0] * exp(-b[1] * x) + b[2] * exp(-b[3] * x) + b[4] * exp(-b[5] * x);
}

/// Lanczos1: y = b1*exp(-b2*x) + b3*exp(-b4*x) + b5*exp(-b6*x)
struct Lanczos1 : OnePredictorModel {
  static constexpr int kNumParameters = 6;
  static constexpr const char* kName = "Lanczos1";
  template <class T> static T model(const T* b, double x) { return lanczos_model(b, x); }
};

/// Lanczos2: the same model as Lanczos1.
struct Lanczos2 : OnePredictorModel {
  static constexpr int kNumParameters = 6;
  static constexpr const char* kName = "Lanczos2";
  template <class T> static T model(const T* b, double x) { return lanczos_model(b, x); }
};

/// Lanczos3: the same model as Lanczos1.
struct Lanczos3 : OnePredictorModel {
  static constexpr int kNumParameters = 6;
  static constexpr const char* kName = "Lanczos3";
  template <class T> static T model(const T* b, double x) { return lanczos_model(b, x); }
};

/// y = b1*(x**2+x*b2) / (x**2+x*b3+b4)
struct MGH09 : OnePredictorModel {
  static constexpr int kNumParameters = 4;
  static constexpr const char* kName = "MGH09";
  template <class T> static T model(const T* b, double x) {
    const double x2 = x * x;
    return b[0] * (x2 + x * b[1]) / (x2 + x * b[2] + b[3]);
  }
};

/// y = b1 * exp[b2/(x+b3)]
struct MGH10 : OnePredictorModel {
  static constexpr int kNumParameters = 3;
  static constexpr const char* kName = "MGH10";
  template <class T> static T model(const T* b, double x) {
    using std::exp;
    return b[0] * exp(b[1] / (x + b[2]));
  }
};

/// y = b1 + b2*exp[-x*b4] + b3*exp[-x*b5]
struct MGH17 : OnePredictorModel {
  static constexpr int kNumParameters = 5;
  static constexpr const char* kName = "MGH17";
  template <class T> static T model(const T* b, double x) {
    using std::exp;
    return b[0] + b[1] * exp(-x * b[3]) + b[2] * exp(-x * b[4]);
  }
};

/// y = b1*(1-exp[-b2*x])
struct Misra1a : OnePredictorModel {
  static constexpr int kNumParameters = 2;
  static constexpr const char* kName = "Misra1a";
  template <class T> static T model(const T* b, double x) {
    using std::exp;
    return b[0] * (1.0 - exp(-b[1] * x));
  }
};

/// y = b1 * (1-(1+b2*x/2)**(-2))
struct Misra1b : OnePredictorModel {
  static constexpr int kNumParameters = 2;
  static constexpr const char* kName = "Misra1b";
  template <class T> static T model(const T* b, double x) {
    using std::pow;
    return b[0] * (1.0 - pow(1.0 + b[1] * x / 2.0, -2.0));
  }
};

/// y = b1 * (1-(1+2*b2*x)**(-.5))
struct Misra1c : OnePredictorModel {
  static constexpr int kNumParameters = 2;
  static constexpr const char* kName = "Misra1c";
  template <class T> static T model(const T* b, double x) {
    using std::pow;
    return b[0] * (1.0 - pow(1.0 + 2.0 * b[1] * x, -0.5));
  }
};

/// y = b1*b2*x*((1+b2*x)**(-1))
struct Misra1d : OnePredictorModel {
  static constexpr int kNumParameters = 2;
  static constexpr const char* kName = "Misra1d";
  template <class T> static T model(const T* b, double x) { return b[0] * b[1] * x / (1.0 + b[1] * x); }
};

/// log[y] = b1 - b2*x1 * exp[-b3*x2]: two predictors, and the response is log(y).
struct Nelson {
  static constexpr int kNumParameters = 3;
  static constexpr int kNumPredictors = 2;
  static constexpr const char* kName = "Nelson";
  static double response(double y) { return std::log(y); }
  template <class T> static T model(const T* b, double x1, double x2) {
    using std::exp;
    return b[0] - b[1] * x1 * exp(-b[2] * x2);
  }
};

/// y = b1 / (1+exp[b2-b3*x])
struct Rat42 : OnePredictorModel {
  static constexpr int kNumParameters = 3;
  static constexpr const char* kName = "Rat42";
  template <class T> static T model(const T* b, double x) {
    using std::exp;
    return b[0] / (1.0 + exp(b[1] - b[2] * x));
  }
};

/// y = b1 / ((1+exp[b2-b3*x])**(1/b4))
struct Rat43 : OnePredictorModel {
  static constexpr int kNumParameters = 4;
  static constexpr const char* kName = "Rat43";
  template <class T> static T model(const T* b, double x) {
    using std::exp;
    using std::pow;
    return b[0] / pow(1.0 + exp(b[1] - b[2] * x), 1.0 / b[3]);
  }
};

/// y = b1 - b2*x - arctan[b3/(x-b4)]/pi, with NIST's certified b1 = 0.20196866396 (the arctan,
/// not an atan2 variant, whose branch would shift b1 by 1).
struct Roszman1 : OnePredictorModel {
  static constexpr int kNumParameters = 4;
  static constexpr const char* kName = "Roszman1";
  template <class T> static T model(const T* b, double x) {
    using std::atan;
    return b[0] - b[1] * x - atan(b[2] / (x - b[3])) / std::numbers::pi;
  }
};

/// y = (b1 + b2*x + b3*x**2 + b4*x**3) / (1 + b5*x + b6*x**2 + b7*x**3)
struct Thurber : OnePredictorModel {
  static constexpr int kNumParameters = 7;
  static constexpr const char* kName = "Thurber";
  template <class T> static T model(const T* b, double x) {
    const double x2 = x * x;
    const double x3 = x2 * x;
    return (b[0] + b[1] * x + b[2] * x2 + b[3] * x3) / (1.0 + b[4] * x + b[5] * x2 + b[6] * x3);
  }
};

/// The 27 models, in alphabetical order of their files.
using AllModels = std::tuple<Bennett5, BoxBOD, Chwirut1, Chwirut2, DanWood, ENSO, Eckerle4, Gauss1, Gauss2, Gauss3,
                             Hahn1, Kirby2, Lanczos1, Lanczos2, Lanczos3, MGH09, MGH10, MGH17, Misra1a, Misra1b,
                             Misra1c, Misra1d, Nelson, Rat42, Rat43, Roszman1, Thurber>;

/// Number of models (27).
inline constexpr std::size_t kNumModels = std::tuple_size_v<AllModels>;

/// A model's name and parameter count, for listing without templates.
struct ModelInfo {
  const char* name;
  int num_parameters;
};

/// {name, kNumParameters} of every model, in the order of AllModels.
inline constexpr std::array<ModelInfo, kNumModels> kModels = []<std::size_t... I>(std::index_sequence<I...>) {
  return std::array<ModelInfo, kNumModels>{
      ModelInfo{std::tuple_element_t<I, AllModels>::kName, std::tuple_element_t<I, AllModels>::kNumParameters}...};
}(std::make_index_sequence<kNumModels>{});

/// Calls `f.template operator()<Model>()` for each of the 27 models, in order.
template <class F> void for_each_model(F&& f) {
  [&]<std::size_t... I>(std::index_sequence<I...>) {
    (f.template operator()<std::tuple_element_t<I, AllModels>>(), ...);
  }(std::make_index_sequence<kNumModels>{});
}

/// Calls `f.template operator()<Model>()` for the model named `name`; false when there is none.
template <class F> bool visit_model(std::string_view name, F&& f) {
  bool found = false;
  for_each_model([&]<class Model>() {
    if (!found && name == Model::kName) {
      found = true;
      f.template operator()<Model>();
    }
  });
  return found;
}

/// The model's regression function at observation (x1, x2); x2 is ignored by 1-predictor models.
template <class Model, class T> T evaluate(const T* b, double x1, double x2 = 0.0) {
  if constexpr (Model::kNumPredictors == 2) {
    return Model::model(b, x1, x2);
  } else {
    return Model::model(b, x1);
  }
}

/// One observation's residual r = response(y) - model(b, x), for the solver's automatic
/// differentiation: `NistResidual<Misra1a>{x, y}`; Nelson also takes x2.
template <class Model> struct NistResidual {
  double x{0};
  double y{0};   ///< the data column as read; Model::response maps it (log for Nelson)
  double x2{0};  ///< second predictor (Nelson only)

  template <class T> bool operator()(const T* b, T* r) const {
    r[0] = T(Model::response(y)) - evaluate<Model>(b, x, x2);
    return true;
  }
};

/// The residual functor of observation `i` of `d`.
template <class Model> NistResidual<Model> make_residual(const Dataset& d, std::size_t i) {
  return {d.predictor(i, 0), d.y[i], Model::kNumPredictors == 2 ? d.predictor(i, 1) : 0.0};
}

/// Residual sum of squares of `Model` over `d` at parameters `b`.
template <class Model> double residual_sum_of_squares(const Dataset& d, const double* b) {
  double rss = 0.0;
  for (std::size_t i = 0; i < d.y.size(); ++i) {
    double r = 0.0;
    make_residual<Model>(d, i)(b, &r);
    rss += r * r;
  }
  return rss;
}

/// Checks that `d` was read for `Model`: parameter and predictor counts match.
template <class Model> void require_matches(const Dataset& d) {
  detail::require(d.num_parameters == Model::kNumParameters && d.num_predictors == Model::kNumPredictors,
                  "nist::require_matches", d.name + " does not fit the model " + Model::kName);
}

}  // namespace badet::nist
