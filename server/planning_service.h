#pragma once

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <random>
#include <string>
#include <thread>

#include "foresight/v1/planning_service.grpc.pb.h"
#include "server/call_counter.h"
#include "server/model_store.h"
#include "server/scene_store.h"
#include "server/session_resume.h"
#include "server/session_settings.h"
#include "server/unary_call.h"
#include "server/worker_pool.h"

namespace foresight::server {

class SessionStream;

// Settings of the PlanningService.
struct PlanningServiceOptions {
  int max_sessions = 8;  // sessions holding a slot at once (>= 1); more get RESOURCE_EXHAUSTED
  // Messages one session may have waiting to be folded in (poses, reports, tick requests);
  // past it the session ends with RESOURCE_EXHAUSTED.
  int max_pending_messages = 20000;
  // Cap on one tick's planning budget, s, > 0 (see ParseSessionStart).
  double max_tick_time = kDefaultMaxTickTime;
  // Poses a SessionStart.resume may carry (RESOURCE_EXHAUSTED past it), >= 0.
  int max_resume_poses = kDefaultMaxResumePoses;
  // Age after which a session is ended at a tick boundary with UNAVAILABLE + SESSION_EXPIRED
  // (each session's limit is drawn within +-10% of it, so sessions started together do not all
  // move at once), s; 0 = sessions never expire.
  double max_session_age = 0.0;
  // Cap on one tick's planning work, > 0 (see CheckTickWork).
  double max_tick_work = kDefaultMaxTickWork;
};

// Wakes TICK_MODE_TIMED sessions on their tick period from one thread. Thread-safe.
class Ticker {
 public:
  Ticker();
  ~Ticker();
  Ticker(const Ticker&) = delete;
  Ticker& operator=(const Ticker&) = delete;

  // Calls session->OnTimer(due) at `due` (unless the session is gone by then).
  void Schedule(std::chrono::steady_clock::time_point due, std::weak_ptr<SessionStream> session);
  // Stops the thread; later Schedule calls are ignored.
  void Stop();

 private:
  void Run();

  std::mutex mutex_;
  std::condition_variable cv_;
  std::multimap<std::chrono::steady_clock::time_point, std::weak_ptr<SessionStream>> due_;
  bool stop_ = false;
  std::thread thread_;
};

// foresight.v1.PlanningService: online planning sessions over the shared models and planning
// worlds, and occupancy snapshots of live sessions. gRPC's threads only validate and enqueue;
// a session's scene is built on `scene_pool` (unless it is built already), cancelled when its
// call ends, and its start and ticks then run on `planning_pool`, one task per session at a
// time, so a session's ticks never overlap, the pool bounds the planning threads and no scene
// build holds a planning worker. GetOccupancy serializes on `io_pool`. Thread-safe.
// Every method is registered raw so that the server parses the messages itself and answers a
// malformed one with INVALID_ARGUMENT (unary_call.h, bidi_stream.h).
using PlanningServiceBase = v1::PlanningService::WithRawCallbackMethod_Session<
    v1::PlanningService::WithRawCallbackMethod_GetOccupancy<
        v1::PlanningService::WithRawCallbackMethod_ListScenes<
            v1::PlanningService::WithRawCallbackMethod_GetScene<v1::PlanningService::Service>>>>;

class PlanningServiceImpl final : public PlanningServiceBase {
 public:
  PlanningServiceImpl(ModelStore* models, SceneStore* scenes, WorkerPool* planning_pool,
                      WorkerPool* scene_pool, WorkerPool* io_pool, PlanningServiceOptions options);
  ~PlanningServiceImpl() override;

  // Whether the models are loaded; until then every call is UNAVAILABLE.
  void SetReady(bool ready) { ready_ = ready; }
  // From now on every call is UNAVAILABLE; live sessions end at their next tick boundary (the
  // running tick, if any, is finished and sent) with UNAVAILABLE + ErrorInfo SESSION_DRAINING, so
  // that their clients resume them elsewhere.
  void BeginShutdown();
  // Cancels the ticks still running (a drain that cannot wait for them any longer): they are
  // not sent, and their sessions end resumably at once.
  void CancelTicks();
  // Calls still being handled (sessions not yet done, GetOccupancy calls not yet answered).
  [[nodiscard]] int active_calls() const { return calls_.active(); }
  // Sessions holding a slot.
  [[nodiscard]] int live_sessions() const { return sessions_->load(); }

  grpc::ServerBidiReactor<grpc::ByteBuffer, grpc::ByteBuffer>* Session(
      grpc::CallbackServerContext* context) override;
  grpc::ServerUnaryReactor* GetOccupancy(grpc::CallbackServerContext* context,
                                         const grpc::ByteBuffer* request,
                                         grpc::ByteBuffer* response) override;
  // The scenes directory: read and parsed on the I/O pool.
  grpc::ServerUnaryReactor* ListScenes(grpc::CallbackServerContext* context,
                                       const grpc::ByteBuffer* request,
                                       grpc::ByteBuffer* response) override;
  grpc::ServerUnaryReactor* GetScene(grpc::CallbackServerContext* context,
                                     const grpc::ByteBuffer* request,
                                     grpc::ByteBuffer* response) override;

 private:
  friend class SessionStream;
  // GetOccupancy's work, on the I/O pool: the live session's latest occupancy as an octomap.
  grpc::Status ExportOccupancy(const v1::GetOccupancyRequest& request,
                               v1::GetOccupancyResponse* response);

  // OK, or UNAVAILABLE while the models load or the server shuts down.
  [[nodiscard]] grpc::Status Availability() const;
  // A session slot, released when the last holder drops it; null when all are taken.
  [[nodiscard]] std::shared_ptr<void> AcquireSessionSlot();
  // A new session id ("s-" and 16 hex digits).
  [[nodiscard]] std::string NewSessionId();
  void Register(const std::string& id, const std::shared_ptr<SessionStream>& stream);
  void Unregister(const std::string& id);
  void UnregisterLive(SessionStream* stream);
  [[nodiscard]] std::shared_ptr<SessionStream> FindSession(const std::string& id);
  // Parses the raw request, then finishes the call with what work(request, &response) returns,
  // run on the I/O pool (RESOURCE_EXHAUSTED when the pool's queue is full, UNAVAILABLE while the
  // server loads or shuts down).
  template <class Request, class Response>
  grpc::ServerUnaryReactor* OnIoPool(grpc::CallbackServerContext* context,
                                     const grpc::ByteBuffer* request_bytes,
                                     grpc::ByteBuffer* response_bytes,
                                     std::function<grpc::Status(const Request&, Response*)> work);
  // A new session's age limit: options_.max_session_age within +-10%; zero = none.
  [[nodiscard]] std::chrono::steady_clock::duration SessionAgeLimit();

  ModelStore* const models_;
  SceneStore* const scenes_;
  WorkerPool* const planning_pool_;
  WorkerPool* const scene_pool_;
  WorkerPool* const io_pool_;
  const PlanningServiceOptions options_;
  CallCounter calls_;
  std::atomic<bool> ready_{false};
  std::atomic<bool> shutting_down_{false};
  std::shared_ptr<std::atomic<int>> sessions_ = std::make_shared<std::atomic<int>>(0);
  Ticker ticker_;
  std::mutex mutex_;
  std::map<std::string, std::weak_ptr<SessionStream>> by_id_;    // started sessions
  std::map<SessionStream*, std::weak_ptr<SessionStream>> live_;  // every live Session call
  uint64_t id_counter_ = 0;
  uint64_t id_salt_ = 0;
  std::mt19937_64 age_rng_{std::random_device{}()};  // session age jitter (mutex_)
};

}  // namespace foresight::server
