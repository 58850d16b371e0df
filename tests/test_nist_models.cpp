// The NIST StRD reader and the 27 hand-written models. The oracle needs no solver: at the
// certified parameters, each model's residual sum of squares must equal the certified one.
#include <cmath>
#include <filesystem>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include <doctest/doctest.h>

#include "badet/autodiff/jet.hpp"
#include "nist_strd.hpp"
#include "test_util.hpp"

namespace fs = std::filesystem;
namespace nist = badet::nist;

namespace {

std::optional<fs::path> nist_dir() {
  const auto data = badet::test::data_dir();
  if (!data || !fs::is_directory(*data / "nist")) return std::nullopt;
  return *data / "nist";
}

/// A small well-formed file in the NIST layout: header lines 5-7 name the blocks, parameters at
/// lines 41-42, the data at 61-63.
std::vector<std::string> synthetic_lines() {
  std::vector<std::string> l(63, "");
  l[0] = "NIST/ITL StRD";
  l[1] = "Dataset Name:  Synthetic (Synthetic.dat)";
  l[4] = "               Starting Values   (lines 41 to 42)";
  l[5] = "               Certified Values  (lines 41 to 47)";
  l[6] = "               Data              (lines 61 to 63)";
  l[40] = "  b1 =   500         250           2.3894212918E+02  2.7070075241E+00";
  l[41] = "  b2 =     0.0001      0.0005      5.5015643181E-04  7.2668688436E-06";
  l[43] = "Residual Sum of Squares:                    1.2455138894E-01";
  l[46] = "Number of Observations:                            3";
  l[59] = "Data:   y               x";
  l[60] = "      10.07E0      77.6E0";
  l[61] = "      14.73E0     114.9E0";
  l[62] = "      17.94E0     141.1E0\r";
  return l;
}

std::string join(const std::vector<std::string>& lines) {
  std::string s;
  for (const auto& l : lines) s += l + "\r\n";
  return s;
}

/// Runs `f`, requires std::invalid_argument, and returns its message.
template <class F> std::string invalid_argument_message(F&& f) {
  try {
    f();
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  FAIL("expected std::invalid_argument");
  return {};
}

}  // namespace

TEST_CASE("nist: a well-formed file parses, CRLF and all") {
  const auto d = nist::parse_dataset(join(synthetic_lines()), "Synthetic.dat");
  CHECK(d.name == "Synthetic");
  CHECK(d.num_parameters == 2);
  CHECK(d.num_predictors == 1);
  CHECK(d.start1 == std::vector<double>{500.0, 0.0001});
  CHECK(d.start2 == std::vector<double>{250.0, 0.0005});
  CHECK(d.certified == std::vector<double>{2.3894212918E+02, 5.5015643181E-04});
  CHECK(d.certified_sd[1] == 7.2668688436E-06);
  CHECK(d.certified_rss == 1.2455138894E-01);
  CHECK(d.num_observations == 3);
  CHECK(d.y == std::vector<double>{10.07, 14.73, 17.94});
  CHECK(d.x == std::vector<double>{77.6, 114.9, 141.1});
  CHECK(d.start(2)[0] == 250.0);
  CHECK_THROWS_AS((void)d.start(3), std::invalid_argument);
}

TEST_CASE("nist: malformed files throw std::invalid_argument naming file and line") {
  auto expect = [](std::vector<std::string> lines, const std::string& where) {
    const std::string msg = invalid_argument_message([&] { (void)nist::parse_dataset(join(lines), "Bad.dat"); });
    INFO(msg);
    CHECK(msg.find(where) != std::string::npos);
  };
  auto l = synthetic_lines();
  l[6] = "               Data";
  expect(l, "Bad.dat: no header line \"Data (lines a to b)\"");
  l = synthetic_lines();
  l[4] = "               Starting Values   (lines 41 to)";
  expect(l, "Bad.dat:5");
  l = synthetic_lines();
  l[6] = "               Data              (lines 61 to 99)";
  expect(l, "Bad.dat:7");
  l = synthetic_lines();
  l[41] = "  b3 =     0.0001      0.0005      5.5015643181E-04  7.2668688436E-06";
  expect(l, "Bad.dat:42");
  l = synthetic_lines();
  l[40] = "  b1 =   500         250           2.3894212918E+02";
  expect(l, "Bad.dat:41");
  l = synthetic_lines();
  l[61] = "      14.73E0     abc";
  expect(l, "Bad.dat:62");
  l = synthetic_lines();
  l[62] = "      14.73E0     1.0   2.0";
  expect(l, "Bad.dat:63");
  l = synthetic_lines();
  l[46] = "Number of Observations:                            4";
  expect(l, "Number of Observations is 4");
  // Fuzzing found this count cast to int before it was bounded (undefined behaviour).
  l[46] = "Number of Observations:                            1e10";
  expect(l, "Bad.dat: Number of Observations is 1e+10, more than the 3 lines of the data block");
  l = synthetic_lines();
  l[43] = "";
  expect(l, "no \"Residual Sum of Squares\" line");
  CHECK_THROWS_AS((void)nist::read_dataset("/nonexistent/Misra1a.dat"), std::invalid_argument);
}

TEST_CASE("nist: log relative error") {
  CHECK(nist::log_relative_error(1.0001, 1.0) == doctest::Approx(4.0).epsilon(1e-6));
  CHECK(nist::log_relative_error(-2.0e-6, -2.0e-6) == 11.0);
  CHECK(nist::log_relative_error(std::nan(""), 1.0) == 0.0);
  CHECK(nist::log_relative_error(5.0, 1.0) == 0.0);
  const auto d = nist::parse_dataset(join(synthetic_lines()), "Synthetic.dat");
  const double b[2] = {2.3894212918E+02 * (1 + 1e-7), 5.5015643181E-04 * (1 + 1e-5)};
  CHECK(nist::log_relative_error(d, b) == doctest::Approx(5.0).epsilon(1e-6));
}

TEST_CASE("nist: the model list") {
  CHECK(nist::kNumModels == 27);
  std::set<std::string> names;
  for (const auto& m : nist::kModels) names.insert(m.name);
  CHECK(names.size() == 27);
  int found_p = 0;
  CHECK(nist::visit_model("Rat43", [&]<class Model>() { found_p = Model::kNumParameters; }));
  CHECK(found_p == 4);
  CHECK_FALSE(nist::visit_model("Rat44", []<class Model>() {}));
}

TEST_CASE("nist: every file parses and fits its model") {
  const auto dir = nist_dir();
  if (!dir) {
    MESSAGE("skipped: NIST data not found (set BADET_DATA_DIR to the shared data folder)");
    return;
  }
  std::set<std::string> files;
  for (const auto& e : fs::directory_iterator(*dir)) {
    if (e.path().extension() == ".dat") files.insert(e.path().stem().string());
  }
  CHECK(files.size() == 27);
  int parsed = 0;
  nist::for_each_model([&]<class Model>() {
    const std::string name = Model::kName;
    CAPTURE(name);
    REQUIRE(files.count(Model::kName) == 1);
    const auto d = nist::read_dataset(*dir / (std::string(Model::kName) + ".dat"));
    CHECK(d.name == Model::kName);
    CHECK(d.num_parameters == Model::kNumParameters);
    CHECK(d.num_predictors == Model::kNumPredictors);
    CHECK(d.start1.size() == static_cast<std::size_t>(Model::kNumParameters));
    CHECK(d.start2.size() == static_cast<std::size_t>(Model::kNumParameters));
    CHECK(d.certified_sd.size() == static_cast<std::size_t>(Model::kNumParameters));
    CHECK(static_cast<int>(d.y.size()) == d.num_observations);
    CHECK(d.x.size() == d.y.size() * static_cast<std::size_t>(d.num_predictors));
    CHECK(d.start1 != d.start2);
    CHECK(d.certified_rss > 0.0);
    CHECK_NOTHROW(nist::require_matches<Model>(d));
    ++parsed;
  });
  CHECK(parsed == 27);

  // Spot checks against the files' text.
  const auto misra = nist::read_dataset(*dir / "Misra1a.dat");
  CHECK(misra.num_observations == 14);
  CHECK(misra.start1 == std::vector<double>{500.0, 0.0001});
  CHECK(misra.start2 == std::vector<double>{250.0, 0.0005});
  CHECK(misra.y.front() == 10.07);
  CHECK(misra.x.back() == 760.0);
  const auto nelson = nist::read_dataset(*dir / "Nelson.dat");
  CHECK(nelson.num_observations == 128);
  CHECK(nelson.num_predictors == 2);
  CHECK(nelson.predictor(0, 0) == 1.0);
  CHECK(nelson.predictor(0, 1) == 180.0);
  CHECK(nelson.start2[1] == 0.000000005);
  const auto roszman = nist::read_dataset(*dir / "Roszman1.dat");
  CHECK(roszman.certified[0] == 2.0196866396E-01);
  const auto enso = nist::read_dataset(*dir / "ENSO.dat");
  CHECK(enso.num_parameters == 9);
  CHECK(enso.num_observations == 168);
  CHECK(enso.certified[8] == 1.4966870418E+00);
  CHECK_THROWS_AS(nist::require_matches<nist::Misra1a>(nelson), std::invalid_argument);
}

TEST_CASE("nist: at the certified parameters each model gives the certified residual sum of squares") {
  const auto dir = nist_dir();
  if (!dir) {
    MESSAGE("skipped: NIST data not found (set BADET_DATA_DIR to the shared data folder)");
    return;
  }
  nist::for_each_model([&]<class Model>() {
    const auto d = nist::read_dataset(*dir / (std::string(Model::kName) + ".dat"));
    const double rss = nist::residual_sum_of_squares<Model>(d, d.certified.data());
    const std::string name = Model::kName;
    CAPTURE(name);
    CAPTURE(rss);
    CAPTURE(d.certified_rss);
    if (std::string_view(Model::kName) == "Lanczos1") {
      // Certified RSS 1.4e-25: residuals at the round-off of the 13-digit data, below what the
      // 11-digit certified parameters resolve (they give about 4e-21). The model is that of
      // Lanczos2 and Lanczos3, which are checked to the full tolerance.
      CHECK(rss < 1e-19);
    } else {
      // Measured: at most 1.1e-10 (Lanczos2); a mistyped model is off by orders of magnitude.
      CHECK(std::abs(rss - d.certified_rss) <= 1e-9 * d.certified_rss);
    }
  });
}

TEST_CASE("nist: automatic derivatives of every model match central differences") {
  const auto dir = nist_dir();
  if (!dir) {
    MESSAGE("skipped: NIST data not found (set BADET_DATA_DIR to the shared data folder)");
    return;
  }
  nist::for_each_model([&]<class Model>() {
    constexpr int P = Model::kNumParameters;
    using J = badet::Jet<double, P>;
    const auto d = nist::read_dataset(*dir / (std::string(Model::kName) + ".dat"));
    const std::string name = Model::kName;
    CAPTURE(name);
    for (const auto* b0 : {&d.start1, &d.certified}) {
      std::array<J, P> bj;
      for (int k = 0; k < P; ++k) bj[k] = J((*b0)[k], k);
      for (std::size_t i = 0; i < d.y.size(); i += 7) {
        const auto f = nist::make_residual<Model>(d, i);
        J rj;
        REQUIRE(f(bj.data(), &rj));
        double r = 0.0;
        f(b0->data(), &r);
        const double scale = std::abs(Model::response(f.y)) + std::abs(r);
        CHECK(std::abs(rj.a - r) <= 1e-14 * scale);
        for (int k = 0; k < P; ++k) {
          std::vector<double> bp = *b0, bm = *b0;
          const double h = 1e-6 * std::max(std::abs((*b0)[k]), 1e-12);
          bp[k] += h;
          bm[k] -= h;
          double rp = 0.0, rm = 0.0;
          f(bp.data(), &rp);
          f(bm.data(), &rm);
          const double numeric = (rp - rm) / (2.0 * h);
          // Relative 1e-5, plus the round-off of the difference quotient (about 500 eps |y| / h).
          const double roundoff = 1e-13 * scale / h;
          CAPTURE(k);
          CHECK(rj.v[k] == doctest::Approx(numeric).epsilon(1e-5).scale(roundoff / 1e-5));
        }
      }
    }
  });
}
