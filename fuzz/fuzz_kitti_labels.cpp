// read_kitti_labels on arbitrary bytes: rows with valid boxes and finite scores, or std::invalid_argument.
#include "badet/eval/kitti_io.hpp"
#include "fuzz_common.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  return badet::fuzz::read_rows(data, size, "kitti_labels.txt", [](const auto& file) { return badet::eval::read_kitti_labels(file); });
}
