// Counts every global allocation of the test executable that includes it, for the tests that
// check a hot path allocates nothing: this header replaces the global operator new (and the
// matching operator delete) with malloc/free, adding one to a counter at each allocation.
//
//   const badet::test::AllocationScope allocs;  // or badet::test::allocations() for the raw count
//   ... the code under test ...
//   CHECK(allocs.count() == 0);
//
// A replacement operator new is defined once per program and may not be inline, so include this
// header in exactly ONE translation unit of an executable. Each tests/test_*.cpp is an executable
// of its own (tests/CMakeLists.txt), linked with doctest_main.cpp only, which does not include it;
// a second translation unit including it fails to link (multiple definition), never silently.
//
// Replaced: operator new(size_t) and operator delete(void*) / (void*, size_t). In libstdc++ the
// array and nothrow forms of new forward to operator new(size_t), so they are counted too; the
// over-aligned forms keep the library's own aligned allocation and are not counted.
#pragma once

#include <atomic>
#include <cstddef>
#include <cstdlib>
#include <new>

namespace badet::test {

/// Global allocations so far in this executable.
inline std::atomic<long> allocation_count{0};

/// The number of global allocations so far in this executable.
inline long allocations() { return allocation_count.load(); }

/// Counts the global allocations made from its construction on.
class AllocationScope {
 public:
  AllocationScope() = default;
  /// Allocations since this scope was made.
  [[nodiscard]] long count() const { return allocations() - start_; }

 private:
  long start_ = allocations();
};

/// The allocations of an iteration loop after its first iteration: set a solver's callback to
/// `callback()` (it records the count at each call and lets the solve go on), then
/// `between_first_and_last()` is what the loop allocated from the first callback to the last.
class IterationAllocations {
 public:
  /// Takes any iteration summary; `this` must outlive the solve.
  auto callback() {
    return [this](const auto&) {
      const long now = allocations();
      if (first_ < 0) first_ = now;
      last_ = now;
      ++calls_;
      return true;
    };
  }
  [[nodiscard]] int calls() const { return calls_; }
  [[nodiscard]] long between_first_and_last() const { return last_ - first_; }

 private:
  long first_ = -1, last_ = -1;
  int calls_ = 0;
};

}  // namespace badet::test

void* operator new(std::size_t n) {
  ++badet::test::allocation_count;
  if (void* p = std::malloc(n == 0 ? 1 : n)) return p;
  throw std::bad_alloc();
}
// GCC 12 inlines these into callers that allocate with the replaced operator new and then warns
// that free() meets operator new's pointer; both are this header's malloc-based pair, so it is a
// false positive (-Wmismatched-new-delete).
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmismatched-new-delete"
void operator delete(void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
#pragma GCC diagnostic pop
