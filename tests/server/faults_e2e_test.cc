// Fault tests against the real foresight-server process: SIGKILL in the middle of uploads and
// trainings (the store stays consistent and the restarted server cleans up), a full disk during
// an upload (a clean error, the server goes on), a client that never reads its ticks (the
// server's memory stays flat) and SIGTERM with a full house of sessions (exit 0).
#include <gmock/gmock.h>
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>
#include <sys/mount.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <memory>
#include <mutex>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "core/model/bundle.h"
#include "core/model/training.h"
#include "core/motion/synth.h"
#include "foresight/v1/model_service.grpc.pb.h"
#include "foresight/v1/planning_service.grpc.pb.h"
#include "tests/server/server_process.h"
#include "tests/testing/run_command.h"
#include "tests/testing/temp_dir.h"

namespace foresight {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;
using ::testing::Not;
using testing::ServerProcess;
using testing::TempDir;

constexpr char kModelService[] = "foresight.v1.ModelService";
constexpr char kPlanningService[] = "foresight.v1.PlanningService";
constexpr auto kCallLimit = std::chrono::seconds(60);

// A small synthetic library and a bundle trained on it, once per test program.
struct Synthetic {
  motion::MotionLibrary library;
  std::string bundle;
};

const Synthetic& Shared() {
  static const Synthetic* s = [] {
    auto* out = new Synthetic;
    motion::SynthParams sp;
    sp.classes = 2;
    sp.per_class = 4;
    sp.seed = 11;
    out->library = motion::SynthesizeLibrary(sp);
    model::TrainingParams tp;
    tp.gmm.components = 2;
    tp.samples_per_trajectory = 30;
    tp.regression_samples = 20;
    tp.grid.voxel_size = 0.1;
    tp.swept.surface_step = 0.05;
    out->bundle = model::SerializeBundle(*model::TrainMotionModel(out->library, tp));
    return out;
  }();
  return *s;
}

std::chrono::system_clock::time_point Deadline() {
  return std::chrono::system_clock::now() + kCallLimit;
}

grpc::Status Upload(const std::shared_ptr<grpc::Channel>& channel, const std::string& id,
                    const std::string& bundle) {
  auto stub = v1::ModelService::NewStub(channel);
  grpc::ClientContext ctx;
  ctx.set_deadline(Deadline());
  v1::UploadModelRequest req;
  req.set_model_id(id);
  req.set_bundle(bundle);
  v1::UploadModelResponse resp;
  return stub->UploadModel(&ctx, req, &resp);
}

std::set<std::string> ListedIds(const std::shared_ptr<grpc::Channel>& channel) {
  auto stub = v1::ModelService::NewStub(channel);
  grpc::ClientContext ctx;
  ctx.set_deadline(Deadline());
  v1::ListModelsResponse resp;
  std::set<std::string> ids;
  if (stub->ListModels(&ctx, v1::ListModelsRequest(), &resp).ok()) {
    for (const v1::Model& m : resp.models()) ids.insert(m.model_id());
  }
  return ids;
}

// The files of a models directory: bundles by id, and everything else (temporaries).
struct StoreFiles {
  std::set<std::string> bundles;
  std::vector<std::string> others;
};

StoreFiles ListStore(const std::string& dir) {
  StoreFiles f;
  for (const fs::directory_entry& e : fs::directory_iterator(dir)) {
    const std::string name = e.path().filename().string();
    if (e.path().extension() == ".fsb" && name.front() != '.') {
      f.bundles.insert(e.path().stem().string());
    } else {
      f.others.push_back(name);
    }
  }
  return f;
}

// Streams a TrainModel of the shared library (fast settings) until the stream ends.
void Train(const std::shared_ptr<grpc::Channel>& channel, const std::string& id) {
  auto stub = v1::ModelService::NewStub(channel);
  grpc::ClientContext ctx;
  ctx.set_deadline(Deadline());
  auto stream = stub->TrainModel(&ctx);
  v1::TrainModelRequest start;
  start.mutable_start()->set_model_id(id);
  const motion::MotionLibrary& lib = Shared().library;
  for (const motion::MotionClass& c : lib.classes) start.mutable_start()->add_class_names(c.name);
  start.mutable_start()->mutable_options()->set_components(2);
  if (!stream->Write(start)) return;
  for (size_t c = 0; c < lib.classes.size(); ++c) {
    for (const motion::Trajectory& t : lib.classes[c].trajectories) {
      v1::TrainModelRequest r;
      r.mutable_trajectory()->set_class_index(static_cast<int>(c));
      for (Eigen::Index i = 0; i < t.q.cols(); ++i) {
        for (Eigen::Index d = 0; d < t.q.rows(); ++d)
          r.mutable_trajectory()->add_positions(t.q(d, i));
        if (t.timed) r.mutable_trajectory()->add_times(t.time(i));
      }
      if (!stream->Write(r)) break;
    }
  }
  stream->WritesDone();
  v1::TrainModelResponse resp;
  while (stream->Read(&resp)) {
  }
  (void)stream->Finish();
}

// SIGKILL while uploads and a training are in flight, at several moments; after each kill a
// restarted server loads exactly the complete bundles (every upload acknowledged before the kill
// among them) and skips nothing; the temporaries a kill leaves are deleted once stale.
TEST(FaultsE2e, SigkillDuringUploadsAndTrainingThenRestartLeavesAConsistentStore) {
  TempDir models;
  const std::string& bundle = Shared().bundle;
  std::set<std::string> acknowledged;
  for (int round = 0; round < 3; ++round) {
    {
      ServerProcess server(models.path(), {"--max-trainings", "1"});
      ASSERT_TRUE(server.WaitServing(kModelService)) << server.log();
      std::mutex mutex;
      std::vector<std::thread> clients;
      for (int i = 0; i < 4; ++i) {
        const std::string id = "r" + std::to_string(round) + "-u" + std::to_string(i);
        clients.emplace_back([&, id] {
          if (Upload(server.NewChannel(), id, bundle).ok()) {
            std::lock_guard<std::mutex> lock(mutex);
            acknowledged.insert(id);
          }
        });
      }
      clients.emplace_back([&] { Train(server.NewChannel(), "r" + std::to_string(round) + "-t"); });
      // Round 0 kills at once, round 1 after a moment, round 2 once an upload is acknowledged.
      if (round == 1) std::this_thread::sleep_for(std::chrono::milliseconds(30));
      for (int i = 0; round == 2 && i < 3000; ++i) {
        {
          std::lock_guard<std::mutex> lock(mutex);
          if (std::any_of(acknowledged.begin(), acknowledged.end(),
                          [](const std::string& id) { return id.rfind("r2-", 0) == 0; })) {
            break;
          }
        }
        std::this_thread::sleep_for(std::chrono::milliseconds(1));
      }
      server.Kill();
      for (std::thread& t : clients) t.join();
    }
    ServerProcess restarted(models.path());
    ASSERT_TRUE(restarted.WaitServing(kModelService)) << restarted.log();
    const StoreFiles files = ListStore(models.path());
    // What a kill leaves besides bundles is only temporaries, which no server loads (another
    // replica sharing the directory may still be writing a young one).
    for (const std::string& other : files.others) {
      EXPECT_THAT(other, ::testing::MatchesRegex("\\..*\\.fsb\\.tmp\\..*")) << "round " << round;
    }
    EXPECT_EQ(ListedIds(restarted.channel()), files.bundles) << "round " << round;
    for (const std::string& id : acknowledged) {
      EXPECT_EQ(files.bundles.count(id), 1u) << id << " was acknowledged but is not stored";
    }
    EXPECT_THAT(restarted.log(), Not(HasSubstr("event=model_skipped")));
    EXPECT_EQ(restarted.Terminate().code, 0) << restarted.log();
  }
  // Temporaries older than ModelStore::kStaleTemporaryAge are deleted by the next start.
  const StoreFiles left = ListStore(models.path());
  for (const std::string& other : left.others) {
    fs::last_write_time(models.File(other),
                        fs::file_time_type::clock::now() - std::chrono::minutes(10));
  }
  ServerProcess restarted(models.path());
  ASSERT_TRUE(restarted.WaitServing(kModelService)) << restarted.log();
  EXPECT_THAT(ListStore(models.path()).others, ::testing::IsEmpty());
  EXPECT_EQ(ListedIds(restarted.channel()), left.bundles);
  EXPECT_EQ(restarted.Terminate().code, 0) << restarted.log();
}

// A tmpfs smaller than a bundle as the models directory: the upload fails with a clear error,
// leaves no partial file, and the server goes on serving.
class TmpfsDir {
 public:
  explicit TmpfsDir(size_t bytes) {
    const std::string options = "size=" + std::to_string(bytes);
    mounted_ = mount("tmpfs", dir_.path().c_str(), "tmpfs", 0, options.c_str()) == 0;
  }
  ~TmpfsDir() {
    if (mounted_) umount2(dir_.path().c_str(), MNT_DETACH);
  }
  TmpfsDir(const TmpfsDir&) = delete;
  TmpfsDir& operator=(const TmpfsDir&) = delete;
  bool mounted() const { return mounted_; }
  const std::string& path() const { return dir_.path(); }

 private:
  TempDir dir_;
  bool mounted_ = false;
};

TEST(FaultsE2e, FullDiskDuringAnUploadIsACleanErrorAndTheServerGoesOn) {
  const std::string& bundle = Shared().bundle;
  ASSERT_GT(bundle.size(), 16u * 1024u);  // a tmpfs holds whole 4 KiB pages
  TmpfsDir disk(bundle.size() / 2);
  if (!disk.mounted()) {
    if (getuid() != 0) GTEST_SKIP() << "mounting a tmpfs needs root (CI runs as root)";
    FAIL() << "cannot mount a tmpfs as root";
  }
  ServerProcess server(disk.path());
  ASSERT_TRUE(server.WaitServing(kModelService)) << server.log();
  const grpc::Status s = Upload(server.channel(), "too-big", bundle);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INTERNAL) << s.error_message();
  EXPECT_THAT(s.error_message(), Not(HasSubstr("bundle:")));  // a storage error, not bad input
  const StoreFiles files = ListStore(disk.path());
  EXPECT_TRUE(files.bundles.empty());
  EXPECT_THAT(files.others, ::testing::IsEmpty());
  EXPECT_EQ(server.Health(kModelService), grpc::health::v1::HealthCheckResponse::SERVING);
  EXPECT_TRUE(ListedIds(server.channel()).empty());
  EXPECT_THAT(server.log(), HasSubstr("event=store_failed"));
  EXPECT_EQ(server.Terminate().code, 0) << server.log();
}

v1::SessionStart TimedStart() {
  v1::SessionStart s;
  s.set_model_id("m");
  s.set_scene_id("pr2_two_cups");
  s.set_tick_mode(v1::TICK_MODE_TIMED);
  s.set_tick_period(0.1);
  s.set_seed(3);
  s.mutable_planner()->set_waypoints(24);
  s.mutable_planner()->set_iterations(3);
  s.mutable_planner()->set_rollouts(4);
  return s;
}

// One raw planning stream: start, then poses from the shared library's first motion.
struct RawSession {
  explicit RawSession(const std::shared_ptr<grpc::Channel>& channel)
      : stub(v1::PlanningService::NewStub(channel)) {
    ctx.set_deadline(Deadline());
    stream = stub->Session(&ctx);
  }
  bool Start() {
    v1::SessionRequest r;
    *r.mutable_start() = TimedStart();
    v1::SessionResponse first;
    return stream->Write(r) && stream->Read(&first) && first.has_started();
  }
  bool Pose(double time, int index) {
    const motion::Trajectory& t = Shared().library.classes[0].trajectories[0];
    v1::SessionRequest r;
    r.mutable_pose()->set_time(time);
    const Eigen::Index col = index % t.q.cols();
    for (Eigen::Index d = 0; d < t.q.rows(); ++d) r.mutable_pose()->add_positions(t.q(d, col));
    return stream->Write(r);
  }
  std::unique_ptr<v1::PlanningService::Stub> stub;
  grpc::ClientContext ctx;
  std::unique_ptr<grpc::ClientReaderWriter<v1::SessionRequest, v1::SessionResponse>> stream;
};

// Resident set of a process, KiB (VmRSS), 0 when unknown.
long RssKib(pid_t pid) {
  std::ifstream in("/proc/" + std::to_string(pid) + "/status");
  std::string key;
  while (in >> key) {
    if (key == "VmRSS:") {
      long kib = 0;
      in >> kib;
      return kib;
    }
  }
  return 0;
}

// A TIMED session whose client sends poses at 30 Hz and never reads a tick: the server keeps
// only the latest tick for it (latest-wins), so its memory stops growing once warm.
TEST(FaultsE2e, ClientThatNeverReadsLeavesTheServersMemoryFlat) {
  TempDir models;
  models.Write("m.fsb", Shared().bundle);
#if defined(__SANITIZE_ADDRESS__)
  // AddressSanitizer keeps freed memory in a quarantine (256 MiB by default), which a server that
  // frees every tick fills: without it the server's RSS measures what the server holds.
  const char* asan = std::getenv("ASAN_OPTIONS");
  const std::string before = asan != nullptr ? asan : "";
  ASSERT_EQ(setenv("ASAN_OPTIONS", (before + ":quarantine_size_mb=0").c_str(), 1), 0);
#endif
  ServerProcess server(models.path());
#if defined(__SANITIZE_ADDRESS__)
  ASSERT_EQ(setenv("ASAN_OPTIONS", before.c_str(), 1), 0);  // the server has its copy
#endif
  ASSERT_TRUE(server.WaitServing(kPlanningService)) << server.log();
  RawSession session(server.NewChannel());
  ASSERT_TRUE(session.Start());
  const auto start = std::chrono::steady_clock::now();
  const auto elapsed = [&] {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  };
  constexpr double kWarmup = 5.0;
  constexpr double kRun = 25.0;
  long warm_rss = 0;
  long peak_after_warmup = 0;
  int poses = 0;
  while (elapsed() < kRun) {
    ASSERT_TRUE(session.Pose(poses / 30.0, poses)) << server.log();
    ++poses;
    if (elapsed() >= kWarmup) {
      const long rss = RssKib(server.pid());
      if (warm_rss == 0) warm_rss = rss;
      peak_after_warmup = std::max(peak_after_warmup, rss);
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(33));
  }
  ASSERT_GT(warm_rss, 0);
  RecordProperty("warm_rss_kib", std::to_string(warm_rss));
  RecordProperty("peak_rss_kib", std::to_string(peak_after_warmup));
  // 20 s at 10 Hz is 200 ticks: a queue of them (each holds an occupancy delta and plans) would
  // add megabytes; latest-wins adds none.
  EXPECT_LT(peak_after_warmup - warm_rss, warm_rss / 20 + 2048)
      << "RSS grew from " << warm_rss << " KiB to " << peak_after_warmup << " KiB";
  session.ctx.TryCancel();
  EXPECT_EQ(server.Terminate().code, 0) << server.log();
}

// SIGTERM with the session cap's 8 sessions live: every one ends UNAVAILABLE and the server exits
// 0 within its 5 s shutdown promise.
TEST(FaultsE2e, SigtermWithEightLiveSessionsExitsZero) {
  TempDir models;
  models.Write("m.fsb", Shared().bundle);
  ServerProcess server(models.path(), {"--max-sessions", "8"});
  ASSERT_TRUE(server.WaitServing(kPlanningService)) << server.log();
  std::vector<std::unique_ptr<RawSession>> sessions;
  for (int i = 0; i < 8; ++i) {
    sessions.push_back(std::make_unique<RawSession>(server.NewChannel()));
    ASSERT_TRUE(sessions.back()->Start()) << "session " << i << "\n" << server.log();
    ASSERT_TRUE(sessions.back()->Pose(0.0, 0));
  }
  v1::SessionResponse r;
  for (auto& s : sessions) ASSERT_TRUE(s->stream->Read(&r));  // every one is ticking
  const testing::ProcessExit e = server.Terminate(std::chrono::seconds(5));
  EXPECT_TRUE(e.exited) << "not exited within 5 s of SIGTERM\n" << server.log();
  EXPECT_EQ(e.code, 0) << server.log();
  RecordProperty("shutdown_seconds", std::to_string(e.seconds));
  for (auto& s : sessions) {
    while (s->stream->Read(&r)) {
    }
    EXPECT_EQ(s->stream->Finish().error_code(), grpc::StatusCode::UNAVAILABLE);
  }
}

}  // namespace
}  // namespace foresight
