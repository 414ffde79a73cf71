#pragma once

#include <grpcpp/grpcpp.h>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <thread>

#include "server/model_service.h"
#include "server/model_store.h"
#include "server/planning_service.h"
#include "server/scene_store.h"
#include "server/security.h"
#include "server/worker_pool.h"

namespace foresight::server {

// Settings of foresight-server (each is also a command-line flag and an environment variable,
// see main.cc).
struct ServerOptions {
  std::string models_dir;  // directory of <id>.fsb model bundles (required)
  std::string scenes_dir;  // directory of <id>.json scene files ("" = inline only)
  // Robot search path, DIR[:DIR...]: where scenes' package:// robot files are found (before the
  // default planning::DefaultRobotSearchPath()); nothing outside it is ever read for a robot.
  std::string robot_path;
  std::string listen = "127.0.0.1:50051";  // HOST:PORT; port 0 picks a free one (see port_file)
  std::string port_file;                   // if set, the bound port is written here once listening
  int max_sessions = 8;      // concurrent planning sessions (RESOURCE_EXHAUSTED past it)
  int planning_threads = 0;  // planning workers; 0 = one per core
  // Threads building starting sessions' planning worlds (distance fields), apart from the
  // planning workers so that no build holds up a tick, [1, 64].
  int scene_threads = 1;
  int max_trainings = 1;                    // concurrent TrainModel calls
  int training_threads = 1;                 // threads of one training run
  int64_t max_training_postures = 1000000;  // postures one TrainModel call may send
  int64_t max_training_memory_mib = 1024;   // memory one TrainModel call may take, MiB
  int max_message_bytes = 64 << 20;         // largest message received or sent, bytes
  double keepalive_time = 20.0;             // s between server keepalive pings on a connection
  double keepalive_timeout = 10.0;          // s to wait for a ping's answer before dropping it
  double shutdown_grace = 3.0;              // s live calls get to end after SIGTERM, then cancelled
  double max_tick_time = kDefaultMaxTickTime;  // s, cap on one tick's planning budget, (0, 60]
  // Cap on one tick's planning work, iterations x rollouts x waypoints x tasks, > 0.
  double max_tick_work = kDefaultMaxTickWork;
  // s between scans of models_dir for models other processes added, replaced or deleted (a
  // shared volume), [0, 3600]; 0 = never (the directory is this server's alone). A poll, not
  // inotify: inotify sees no change made through another host's mount of a network volume.
  double models_poll = 1.0;
  // Poses a resumed session's history may carry (SessionStart.resume), [0, 1000000].
  int max_resume_poses = kDefaultMaxResumePoses;
  // s after which a session is ended at a tick boundary for its client to resume elsewhere
  // (SESSION_EXPIRED, +-10% per session), so long sessions rebalance; 0 = never, else >= 1.
  double max_session_age = 0.0;
  bool reflection = true;    // serve grpc.reflection.v1alpha
  SecurityOptions security;  // TLS, mutual TLS and bearer tokens
  // Testing aid: load the models only once this file exists (the server stays NOT_SERVING
  // until then), so readiness can be observed deterministically.
  std::string load_gate;

  // Throws std::invalid_argument naming the first out-of-range setting.
  void Validate() const;
};

// The gRPC server: ModelService over the model store, PlanningService over the models and the
// scenes, health, reflection, keepalive and message limits, and graceful shutdown. Lifecycle: Start
// (listening, NOT_SERVING), LoadModels (SERVING), Shutdown (from another thread, e.g. on SIGTERM),
// Wait.
class ForesightServer {
 public:
  // Validates the options and opens the model directory. Throws std::invalid_argument.
  explicit ForesightServer(ServerOptions options);
  ~ForesightServer();
  ForesightServer(const ForesightServer&) = delete;
  ForesightServer& operator=(const ForesightServer&) = delete;

  // Binds the address and starts serving with every service NOT_SERVING, then writes the port
  // file. Throws std::runtime_error when the address cannot be bound (in use, invalid).
  void Start();
  // The bound port (after Start).
  int port() const { return port_; }

  // Waits for the load gate (if any), loads every bundle of the models directory (a corrupt one is
  // logged and skipped), turns the services SERVING and starts the directory poll. While the
  // directory cannot be read the server stays NOT_SERVING (logged) and retries every poll period
  // (1 s without one). Returns false when shutdown began first.
  bool LoadModels();

  // Graceful shutdown: NOT_SERVING at once, live streams end with UNAVAILABLE, new calls are
  // refused, and calls still running after shutdown_grace are cancelled. Blocks until gRPC's
  // shutdown is done. Thread-safe; later calls return at once.
  void Shutdown();

  // Blocks until Shutdown has run, then stops the worker pools. Returns false when a training run
  // was still busy 4.5 s after shutdown began (it is abandoned: the caller should exit at once).
  bool Wait();

 private:
  void SetServing(bool serving);
  // Logs what a scan of the models directory changed.
  static void LogReport(const LoadReport& report, const ModelStore& store);
  // The directory poll (a thread): Refresh every models_poll seconds until shutdown; an
  // unreadable directory turns the server NOT_SERVING until it is readable again.
  void PollModels();
  // Records whether the last scan could read the directory (logs the changes, sets health).
  void SetStoreReadable(bool readable, const std::string& error);

  const ServerOptions options_;
  ModelStore store_;
  std::unique_ptr<WorkerPool> io_pool_;
  std::unique_ptr<WorkerPool> training_pool_;
  std::unique_ptr<WorkerPool> planning_pool_;
  std::unique_ptr<WorkerPool> scene_pool_;
  SceneStore scenes_;
  std::unique_ptr<ModelServiceImpl> model_service_;
  std::unique_ptr<PlanningServiceImpl> planning_service_;
  std::unique_ptr<grpc::Server> server_;
  int port_ = 0;

  std::mutex mutex_;
  std::condition_variable cv_;
  bool shutdown_started_ = false;
  bool serving_ = false;        // models loaded and the directory readable
  bool store_readable_ = true;  // the last scan could list the directory
  std::thread poller_;
  bool shutdown_done_ = false;
  bool waited_ = false;
  bool wait_result_ = true;
  std::chrono::steady_clock::time_point shutdown_start_;
};

}  // namespace foresight::server
