#pragma once

#include <atomic>
#include <stdexcept>
#include <string>

namespace foresight {

// Thrown by long computations (a distance field's build, a training run) when the caller's
// cancel flag was raised: the work is abandoned and nothing it built is kept. Not an error of
// the input, so it derives from neither std::invalid_argument nor InternalError.
class Cancelled : public std::runtime_error {
 public:
  explicit Cancelled(const std::string& what) : std::runtime_error(what + " cancelled") {}
};

// Throws Cancelled("<what> cancelled") when `cancel` (may be null: never) reads true. One relaxed
// load: cheap enough to poll in every outer loop.
inline void ThrowIfCancelled(const std::atomic<bool>* cancel, const char* what) {
  if (cancel != nullptr && cancel->load(std::memory_order_relaxed)) throw Cancelled(what);
}

}  // namespace foresight
