#pragma once

#include <grpcpp/grpcpp.h>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <memory>
#include <mutex>
#include <string>

#include "server/model_service.h"
#include "server/model_store.h"
#include "server/planning_service.h"
#include "server/scene_store.h"
#include "server/worker_pool.h"

namespace foresight::server {

// Settings of foresight-server (each is also a command-line flag and an environment variable,
// see main.cc).
struct ServerOptions {
  std::string models_dir;                  // directory of <id>.fsb model bundles (required)
  std::string scenes_dir;                  // directory of <id>.json scene files ("" = inline only)
  std::string listen = "127.0.0.1:50051";  // HOST:PORT; port 0 picks a free one (see port_file)
  std::string port_file;                   // if set, the bound port is written here once listening
  int max_sessions = 8;      // concurrent planning sessions (RESOURCE_EXHAUSTED past it)
  int planning_threads = 0;  // planning workers; 0 = one per core
  int max_trainings = 1;     // concurrent TrainModel calls
  int training_threads = 1;  // threads of one training run
  int64_t max_training_postures = 1000000;  // postures one TrainModel call may send
  int max_message_bytes = 64 << 20;         // largest message received or sent, bytes
  double keepalive_time = 20.0;             // s between server keepalive pings on a connection
  double keepalive_timeout = 10.0;          // s to wait for a ping's answer before dropping it
  double shutdown_grace = 3.0;              // s live calls get to end after SIGTERM, then cancelled
  double max_tick_time = 10.0;              // s, cap on one tick's planning budget, (0, 60]
  bool reflection = true;                   // serve grpc.reflection.v1alpha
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
  // logged and skipped) and turns the services SERVING. Returns false when shutdown began first.
  // Throws std::runtime_error when the directory cannot be read.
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

  const ServerOptions options_;
  ModelStore store_;
  std::unique_ptr<WorkerPool> io_pool_;
  std::unique_ptr<WorkerPool> training_pool_;
  std::unique_ptr<WorkerPool> planning_pool_;
  SceneStore scenes_;
  std::unique_ptr<ModelServiceImpl> model_service_;
  std::unique_ptr<PlanningServiceImpl> planning_service_;
  std::unique_ptr<grpc::Server> server_;
  int port_ = 0;

  std::mutex mutex_;
  std::condition_variable cv_;
  bool shutdown_started_ = false;
  bool shutdown_done_ = false;
  bool waited_ = false;
  bool wait_result_ = true;
  std::chrono::steady_clock::time_point shutdown_start_;
};

}  // namespace foresight::server
