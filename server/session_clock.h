#pragma once

#include <chrono>
#include <cstdint>
#include <optional>

namespace foresight::server {

// The tick grid of a TICK_MODE_TIMED session. The server wakes the session every `period`;
// wake-up k is grid point k (k = 0, 1, ...). The first tick computed, at grid point k0, plans at
// the session's own choice of time t0 (the latest pose's time, or 0 before any pose); grid point
// k plans at t0 + (k - k0) * period on the session clock, so ticks that were not computed
// (overruns, a ticker that fell behind) leave gaps instead of shifting the later ticks.
// The ticker side (Advance) and the drain side (TimeOf, Anchor) touch disjoint state and may run
// on two threads; each side is used by one thread at a time.
class TimedTickClock {
 public:
  using Clock = std::chrono::steady_clock;

  // `period_s`: the tick period, s, > 0.
  explicit TimedTickClock(double period_s);

  // One wake-up of the ticker.
  struct Wake {
    int64_t index = 0;           // this wake-up's grid point
    Clock::time_point next_due;  // when the next wake-up is due
    int64_t lost = 0;            // grid points skipped because the ticker fell behind
  };
  // Ticker thread: the wake-up due at `due`, seen at `now`. When the ticker fell behind by more
  // than a period, the grid points that passed meanwhile are lost (they still take an index).
  [[nodiscard]] Wake Advance(Clock::time_point due, Clock::time_point now);

  // Drain task: the session-clock time of grid point `index`, s; nullopt until a tick anchored
  // the grid (the first tick's time is the session's to choose).
  [[nodiscard]] std::optional<double> TimeOf(int64_t index) const;
  // Drain task: the first computed tick (grid point `index`, planned at `time_s`) anchors the
  // grid; later calls change nothing.
  void Anchor(int64_t index, double time_s);

  [[nodiscard]] double period() const { return period_s_; }
  [[nodiscard]] Clock::duration period_duration() const { return period_; }

 private:
  const double period_s_;
  const Clock::duration period_;
  // Ticker side.
  int64_t next_index_ = 0;
  // Drain side.
  int64_t first_index_ = -1;
  double origin_s_ = 0.0;
};

}  // namespace foresight::server
