#include "server/worker_pool.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <atomic>
#include <exception>
#include <memory>
#include <utility>

#include "core/common/demand.h"
#include "server/log.h"

namespace foresight::server {

WorkerPool::WorkerPool(std::string name, int threads, int max_queued)
    : name_(std::move(name)), max_queued_(max_queued) {
  FORESIGHT_DEMAND(threads >= 1 && max_queued >= 0);
  workers_.reserve(static_cast<size_t>(threads));
  for (int i = 0; i < threads; ++i) workers_.emplace_back([this] { Run(); });
}

WorkerPool::~WorkerPool() { Stop(std::chrono::hours(24 * 365)); }

bool WorkerPool::TrySubmit(std::function<void()> task) { return Submit(std::move(task), false); }

bool WorkerPool::Submit(std::function<void()> task, bool helper) {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (stopping_) return false;
    const int pending_tasks = static_cast<int>(queue_.size()) + running_;
    if (pending_tasks >= static_cast<int>(workers_.size()) + max_queued_) return false;
    queue_.push_back(Task{std::move(task), helper});
    if (helper) ++queued_helpers_;
  }
  work_cv_.notify_one();
  return true;
}

bool WorkerPool::OthersWaiting() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return static_cast<int>(queue_.size()) > queued_helpers_;
}

void WorkerPool::RunBatch(int count, const std::function<void(int)>& job, int reserve) {
  if (count <= 0) return;
  // Shared with the helpers, which may start (and find nothing left) after this call returned:
  // they touch `job` only for an index they claimed, and the caller waits for every claim.
  struct Batch {
    std::atomic<int> next{0};
    std::mutex mutex;
    std::condition_variable cv;
    int finished = 0;
    std::exception_ptr error;
  };
  const auto batch = std::make_shared<Batch>();
  const auto work = [this, batch, count, job_ptr = &job](bool helper) {
    for (;;) {
      // A helper leaves the rest of the batch to its caller as soon as others wait for a worker.
      if (helper && OthersWaiting()) return;
      const int i = batch->next.fetch_add(1);
      if (i >= count) return;
      std::exception_ptr error;
      try {
        (*job_ptr)(i);
      } catch (...) {
        error = std::current_exception();
      }
      std::lock_guard<std::mutex> lock(batch->mutex);
      if (error && !batch->error) batch->error = error;
      if (++batch->finished == count) batch->cv.notify_all();
    }
  };
  int idle = 0;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    idle = static_cast<int>(workers_.size()) - static_cast<int>(queue_.size()) - running_;
  }
  for (int h = 0; h < std::min(idle - reserve, count - 1); ++h) {
    if (!Submit([work] { work(true); }, true)) break;
  }
  work(false);
  std::unique_lock<std::mutex> lock(batch->mutex);
  batch->cv.wait(lock, [&] { return batch->finished == count; });
  if (batch->error) std::rethrow_exception(batch->error);
}

int WorkerPool::pending() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return static_cast<int>(queue_.size()) + running_;
}

void WorkerPool::Run() {
  for (;;) {
    std::function<void()> task;
    {
      std::unique_lock<std::mutex> lock(mutex_);
      work_cv_.wait(lock, [this] { return stopping_ || !queue_.empty(); });
      if (queue_.empty()) return;  // stopping and drained
      if (queue_.front().helper) --queued_helpers_;
      task = std::move(queue_.front().run);
      queue_.pop_front();
      ++running_;
    }
    try {
      task();
    } catch (const std::exception& e) {
      spdlog::error("event=task_failed pool={} error={}", name_, LogValue(e.what()));
    } catch (...) {
      spdlog::error("event=task_failed pool={} error=unknown", name_);
    }
    {
      std::lock_guard<std::mutex> lock(mutex_);
      --running_;
    }
    idle_cv_.notify_all();
  }
}

bool WorkerPool::Stop(std::chrono::steady_clock::duration timeout) {
  std::unique_lock<std::mutex> lock(mutex_);
  if (joined_) return true;
  stopping_ = true;
  work_cv_.notify_all();
  const bool idle =
      idle_cv_.wait_for(lock, timeout, [this] { return queue_.empty() && running_ == 0; });
  lock.unlock();
  if (!idle) {
    for (std::thread& t : workers_) t.detach();
    lock.lock();
    joined_ = true;
    return false;
  }
  for (std::thread& t : workers_) t.join();
  lock.lock();
  joined_ = true;
  return true;
}

}  // namespace foresight::server
