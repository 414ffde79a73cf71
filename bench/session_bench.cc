// PlanningService session benchmark: what gRPC costs a planning tick, and how many timed sessions
// one server holds.
//
//  1. Tick latency end to end over loopback: a TICK_MODE_CLIENT session sends the tick's poses
//     and a TickRequest and waits for the TickUpdate; against the same ticks in process
//     (PlanningSession::AddPose + Tick, same model, scene, planner and seed), the two stepped in
//     lockstep (alternating which goes first). Median, p99 and the median overhead ratio.
//  2. Capacity: N concurrent TICK_MODE_TIMED sessions at --timed-period (10 ticks/s) for
//     --timed-seconds each, N = 1, 2, 3, 4, 6, 9, ... (their starts spread over one period, as
//     independent clients' would be); a session's tick latency is the server's due-to-ready
//     time (TickTimings.queue + compute). Prints p99 per N and the largest N with
//     p99 <= --budget-ms and no overrun.
//
// The server runs in this process (ForesightServer on 127.0.0.1:0, its own threads); clients talk
// to it through real TCP loopback channels. The model is trained at start on a synthetic library.
//
//   cmake --build <dir> --target session_bench && <dir>/bench/session_bench [--ticks 200]
#include <grpcpp/grpcpp.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "core/common/stats.h"
#include "core/model/bundle.h"
#include "core/model/training.h"
#include "core/motion/synth.h"
#include "core/planning/scene.h"
#include "core/session/session.h"
#include "foresight/v1/planning_service.grpc.pb.h"
#include "server/server.h"
#include "server/session_settings.h"
#include "tests/testing/temp_dir.h"

namespace foresight {
namespace {

using Clock = std::chrono::steady_clock;

struct Options {
  int ticks = 200;     // ticks of the latency comparison
  int waypoints = 32;  // planner settings of every session
  int iterations = 10;
  int rollouts = 10;
  double tick_period = 0.1;  // s, both parts
  double timed_seconds = 3.0;
  double budget_ms = 50.0;
  int max_timed = 64;
  int planning_threads = 0;  // 0 = one per core
};

double Millis(Clock::duration d) { return std::chrono::duration<double, std::milli>(d).count(); }

// The poses of `motion` repeated back to back (each repetition later by its duration plus a
// tick), as (time, posture) pairs.
struct Stream {
  std::vector<double> time;
  std::vector<Eigen::VectorXd> q;
};

Stream Repeat(const motion::Trajectory& motion, double until) {
  Stream s;
  const double span = motion.time[motion.size() - 1] - motion.time[0] + 0.1;
  for (int rep = 0; !s.time.empty() ? s.time.back() < until : true; ++rep) {
    for (int i = 0; i < motion.size(); ++i) {
      s.time.push_back(motion.time[i] - motion.time[0] + rep * span);
      s.q.push_back(motion.q.col(i));
    }
  }
  return s;
}

v1::SessionStart Start(const Options& o, v1::TickMode mode) {
  v1::SessionStart s;
  s.set_model_id("bench");
  s.set_scene_id("pr2_two_cups");
  s.set_tick_mode(mode);
  s.set_tick_period(o.tick_period);
  s.set_seed(17);
  s.mutable_planner()->set_waypoints(o.waypoints);
  s.mutable_planner()->set_iterations(o.iterations);
  s.mutable_planner()->set_rollouts(o.rollouts);
  return s;
}

v1::SessionRequest Pose(double t, const Eigen::VectorXd& q) {
  v1::SessionRequest r;
  r.mutable_pose()->set_time(t);
  for (Eigen::Index d = 0; d < q.size(); ++d) r.mutable_pose()->add_positions(q[d]);
  return r;
}

// In process: the same ticks with PlanningSession directly.
class LocalRun {
 public:
  LocalRun(const Options& o, const std::shared_ptr<const model::MotionModel>& m) : o_(o) {
    server::SessionSettings settings;
    if (!server::ParseSessionStart(Start(o, v1::TICK_MODE_CLIENT), &settings).ok()) std::abort();
    session::SessionConfig config;
    config.model = m;
    config.world = session::BuildPlanningWorld(
        planning::LoadScene(std::string(FORESIGHT_SOURCE_DIR) + "/scenes/pr2_two_cups.json"));
    config.planner = server::ToReplannerParams(settings);
    // The server lends a lone session's tick its idle planning workers (one per core by
    // default): the in-process run gets as many threads.
    config.planner.threads =
        o.planning_threads > 0
            ? o.planning_threads
            : static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
    session_ = std::make_unique<session::PlanningSession>(config);
  }
  // Tick i (poses up to its time, then the tick); returns its ms.
  double Step(int i, const Stream& poses) {
    const double t = o_.tick_period * i;
    const Clock::time_point begin = Clock::now();
    while (next_ < poses.time.size() && poses.time[next_] <= t) {
      (void)session_->AddPose(poses.time[next_], poses.q[next_]);
      ++next_;
    }
    (void)session_->Tick(t);
    return Millis(Clock::now() - begin);
  }

 private:
  const Options& o_;
  std::unique_ptr<session::PlanningSession> session_;
  size_t next_ = 0;
};

// Over loopback: one CLIENT session, same messages.
class RemoteRun {
 public:
  RemoteRun(const Options& o, const std::string& address)
      : o_(o),
        stub_(v1::PlanningService::NewStub(
            grpc::CreateChannel(address, grpc::InsecureChannelCredentials()))) {
    stream_ = stub_->Session(&ctx_);
    v1::SessionRequest start;
    *start.mutable_start() = Start(o, v1::TICK_MODE_CLIENT);
    v1::SessionResponse r;
    if (!stream_->Write(start) || !stream_->Read(&r) || !r.has_started()) {
      std::fprintf(stderr, "session did not start: %s\n",
                   stream_->Finish().error_message().c_str());
      std::exit(1);
    }
  }
  ~RemoteRun() {
    stream_->WritesDone();
    v1::SessionResponse r;
    while (stream_->Read(&r)) {
    }
    (void)stream_->Finish();
  }
  // Tick i: sends its poses and the TickRequest, waits for the TickUpdate; returns its ms.
  double Step(int i, const Stream& poses) {
    const double t = o_.tick_period * i;
    const Clock::time_point begin = Clock::now();
    while (next_ < poses.time.size() && poses.time[next_] <= t) {
      (void)stream_->Write(Pose(poses.time[next_], poses.q[next_]));
      ++next_;
    }
    v1::SessionRequest tick;
    tick.mutable_tick()->set_time(t);
    (void)stream_->Write(tick);
    v1::SessionResponse r;
    do {
      if (!stream_->Read(&r)) std::exit(1);
    } while (!r.has_tick());
    return Millis(Clock::now() - begin);
  }

 private:
  const Options& o_;
  std::unique_ptr<v1::PlanningService::Stub> stub_;
  grpc::ClientContext ctx_;
  std::unique_ptr<grpc::ClientReaderWriter<v1::SessionRequest, v1::SessionResponse>> stream_;
  size_t next_ = 0;
};

struct TimedResult {
  std::vector<double> latency_ms;  // due to ready, every received tick
  uint64_t overruns = 0;
  uint64_t skipped = 0;
  int failed = 0;
};

// N timed sessions at once for o.timed_seconds.
TimedResult Timed(const Options& o, const std::string& address, const Stream& poses, int n) {
  TimedResult out;
  std::mutex mutex;
  std::vector<std::thread> threads;
  threads.reserve(static_cast<size_t>(n));
  for (int s = 0; s < n; ++s) {
    threads.emplace_back([&, s] {
      // Clients start at different moments, so their ticks are spread over the period.
      std::this_thread::sleep_for(std::chrono::duration<double>(o.tick_period * s / n));
      auto channel = grpc::CreateChannel(address, grpc::InsecureChannelCredentials());
      auto stub = v1::PlanningService::NewStub(channel);
      grpc::ClientContext ctx;
      auto stream = stub->Session(&ctx);
      v1::SessionRequest start;
      *start.mutable_start() = Start(o, v1::TICK_MODE_TIMED);
      v1::SessionResponse r;
      if (!stream->Write(start) || !stream->Read(&r) || !r.has_started()) {
        std::lock_guard<std::mutex> lock(mutex);
        ++out.failed;
        return;
      }
      const int count = std::min<int>(static_cast<int>(poses.time.size()), 200);
      for (int i = 0; i < count; ++i) (void)stream->Write(Pose(poses.time[i], poses.q[i]));
      std::vector<double> mine;
      uint64_t overruns = 0, skipped = 0;
      const Clock::time_point end =
          Clock::now() + std::chrono::milliseconds(static_cast<int>(o.timed_seconds * 1000));
      while (Clock::now() < end && stream->Read(&r)) {
        if (!r.has_tick()) continue;
        const v1::TickTimings& t = r.tick().timings();
        if (r.tick().tick() > 2) mine.push_back(1000.0 * (t.queue() + t.compute()));  // warm-up
        overruns = r.tick().overrun_ticks();
        skipped = r.tick().skipped_ticks();
      }
      stream->WritesDone();
      while (stream->Read(&r)) {
      }
      (void)stream->Finish();
      std::lock_guard<std::mutex> lock(mutex);
      out.latency_ms.insert(out.latency_ms.end(), mine.begin(), mine.end());
      out.overruns += overruns;
      out.skipped += skipped;
    });
  }
  for (std::thread& t : threads) t.join();
  return out;
}

bool ParseFlag(int* i, int argc, char** argv, const char* name, double* value) {
  if (std::strcmp(argv[*i], name) != 0 || *i + 1 >= argc) return false;
  *value = std::atof(argv[++*i]);
  return true;
}

int Main(int argc, char** argv) {
  Options o;
  for (int i = 1; i < argc; ++i) {
    double v = 0.0;
    if (ParseFlag(&i, argc, argv, "--ticks", &v))
      o.ticks = static_cast<int>(v);
    else if (ParseFlag(&i, argc, argv, "--waypoints", &v))
      o.waypoints = static_cast<int>(v);
    else if (ParseFlag(&i, argc, argv, "--iterations", &v))
      o.iterations = static_cast<int>(v);
    else if (ParseFlag(&i, argc, argv, "--rollouts", &v))
      o.rollouts = static_cast<int>(v);
    else if (ParseFlag(&i, argc, argv, "--timed-seconds", &v))
      o.timed_seconds = v;
    else if (ParseFlag(&i, argc, argv, "--timed-period", &v))
      o.tick_period = v;
    else if (ParseFlag(&i, argc, argv, "--budget-ms", &v))
      o.budget_ms = v;
    else if (ParseFlag(&i, argc, argv, "--max-timed", &v))
      o.max_timed = static_cast<int>(v);
    else if (ParseFlag(&i, argc, argv, "--planning-threads", &v))
      o.planning_threads = static_cast<int>(v);
    else {
      std::fprintf(stderr,
                   "usage: session_bench [--ticks N] [--waypoints N] [--iterations N] "
                   "[--rollouts N] [--timed-seconds S] [--timed-period S] [--budget-ms MS] "
                   "[--max-timed N] [--planning-threads N]\n");
      return 2;
    }
  }
  spdlog::set_level(spdlog::level::warn);

  motion::SynthParams sp;
  sp.classes = 4;
  sp.per_class = 6;
  sp.seed = 7;
  const motion::MotionLibrary lib = motion::SynthesizeLibrary(sp);
  model::TrainingParams tp;
  tp.gmm.components = 4;
  tp.threads = 2;
  tp.classifier.calibrate = false;
  const std::shared_ptr<const model::MotionModel> m = model::TrainMotionModel(lib, tp);
  testing::TempDir models;
  models.Write("bench.fsb", model::SerializeBundle(*m));
  const Stream poses = Repeat(lib.classes[1].trajectories[0], o.ticks * o.tick_period + 1.0);

  server::ServerOptions so;
  so.models_dir = models.path();
  so.scenes_dir = std::string(FORESIGHT_SOURCE_DIR) + "/scenes";
  so.listen = "127.0.0.1:0";
  so.max_sessions = std::max(8, o.max_timed);
  so.planning_threads = o.planning_threads;
  so.reflection = false;
  server::ForesightServer srv(so);
  srv.Start();
  if (!srv.LoadModels()) return 1;
  const std::string address = "127.0.0.1:" + std::to_string(srv.port());

  std::printf(
      "session_bench: model 4 synthetic classes, scene pr2_two_cups (K = 2 tasks), "
      "planner %d waypoints x %d iterations x %d rollouts, %u cores\n",
      o.waypoints, o.iterations, o.rollouts, std::thread::hardware_concurrency());
  {  // warm-up: the server's scene cache, the connection
    RemoteRun warm(o, address);
    for (int i = 0; i < 5; ++i) (void)warm.Step(i, poses);
  }
  // Both runs step in lockstep, so load from elsewhere on the machine hits them alike. The
  // server still finishes a tick's delivery after the client has read it, which would slow
  // whichever run comes next: the order alternates and each step is followed by a short pause.
  std::vector<double> local, remote;
  {
    LocalRun l(o, m);
    RemoteRun r(o, address);
    const auto pause = [] { std::this_thread::sleep_for(std::chrono::milliseconds(2)); };
    for (int i = 0; i < o.ticks; ++i) {
      if (i % 2 == 0) {
        local.push_back(l.Step(i, poses));
        pause();
        remote.push_back(r.Step(i, poses));
      } else {
        remote.push_back(r.Step(i, poses));
        pause();
        local.push_back(l.Step(i, poses));
      }
      pause();
    }
  }
  const double lm = common::Percentile(local, 0.5), rm = common::Percentile(remote, 0.5);
  std::printf("tick latency over %d ticks:   median      p99\n", o.ticks);
  std::printf("  in process (AddPose+Tick)  %7.2f ms %7.2f ms\n", lm,
              common::Percentile(local, 0.99));
  std::printf("  gRPC loopback (send..read) %7.2f ms %7.2f ms\n", rm,
              common::Percentile(remote, 0.99));
  std::printf("  overhead: median %+.2f ms, ratio %.3f\n", rm - lm, lm > 0 ? rm / lm : 0.0);

  std::printf("timed sessions at %.0f ticks/s for %.1f s each (latency = due to ready):\n",
              1.0 / o.tick_period, o.timed_seconds);
  int held = 0;
  for (int n = 1; n <= o.max_timed; n = n < 4 ? n + 1 : n + n / 2) {
    const TimedResult r = Timed(o, address, poses, n);
    const double p99 = common::Percentile(r.latency_ms, 0.99);
    const bool ok = r.failed == 0 && p99 <= o.budget_ms && r.overruns == 0;
    std::printf(
        "  N=%3d  ticks=%5zu  median=%6.2f ms  p99=%7.2f ms  overruns=%llu  skipped=%llu%s\n", n,
        r.latency_ms.size(), common::Percentile(r.latency_ms, 0.5), p99,
        static_cast<unsigned long long>(r.overruns), static_cast<unsigned long long>(r.skipped),
        ok ? "" : "  (over budget)");
    if (!ok) break;
    held = n;
  }
  std::printf("capacity: %d concurrent timed sessions with p99 <= %.0f ms and no overrun\n", held,
              o.budget_ms);
  srv.Shutdown();
  (void)srv.Wait();
  return 0;
}

}  // namespace
}  // namespace foresight

int main(int argc, char** argv) {
  try {
    return foresight::Main(argc, argv);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "session_bench: %s\n", e.what());
    return 1;
  }
}
