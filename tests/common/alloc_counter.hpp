#pragma once
// Counts heap allocations made through operator new in this test binary (alloc_counter.cpp replaces it),
// so tests can prove the real-time paths never allocate.
#include <cstddef>

namespace lancio::test {

std::size_t allocation_count();

// Allocations made during the lifetime of the guard.
class AllocationGuard {
 public:
  AllocationGuard() : start_(allocation_count()) {}
  std::size_t allocations() const { return allocation_count() - start_; }

 private:
  std::size_t start_;
};

}  // namespace lancio::test
