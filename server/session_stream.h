#pragma once

#include <atomic>
#include <chrono>
#include <cstdint>
#include <memory>
#include <mutex>
#include <optional>
#include <string>

#include "core/occupancy/grid_spec.h"
#include "core/occupancy/occupancy_predictor.h"
#include "core/session/session.h"
#include "foresight/v1/planning_service.grpc.pb.h"
#include "server/bidi_stream.h"
#include "server/call_counter.h"
#include "server/model_store.h"
#include "server/occupancy_stream.h"
#include "server/session_clock.h"
#include "server/session_convert.h"
#include "server/session_queue.h"
#include "server/session_settings.h"

namespace foresight::server {

class PlanningServiceImpl;

// The message of a session a draining server ends resumably.
inline constexpr char kDrainingMessage[] =
    "server shutting down: resume the session (another replica takes it)";

// One PlanningService.Session call: the reactor. Messages are validated on gRPC's threads and
// queued in arrival order (SessionEventQueue); a drain task on the planning pool (at most one per
// session at a time) folds them into the PlanningSession and runs the ticks, so a tick sees
// exactly the messages received before it. The first drain task waits for the session's scene:
// a build on the scene pool (BuildWorld, cancelled with the call) when it is not built yet. Ticks
// are delivered latest-wins; each tick's occupancy is encoded (OccupancyStreamEncoder) against what
// the client last received at the moment it is queued for writing (SendLatestFinalized).
// TICK_MODE_TIMED ticks come from the service's ticker (OnTimer) on the session's TimedTickClock.
class SessionStream final : public BidiStream<v1::SessionRequest, v1::SessionResponse> {
 public:
  using Clock = std::chrono::steady_clock;

  // What GetOccupancy serves: the predicted occupancy of the latest tick.
  struct OccupancyExport {
    uint64_t tick = 0;
    occupancy::GridSpec grid;
    std::shared_ptr<const occupancy::OccupancySnapshot> snapshot;
  };

  SessionStream(grpc::CallbackServerContext* context, PlanningServiceImpl* service);

  // Ends the session with `status` and cancels its running tick.
  void Fail(const grpc::Status& status);

  // Ticker thread (TICK_MODE_TIMED): the tick due at `due`. Returns when the next one is due,
  // or nullopt when the session no longer ticks.
  std::optional<Clock::time_point> OnTimer(Clock::time_point due);

  // Ends the session resumably (UNAVAILABLE + ErrorInfo `reason`, session_resume.h) at its next
  // tick boundary: at once when no message is being processed, else right after the running one
  // (a tick is sent first). Queued messages are dropped: the client sends them again to the
  // session it resumes. A session that has not started yet simply ends with UNAVAILABLE.
  void EndAtTickBoundary(const char* reason, const std::string& message);

  // Cancels the running tick, if any; it is not sent when the session is ending resumably.
  void CancelTick() { cancel_ = true; }

  // The occupancy of the latest tick; nullopt before the first.
  [[nodiscard]] std::optional<OccupancyExport> CurrentOccupancy() const;

 private:
  [[nodiscard]] std::string id_or_none() const;

  // gRPC threads.
  void OnRequest(const v1::SessionRequest& message) override;
  void OnStart(const v1::SessionStart& start);
  void OnReadsDone() override;
  void OnCancelled() override;
  void OnFinished() override;
  // Queues an event for the drain task, starting one if none runs (after the scene build when
  // `build_scene_first`).
  void Enqueue(SessionEvent event, bool build_scene_first = false);
  void SubmitDrain();
  void SubmitSceneBuild();

  // The scene pool: builds the session's world (or the error that ends it), then starts the
  // drain task.
  void BuildWorld();
  // A recoverable problem with message `seq`: a Diagnostic (at most kMaxDiagnostics a session).
  void Diagnose(uint64_t seq, grpc::StatusCode code, const std::string& message,
                const std::string& field);
  // The client half-closed and everything it sent is done: send what is queued, then OK.
  void Complete();
  // Whether EndAtTickBoundary was called (or the session expired).
  [[nodiscard]] bool ending() const;
  // Ends the call, after what is queued for writing (the last tick), with the resumable status.
  void EndResumably();

  // The planning pool (one drain task per session at a time).
  void Drain();
  void Process(const SessionEvent& event);
  void RunStart();
  void RunPose(const SessionEvent& event);
  // Folds one pose in (a keypoint frame is fitted first): nullopt, or why it was refused and
  // the field at fault.
  struct PoseProblem {
    grpc::StatusCode code;
    std::string message;
    std::string field;
  };
  std::optional<PoseProblem> FoldPose(double time, const Eigen::VectorXd& values,
                                      const std::optional<motion::KeypointFrame>& keypoints);
  void RunRobotState(const SessionEvent& event);
  void RunTick(const SessionEvent& event);
  // The latest tick's occupancy as an OctoMap file, on the stream.
  void RunOctomap(const SessionEvent& event);

  PlanningServiceImpl* const service_;
  CallCounter::Scope call_;
  SessionEventQueue queue_;
  std::atomic<bool> cancel_{false};
  std::atomic<bool> started_{false};
  std::atomic<int> diagnostics_{0};
  std::atomic<int64_t> ticks_done_{0};
  std::atomic<uint64_t> overrun_ticks_{0};
  std::atomic<uint64_t> skipped_ticks_{0};

  // Set once by OnStart (before the start event is queued; the drain task and the ticker read
  // them after).
  SessionSettings settings_;
  StoredModel model_;
  std::string id_;
  std::optional<TimedTickClock> clock_;  // TICK_MODE_TIMED only
  std::string resume_key_;
  v1::SessionResume resume_;  // until RunStart folds it in
  Clock::time_point started_at_;
  Clock::duration max_age_{0};  // 0 = none

  // gRPC threads only (reads are serialised).
  uint64_t max_seq_ = 0;

  // Guarded by mutex_.
  mutable std::mutex mutex_;
  std::shared_ptr<void> slot_;
  std::optional<OccupancyExport> export_;
  const char* end_reason_ = nullptr;  // set by EndAtTickBoundary or the age limit
  std::string end_message_;

  // Set by BuildWorld (or OnStart, for a world built already) before the first drain task is
  // submitted; taken by RunStart.
  std::shared_ptr<const session::PlanningWorld> world_;
  grpc::Status world_error_;  // why there is no world_ (OK: the build did not run)

  // The drain task only (one at a time; the queue's mutex orders them).
  std::unique_ptr<session::PlanningSession> session_;
  std::optional<PersonFit> person_fit_;  // the keypoint poses' fit
  std::optional<OccupancyStreamEncoder> encoder_;
  std::string scene_name_;
  TickCounters counters_;
};

}  // namespace foresight::server
