#pragma once

// Counts heap allocations (malloc and friends, hence also operator new and Eigen) made while a
// MallocCounter is alive, and the most heap in use meanwhile. Eigen's EIGEN_RUNTIME_NO_MALLOC
// check only fires where Eigen asserts are compiled in (not in Release), so the tests use both.
// Under AddressSanitizer the counter is unavailable (ASan owns malloc) and supported() is false.
namespace foresight::testing {

class MallocCounter {
 public:
  MallocCounter();
  ~MallocCounter();
  MallocCounter(const MallocCounter&) = delete;
  MallocCounter& operator=(const MallocCounter&) = delete;

  // Allocations since construction.
  [[nodiscard]] long count() const;
  // The largest rise of the heap in use (allocated blocks' usable sizes) above what was in use at
  // construction, bytes, whatever thread allocated.
  [[nodiscard]] long peak_bytes() const;
  [[nodiscard]] static bool supported();
};

}  // namespace foresight::testing
