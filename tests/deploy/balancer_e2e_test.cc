// Three foresight-server replicas sharing one models directory behind Debian's nginx running the
// shipped configuration (deploy/nginx/), every call made through the balancer: sessions spread
// over the replicas, uploads reach every replica, and clients ride out replicas that are missing,
// killed or draining.
#include <gmock/gmock.h>
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>
#include <signal.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <filesystem>
#include <functional>
#include <memory>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "foresight/v1/model_service.grpc.pb.h"
#include "foresight/v1/planning_service.grpc.pb.h"
#include "tests/client/replay_testing.h"
#include "tests/deploy/nginx_process.h"
#include "tests/server/server_process.h"
#include "tests/testing/temp_dir.h"

namespace foresight {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;
using testing::NginxProcess;
using testing::ServerProcess;
using testing::TempDir;
using HealthStatus = grpc::health::v1::HealthCheckResponse;

constexpr int kReplicas = 3;
constexpr char kModel[] = "small";

// Generous bounds for a loaded 2-core CI machine; the product's own figures are recorded as test
// properties and measured by bench/balancer_bench.sh.
constexpr std::chrono::seconds kWaitLimit{30};

bool WaitFor(const std::function<bool()>& done, std::chrono::seconds limit,
             double* seconds = nullptr) {
  const auto start = std::chrono::steady_clock::now();
  for (;;) {
    if (done()) {
      if (seconds) {
        *seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
      }
      return true;
    }
    if (std::chrono::steady_clock::now() - start > limit) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
}

int Count(const std::string& text, const std::string& what) {
  int n = 0;
  for (size_t at = text.find(what); at != std::string::npos; at = text.find(what, at + 1)) ++n;
  return n;
}

// A small model and a held-out motion, made with the CLI once per test program.
class Fixture {
 public:
  static Fixture& Get() {
    static Fixture* f = new Fixture;
    return *f;
  }
  const testing::CliRun& setup() const { return setup_; }
  std::string motion() const { return dir_.File("held/raw/motion_001.csv"); }
  std::string bundle() const { return dir_.File("small.fsb"); }

 private:
  Fixture() {
    setup_ = testing::Foresight("synth --out " + dir_.File("train") +
                                " --classes 3 --per-class 4 --seed 11");
    if (setup_.exit_code != 0) return;
    setup_ =
        testing::Foresight("train --library " + dir_.File("train/compound") + " --out " + bundle() +
                           " --components 2 --seed 1 --voxel-size 0.1 --surface-step 0.05 "
                           "--threads 2");
    if (setup_.exit_code != 0) return;
    setup_ = testing::Foresight("synth --out " + dir_.File("held") +
                                " --classes 3 --per-class 1 --seed 12");
  }
  TempDir dir_;
  testing::CliRun setup_;
};

// Three replicas on one models directory (holding the small model) and nginx in front.
class Balanced : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_EQ(Fixture::Get().setup().exit_code, 0) << Fixture::Get().setup().out;
    fs::copy_file(Fixture::Get().bundle(), models_.File(std::string(kModel) + ".fsb"));
    std::vector<std::string> addresses;
    for (int i = 0; i < kReplicas; ++i) {
      replicas_.push_back(std::make_unique<ServerProcess>(
          models_.path(), std::vector<std::string>{"--max-sessions", "16", "--scenes",
                                                   FORESIGHT_SOURCE_DIR "/scenes"}));
      ASSERT_TRUE(replicas_.back()->started()) << replicas_.back()->log();
      addresses.push_back(replicas_.back()->address());
    }
    for (auto& r : replicas_) ASSERT_TRUE(r->WaitServing()) << r->log();
    nginx_ = std::make_unique<NginxProcess>(addresses);
    ASSERT_TRUE(nginx_->started()) << nginx_->log();
  }

  // Every replica's log, for failure messages.
  std::string Logs() const {
    std::string all = nginx_ ? "--- nginx:\n" + nginx_->log() : "";
    for (size_t i = 0; i < replicas_.size(); ++i) {
      all += "\n--- replica " + std::to_string(i) + ":\n" + replicas_[i]->log();
    }
    return all;
  }

  TempDir models_;
  std::vector<std::unique_ptr<ServerProcess>> replicas_;
  std::unique_ptr<NginxProcess> nginx_;
};

// An open session through `channel` (client-ticked, so it costs nothing while it waits).
struct OpenSession {
  grpc::ClientContext context;
  std::unique_ptr<grpc::ClientReaderWriter<v1::SessionRequest, v1::SessionResponse>> stream;
  v1::SessionResponse first;
};

std::unique_ptr<OpenSession> Open(v1::PlanningService::Stub* stub) {
  auto s = std::make_unique<OpenSession>();
  s->stream = stub->Session(&s->context);
  v1::SessionRequest r;
  v1::SessionStart* start = r.mutable_start();
  start->set_model_id(kModel);
  start->set_scene_id("pr2_two_cups");
  start->set_tick_mode(v1::TICK_MODE_CLIENT);
  start->mutable_planner()->set_waypoints(8);
  start->mutable_planner()->set_iterations(1);
  start->mutable_planner()->set_rollouts(2);
  if (!s->stream->Write(r) || !s->stream->Read(&s->first)) s->first.Clear();
  return s;
}

TEST_F(Balanced, ThirtySessionsSpreadOverTheThreeReplicas) {
  auto channel = nginx_->NewChannel();
  auto stub = v1::PlanningService::NewStub(channel);
  std::vector<std::unique_ptr<OpenSession>> sessions;
  for (int i = 0; i < 30; ++i) {
    sessions.push_back(Open(stub.get()));
    ASSERT_TRUE(sessions.back()->first.has_started()) << "session " << i << "\n" << Logs();
  }
  // Each replica logs a session right after it has sent `started`: wait for the last lines.
  std::array<int, kReplicas> per{};
  const auto all_logged = [&] {
    for (int i = 0; i < kReplicas; ++i) {
      per[static_cast<size_t>(i)] =
          Count(replicas_[static_cast<size_t>(i)]->log(), "event=session_started");
    }
    return per[0] + per[1] + per[2] == 30;
  };
  EXPECT_TRUE(WaitFor(all_logged, kWaitLimit)) << Logs();
  for (int i = 0; i < kReplicas; ++i) {
    ::testing::Test::RecordProperty("sessions_replica_" + std::to_string(i),
                                    per[static_cast<size_t>(i)]);
  }
  for (int n : per) {
    EXPECT_GE(n, 6) << Logs();
    EXPECT_LE(n, 14) << Logs();
  }
  for (auto& s : sessions) {
    s->stream->WritesDone();
    v1::SessionResponse r;
    while (s->stream->Read(&r)) {
    }
    EXPECT_TRUE(s->stream->Finish().ok());
  }
}

TEST_F(Balanced, AModelUploadedThroughTheBalancerAppearsOnEveryReplica) {
  auto stub = v1::ModelService::NewStub(nginx_->NewChannel());
  v1::UploadModelRequest req;
  req.set_model_id("uploaded");
  req.set_bundle(testing::Slurp(Fixture::Get().bundle()));
  v1::UploadModelResponse resp;
  grpc::ClientContext ctx;
  ASSERT_TRUE(stub->UploadModel(&ctx, req, &resp).ok()) << Logs();
  // Asked of each replica directly: the one that stored it and the two that read the directory.
  const auto holds = [](ServerProcess& replica) {
    auto s = v1::ModelService::NewStub(replica.channel());
    grpc::ClientContext c;
    v1::GetModelRequest g;
    g.set_model_id("uploaded");
    v1::GetModelResponse m;
    return s->GetModel(&c, g, &m).ok();
  };
  double seconds = 0.0;
  ASSERT_TRUE(WaitFor(
      [&] {
        return std::all_of(replicas_.begin(), replicas_.end(),
                           [&](const std::unique_ptr<ServerProcess>& r) { return holds(*r); });
      },
      kWaitLimit, &seconds))
      << Logs();
  ::testing::Test::RecordProperty("upload_visible_on_all_seconds", std::to_string(seconds));
  // And through the balancer, a second upload of the id is refused whichever replica takes it.
  grpc::ClientContext again;
  EXPECT_EQ(stub->UploadModel(&again, req, &resp).error_code(), grpc::StatusCode::ALREADY_EXISTS);

  // The other calls through the balancer: health, list, get, delete (seen by every replica).
  auto health = grpc::health::v1::Health::NewStub(nginx_->NewChannel());
  grpc::ClientContext hc;
  grpc::health::v1::HealthCheckRequest hreq;
  grpc::health::v1::HealthCheckResponse hresp;
  ASSERT_TRUE(health->Check(&hc, hreq, &hresp).ok());
  EXPECT_EQ(hresp.status(), HealthStatus::SERVING);
  grpc::ClientContext lc;
  v1::ListModelsResponse list;
  ASSERT_TRUE(stub->ListModels(&lc, v1::ListModelsRequest{}, &list).ok());
  EXPECT_EQ(list.models_size(), 2);
  grpc::ClientContext gc;
  v1::GetModelRequest get;
  get.set_model_id("uploaded");
  v1::GetModelResponse got;
  ASSERT_TRUE(stub->GetModel(&gc, get, &got).ok());
  EXPECT_EQ(got.model().model_id(), "uploaded");
  grpc::ClientContext dc;
  v1::DeleteModelRequest del;
  del.set_model_id("uploaded");
  v1::DeleteModelResponse deleted;
  ASSERT_TRUE(stub->DeleteModel(&dc, del, &deleted).ok());
  EXPECT_TRUE(WaitFor(
      [&] {
        return std::none_of(replicas_.begin(), replicas_.end(),
                            [&](const std::unique_ptr<ServerProcess>& r) { return holds(*r); });
      },
      kWaitLimit))
      << Logs();
}

// A `foresight replay` child process (its output in a log file), for tests that act on the
// servers while it runs.
class ReplayProcess {
 public:
  ReplayProcess(const std::string& server, const std::string& out, const std::string& extra)
      : out_(out) {
    std::vector<std::string> args = {"replay",
                                     "--server",
                                     server,
                                     "--model",
                                     kModel,
                                     "--motion",
                                     Fixture::Get().motion(),
                                     "--scene",
                                     "pr2_two_cups",
                                     "--scenes-dir",
                                     std::string(FORESIGHT_SOURCE_DIR) + "/scenes",
                                     "--out",
                                     out,
                                     "--no-report",
                                     "--tries",
                                     "12",
                                     "--backoff",
                                     "0.1"};
    std::istringstream words(extra);
    for (std::string w; words >> w;) args.push_back(w);
    pid_ = testing::Spawn(FORESIGHT_CLI, args, log_.File("replay.log"));
  }
  ~ReplayProcess() {
    if (pid_ > 0) {
      kill(pid_, SIGKILL);
      testing::WaitExit(pid_, std::chrono::seconds(10));
    }
  }
  // Waits for the exit (bounded); -1 when it did not exit normally in time.
  int Wait() {
    const testing::ProcessExit e = testing::WaitExit(pid_, std::chrono::minutes(4));
    if (e.exited || e.signal != 0) pid_ = -1;
    return e.exited ? e.code : -1;
  }
  std::string log() const { return testing::ReadFile(log_.File("replay.log")); }
  // Ticks written so far (complete lines: the file is being written while this reads it).
  size_t ticks_so_far() const {
    const std::string text = testing::ReadFile(out_ + "/ticks.jsonl");
    return static_cast<size_t>(std::count(text.begin(), text.end(), '\n'));
  }
  // Every tick, once the replay has exited.
  std::vector<nlohmann::json> ticks() const {
    return testing::ReadJsonLines(out_ + "/ticks.jsonl");
  }
  nlohmann::json summary() const {
    return nlohmann::json::parse(testing::Slurp(out_ + "/summary.json"));
  }

 private:
  TempDir log_;
  std::string out_;
  pid_t pid_ = -1;
};

// The replay settings of the resume tests: client-ticked (deterministic), ticks slow enough that
// a replica can be stopped in the middle of the motion.
constexpr char kSlowReplay[] =
    "--speed max --waypoints 24 --iterations 40 --rollouts 8 --tick-period 0.1 --tail 1 --quiet";

TEST_F(Balanced, AReplicaKilledMidReplayIsResumedOnAnotherAndTheTicksMatchAnUnbrokenRun) {
  TempDir out;
  // The reference: the same replay, uninterrupted, straight to one replica.
  ReplayProcess reference(replicas_[2]->address(), out.File("reference"), kSlowReplay);
  ASSERT_EQ(reference.Wait(), 0) << reference.log();
  const std::vector<nlohmann::json> want = reference.ticks();
  ASSERT_GE(want.size(), 10u);

  std::array<int, kReplicas> before{};
  for (int i = 0; i < kReplicas; ++i) {
    before[static_cast<size_t>(i)] =
        Count(replicas_[static_cast<size_t>(i)]->log(), "event=session_started");
  }
  ReplayProcess replay(nginx_->address(), out.File("balanced"), kSlowReplay);
  // Kill the replica holding the session once a few ticks have come back.
  ASSERT_TRUE(WaitFor([&] { return replay.ticks_so_far() >= 3; }, kWaitLimit)) << replay.log();
  int holder = -1;
  for (int i = 0; i < kReplicas; ++i) {
    if (Count(replicas_[static_cast<size_t>(i)]->log(), "event=session_started") >
        before[static_cast<size_t>(i)]) {
      holder = i;
    }
  }
  ASSERT_GE(holder, 0) << Logs();
  replicas_[static_cast<size_t>(holder)]->Kill();
  ASSERT_EQ(replay.Wait(), 0) << replay.log() << Logs();

  const std::vector<nlohmann::json> got = replay.ticks();
  ASSERT_EQ(got.size(), want.size()) << replay.log();
  for (size_t i = 0; i < got.size(); ++i) {
    const nlohmann::json& g = got[i]["tick"];
    const nlohmann::json& w = want[i]["tick"];
    ASSERT_EQ(g["tick"], w["tick"]) << "tick " << i;
    ASSERT_EQ(g["class_probabilities"].size(), w["class_probabilities"].size());
    for (size_t m = 0; m < g["class_probabilities"].size(); ++m) {
      EXPECT_NEAR(g["class_probabilities"][m].get<double>(),
                  w["class_probabilities"][m].get<double>(), 1e-12)
          << "tick " << i << " class " << m;
    }
  }
  const nlohmann::json summary = replay.summary();
  EXPECT_EQ(summary["resumes"], 1);
  EXPECT_EQ(summary["status"], "OK");
  ASSERT_EQ(summary["resume_gaps_s"].size(), 1u);
  ::testing::Test::RecordProperty("kill_to_resumed_start_seconds",
                                  std::to_string(summary["resume_gaps_s"][0].get<double>()));
  EXPECT_THAT(replay.log(), HasSubstr("resuming with"));
}

TEST_F(Balanced, ASigtermedReplicaDrainsItsSessionsOntoTheOthers) {
  TempDir out;
  constexpr int kSessions = 6;
  std::vector<std::unique_ptr<ReplayProcess>> replays;
  replays.reserve(kSessions);
  for (int i = 0; i < kSessions; ++i) {
    replays.push_back(std::make_unique<ReplayProcess>(
        nginx_->address(), out.File("r" + std::to_string(i)),
        "--speed 1 --waypoints 12 --iterations 3 --rollouts 4 --tick-period 0.1 --tail 4 --quiet"));
  }
  // Every session started and ticking, two per replica.
  ASSERT_TRUE(WaitFor(
      [&] {
        return std::all_of(
            replays.begin(), replays.end(),
            [](const std::unique_ptr<ReplayProcess>& r) { return r->ticks_so_far() >= 2; });
      },
      kWaitLimit))
      << Logs();
  const int drained = Count(replicas_[0]->log(), "event=session_started");
  ASSERT_GE(drained, 1) << Logs();
  const testing::ProcessExit e = replicas_[0]->Terminate(std::chrono::seconds(10));
  EXPECT_TRUE(e.exited && e.code == 0) << replicas_[0]->log();
  EXPECT_EQ(Count(replicas_[0]->log(), "event=session_handed_off"), drained) << Logs();
  int resumed = 0;
  for (auto& r : replays) {
    ASSERT_EQ(r->Wait(), 0) << r->log();
    resumed += r->summary()["resumes"].get<int>();
  }
  EXPECT_EQ(resumed, drained);
  // The drained sessions went on on the other two replicas, seeded with their history.
  EXPECT_EQ(Count(replicas_[1]->log(), "resumes=s-") + Count(replicas_[2]->log(), "resumes=s-"),
            drained)
      << Logs();
}

TEST_F(Balanced, ASessionsOccupancyIsServedOnItsStreamThroughTheBalancer) {
  auto stub = v1::PlanningService::NewStub(nginx_->NewChannel());
  std::unique_ptr<OpenSession> s = Open(stub.get());
  ASSERT_TRUE(s->first.has_started()) << Logs();
  v1::SessionRequest r;
  r.mutable_tick()->set_time(0.0);
  ASSERT_TRUE(s->stream->Write(r));
  v1::SessionRequest ask;
  ask.mutable_octomap()->set_format(v1::OCTOMAP_FORMAT_BINARY);
  ASSERT_TRUE(s->stream->Write(ask));
  v1::SessionResponse m;
  bool got = false;
  while (!got && s->stream->Read(&m)) got = m.has_octomap();
  ASSERT_TRUE(got) << Logs();
  EXPECT_EQ(m.octomap().tick(), 1u);
  EXPECT_FALSE(m.octomap().octomap().empty());
  s->stream->WritesDone();
  while (s->stream->Read(&m)) {
  }
  EXPECT_TRUE(s->stream->Finish().ok());
}

TEST(BalancerWithoutReplicas, CallsAreUnavailableAndReplayRetriesUntilOneComesUp) {
  ASSERT_EQ(Fixture::Get().setup().exit_code, 0) << Fixture::Get().setup().out;
  const int port = testing::FreePort();
  const std::string replica = "127.0.0.1:" + std::to_string(port);
  NginxProcess nginx({replica});
  ASSERT_TRUE(nginx.started()) << nginx.log();

  auto stub = v1::ModelService::NewStub(nginx.NewChannel());
  grpc::ClientContext ctx;
  v1::ListModelsResponse resp;
  const grpc::Status status = stub->ListModels(&ctx, v1::ListModelsRequest{}, &resp);
  EXPECT_EQ(status.error_code(), grpc::StatusCode::UNAVAILABLE) << status.error_message();
  EXPECT_THAT(status.error_message(), HasSubstr("no foresight replica is reachable"));

  // A replay that gives up: exit 3 after its tries, each announced.
  TempDir out;
  const std::string replay = "replay --server " + nginx.address() + " --model " + kModel +
                             " --motion " + Fixture::Get().motion() +
                             " --scene pr2_two_cups --scenes-dir " FORESIGHT_SOURCE_DIR
                             "/scenes --speed max --waypoints 8 --iterations 2 --rollouts 2 "
                             "--tick-period 0.2 --tail 0 --no-report --quiet";
  const testing::CliRun gave_up =
      testing::Foresight(replay + " --out " + out.File("a") + " --tries 3 --backoff 0.05");
  EXPECT_EQ(gave_up.exit_code, 3) << gave_up.out;
  EXPECT_THAT(gave_up.out, HasSubstr("try 3/3"));

  // A replay that outlasts the outage: a replica comes up while it backs off.
  TempDir models;
  fs::copy_file(Fixture::Get().bundle(), models.File(std::string(kModel) + ".fsb"));
  std::unique_ptr<ServerProcess> late;
  std::thread starter([&] {
    std::this_thread::sleep_for(std::chrono::milliseconds(500));
    late = std::make_unique<ServerProcess>(
        models.path(), std::vector<std::string>{"--scenes", FORESIGHT_SOURCE_DIR "/scenes"},
        replica);
  });
  const testing::CliRun waited =
      testing::Foresight(replay + " --out " + out.File("b") + " --tries 12 --backoff 0.25");
  starter.join();
  EXPECT_EQ(waited.exit_code, 0) << waited.out << (late ? late->log() : "");
  EXPECT_THAT(waited.out, HasSubstr("unavailable"));
  EXPECT_TRUE(fs::exists(out.File("b/ticks.jsonl")));
}

}  // namespace
}  // namespace foresight
