#include "server/session_clock.h"

#include <algorithm>

namespace foresight::server {
namespace {

// The period as a clock duration, at least one clock tick (a period that rounds to zero must not
// make the grid arithmetic divide by zero).
std::chrono::steady_clock::duration ToDuration(double period_s) {
  using Duration = std::chrono::steady_clock::duration;
  return std::max(Duration(1),
                  std::chrono::duration_cast<Duration>(std::chrono::duration<double>(period_s)));
}

}  // namespace

TimedTickClock::TimedTickClock(double period_s)
    : period_s_(period_s), period_(ToDuration(period_s)) {}

TimedTickClock::Wake TimedTickClock::Advance(Clock::time_point due, Clock::time_point now) {
  Wake w;
  w.index = next_index_++;
  w.next_due = due + period_;
  // The ticker fell behind: the grid points whose whole period has passed are lost.
  if (now >= w.next_due) {
    w.lost = (now - w.next_due) / period_;
    w.next_due += w.lost * period_;
    next_index_ += w.lost;
  }
  return w;
}

std::optional<double> TimedTickClock::TimeOf(int64_t index) const {
  if (first_index_ < 0) return std::nullopt;
  return origin_s_ + static_cast<double>(index - first_index_) * period_s_;
}

void TimedTickClock::Anchor(int64_t index, double time_s) {
  if (first_index_ >= 0) return;
  first_index_ = index;
  origin_s_ = time_s;
}

}  // namespace foresight::server
