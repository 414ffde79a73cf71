#pragma once

#include <algorithm>
#include <atomic>
#include <exception>
#include <functional>
#include <mutex>
#include <thread>
#include <vector>

namespace foresight::common {

// Called after each finished task with how many have finished and how many there are.
using ParallelProgress = std::function<void(int done, int total)>;

// Runs task(i) for every i in [0, count) on min(threads, count) threads, the caller's included
// (threads < 1 counts as 1); progress, when set, runs under a lock after each task. Once a task
// throws, no further task starts; the first exception is rethrown after the running ones end.
template <typename Task>
void ParallelFor(int count, int threads, const ParallelProgress& progress, const Task& task) {
  if (count <= 0) return;
  std::atomic<int> next{0};
  std::atomic<int> done{0};
  std::mutex mutex;
  std::exception_ptr error;
  auto worker = [&] {
    for (;;) {
      const int i = next.fetch_add(1);
      if (i >= count) return;
      try {
        task(i);
      } catch (...) {
        std::lock_guard<std::mutex> lock(mutex);
        if (!error) error = std::current_exception();
        next.store(count);
        return;
      }
      const int d = done.fetch_add(1) + 1;
      if (progress) {
        std::lock_guard<std::mutex> lock(mutex);
        progress(d, count);
      }
    }
  };
  std::vector<std::thread> pool;
  const int n = std::max(1, std::min(threads, count));
  for (int w = 1; w < n; ++w) pool.emplace_back(worker);
  worker();
  for (std::thread& th : pool) th.join();
  if (error) std::rethrow_exception(error);
}

}  // namespace foresight::common
