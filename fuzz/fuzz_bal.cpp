// read_bal on arbitrary bytes: a problem whose indices are in range, or std::invalid_argument.
#include <stdexcept>

#include "badet/solver/bal.hpp"
#include "fuzz_common.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const auto file = badet::fuzz::as_file(data, size, "bal.txt");
  try {
    const auto p = badet::solver::read_bal(file);
    for (const auto& o : p.observations) {
      badet::fuzz::expect(o.camera >= 0 && o.camera < p.num_cameras() && o.point >= 0 && o.point < p.num_points(),
                          "observation index in range");
    }
    // A file of B bytes holds at most B / 2 + 1 numbers: nothing was sized from the header alone.
    badet::fuzz::expect(4 * p.observations.size() + p.cameras.size() + p.points.size() <= size / 2 + 1,
                        "no more numbers than the file holds");
  } catch (const std::invalid_argument&) {
  }
  return 0;
}
