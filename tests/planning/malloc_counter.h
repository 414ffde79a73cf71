#pragma once

// Counts heap allocations (malloc and friends, hence also operator new and Eigen) made while a
// MallocCounter is alive. Eigen's EIGEN_RUNTIME_NO_MALLOC check only fires where Eigen asserts
// are compiled in (not in Release), so the tests use both. Under AddressSanitizer the counter is
// unavailable (ASan owns malloc) and supported() is false.
namespace foresight::planning::testing {

class MallocCounter {
 public:
  MallocCounter();
  ~MallocCounter();
  MallocCounter(const MallocCounter&) = delete;
  MallocCounter& operator=(const MallocCounter&) = delete;

  // Allocations since construction.
  [[nodiscard]] long count() const;
  [[nodiscard]] static bool supported();
};

}  // namespace foresight::planning::testing
