#pragma once

#include <atomic>
#include <memory>

namespace foresight::server {

// Counts the RPCs a service is still working on, so that shutdown can tell "idle" from "busy":
// gRPC's Server::Shutdown(deadline) waits for the deadline as long as a client keeps an idle
// connection open, so the server waits for its own calls instead and then shuts gRPC down
// with a short deadline. Thread-safe.
class CallCounter {
 public:
  // Holds one count until destroyed or Release()d. Movable.
  class Scope {
   public:
    Scope() = default;
    explicit Scope(std::shared_ptr<std::atomic<int>> count) : count_(std::move(count)) {
      ++*count_;
    }
    Scope(Scope&& other) noexcept = default;
    Scope& operator=(Scope&& other) noexcept {
      Release();
      count_ = std::move(other.count_);
      return *this;
    }
    Scope(const Scope&) = delete;
    Scope& operator=(const Scope&) = delete;
    ~Scope() { Release(); }
    void Release() {
      if (count_) --*count_;
      count_.reset();
    }

   private:
    std::shared_ptr<std::atomic<int>> count_;
  };

  [[nodiscard]] Scope Enter() { return Scope(count_); }
  [[nodiscard]] int active() const { return count_->load(); }

 private:
  std::shared_ptr<std::atomic<int>> count_ = std::make_shared<std::atomic<int>>(0);
};

// One of at most `max` slots counted by `count`: a handle whose last copy gives the slot back (it
// holds the counter, not its owner), or null when all are taken. Thread-safe.
[[nodiscard]] inline std::shared_ptr<void> AcquireSlot(
    const std::shared_ptr<std::atomic<int>>& count, int max) {
  int current = count->load();
  do {
    if (current >= max) return nullptr;
  } while (!count->compare_exchange_weak(current, current + 1));
  return std::shared_ptr<void>(static_cast<void*>(count.get()), [count](void*) { --*count; });
}

}  // namespace foresight::server
