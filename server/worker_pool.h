#pragma once

#include <chrono>
#include <condition_variable>
#include <deque>
#include <functional>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

namespace foresight::server {

// A fixed set of worker threads with a bounded queue: work beyond `threads + max_queued` pending
// tasks is refused, never queued without bound. Tasks must not throw (an escaping exception is
// logged and dropped). Thread-safe.
class WorkerPool {
 public:
  // Starts `threads` (>= 1) workers named `name` in logs; `max_queued` (>= 0) tasks may wait.
  WorkerPool(std::string name, int threads, int max_queued);
  // Stops accepting work, runs what is queued and joins the workers (see Stop).
  ~WorkerPool();
  WorkerPool(const WorkerPool&) = delete;
  WorkerPool& operator=(const WorkerPool&) = delete;

  // Queues `task`; false when the pool is full or stopped (the task is not run).
  [[nodiscard]] bool TrySubmit(std::function<void()> task);

  // Runs job(i) for every i in [0, count) on the calling thread, helped by workers of this pool
  // that are idle right now, and returns when every job has finished; the first exception a job
  // threw is then rethrown. Never waits for a busy pool: the caller runs whatever no helper has
  // taken, so it is safe to call from one of this pool's own tasks. A helper takes no further
  // job once other work is queued: it returns to the queue, so that one caller's large batch
  // delays other tasks by at most one job. `reserve` (>= 0) workers idle right now are left
  // alone: they stay free for other callers' tasks, which then wait for no job at all.
  // Thread-safe.
  void RunBatch(int count, const std::function<void(int)>& job, int reserve = 0);

  // Stops accepting work and waits up to `timeout` for the queued and running tasks to end.
  // Returns true when they did (the workers are then joined); false when some still run, in which
  // case the workers are detached and the caller must not destroy what they use (the process is
  // about to exit).
  bool Stop(std::chrono::steady_clock::duration timeout);

  // Tasks queued or running.
  [[nodiscard]] int pending() const;
  [[nodiscard]] int threads() const { return static_cast<int>(workers_.size()); }

 private:
  void Run();
  bool Submit(std::function<void()> task, bool helper);
  // Whether a task other than a batch helper waits in the queue.
  [[nodiscard]] bool OthersWaiting() const;

  struct Task {
    std::function<void()> run;
    bool helper = false;  // a RunBatch helper
  };
  const std::string name_;
  const int max_queued_;
  mutable std::mutex mutex_;
  std::condition_variable work_cv_;
  std::condition_variable idle_cv_;
  std::deque<Task> queue_;
  int queued_helpers_ = 0;
  int running_ = 0;
  bool stopping_ = false;
  bool joined_ = false;
  std::vector<std::thread> workers_;
};

}  // namespace foresight::server
