#include "server/session_queue.h"

#include <algorithm>
#include <utility>

namespace foresight::server {

SessionEventQueue::PushResult SessionEventQueue::Push(SessionEvent event) {
  std::lock_guard<std::mutex> lock(mutex_);
  if (static_cast<int>(events_.size()) >= capacity_) return PushResult::kFull;
  if (event.kind == SessionEvent::Kind::kTick) tick_pending_ = true;
  events_.push_back(std::move(event));
  if (drain_scheduled_) return PushResult::kQueued;
  drain_scheduled_ = true;
  return PushResult::kStartDrain;
}

SessionEventQueue::TakeResult SessionEventQueue::Take(bool ticked, SessionEvent* out) {
  std::lock_guard<std::mutex> lock(mutex_);
  if (stop_requested_) return TakeResult::kStop;
  if (events_.empty()) {
    drain_scheduled_ = false;
    return reads_closed_ ? TakeResult::kComplete : TakeResult::kIdle;
  }
  if (ticked) return TakeResult::kYield;
  *out = std::move(events_.front());
  events_.pop_front();
  return TakeResult::kEvent;
}

void SessionEventQueue::TickDone() {
  std::lock_guard<std::mutex> lock(mutex_);
  tick_pending_ = std::any_of(events_.begin(), events_.end(), [](const SessionEvent& later) {
    return later.kind == SessionEvent::Kind::kTick;
  });
}

void SessionEventQueue::DrainNotStarted() {
  std::lock_guard<std::mutex> lock(mutex_);
  drain_scheduled_ = false;
}

void SessionEventQueue::StopDraining() {
  std::lock_guard<std::mutex> lock(mutex_);
  events_.clear();
  drain_scheduled_ = false;
  tick_pending_ = false;
}

void SessionEventQueue::DropWaiting() {
  std::lock_guard<std::mutex> lock(mutex_);
  events_.clear();
}

bool SessionEventQueue::RequestStop() {
  std::lock_guard<std::mutex> lock(mutex_);
  if (stop_requested_) return false;
  stop_requested_ = true;
  return !drain_scheduled_;
}

bool SessionEventQueue::CloseReads() {
  std::lock_guard<std::mutex> lock(mutex_);
  reads_closed_ = true;
  return !drain_scheduled_ && events_.empty();
}

bool SessionEventQueue::reads_closed() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return reads_closed_;
}

bool SessionEventQueue::tick_pending() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return tick_pending_;
}

}  // namespace foresight::server
