// Shared by the fuzz harnesses: raw bytes as files and as bounded numbers, and the check that
// ends a run when a guarantee is broken (libFuzzer reports the trap with its input).
#pragma once

#include <unistd.h>

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <stdexcept>
#include <string>

#include <fuzzer/FuzzedDataProvider.h>

#include "badet/geometry/box3d.hpp"

namespace badet::fuzz {

/// Stops the run when `ok` is false: a broken guarantee, not a rejected input.
inline void expect(bool ok, const char* what) {
  if (!ok) {
    std::fprintf(stderr, "badet fuzz: guarantee broken: %s\n", what);
    __builtin_trap();
  }
}

/// The bytes written to a file of this process (the readers under test take paths).
inline std::filesystem::path as_file(const std::uint8_t* data, std::size_t size, const char* name) {
  const auto path = std::filesystem::temp_directory_path() / ("badet_fuzz_" + std::to_string(::getpid()) + "_" + name);
  std::ofstream(path, std::ios::binary).write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
  return path;
}

/// A double from the input: usually in [lo, hi], sometimes any bit pattern (NaN, inf, subnormal,
/// huge), so that both the valid region and its edges are explored.
inline double number(FuzzedDataProvider& in, double lo, double hi) {
  if (in.ConsumeIntegralInRange<int>(0, 15) == 0) return in.ConsumeFloatingPoint<double>();
  return in.ConsumeFloatingPointInRange<double>(lo, hi);
}

/// A box near the camera (KITTI-like ranges), with the edges of `number`.
inline Box3D<double> box(FuzzedDataProvider& in) {
  Box3D<double> b;
  b.center.x() = number(in, -40, 40);
  b.center.y() = number(in, -3, 3);
  b.center.z() = number(in, -5, 80);
  b.l = number(in, 0, 10);
  b.w = number(in, 0, 4);
  b.h = number(in, 0, 4);
  b.yaw = number(in, -7, 7);
  return b;
}

/// A row read from a KITTI file: its 3D box valid (DontCare label rows carry placeholders).
template <class Row>
void check_row(const Row& row) {
  if constexpr (requires { row.is_dont_care(); }) {
    if (row.is_dont_care()) return;
  }
  expect(row.box3d.is_valid(), "a row's 3D box is valid");
  if constexpr (requires { row.score; }) expect(std::isfinite(row.score), "a row's score is finite");
}

/// A KITTI reader on the bytes as a file: every row checked (check_row), or std::invalid_argument.
template <class Reader>
int read_rows(const std::uint8_t* data, std::size_t size, const char* name, Reader&& read) {
  const auto file = as_file(data, size, name);
  try {
    for (const auto& row : read(file)) check_row(row);
  } catch (const std::invalid_argument&) {
  }
  return 0;
}

}  // namespace badet::fuzz
