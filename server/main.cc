// foresight-server: the Foresight gRPC service.
#include <pthread.h>
#include <signal.h>
#include <spdlog/spdlog.h>

#include <CLI/CLI.hpp>
#include <atomic>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <exception>
#include <filesystem>
#include <iostream>
#include <string>
#include <thread>

#include "server/log.h"
#include "server/server.h"

namespace foresight::server {
namespace {

constexpr int kExitOk = 0;
constexpr int kExitFailure = 1;
constexpr int kExitUsage = 2;

#ifndef FORESIGHT_DEFAULT_SCENES_DIR
#define FORESIGHT_DEFAULT_SCENES_DIR ""
#endif

// The scenes directory when --scenes is not given: the source tree's scenes/ (a build that runs
// where it was built), else the installed /usr/share/foresight/scenes, else none.
std::string DefaultScenesDir() {
  std::error_code ec;
  for (const char* dir : {FORESIGHT_DEFAULT_SCENES_DIR, "/usr/share/foresight/scenes"}) {
    if (dir[0] != '\0' && std::filesystem::is_directory(dir, ec)) return dir;
  }
  return "";
}

// Waits for SIGTERM or SIGINT (blocked in every thread) and shuts the server down. Polls `stop`
// so the thread can be joined when the server ends for another reason.
void SignalLoop(const sigset_t& signals, ForesightServer* server, const std::atomic<bool>* stop) {
  const timespec poll{0, 100L * 1000 * 1000};  // 0.1 s
  while (!*stop) {
    const int sig = sigtimedwait(&signals, nullptr, &poll);
    if (sig == SIGTERM || sig == SIGINT) {
      spdlog::info("event=signal signal={}", sig == SIGTERM ? "SIGTERM" : "SIGINT");
      server->Shutdown();
      return;
    }
  }
}

int Main(int argc, char** argv) {
  // Block the shutdown signals before any thread exists, so every thread inherits the mask and
  // only the signal thread receives them (a handler could not call into gRPC safely).
  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGTERM);
  sigaddset(&signals, SIGINT);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);

  ServerOptions o;
  std::string log_level = "info";
  CLI::App app{
      "foresight-server: the Foresight planning service (gRPC).\n"
      "Serves foresight.v1.ModelService (list, describe, train, upload and delete the "
      "human-motion\n"
      "models in --models), foresight.v1.PlanningService (online planning sessions over those\n"
      "models and the scenes in --scenes) plus gRPC health (grpc.health.v1: NOT_SERVING until the "
      "models are\n"
      "loaded) and reflection. SIGTERM or SIGINT shut it down gracefully (exit 0 within 5 s).\n"
      "Every option can also be set by the environment variable shown beside it."};
  app.get_formatter()->column_width(40);
  app.add_option("--models", o.models_dir,
                 "Directory of model bundles: every <id>.fsb in it is loaded at start (a corrupt "
                 "one is logged and skipped); trained and uploaded models are written there")
      ->envname("FORESIGHT_MODELS")
      ->required()
      ->check(CLI::ExistingDirectory);
  o.scenes_dir = DefaultScenesDir();
  app.add_option("--scenes", o.scenes_dir,
                 "Directory of scene files: a session's scene_id names <id>.json in it (default: "
                 "the source tree's scenes/, else /usr/share/foresight/scenes)")
      ->envname("FORESIGHT_SCENES")
      ->capture_default_str()
      ->check(CLI::ExistingDirectory);
  app.add_option("--robot-path", o.robot_path,
                 "Robot search path, DIR[:DIR...]: a scene's package://NAME/... robot files are "
                 "DIR/NAME/... in the first DIR holding them, searched before the robots this "
                 "build ships; no robot file outside it is ever read")
      ->envname("FORESIGHT_ROBOT_PATH");
  app.add_option("--listen", o.listen, "Address to serve on, HOST:PORT (PORT 0 = any free port)")
      ->envname("FORESIGHT_LISTEN")
      ->capture_default_str();
  app.add_option("--port-file", o.port_file,
                 "Write the bound port to this file once listening (useful with PORT 0)")
      ->envname("FORESIGHT_PORT_FILE");
  app.add_option("--max-sessions", o.max_sessions,
                 "Concurrent planning sessions; more get RESOURCE_EXHAUSTED")
      ->envname("FORESIGHT_MAX_SESSIONS")
      ->capture_default_str()
      ->check(CLI::Range(1, 10000));
  app.add_option("--planning-threads", o.planning_threads,
                 "Planning worker threads (0 = one per core)")
      ->envname("FORESIGHT_PLANNING_THREADS")
      ->capture_default_str()
      ->check(CLI::Range(0, 1024));
  app.add_option("--scene-threads", o.scene_threads,
                 "Threads that build starting sessions' scenes (distance fields), apart from the "
                 "planning workers: a costly scene delays other starts, never a tick")
      ->envname("FORESIGHT_SCENE_THREADS")
      ->capture_default_str()
      ->check(CLI::Range(1, 64));
  app.add_option("--max-tick-time", o.max_tick_time,
                 "Seconds of planning one session's tick may take at most: a session asking for "
                 "a larger planner.time_limit is refused, so no client holds a shared planning "
                 "worker longer")
      ->envname("FORESIGHT_MAX_TICK_TIME")
      ->capture_default_str()
      ->check(CLI::Range(0.001, 60.0));
  app.add_option("--max-tick-work", o.max_tick_work,
                 "Planning work one session's tick may take at most, as STOMP iterations x "
                 "rollouts x waypoints x tasks: a session asking for more is refused (the default "
                 "plans in about 50 ms)")
      ->envname("FORESIGHT_MAX_TICK_WORK")
      ->capture_default_str()
      ->check(CLI::Range(1.0, 1e12));
  app.add_option("--max-trainings", o.max_trainings,
                 "Concurrent TrainModel calls; more get RESOURCE_EXHAUSTED")
      ->envname("FORESIGHT_MAX_TRAININGS")
      ->capture_default_str()
      ->check(CLI::Range(1, 64));
  app.add_option("--training-threads", o.training_threads, "Threads of one training run")
      ->envname("FORESIGHT_TRAINING_THREADS")
      ->capture_default_str()
      ->check(CLI::Range(1, 256));
  app.add_option("--max-training-postures", o.max_training_postures,
                 "Postures one TrainModel call may stream (all trajectories together)")
      ->envname("FORESIGHT_MAX_TRAINING_POSTURES")
      ->capture_default_str()
      ->check(CLI::Range(int64_t{2}, int64_t{100000000}));
  app.add_option("--max-training-memory", o.max_training_memory_mib,
                 "MiB one TrainModel call may take (the library and what training it needs); a "
                 "larger library is refused as it arrives")
      ->envname("FORESIGHT_MAX_TRAINING_MEMORY")
      ->capture_default_str()
      ->check(CLI::Range(int64_t{16}, int64_t{1} << 20));
  app.add_option("--max-message-size", o.max_message_bytes,
                 "Largest message received or sent, bytes (uploads are one message)")
      ->envname("FORESIGHT_MAX_MESSAGE_SIZE")
      ->capture_default_str()
      ->check(CLI::Range(1024, 1 << 30));
  app.add_option("--keepalive-time", o.keepalive_time,
                 "Seconds between keepalive pings to a client")
      ->envname("FORESIGHT_KEEPALIVE_TIME")
      ->capture_default_str()
      ->check(CLI::Range(1.0, 7200.0));
  app.add_option("--keepalive-timeout", o.keepalive_timeout,
                 "Seconds a ping may go unanswered before the connection is dropped")
      ->envname("FORESIGHT_KEEPALIVE_TIMEOUT")
      ->capture_default_str()
      ->check(CLI::Range(1.0, 600.0));
  app.add_option("--models-poll", o.models_poll,
                 "Seconds between scans of --models for models other replicas (or people) added, "
                 "replaced or deleted there, so that replicas sharing one volume agree within "
                 "about this long; 0 = never scan (the directory is this server's alone)")
      ->envname("FORESIGHT_MODELS_POLL")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 3600.0));
  app.add_option("--max-resume-poses", o.max_resume_poses,
                 "Poses a resumed session may bring from the session it continues "
                 "(SessionStart.resume); more get RESOURCE_EXHAUSTED")
      ->envname("FORESIGHT_MAX_RESUME_POSES")
      ->capture_default_str()
      ->check(CLI::Range(0, 1000000));
  app.add_option("--max-session-age", o.max_session_age,
                 "Seconds after which a session is ended at a tick boundary with UNAVAILABLE and "
                 "ErrorInfo SESSION_EXPIRED, for its client to resume it (through a balancer: on "
                 "the least loaded replica), so long sessions rebalance; each session's limit is "
                 "within +-10% of it; 0 = never")
      ->envname("FORESIGHT_MAX_SESSION_AGE")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 1e7));
  app.add_option("--shutdown-grace", o.shutdown_grace,
                 "Seconds live calls get to end after SIGTERM before they are cancelled")
      ->envname("FORESIGHT_SHUTDOWN_GRACE")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 4.0));
  app.add_flag("--reflection,!--no-reflection", o.reflection,
               "Serve gRPC reflection (grpc.reflection.v1alpha, for grpcurl and friends)")
      ->envname("FORESIGHT_REFLECTION")
      ->capture_default_str();
  app.add_option("--tls-cert", o.security.tls_cert,
                 "PEM certificate chain to serve TLS with (with --tls-key); without it the server "
                 "speaks plaintext, which a non-loopback --listen refuses unless --insecure")
      ->envname("FORESIGHT_TLS_CERT")
      ->check(CLI::ExistingFile);
  app.add_option("--tls-key", o.security.tls_key, "PEM private key of --tls-cert (unencrypted)")
      ->envname("FORESIGHT_TLS_KEY")
      ->check(CLI::ExistingFile);
  app.add_option("--tls-client-ca", o.security.tls_client_ca,
                 "PEM CA bundle for mutual TLS: every client must present a certificate it signed")
      ->envname("FORESIGHT_TLS_CLIENT_CA")
      ->check(CLI::ExistingFile);
  app.add_option("--token-file", o.security.token_file,
                 "Bearer tokens, one 'ROLE NAME TOKEN' line each (ROLE plan: sessions, occupancy, "
                 "list/get models; admin: also upload, train, delete). Every call but health "
                 "checks then needs 'authorization: Bearer TOKEN' (UNAUTHENTICATED, "
                 "PERMISSION_DENIED). Needs TLS unless --listen is loopback")
      ->envname("FORESIGHT_TOKEN_FILE")
      ->check(CLI::ExistingFile);
  app.add_flag("--insecure", o.security.insecure,
               "Serve plaintext on a non-loopback --listen (only behind a TLS-terminating proxy "
               "or on a trusted network)")
      ->envname("FORESIGHT_INSECURE");
  app.add_option("--log-level", log_level,
                 "trace, debug, info, warn, error or off (stderr, one line per event)")
      ->envname("FORESIGHT_LOG_LEVEL")
      ->capture_default_str();
  // Testing aid, not shown in --help.
  app.add_option("--load-gate", o.load_gate, "Load the models only once this file exists")
      ->envname("FORESIGHT_LOAD_GATE")
      ->group("");

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? kExitOk : kExitUsage;
  }

  try {
    InitLogging(log_level);
  } catch (const std::exception& e) {
    std::cerr << "foresight-server: " << e.what() << "\n";
    return kExitUsage;
  }

  std::atomic<bool> stop_signals{false};
  std::thread signal_thread;
  int code = kExitOk;
  try {
    ForesightServer server(o);
    server.Start();
    signal_thread = std::thread(SignalLoop, signals, &server, &stop_signals);
    try {
      server.LoadModels();
    } catch (const std::exception& e) {
      spdlog::critical("event=load_failed models={} error={}", LogValue(o.models_dir),
                       LogValue(e.what()));
      code = kExitFailure;
      server.Shutdown();
    }
    const bool clean = server.Wait();
    stop_signals = true;
    signal_thread.join();
    if (!clean) {
      // A training run cannot be interrupted: leave it behind rather than overrun the deadline.
      // (No spdlog::shutdown: the abandoned thread may still log.)
      spdlog::info("event=exit code={} abandoned_training=true", code);
      spdlog::default_logger()->flush();
      std::_Exit(code);
    }
  } catch (const std::exception& e) {
    spdlog::critical("event=startup_failed error={}", LogValue(e.what()));
    stop_signals = true;
    if (signal_thread.joinable()) signal_thread.join();
    return kExitFailure;
  }
  spdlog::info("event=exit code={}", code);
  spdlog::shutdown();
  return code;
}

}  // namespace
}  // namespace foresight::server

int main(int argc, char** argv) {
  // Main reports every failure itself; this catches what escapes it so that the process still
  // ends with exit code 1 instead of std::terminate.
  try {
    return foresight::server::Main(argc, argv);
  } catch (...) {
    std::fputs("foresight-server: unexpected internal error\n", stderr);
    return 1;
  }
}
