// Portable random numbers for the simulator: the same seed gives the same numbers with every
// standard library. std::mt19937_64's output is specified by the standard, but std::*_distribution
// are not (libstdc++ and libc++ give different normal samples), so the distributions here are
// written out from the raw 64-bit words: uniform from the top 53 bits, normal by Box-Muller.
// Seeds of sub-streams (per vehicle, per frame) are derived with SplitMix64 so that adding a
// vehicle or a frame does not shift the numbers of the others.
#pragma once

#include <cmath>
#include <cstdint>
#include <initializer_list>
#include <numbers>
#include <random>

namespace badet::sim {

/// SplitMix64's finaliser: a bijective 64-bit mix (Steele, Lea and Flood 2014).
constexpr std::uint64_t splitmix64(std::uint64_t x) {
  x += 0x9E3779B97F4A7C15ULL;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ULL;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBULL;
  return x ^ (x >> 31);
}

/// A seed derived from a list of integers (seed, stream name, object id, frame, ...).
constexpr std::uint64_t derive_seed(std::initializer_list<std::uint64_t> parts) {
  std::uint64_t h = 0x243F6A8885A308D3ULL;
  for (const auto p : parts) h = splitmix64(h ^ splitmix64(p));
  return h;
}

/// A uniform double in [0, 1) from the top 53 bits of a 64-bit word.
constexpr double unit_from_bits(std::uint64_t bits) {
  return static_cast<double>(bits >> 11) * 0x1.0p-53;
}

/// Random numbers with portable distributions on top of std::mt19937_64.
class Rng {
 public:
  explicit Rng(std::uint64_t seed) : engine_(seed) {}

  std::uint64_t bits() { return engine_(); }
  /// Uniform in [0, 1).
  double uniform() { return unit_from_bits(engine_()); }
  /// Uniform in [a, b).
  double uniform(double a, double b) { return a + (b - a) * uniform(); }
  /// Standard normal by Box-Muller (one of the pair; the other is discarded for simplicity).
  double normal() {
    const double u1 = 1.0 - uniform();  // (0, 1]
    const double u2 = uniform();
    return std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * std::numbers::pi * u2);
  }
  double normal(double mean, double sd) { return mean + sd * normal(); }
  /// True with probability p.
  bool bernoulli(double p) { return uniform() < p; }
  /// Exponential with the given mean.
  double exponential(double mean) { return -mean * std::log(1.0 - uniform()); }
  /// Poisson by Knuth's product of uniforms (fine for the small means used here).
  int poisson(double mean) {
    const double limit = std::exp(-mean);
    int k = 0;
    double p = uniform();
    while (p > limit && k < 10000) {
      ++k;
      p *= uniform();
    }
    return k;
  }
  /// An index in [0, n) for n >= 1.
  int index(int n) { return static_cast<int>(uniform() * n) % n; }

 private:
  std::mt19937_64 engine_;
};

/// A cheap 2D lattice hash to [0, 1) (multiply-xorshift; enough for texture noise).
inline double lattice_value(std::uint64_t a, std::uint64_t b, std::uint64_t seed) {
  std::uint64_t h = seed ^ (a * 0x9E3779B97F4A7C15ULL) ^ (b * 0xC2B2AE3D27D4EB4FULL);
  h ^= h >> 32;
  h *= 0xD6E8FEB86659FD93ULL;
  h ^= h >> 32;
  return unit_from_bits(h);
}

/// Smooth 2D value noise in [0, 1): hashed lattice values, smoothstep-interpolated; period 1 in
/// (x, y) lattice units; a different `seed` gives an independent field. For |x|, |y| < 2^52.
inline double value_noise(double x, double y, std::uint64_t seed) {
  auto ix = static_cast<std::int64_t>(x);
  auto iy = static_cast<std::int64_t>(y);
  ix -= static_cast<double>(ix) > x ? 1 : 0;  // floor for negative x
  iy -= static_cast<double>(iy) > y ? 1 : 0;
  const double tx = x - static_cast<double>(ix);
  const double ty = y - static_cast<double>(iy);
  const double sx = tx * tx * (3 - 2 * tx);
  const double sy = ty * ty * (3 - 2 * ty);
  const auto ux = static_cast<std::uint64_t>(ix);
  const auto uy = static_cast<std::uint64_t>(iy);
  const double v00 = lattice_value(ux, uy, seed);
  const double v10 = lattice_value(ux + 1, uy, seed);
  const double v01 = lattice_value(ux, uy + 1, seed);
  const double v11 = lattice_value(ux + 1, uy + 1, seed);
  const double a = v00 + sx * (v10 - v00);
  const double b = v01 + sx * (v11 - v01);
  return a + sy * (b - a);
}

}  // namespace badet::sim
