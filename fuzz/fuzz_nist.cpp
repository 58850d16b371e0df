// nist::parse_dataset on arbitrary text: a consistent dataset, or std::invalid_argument.
#include <stdexcept>
#include <string_view>

#include "nist_strd.hpp"
#include "fuzz_common.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  try {
    const auto d = badet::nist::parse_dataset(std::string_view(reinterpret_cast<const char*>(data), size), "fuzz.dat");
    badet::fuzz::expect(static_cast<int>(d.y.size()) == d.num_observations, "one y per observation");
    badet::fuzz::expect(d.x.size() == d.y.size() * static_cast<std::size_t>(d.num_predictors), "x rows");
    badet::fuzz::expect(static_cast<int>(d.start1.size()) == d.num_parameters, "one start per parameter");
  } catch (const std::invalid_argument&) {
  }
  return 0;
}
