#pragma once

#include <condition_variable>
#include <exception>
#include <functional>
#include <mutex>
#include <thread>
#include <vector>

namespace foresight::planning {

// Runs job(i) for every i in [0, count) and returns when all have finished, rethrowing the first
// exception a job threw. Lets a caller choose where a batch runs (e.g. a server's shared pool)
// instead of a ThreadPool of its own.
using BatchRunner = std::function<void(int count, const std::function<void(int)>& job)>;

// A small fixed pool that runs batches of indexed jobs, the caller's thread included.
// Run() is not reentrant: one batch at a time, from one thread at a time.
class ThreadPool {
 public:
  // threads >= 1 workers in total (threads - 1 are spawned; the caller is the last one).
  // Throws std::invalid_argument for threads < 1.
  explicit ThreadPool(int threads);
  ~ThreadPool();
  ThreadPool(const ThreadPool&) = delete;
  ThreadPool& operator=(const ThreadPool&) = delete;

  [[nodiscard]] int size() const { return static_cast<int>(workers_.size()) + 1; }

  // Runs job(i) for every i in [0, count) across the pool and returns when all have finished.
  // If jobs throw, the first exception is rethrown after the batch completes.
  void Run(int count, const std::function<void(int)>& job);

 private:
  void WorkerLoop();
  void Drain();  // runs jobs of the current batch until none is left

  std::vector<std::thread> workers_;
  std::mutex mutex_;
  std::condition_variable start_;
  std::condition_variable done_;
  const std::function<void(int)>* job_ = nullptr;
  int count_ = 0;
  int next_ = 0;
  int finished_ = 0;
  long generation_ = 0;
  bool stop_ = false;
  std::exception_ptr error_;
};

}  // namespace foresight::planning
