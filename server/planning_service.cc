#include "server/planning_service.h"

#include <cmath>
#include <cstdio>
#include <exception>
#include <functional>
#include <optional>
#include <random>
#include <stdexcept>
#include <utility>
#include <vector>

#include "core/common/hash.h"
#include "server/convert.h"
#include "server/errors.h"
#include "server/octomap_request.h"
#include "server/session_convert.h"
#include "server/session_resume.h"
#include "server/session_stream.h"
#include "server/unary_call.h"

namespace foresight::server {

using Clock = std::chrono::steady_clock;

// ---- Ticker --------------------------------------------------------------------------------

Ticker::Ticker() : thread_([this] { Run(); }) {}

Ticker::~Ticker() { Stop(); }

void Ticker::Schedule(Clock::time_point due, std::weak_ptr<SessionStream> session) {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (stop_) return;
    due_.emplace(due, std::move(session));
  }
  cv_.notify_one();
}

void Ticker::Stop() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (stop_ && !thread_.joinable()) return;
    stop_ = true;
    due_.clear();
  }
  cv_.notify_one();
  if (thread_.joinable()) thread_.join();
}

void Ticker::Run() {
  std::unique_lock<std::mutex> lock(mutex_);
  while (!stop_) {
    if (due_.empty()) {
      cv_.wait(lock);
      continue;
    }
    const Clock::time_point due = due_.begin()->first;
    if (Clock::now() < due) {
      cv_.wait_until(lock, due);
      continue;
    }
    std::weak_ptr<SessionStream> weak = std::move(due_.begin()->second);
    due_.erase(due_.begin());
    lock.unlock();
    std::optional<Clock::time_point> next;
    if (std::shared_ptr<SessionStream> session = weak.lock()) {
      try {
        next = session->OnTimer(due);
      } catch (const std::exception& e) {
        // This session stops ticking; the thread goes on for every other one.
        session->Fail(grpc::Status(grpc::StatusCode::INTERNAL,
                                   Bounded(std::string("tick timer failed: ") + e.what())));
      }
    }
    lock.lock();
    if (next && !stop_) due_.emplace(*next, std::move(weak));
  }
}

// ---- PlanningServiceImpl ------------------------------------------------------------------

PlanningServiceImpl::PlanningServiceImpl(ModelStore* models, SceneStore* scenes,
                                         WorkerPool* planning_pool, WorkerPool* scene_pool,
                                         WorkerPool* io_pool, PlanningServiceOptions options)
    : models_(models),
      scenes_(scenes),
      planning_pool_(planning_pool),
      scene_pool_(scene_pool),
      io_pool_(io_pool),
      options_(options) {
  std::random_device rd;
  id_salt_ = (static_cast<uint64_t>(rd()) << 32) ^ rd();
}

PlanningServiceImpl::~PlanningServiceImpl() { ticker_.Stop(); }

grpc::Status PlanningServiceImpl::Availability() const {
  if (shutting_down_) return grpc::Status(grpc::StatusCode::UNAVAILABLE, "server shutting down");
  if (!ready_) return grpc::Status(grpc::StatusCode::UNAVAILABLE, "server is loading its models");
  return grpc::Status::OK;
}

std::shared_ptr<void> PlanningServiceImpl::AcquireSessionSlot() {
  return AcquireSlot(sessions_, options_.max_sessions);
}

std::string PlanningServiceImpl::NewSessionId() {
  uint64_t n = 0;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    n = ++id_counter_;
  }
  // The n-th splitmix64 output from the salt: unique per process, hard to guess across restarts.
  const uint64_t z = common::SplitMix64(id_salt_ + (n - 1) * common::kSplitMix64Increment);
  char buf[24];
  std::snprintf(buf, sizeof(buf), "s-%016llx", static_cast<unsigned long long>(z));
  return buf;
}

void PlanningServiceImpl::Register(const std::string& id, const std::shared_ptr<SessionStream>& s) {
  std::lock_guard<std::mutex> lock(mutex_);
  by_id_[id] = s;
}

void PlanningServiceImpl::Unregister(const std::string& id) {
  std::lock_guard<std::mutex> lock(mutex_);
  by_id_.erase(id);
}

void PlanningServiceImpl::UnregisterLive(SessionStream* stream) {
  std::lock_guard<std::mutex> lock(mutex_);
  live_.erase(stream);
}

std::shared_ptr<SessionStream> PlanningServiceImpl::FindSession(const std::string& id) {
  std::lock_guard<std::mutex> lock(mutex_);
  auto it = by_id_.find(id);
  return it == by_id_.end() ? nullptr : it->second.lock();
}

void PlanningServiceImpl::BeginShutdown() {
  shutting_down_ = true;
  std::vector<std::shared_ptr<SessionStream>> live;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    for (const auto& [ptr, weak] : live_) {
      if (std::shared_ptr<SessionStream> s = weak.lock()) live.push_back(std::move(s));
    }
  }
  for (const std::shared_ptr<SessionStream>& s : live) {
    s->EndAtTickBoundary(kSessionDraining, kDrainingMessage);
  }
  ticker_.Stop();
}

void PlanningServiceImpl::CancelTicks() {
  std::vector<std::shared_ptr<SessionStream>> live;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    for (const auto& [ptr, weak] : live_) {
      if (std::shared_ptr<SessionStream> s = weak.lock()) live.push_back(std::move(s));
    }
  }
  for (const std::shared_ptr<SessionStream>& s : live) s->CancelTick();
  ticker_.Stop();
}

std::chrono::steady_clock::duration PlanningServiceImpl::SessionAgeLimit() {
  if (!(options_.max_session_age > 0.0)) return Clock::duration::zero();
  double jitter = 1.0;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    std::uniform_real_distribution<double> draw(0.9, 1.1);
    jitter = draw(age_rng_);
  }
  return std::chrono::duration_cast<Clock::duration>(
      std::chrono::duration<double>(options_.max_session_age * jitter));
}

grpc::ServerBidiReactor<grpc::ByteBuffer, grpc::ByteBuffer>* PlanningServiceImpl::Session(
    grpc::CallbackServerContext* context) {
  auto stream = std::make_shared<SessionStream>(context, this);
  {
    std::lock_guard<std::mutex> lock(mutex_);
    live_[stream.get()] = stream;
  }
  if (shutting_down_)
    stream->Fail(grpc::Status(grpc::StatusCode::UNAVAILABLE, "server shutting down"));
  return BidiStream<v1::SessionRequest, v1::SessionResponse>::Start(std::move(stream));
}

grpc::ServerUnaryReactor* PlanningServiceImpl::GetOccupancy(grpc::CallbackServerContext* context,
                                                            const grpc::ByteBuffer* request,
                                                            grpc::ByteBuffer* response) {
  return OnIoPool<v1::GetOccupancyRequest, v1::GetOccupancyResponse>(
      context, request, response,
      [this](const v1::GetOccupancyRequest& r, v1::GetOccupancyResponse* out) {
        return ExportOccupancy(r, out);
      });
}

grpc::Status PlanningServiceImpl::ExportOccupancy(const v1::GetOccupancyRequest& request,
                                                  v1::GetOccupancyResponse* response) {
  OctomapChoice choice;
  grpc::Status status =
      ParseOctomapChoice(request.format(), request.occupancy_threshold(), "", &choice);
  if (!status.ok()) return status;
  if (request.session_id().empty()) return InvalidField("session_id", "required");
  if (request.session_id().size() > kMaxEchoBytes) {
    // Session ids are "s-" and 16 hex digits; a long one is echoed by nothing.
    return InvalidField("session_id", "at most " + std::to_string(kMaxEchoBytes) + " bytes, got " +
                                          std::to_string(request.session_id().size()));
  }
  std::shared_ptr<SessionStream> session = FindSession(request.session_id());
  if (!session || session->finishing()) {
    return grpc::Status(grpc::StatusCode::NOT_FOUND,
                        "no live session " + Quoted(request.session_id()));
  }
  const std::optional<SessionStream::OccupancyExport> current = session->CurrentOccupancy();
  if (!current) {
    return FailedPrecondition("session " + Quoted(request.session_id()) + " has not ticked yet");
  }
  ExportOctomap(current->grid, *current->snapshot, current->tick, choice, response);
  return grpc::Status::OK;
}

template <class Request, class Response>
grpc::ServerUnaryReactor* PlanningServiceImpl::OnIoPool(
    grpc::CallbackServerContext* context, const grpc::ByteBuffer* request_bytes,
    grpc::ByteBuffer* response_bytes, std::function<grpc::Status(const Request&, Response*)> work) {
  using Call = UnaryCall<Request, Response>;
  return ServeUnary<Request, Response>(
      context, request_bytes, response_bytes,
      [this, work = std::move(work)](const std::shared_ptr<Call>& call) {
        auto held = std::make_shared<CallCounter::Scope>(calls_.Enter());
        const grpc::Status available = Availability();
        if (!available.ok()) return call->Finish(available);
        const bool queued = io_pool_->TrySubmit([call, work, held] {
          grpc::Status status;
          try {
            status = work(call->request, &call->response);
          } catch (const std::exception& e) {
            spdlog::error("event=handler_failed method={} error={}", Request::descriptor()->name(),
                          LogValue(e.what()));
            status = grpc::Status(grpc::StatusCode::INTERNAL,
                                  Bounded(std::string("internal error: ") + e.what()));
          }
          call->Finish(status);
        });
        if (!queued) {
          call->Finish(grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED,
                                    "server busy: too many uploads or exports in progress"));
        }
      });
}

grpc::ServerUnaryReactor* PlanningServiceImpl::ListScenes(grpc::CallbackServerContext* context,
                                                          const grpc::ByteBuffer* request,
                                                          grpc::ByteBuffer* response) {
  return OnIoPool<v1::ListScenesRequest, v1::ListScenesResponse>(
      context, request, response,
      [this](const v1::ListScenesRequest& /*request*/, v1::ListScenesResponse* out) {
        for (const std::string& id : scenes_->ListIds()) {
          try {
            const SceneStore::SceneFile file = scenes_->Load(id);  // before add_scenes: may throw
            ToProto(file.scene, id, out->add_scenes());
          } catch (const std::exception& e) {  // a file that does not load is listed as such
            v1::UnreadableScene* u = out->add_unreadable();
            u->set_scene_id(id);
            u->set_reason(Bounded(e.what()));
          }
        }
        return grpc::Status::OK;
      });
}

grpc::ServerUnaryReactor* PlanningServiceImpl::GetScene(grpc::CallbackServerContext* context,
                                                        const grpc::ByteBuffer* request,
                                                        grpc::ByteBuffer* response) {
  return OnIoPool<v1::GetSceneRequest, v1::GetSceneResponse>(
      context, request, response, [this](const v1::GetSceneRequest& r, v1::GetSceneResponse* out) {
        try {
          SceneStore::SceneFile file = scenes_->Load(r.scene_id());
          v1::Scene* scene = out->mutable_scene();
          ToProto(file.scene, r.scene_id(), scene);
          scene->set_json(std::move(file.json));
          return grpc::Status::OK;
        } catch (const SceneNotFound& e) {
          return grpc::Status(grpc::StatusCode::NOT_FOUND, Bounded(e.what()));
        } catch (const std::invalid_argument& e) {  // a malformed id or file (a bug is INTERNAL)
          return InvalidField("scene_id", e.what());
        }
      });
}

}  // namespace foresight::server
