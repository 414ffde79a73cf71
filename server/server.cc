#include "server/server.h"

#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <grpcpp/health_check_service_interface.h>
#include <grpcpp/impl/server_builder_option.h>
#include <grpcpp/impl/server_builder_plugin.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>
#include <stdexcept>
#include <string>
#include <system_error>
#include <thread>
#include <utility>
#include <vector>

#include "core/common/clock.h"
#include "foresight/v1/model_service.grpc.pb.h"
#include "foresight/v1/planning_service.grpc.pb.h"
#include "server/log.h"

namespace foresight::server {
namespace {

// --robot-path's entries, then the default search path.
planning::RobotLoadOptions RobotLoading(const std::string& robot_path) {
  planning::RobotLoadOptions options;
  planning::RobotSearchPath path = planning::RobotSearchPath::Parse(robot_path);
  for (const auto& dir : options.search_path.dirs) path.dirs.push_back(dir);
  options.search_path = std::move(path);
  return options;
}

}  // namespace
namespace {

using Clock = std::chrono::steady_clock;

// The shutdown budget: SIGTERM to exit within 5 s.
constexpr std::chrono::milliseconds kShutdownBudget{4500};

int Millis(double seconds) { return static_cast<int>(std::lround(seconds * 1000.0)); }

void WritePortFile(const std::string& path, int port) {
  const std::string tmp = path + ".tmp";
  {
    std::ofstream out(tmp, std::ios::trunc);
    out << port << "\n";
    if (!out.flush()) throw std::runtime_error("cannot write port file " + tmp);
  }
  std::error_code ec;
  std::filesystem::rename(tmp, path, ec);
  if (ec) throw std::runtime_error("cannot write port file " + path + ": " + ec.message());
}

// Removes gRPC's reflection plugin from a server being built. Linking grpc++_reflection
// registers the plugin for every server at static initialisation, so leaving
// InitProtoReflectionServerBuilderPlugin uncalled does not turn reflection off.
class WithoutReflection final : public grpc::ServerBuilderOption {
 public:
  void UpdateArguments(grpc::ChannelArguments* /*args*/) override {}
  void UpdatePlugins(std::vector<std::unique_ptr<grpc::ServerBuilderPlugin>>* plugins) override {
    plugins->erase(
        std::remove_if(plugins->begin(), plugins->end(),
                       [](const std::unique_ptr<grpc::ServerBuilderPlugin>& p) {
                         return dynamic_cast<grpc::reflection::ProtoServerReflectionPlugin*>(
                                    p.get()) != nullptr;
                       }),
        plugins->end());
  }
};

}  // namespace

void ServerOptions::Validate() const {
  auto fail = [](const std::string& what) { throw std::invalid_argument(what); };
  if (models_dir.empty()) fail("--models is required");
  if (listen.empty()) fail("--listen must be HOST:PORT");
  if (max_sessions < 1) fail("--max-sessions must be >= 1, got " + std::to_string(max_sessions));
  if (planning_threads < 0)
    fail("--planning-threads must be >= 0, got " + std::to_string(planning_threads));
  if (scene_threads < 1 || scene_threads > 64)
    fail("--scene-threads must be in [1, 64], got " + std::to_string(scene_threads));
  if (max_trainings < 1) fail("--max-trainings must be >= 1, got " + std::to_string(max_trainings));
  if (training_threads < 1)
    fail("--training-threads must be >= 1, got " + std::to_string(training_threads));
  if (max_training_postures < 2) fail("--max-training-postures must be >= 2");
  if (max_training_memory_mib < 16) fail("--max-training-memory must be >= 16 MiB");
  if (!(max_tick_work >= 1.0)) fail("--max-tick-work must be >= 1");
  if (max_message_bytes < 1024) fail("--max-message-size must be >= 1024 bytes");
  if (!(keepalive_time >= 1.0 && keepalive_time <= 7200.0))
    fail("--keepalive-time must be in [1, 7200] s");
  if (!(keepalive_timeout >= 1.0 && keepalive_timeout <= 600.0))
    fail("--keepalive-timeout must be in [1, 600] s");
  if (!(max_tick_time > 0.0 && max_tick_time <= 60.0)) fail("--max-tick-time must be in (0, 60] s");
  if (!(models_poll >= 0.0 && models_poll <= 3600.0)) fail("--models-poll must be in [0, 3600] s");
  if (max_resume_poses < 0 || max_resume_poses > 1000000)
    fail("--max-resume-poses must be in [0, 1000000]");
  if (!(max_session_age == 0.0 || (max_session_age >= 1.0 && max_session_age <= 1e7)))
    fail("--max-session-age must be 0 (never) or in [1, 1e7] s");
  if (!(shutdown_grace >= 0.0 && shutdown_grace <= 4.0)) {
    fail("--shutdown-grace must be in [0, 4] s (SIGTERM must end the server within 5 s)");
  }
  security.Validate(listen);
}

ForesightServer::ForesightServer(ServerOptions options)
    : options_((options.Validate(), std::move(options))),
      store_(options_.models_dir),
      scenes_(options_.scenes_dir, RobotLoading(options_.robot_path)) {
  io_pool_ = std::make_unique<WorkerPool>("io", 2, 16);
  // A training gives its slot back just before its pool task returns, so the next slot holder
  // may find every thread still busy for a moment: it waits in the queue (bounded by the cap).
  training_pool_ =
      std::make_unique<WorkerPool>("training", options_.max_trainings, options_.max_trainings);
  ModelServiceOptions m;
  m.max_trainings = options_.max_trainings;
  m.training.max_postures = options_.max_training_postures;
  m.training.threads = options_.training_threads;
  m.training.max_memory_bytes = static_cast<double>(options_.max_training_memory_mib) * 1048576.0;
  model_service_ =
      std::make_unique<ModelServiceImpl>(&store_, io_pool_.get(), training_pool_.get(), m);
  const int planning_threads =
      options_.planning_threads > 0
          ? options_.planning_threads
          : std::max(1, static_cast<int>(std::thread::hardware_concurrency()));
  // Every session has at most one task queued or running, plus one being requeued.
  planning_pool_ =
      std::make_unique<WorkerPool>("planning", planning_threads, 2 * options_.max_sessions);
  // Every live session has at most one scene build queued or running; sessions that ended while
  // theirs waited behind another build of the same scene keep their (then instant) task queued
  // until it runs, so quick churn behind one slow build needs room beyond the session cap.
  scene_pool_ =
      std::make_unique<WorkerPool>("scene", options_.scene_threads, 4 * options_.max_sessions);
  PlanningServiceOptions p;
  p.max_sessions = options_.max_sessions;
  p.max_tick_time = options_.max_tick_time;
  p.max_resume_poses = options_.max_resume_poses;
  p.max_session_age = options_.max_session_age;
  p.max_tick_work = options_.max_tick_work;
  planning_service_ = std::make_unique<PlanningServiceImpl>(&store_, &scenes_, planning_pool_.get(),
                                                            scene_pool_.get(), io_pool_.get(), p);
}

ForesightServer::~ForesightServer() {
  Shutdown();
  Wait();
}

void ForesightServer::Start() {
  grpc::EnableDefaultHealthCheckService(true);
  if (options_.reflection) grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  grpc::ServerBuilder builder;
  if (!options_.reflection) builder.SetOption(std::make_unique<WithoutReflection>());
  builder.AddListeningPort(options_.listen,
                           MakeServerCredentials(options_.security, options_.listen), &port_);
  builder.RegisterService(model_service_.get());
  builder.RegisterService(planning_service_.get());
  builder.SetMaxReceiveMessageSize(options_.max_message_bytes);
  builder.SetMaxSendMessageSize(options_.max_message_bytes);
  // A second server on the same port must fail, not share it silently.
  builder.AddChannelArgument(GRPC_ARG_ALLOW_REUSEPORT, 0);
  // Detect dead clients (pulled cables, vanished containers) within tens of seconds, not 2 h.
  builder.AddChannelArgument(GRPC_ARG_KEEPALIVE_TIME_MS, Millis(options_.keepalive_time));
  builder.AddChannelArgument(GRPC_ARG_KEEPALIVE_TIMEOUT_MS, Millis(options_.keepalive_timeout));
  builder.AddChannelArgument(GRPC_ARG_KEEPALIVE_PERMIT_WITHOUT_CALLS, 1);
  // Accept client keepalive pings down to every 5 s (clients pinging more often get GOAWAY).
  builder.AddChannelArgument(GRPC_ARG_HTTP2_MIN_RECV_PING_INTERVAL_WITHOUT_DATA_MS, 5000);
  builder.AddChannelArgument(GRPC_ARG_MAX_CONCURRENT_STREAMS, 100);
  server_ = builder.BuildAndStart();
  if (!server_ || port_ == 0) {
    server_.reset();
    throw std::runtime_error("cannot listen on " + options_.listen +
                             " (address in use, not an address of this host, or malformed)");
  }
  SetServing(false);
  spdlog::info(
      "event=listening address={} port={} tls={} mutual_tls={} tokens={} reflection={} "
      "max_message_bytes={} keepalive_s={} max_sessions={} planning_threads={} scene_threads={} "
      "max_trainings={} "
      "scenes={}",
      LogValue(options_.listen), port_, !options_.security.tls_cert.empty(),
      !options_.security.tls_client_ca.empty(), !options_.security.token_file.empty(),
      options_.reflection, options_.max_message_bytes, options_.keepalive_time,
      options_.max_sessions, planning_pool_->threads(), scene_pool_->threads(),
      options_.max_trainings, LogValue(options_.scenes_dir));
  if (!options_.port_file.empty()) WritePortFile(options_.port_file, port_);
}

void ForesightServer::SetServing(bool serving) {
  grpc::HealthCheckServiceInterface* health = server_ ? server_->GetHealthCheckService() : nullptr;
  if (health == nullptr) return;
  health->SetServingStatus("", serving);
  health->SetServingStatus(v1::ModelService::service_full_name(), serving);
  health->SetServingStatus(v1::PlanningService::service_full_name(), serving);
}

void ForesightServer::LogReport(const LoadReport& report, const ModelStore& store) {
  for (const std::string& tmp : report.removed_temporaries) {
    spdlog::warn("event=removed_temporary file={}", LogValue(tmp));
  }
  for (const SkippedBundle& s : report.skipped) {
    spdlog::error("event=model_skipped file={} error={}", LogValue(s.path), LogValue(s.reason));
  }
  for (const std::string& id : report.loaded) {
    const std::optional<StoredModel> m = store.Find(id);
    if (m) {
      spdlog::info("event=model_loaded model_id={} classes={} file={}", LogValue(id),
                   m->model->num_classes(), LogValue(m->path));
    }
  }
  for (const std::string& id : report.removed) {
    spdlog::info("event=model_unloaded model_id={} reason=file_removed", LogValue(id));
  }
}

void ForesightServer::SetStoreReadable(bool readable, const std::string& error) {
  std::lock_guard<std::mutex> lock(mutex_);
  if (readable == store_readable_) return;
  store_readable_ = readable;
  model_service_->SetStoreReadable(readable);
  if (readable) {
    spdlog::info("event=models_readable models={}", LogValue(options_.models_dir));
  } else {
    spdlog::error("event=models_unreadable models={} error={} serving=false",
                  LogValue(options_.models_dir), LogValue(error));
  }
  if (serving_ && !shutdown_started_) SetServing(readable);
}

bool ForesightServer::LoadModels() {
  if (!options_.load_gate.empty()) {
    spdlog::info("event=waiting_for_load_gate file={}", LogValue(options_.load_gate));
    std::unique_lock<std::mutex> lock(mutex_);
    for (;;) {
      if (shutdown_started_) return false;
      std::error_code ec;
      if (std::filesystem::exists(options_.load_gate, ec)) break;
      cv_.wait_for(lock, std::chrono::milliseconds(20));
    }
  }
  const auto retry = std::chrono::milliseconds(
      options_.models_poll > 0.0 ? Millis(std::max(options_.models_poll, 0.05)) : 1000);
  LoadReport report;
  Clock::time_point start;
  for (;;) {
    start = Clock::now();
    try {
      report = store_.LoadAll();
      SetStoreReadable(true, "");
      break;
    } catch (const std::runtime_error& e) {
      SetStoreReadable(false, e.what());
    }
    std::unique_lock<std::mutex> lock(mutex_);
    if (cv_.wait_for(lock, retry, [this] { return shutdown_started_; })) return false;
  }
  LogReport(report, store_);
  std::lock_guard<std::mutex> lock(mutex_);
  if (shutdown_started_) return false;
  model_service_->SetReady(true);
  planning_service_->SetReady(true);
  serving_ = true;
  SetServing(true);
  spdlog::info("event=serving models={} skipped={} load_ms={:.1f} poll_s={}", report.loaded.size(),
               report.skipped.size(), common::MillisecondsSince(start), options_.models_poll);
  if (options_.models_poll > 0.0) poller_ = std::thread([this] { PollModels(); });
  return true;
}

void ForesightServer::PollModels() {
  const auto period = std::chrono::milliseconds(Millis(options_.models_poll));
  for (;;) {
    {
      std::unique_lock<std::mutex> lock(mutex_);
      if (cv_.wait_for(lock, period, [this] { return shutdown_started_; })) return;
    }
    try {
      const LoadReport report = store_.Refresh();
      SetStoreReadable(true, "");
      LogReport(report, store_);
    } catch (const std::exception& e) {
      SetStoreReadable(false, e.what());
    }
  }
}

void ForesightServer::Shutdown() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (shutdown_started_) return;
    shutdown_started_ = true;
    shutdown_start_ = Clock::now();
    // Under the lock, so LoadModels cannot turn SERVING again afterwards.
    SetServing(false);
  }
  cv_.notify_all();
  spdlog::info("event=shutdown_started grace_s={}", options_.shutdown_grace);
  model_service_->BeginShutdown();
  planning_service_->BeginShutdown();
  const auto active = [this] {
    return model_service_->active_calls() + planning_service_->active_calls();
  };
  if (server_) {
    // Live calls get the grace period to end: sessions end at their next tick boundary, and a
    // tick still running 0.5 s before the end of the grace is cancelled so that its session ends
    // resumably in time. gRPC's own Shutdown would also wait that long for idle client
    // connections to go away, so wait for the server's calls here and then give gRPC only a
    // moment: idle connections are closed, nothing that still works is cut short.
    const Clock::time_point start = Clock::now();
    const Clock::time_point deadline =
        start + std::chrono::milliseconds(Millis(options_.shutdown_grace));
    const Clock::time_point cancel_ticks =
        std::max(start, deadline - std::chrono::milliseconds(500));
    bool cancelled = false;
    while (active() > 0 && Clock::now() < deadline) {
      if (!cancelled && Clock::now() >= cancel_ticks) {
        planning_service_->CancelTicks();
        cancelled = true;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    if (active() > 0) spdlog::warn("event=shutdown_cancelling_calls calls={}", active());
    server_->Shutdown(std::chrono::system_clock::now() + std::chrono::milliseconds(50));
  }
  {
    std::lock_guard<std::mutex> lock(mutex_);
    shutdown_done_ = true;
  }
  cv_.notify_all();
}

bool ForesightServer::Wait() {
  {
    std::unique_lock<std::mutex> lock(mutex_);
    cv_.wait(lock, [this] { return shutdown_done_; });
    if (waited_) return wait_result_;
    waited_ = true;
  }
  if (server_) server_->Wait();
  if (poller_.joinable()) poller_.join();
  const auto left = [this] {
    const Clock::duration spent = Clock::now() - shutdown_start_;
    return spent < kShutdownBudget ? kShutdownBudget - spent : Clock::duration::zero();
  };
  // Scene builds first: a finished build hands its session to the planning pool.
  const bool scene_done = scene_pool_->Stop(left());
  const bool planning_done = planning_pool_->Stop(left());
  const bool io_done = io_pool_->Stop(left());
  const bool training_done = training_pool_->Stop(left());
  if (!scene_done || !planning_done || !io_done || !training_done) {
    spdlog::warn(
        "event=shutdown_abandoned_work scene_builds={} planning_tasks={} io_tasks={} "
        "trainings={}",
        scene_pool_->pending(), planning_pool_->pending(), io_pool_->pending(),
        training_pool_->pending());
    std::lock_guard<std::mutex> lock(mutex_);
    wait_result_ = false;
    return false;
  }
  spdlog::info("event=shutdown_done ms={:.0f}", common::MillisecondsSince(shutdown_start_));
  return true;
}

}  // namespace foresight::server
