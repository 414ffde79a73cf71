#pragma once

#include <Eigen/Core>
#include <chrono>
#include <cstdint>
#include <deque>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "core/motion/joint_set.h"
#include "server/octomap_request.h"

namespace foresight::server {

// One client message (or TIMED tick) waiting to be folded into a planning session.
struct SessionEvent {
  enum class Kind { kStart, kPose, kRobotState, kTick, kKeyframe, kOctomap };
  Kind kind = Kind::kPose;
  uint64_t seq = 0;                                // SessionRequest.seq (0: unnumbered)
  std::chrono::steady_clock::time_point received;  // arrival (a TIMED tick: when it was due)
  std::optional<double> time;            // pose time; tick time (CLIENT mode, when given), s
  Eigen::VectorXd values;                // pose (12 DoF) or robot configuration
  Eigen::VectorXd velocities;            // robot state: joint velocities (empty = at rest)
  std::vector<std::string> joint_names;  // robot state: as sent (checked against the robot)
  std::optional<motion::KeypointFrame> keypoints;  // a keypoint pose (values empty)
  int64_t timed_index = -1;  // TIMED ticks: the tick's index on the server's tick grid
  OctomapChoice octomap;     // kOctomap: what to export
};

// A session's messages in arrival order, and who folds them in: at most one drain task per
// session at a time, which runs at most one tick and then yields (requeues behind the other
// sessions' work). Producers (gRPC threads, the ticker) Push; the drain task Takes. Thread-safe.
class SessionEventQueue {
 public:
  // At most `capacity` (>= 1) events wait at once.
  explicit SessionEventQueue(int capacity) : capacity_(capacity) {}

  enum class PushResult {
    kQueued,      // a drain task is already scheduled and will take it
    kStartDrain,  // queued, and no drain task was scheduled: the caller must start one
    kFull,        // not queued: `capacity` events already wait
  };
  [[nodiscard]] PushResult Push(SessionEvent event);

  enum class TakeResult {
    kStop,      // RequestStop was called: end the session now (waiting events stay unprocessed)
    kEvent,     // *out is the next event to fold in
    kYield,     // the task already ran a tick: end it and start another (it stays scheduled)
    kIdle,      // nothing waits: the task ends (no longer scheduled)
    kComplete,  // nothing waits and the client half-closed: the task ends, the session is done
  };
  // The drain task's next step; `ticked`: it already ran a tick. A stop request comes first.
  [[nodiscard]] TakeResult Take(bool ticked, SessionEvent* out);

  // The drain task finished a tick: a tick is pending again only if another one waits.
  void TickDone();
  // A drain task the caller was told to start (kStartDrain, kYield) could not be started.
  void DrainNotStarted();
  // The drain task stops because the session is ending: drops every waiting event; no drain
  // task is scheduled any more and no tick is pending.
  void StopDraining();
  // Drops every waiting event (the call is over). A running drain task stays scheduled until
  // its next Take, so no second one can start meanwhile.
  void DropWaiting();
  // Asks the drain task to stop at its next step (after the event being folded in, a tick
  // boundary). Returns whether no drain task is scheduled: then the caller ends the session
  // itself, now. Only the first request counts (later ones return false).
  [[nodiscard]] bool RequestStop();
  // The client half-closed. Returns whether nothing is waiting or being folded in (the session
  // can complete now; otherwise the drain task completes it when it runs out of events).
  [[nodiscard]] bool CloseReads();

  [[nodiscard]] bool reads_closed() const;
  // A tick is waiting or being computed (a TIMED tick due now would overrun).
  [[nodiscard]] bool tick_pending() const;
  [[nodiscard]] int capacity() const { return capacity_; }

 private:
  const int capacity_;
  mutable std::mutex mutex_;
  std::deque<SessionEvent> events_;
  bool drain_scheduled_ = false;
  bool reads_closed_ = false;
  bool stop_requested_ = false;
  bool tick_pending_ = false;
};

}  // namespace foresight::server
