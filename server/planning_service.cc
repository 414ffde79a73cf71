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
    if (std::shared_ptr<SessionStream> session = weak.lock()) next = session->OnTimer(due);
    lock.lock();
    if (next && !stop_) due_.emplace(*next, std::move(weak));
  }
}

// ---- PlanningServiceImpl ------------------------------------------------------------------

PlanningServiceImpl::PlanningServiceImpl(ModelStore* models, SceneStore* scenes,
                                         WorkerPool* planning_pool, WorkerPool* io_pool,
                                         PlanningServiceOptions options)
    : models_(models),
      scenes_(scenes),
      planning_pool_(planning_pool),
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

grpc::ServerBidiReactor<v1::SessionRequest, v1::SessionResponse>* PlanningServiceImpl::Session(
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
                                                            const v1::GetOccupancyRequest* request,
                                                            v1::GetOccupancyResponse* response) {
  CallCounter::Scope call = calls_.Enter();
  grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
  grpc::Status status = Availability();
  OctomapChoice choice;
  if (status.ok()) {
    status = ParseOctomapChoice(request->format(), request->occupancy_threshold(), "", &choice);
    if (status.ok() && request->session_id().empty())
      status = InvalidField("session_id", "required");
  }
  std::optional<SessionStream::OccupancyExport> current;
  if (status.ok()) {
    std::shared_ptr<SessionStream> session = FindSession(request->session_id());
    if (!session || session->finishing()) {
      status = grpc::Status(grpc::StatusCode::NOT_FOUND,
                            "no live session '" + request->session_id() + "'");
    } else {
      current = session->CurrentOccupancy();
      if (!current)
        status = FailedPrecondition("session '" + request->session_id() + "' has not ticked yet");
    }
  }
  if (!status.ok()) {
    reactor->Finish(status);
    return reactor;
  }
  auto held = std::make_shared<CallCounter::Scope>(std::move(call));
  const bool queued = io_pool_->TrySubmit([reactor, response, current, choice, held] {
    grpc::Status result;
    try {
      ExportOctomap(current->grid, *current->snapshot, current->tick, choice, response);
    } catch (const std::exception& e) {
      result = grpc::Status(grpc::StatusCode::INTERNAL,
                            std::string("octomap export failed: ") + e.what());
    }
    reactor->Finish(result);
  });
  if (!queued) {
    reactor->Finish(grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED,
                                 "server busy: too many uploads or exports in progress"));
  }
  return reactor;
}

grpc::ServerUnaryReactor* PlanningServiceImpl::OnIoPool(grpc::CallbackServerContext* context,
                                                        std::function<grpc::Status()> work) {
  auto held = std::make_shared<CallCounter::Scope>(calls_.Enter());
  grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
  const grpc::Status available = Availability();
  if (!available.ok()) {
    reactor->Finish(available);
    return reactor;
  }
  const bool queued = io_pool_->TrySubmit([reactor, work = std::move(work), held] {
    grpc::Status status;
    try {
      status = work();
    } catch (const std::exception& e) {
      status = grpc::Status(grpc::StatusCode::INTERNAL, e.what());
    }
    reactor->Finish(status);
  });
  if (!queued) {
    reactor->Finish(grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED,
                                 "server busy: too many uploads or exports in progress"));
  }
  return reactor;
}

grpc::ServerUnaryReactor* PlanningServiceImpl::ListScenes(grpc::CallbackServerContext* context,
                                                          const v1::ListScenesRequest* /*request*/,
                                                          v1::ListScenesResponse* response) {
  return OnIoPool(context, [this, response] {
    for (const std::string& id : scenes_->ListIds()) {
      try {
        const SceneStore::SceneFile file = scenes_->Load(id);  // before add_scenes: may throw
        ToProto(file.scene, id, response->add_scenes());
      } catch (const std::exception& e) {  // a file that does not load is listed as such
        v1::UnreadableScene* u = response->add_unreadable();
        u->set_scene_id(id);
        u->set_reason(e.what());
      }
    }
    return grpc::Status::OK;
  });
}

grpc::ServerUnaryReactor* PlanningServiceImpl::GetScene(grpc::CallbackServerContext* context,
                                                        const v1::GetSceneRequest* request,
                                                        v1::GetSceneResponse* response) {
  return OnIoPool(context, [this, request, response] {
    try {
      SceneStore::SceneFile file = scenes_->Load(request->scene_id());
      v1::Scene* scene = response->mutable_scene();
      ToProto(file.scene, request->scene_id(), scene);
      scene->set_json(std::move(file.json));
      return grpc::Status::OK;
    } catch (const SceneNotFound& e) {
      return grpc::Status(grpc::StatusCode::NOT_FOUND, e.what());
    } catch (const std::invalid_argument& e) {  // a malformed id or file (a bug is INTERNAL)
      return InvalidField("scene_id", e.what());
    }
  });
}

}  // namespace foresight::server
