// Unit tests of the server's pieces that need no network: the model store, the TrainModel
// request assembly and the worker pool.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <limits>
#include <mutex>
#include <random>
#include <set>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "core/model/bundle.h"
#include "core/model/classifier_config.h"
#include "core/model/training.h"
#include "core/motion/trajectory.h"
#include "core/planning/robot_description.h"
#include "core/planning/trajectory_cost.h"
#include "foresight/v1/model_service.grpc.pb.h"
#include "google/rpc/error_details.pb.h"
#include "google/rpc/status.pb.h"
#include "server/bidi_stream.h"
#include "server/call_counter.h"
#include "server/errors.h"
#include "server/log.h"
#include "server/model_store.h"
#include "server/scene_store.h"
#include "server/session_resume.h"
#include "server/session_settings.h"
#include "server/training_request.h"
#include "server/unary_call.h"
#include "server/worker_pool.h"
#include "tests/server/raw_call.h"
#include "tests/server/rpc_errors.h"
#include "tests/testing/temp_dir.h"

namespace foresight::server {
namespace {

namespace fs = std::filesystem;
using ::testing::ElementsAre;
using ::testing::HasSubstr;
using testing::TempDir;

// Two classes of noisy reaches (as in the e2e test), small enough to train in well under a second.
std::shared_ptr<const model::MotionModel> TinyModel() {
  static const std::shared_ptr<const model::MotionModel> m = [] {
    std::mt19937_64 rng(5);
    std::normal_distribution<double> noise(0.0, 0.01);
    motion::MotionLibrary lib;
    for (int c = 0; c < 2; ++c) {
      motion::MotionClass mc;
      mc.name = "c" + std::to_string(c);
      for (int n = 0; n < 4; ++n) {
        motion::Trajectory t;
        t.time = Eigen::VectorXd::LinSpaced(20, 0, 19);
        t.q.resize(12, 20);
        for (int i = 0; i < 20; ++i) {
          Eigen::VectorXd q(12);
          q << -0.18, -1.83, 0.76, 1.25, 0.1, 0.03, 0.0, 1.33, -0.18, -0.37, 0.1, 0.4;
          q(7) -= 0.04 * i;
          q(8) += (c == 0 ? 0.03 : -0.02) * i;
          for (int d = 0; d < 12; ++d) q(d) += noise(rng);
          t.q.col(i) = q;
        }
        mc.trajectories.push_back(t);
      }
      lib.classes.push_back(mc);
    }
    model::TrainingParams p;
    p.gmm.components = 2;
    p.samples_per_trajectory = 20;
    p.regression_samples = 10;
    p.grid.voxel_size = 0.1;
    p.swept.surface_step = 0.05;
    p.threads = 1;
    p.classifier.calibrate = false;
    return model::TrainMotionModel(lib, p);
  }();
  return m;
}

std::string ReadFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

std::vector<std::string> Fields(const grpc::Status& status) {
  std::vector<std::string> out;
  google::rpc::Status rich;
  if (!rich.ParseFromString(status.error_details())) return out;
  for (const auto& any : rich.details()) {
    google::rpc::BadRequest bad;
    if (any.UnpackTo(&bad)) {
      for (const auto& v : bad.field_violations()) out.push_back(v.field());
    }
  }
  return out;
}

TEST(ModelStore, IdsAreFileSafeNames) {
  EXPECT_TRUE(ModelStore::IsValidId("iros8"));
  EXPECT_TRUE(ModelStore::IsValidId("A.b_c-9"));
  EXPECT_FALSE(ModelStore::IsValidId(""));
  EXPECT_FALSE(ModelStore::IsValidId(".hidden"));
  EXPECT_FALSE(ModelStore::IsValidId("../up"));
  EXPECT_FALSE(ModelStore::IsValidId("a/b"));
  EXPECT_FALSE(ModelStore::IsValidId("with space"));
  EXPECT_FALSE(ModelStore::IsValidId(std::string(65, 'a')));
  EXPECT_TRUE(ModelStore::IsValidId(std::string(64, 'a')));
}

TEST(ModelStore, ContentIdDependsOnEveryByte) {
  const std::string a = ModelStore::ContentId("bundle bytes");
  EXPECT_THAT(a, ::testing::MatchesRegex("model-[0-9a-f]{16}"));
  EXPECT_EQ(a, ModelStore::ContentId("bundle bytes"));
  EXPECT_NE(a, ModelStore::ContentId("bundle bytez"));
  EXPECT_TRUE(ModelStore::IsValidId(a));
}

TEST(ModelStore, RefusesAMissingDirectory) {
  TempDir dir;
  EXPECT_THROW(ModelStore(dir.File("missing")), std::invalid_argument);
}

// Sets a file's modification time `age` into the past.
void Age(const std::string& path, std::chrono::seconds age) {
  fs::last_write_time(path, fs::file_time_type::clock::now() - age);
}

TEST(ModelStore, LoadAllSkipsCorruptBundlesAndCleansStaleTemporaries) {
  TempDir dir;
  model::WriteBundleFile(*TinyModel(), dir.File("good.fsb"));
  dir.Write("bad.fsb", "garbage");
  Age(dir.File("bad.fsb"), std::chrono::seconds(60));
  dir.Write(".x.fsb.tmp.99", "partial");
  Age(dir.File(".x.fsb.tmp.99"), ModelStore::kStaleTemporaryAge + std::chrono::seconds(1));
  // Another process sharing the directory is writing this one right now: it must survive.
  dir.Write(".y.fsb.tmp.1.AbC123", "being written");
  dir.Write("readme.md", "not a bundle");
  ModelStore store(dir.path());
  const LoadReport report = store.LoadAll();
  EXPECT_THAT(report.loaded, ElementsAre("good"));
  ASSERT_EQ(report.skipped.size(), 1u);
  EXPECT_EQ(report.skipped[0].path, dir.File("bad.fsb"));
  EXPECT_THAT(report.skipped[0].reason, HasSubstr("bad magic"));
  EXPECT_THAT(report.removed_temporaries, ElementsAre(dir.File(".x.fsb.tmp.99")));
  EXPECT_TRUE(fs::exists(dir.File(".y.fsb.tmp.1.AbC123")));
  ASSERT_TRUE(store.Find("good").has_value());
  EXPECT_EQ(store.Find("good")->bundle_size,
            static_cast<int64_t>(fs::file_size(dir.File("good.fsb"))));
  EXPECT_FALSE(store.Find("bad").has_value());
}

TEST(ModelStore, AddWritesTheFileAndRefusesTakenIds) {
  TempDir dir;
  dir.Write("skipped.fsb", "garbage");
  ModelStore store(dir.path());
  (void)store.LoadAll();
  const StoreResult added = store.Add("m1", TinyModel());
  ASSERT_EQ(added.status, StoreStatus::kOk) << added.message;
  EXPECT_EQ(added.model->path, dir.File("m1.fsb"));
  EXPECT_EQ(model::ReadBundleFile(dir.File("m1.fsb"))->num_classes(), 2);
  EXPECT_EQ(store.Add("m1", TinyModel()).status, StoreStatus::kAlreadyExists);
  // A file the store skipped is never overwritten.
  EXPECT_EQ(store.Add("skipped", TinyModel()).status, StoreStatus::kAlreadyExists);
  EXPECT_EQ(ReadFile(dir.File("skipped.fsb")), "garbage");
  EXPECT_EQ(store.size(), 1u);
}

TEST(ModelStore, RefreshSeesWhatAnotherStoreOnTheDirectoryAddsReplacesAndDeletes) {
  TempDir dir;
  ModelStore a(dir.path());
  ModelStore b(dir.path());
  (void)a.LoadAll();
  (void)b.LoadAll();
  ASSERT_EQ(a.Add("m1", TinyModel()).status, StoreStatus::kOk);
  EXPECT_FALSE(b.Contains("m1"));
  LoadReport r = b.Refresh();
  EXPECT_THAT(r.loaded, ElementsAre("m1"));
  ASSERT_TRUE(b.Find("m1").has_value());
  EXPECT_EQ(b.Find("m1")->bundle_size, a.Find("m1")->bundle_size);
  // Nothing changed: nothing is read again.
  r = b.Refresh();
  EXPECT_TRUE(r.loaded.empty() && r.removed.empty() && r.skipped.empty());
  // b still holds m1 when a deletes it: b's Remove finds the file gone (one delete wins).
  ASSERT_EQ(a.Remove("m1").status, StoreStatus::kOk);
  EXPECT_EQ(b.Remove("m1").status, StoreStatus::kNotFound);
  ASSERT_EQ(a.Add("m2", TinyModel()).status, StoreStatus::kOk);
  (void)b.Refresh();
  ASSERT_TRUE(b.Contains("m2"));
  const std::shared_ptr<const model::MotionModel> held = b.Find("m2")->model;
  // Replaced by a person (a different file under the same name): the new version is served.
  const std::string other = dir.File("other.fsb.part");
  model::WriteBundleFile(*TinyModel(), other);
  fs::rename(other, dir.File("m2.fsb"));
  r = b.Refresh();
  EXPECT_THAT(r.loaded, ElementsAre("m2"));
  EXPECT_NE(b.Find("m2")->model, held);
  fs::remove(dir.File("m2.fsb"));
  r = b.Refresh();
  EXPECT_THAT(r.removed, ElementsAre("m2"));
  EXPECT_EQ(b.size(), 0u);
  EXPECT_EQ(held->num_classes(), 2) << "a holder keeps its model";
}

TEST(ModelStore, AHalfCopiedBundleIsRetriedUntilWholeAndReportedOnce) {
  TempDir dir;
  ModelStore store(dir.path());
  (void)store.LoadAll();
  const std::string bytes = model::SerializeBundle(*TinyModel());
  // A copy in progress (young file): neither loaded nor reported yet.
  dir.Write("copied.fsb", bytes.substr(0, bytes.size() / 2));
  LoadReport r = store.Refresh();
  EXPECT_TRUE(r.loaded.empty());
  EXPECT_TRUE(r.skipped.empty());
  // Still broken long after: reported, once.
  Age(dir.File("copied.fsb"), std::chrono::seconds(30));
  r = store.Refresh();
  ASSERT_EQ(r.skipped.size(), 1u);
  EXPECT_EQ(r.skipped[0].path, dir.File("copied.fsb"));
  EXPECT_TRUE(store.Refresh().skipped.empty());
  EXPECT_FALSE(store.Contains("copied"));
  // The copy completes: loaded.
  dir.Write("copied.fsb", bytes);
  r = store.Refresh();
  EXPECT_THAT(r.loaded, ElementsAre("copied"));
  EXPECT_TRUE(store.Contains("copied"));
}

TEST(ModelStore, AnUnreadableDirectoryThrowsAndKeepsTheModelsHeld) {
  TempDir parent;
  const std::string path = parent.File("models");
  fs::create_directory(path);
  ModelStore store(path);
  ASSERT_EQ(store.Add("m", TinyModel()).status, StoreStatus::kOk);
  fs::rename(path, parent.File("elsewhere"));  // a lost mount, a moved directory
  EXPECT_THROW((void)store.Refresh(), std::runtime_error);
  EXPECT_TRUE(store.Contains("m"));
  fs::rename(parent.File("elsewhere"), path);
  const LoadReport r = store.Refresh();
  EXPECT_TRUE(r.removed.empty());
  EXPECT_TRUE(store.Contains("m"));
}

TEST(ModelStore, TwoStoresAddingOneIdOnOneDirectoryStoreItOnce) {
  // Two stores = two replicas: neither sees the other's in-flight write, so only the file system
  // can decide (RENAME_NOREPLACE / link). Different bundles, so a lost race that overwrote the
  // winner's file would show.
  TempDir dir;
  for (int round = 0; round < 20; ++round) {
    ModelStore a(dir.path());
    ModelStore b(dir.path());
    const std::string id = "same" + std::to_string(round);
    StoreResult ra;
    StoreResult rb;
    std::thread ta([&] { ra = a.Add(id, TinyModel()); });
    std::thread tb([&] { rb = b.Add(id, TinyModel()); });
    ta.join();
    tb.join();
    const int wins = (ra.status == StoreStatus::kOk) + (rb.status == StoreStatus::kOk);
    const int taken =
        (ra.status == StoreStatus::kAlreadyExists) + (rb.status == StoreStatus::kAlreadyExists);
    EXPECT_EQ(wins, 1) << ra.message << " / " << rb.message;
    EXPECT_EQ(taken, 1);
    EXPECT_EQ(model::ReadBundleFile(dir.File(id + ".fsb"))->num_classes(), 2);
  }
  // No temporary is left behind.
  for (const fs::directory_entry& e : fs::directory_iterator(dir.path())) {
    EXPECT_EQ(e.path().extension(), ".fsb") << e.path();
  }
}

TEST(Bundle, WriteNewBundleFileNeverReplaces) {
  TempDir dir;
  const std::string path = dir.File("x.fsb");
  dir.Write("x.fsb", "someone else's");
  EXPECT_EQ(model::WriteNewBundleFile(*TinyModel(), path), model::NewFileOutcome::kExists);
  EXPECT_EQ(ReadFile(path), "someone else's");
  EXPECT_EQ(model::WriteNewBundleFile(*TinyModel(), dir.File("y.fsb")),
            model::NewFileOutcome::kWritten);
  EXPECT_EQ(model::ReadBundleFile(dir.File("y.fsb"))->num_classes(), 2);
  EXPECT_EQ(std::distance(fs::directory_iterator(dir.path()), fs::directory_iterator()), 2);
}

v1::HumanPose Pose(double time, double value = 0.1) {
  v1::HumanPose p;
  p.set_time(time);
  for (int d = 0; d < 12; ++d) p.add_positions(value);
  return p;
}

TEST(SessionResume, TheKeyNamesModelContentAndScene) {
  const std::string key = ResumeKey("model-00000000000000aa", SceneIdentity("pr2_two_cups", ""));
  EXPECT_THAT(key, ::testing::MatchesRegex("[0-9a-f]{16}"));
  EXPECT_EQ(key, ResumeKey("model-00000000000000aa", SceneIdentity("pr2_two_cups", "")));
  EXPECT_NE(key, ResumeKey("model-00000000000000ab", SceneIdentity("pr2_two_cups", "")));
  EXPECT_NE(key, ResumeKey("model-00000000000000aa", SceneIdentity("other", "")));
  // Inline scenes are named by their text.
  EXPECT_EQ(SceneIdentity("", "{\"a\":1}"), SceneIdentity("", "{\"a\":1}"));
  EXPECT_NE(SceneIdentity("", "{\"a\":1}"), SceneIdentity("", "{\"a\":2}"));
  EXPECT_NE(ResumeKey("ab", "c"), ResumeKey("a", "bc"));
}

TEST(SessionResume, CheckRefusesOtherKeysLongHistoriesAndBadPoses) {
  const std::string key = ResumeKey("m", "id:s");
  v1::SessionResume r;
  r.set_resume_key(key);
  for (int i = 0; i < 5; ++i) *r.add_poses() = Pose(0.1 * i);
  EXPECT_TRUE(CheckResume(r, key, 5).ok());

  const grpc::Status cap = CheckResume(r, key, 4);
  EXPECT_EQ(cap.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
  EXPECT_EQ(testing::ErrorReason(cap), "RESUME_HISTORY_TOO_LONG");

  const grpc::Status other = CheckResume(r, ResumeKey("m", "id:other scene"), 5);
  EXPECT_EQ(other.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(testing::ViolationFields(other), ElementsAre("start.resume.resume_key"));

  v1::SessionResume bad = r;
  bad.mutable_poses(2)->set_positions(4, std::nan(""));
  EXPECT_THAT(testing::ViolationFields(CheckResume(bad, key, 5)),
              ElementsAre("start.resume.poses[2].positions[4]"));
  bad = r;
  bad.mutable_poses(3)->set_time(0.0);
  EXPECT_THAT(testing::ViolationFields(CheckResume(bad, key, 5)),
              ElementsAre("start.resume.poses[3].time"));
  bad = r;
  bad.mutable_poses(1)->add_positions(0.0);
  EXPECT_THAT(testing::ViolationFields(CheckResume(bad, key, 5)),
              ElementsAre("start.resume.poses[1].positions"));
}

TEST(SessionResume, TheEndStatusTellsWhatToResume) {
  const grpc::Status s = ResumableEnd(kSessionDraining, "draining", "s-1", "k", 17);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::UNAVAILABLE);
  EXPECT_EQ(testing::ErrorReason(s), "SESSION_DRAINING");
  const std::map<std::string, std::string> m = testing::ErrorMetadata(s);
  EXPECT_EQ(m.at("session_id"), "s-1");
  EXPECT_EQ(m.at("resume_key"), "k");
  EXPECT_EQ(m.at("ticks"), "17");
}

TEST(ModelStore, RemovedModelsLiveOnInTheirHolders) {
  TempDir dir;
  ModelStore store(dir.path());
  ASSERT_EQ(store.Add("m", TinyModel()).status, StoreStatus::kOk);
  const std::shared_ptr<const model::MotionModel> held = store.Find("m")->model;
  ASSERT_EQ(store.Remove("m").status, StoreStatus::kOk);
  EXPECT_FALSE(fs::exists(dir.File("m.fsb")));
  EXPECT_EQ(store.Remove("m").status, StoreStatus::kNotFound);
  EXPECT_EQ(held->num_classes(), 2);
}

TEST(ModelStore, ConcurrentAddsOfOneIdStoreItOnce) {
  TempDir dir;
  ModelStore store(dir.path());
  std::atomic<int> ok{0};
  std::atomic<int> taken{0};
  std::vector<std::thread> threads;
  threads.reserve(4);
  for (int i = 0; i < 4; ++i) {
    threads.emplace_back([&] {
      const StoreStatus s = store.Add("same", TinyModel()).status;
      if (s == StoreStatus::kOk) ++ok;
      if (s == StoreStatus::kAlreadyExists) ++taken;
    });
  }
  for (std::thread& t : threads) t.join();
  EXPECT_EQ(ok.load(), 1);
  EXPECT_EQ(taken.load(), 3);
}

v1::TrainModelStart Start() {
  v1::TrainModelStart s;
  s.add_class_names("a");
  s.add_class_names("b");
  s.mutable_options()->set_components(3);
  return s;
}

v1::TrainingTrajectory Traj(int class_index, int postures) {
  v1::TrainingTrajectory t;
  t.set_class_index(class_index);
  for (int n = 0; n < postures; ++n) {
    // Within every DoF's range of the human model (rArmTrans, DoF 10, within +-0.5 m).
    for (int d = 0; d < 12; ++d) t.add_positions(0.01 * n + 0.04 * d);
    t.add_times(0.1 * n);
  }
  return t;
}

TEST(TrainingRequest, FillsDefaultsAndBuildsTheLibrary) {
  TrainingRequest r(TrainingLimits{});
  ASSERT_TRUE(r.Start(Start()).ok());
  EXPECT_EQ(r.params().gmm.components, 3);
  EXPECT_EQ(r.params().samples_per_trajectory, 100);
  EXPECT_TRUE(r.params().auto_grid);
  EXPECT_DOUBLE_EQ(r.params().grid.voxel_size, 0.05);
  EXPECT_DOUBLE_EQ(r.params().swept.surface_step, 0.02);
  EXPECT_TRUE(r.params().classifier.calibrate) << "the RPC trains a calibrated classifier";
  ASSERT_TRUE(r.Add(Traj(0, 5)).ok());
  EXPECT_FALSE(r.Complete().ok());
  ASSERT_TRUE(r.Add(Traj(1, 4)).ok());
  // One trajectory in a class cannot be held out to calibrate the classifier.
  const grpc::Status single = r.Complete();
  EXPECT_EQ(single.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(single.error_message().find("needs at least 2 per class"), std::string::npos)
      << single.error_message();
  ASSERT_TRUE(r.Add(Traj(0, 5)).ok());
  ASSERT_TRUE(r.Add(Traj(1, 4)).ok());
  EXPECT_TRUE(r.Complete().ok());
  const motion::Trajectory& t = r.library().classes[0].trajectories[0];
  ASSERT_EQ(t.q.rows(), 12);
  ASSERT_EQ(t.q.cols(), 5);
  EXPECT_DOUBLE_EQ(t.q(3, 2), 0.02 + 0.04 * 3);  // posture-major positions[12 n + d] -> q(d, n)
  EXPECT_TRUE(t.timed);
  EXPECT_DOUBLE_EQ(t.time(4), 0.4);
  EXPECT_EQ(r.postures(), 18);
}

TEST(TrainingRequest, TakesTheClassifierChoicesOfTheCli) {
  TrainingRequest defaults(TrainingLimits{});
  ASSERT_TRUE(defaults.Start(Start()).ok());
  const model::ClassifierConfig cli;  // what `foresight train` starts from
  EXPECT_EQ(defaults.params().classifier.relative_dofs, cli.relative_dofs);
  EXPECT_DOUBLE_EQ(defaults.params().classifier.hand_weight, cli.hand_weight);
  EXPECT_EQ(defaults.params().classifier.hand_components, cli.hand_components);

  v1::TrainModelStart s = Start();
  v1::TrainingOptions* o = s.mutable_options();
  o->set_calibrate(false);
  o->set_features(v1::CLASSIFIER_FEATURES_ABSOLUTE);
  o->set_hand_weight(0.0);
  o->set_hand_components(4);
  TrainingRequest r(TrainingLimits{});
  ASSERT_TRUE(r.Start(s).ok());
  EXPECT_FALSE(r.params().classifier.calibrate);
  EXPECT_TRUE(r.params().classifier.relative_dofs.empty());
  EXPECT_DOUBLE_EQ(r.params().classifier.hand_weight, 0.0) << "an explicit 0 turns it off";
  EXPECT_EQ(r.params().classifier.hand_components, 4);
  ASSERT_TRUE(r.Add(Traj(0, 5)).ok());
  ASSERT_TRUE(r.Add(Traj(1, 4)).ok());
  EXPECT_TRUE(r.Complete().ok()) << "one trajectory per class is enough without calibration";

  o->set_hand_weight(-1.0);
  o->set_hand_components(5000);
  o->set_features(static_cast<v1::ClassifierFeatures>(7));
  TrainingRequest bad(TrainingLimits{});
  const grpc::Status st = bad.Start(s);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(Fields(st), ::testing::UnorderedElementsAre("start.options.hand_weight",
                                                          "start.options.hand_components",
                                                          "start.options.features"));
}

TEST(TrainingRequest, UnwrapsAngles) {
  TrainingRequest r(TrainingLimits{});
  ASSERT_TRUE(r.Start(Start()).ok());
  v1::TrainingTrajectory t = Traj(0, 3);
  t.set_positions(12 + 3, 3.1);   // PelvisRotZ of posture 1
  t.set_positions(24 + 3, -3.1);  // jumps by ~2 pi to posture 2
  ASSERT_TRUE(r.Add(t).ok());
  EXPECT_NEAR(r.library().classes[0].trajectories[0].q(3, 2), 2 * M_PI - 3.1, 1e-12);
}

TEST(TrainingRequest, NamesEveryBadStartField) {
  TrainingRequest r(TrainingLimits{});
  v1::TrainModelStart s = Start();
  s.set_model_id("no/slash");
  s.add_class_names("a");
  s.mutable_options()->set_components(-1);
  s.mutable_options()->set_covariance_floor(std::nan(""));
  s.mutable_options()->set_surface_step(9.0);
  const grpc::Status st = r.Start(s);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(Fields(st), ::testing::UnorderedElementsAre(
                              "start.model_id", "start.class_names[2]", "start.options.components",
                              "start.options.covariance_floor", "start.options.surface_step"));
  EXPECT_FALSE(r.started());
}

TEST(TrainingRequest, RejectsMalformedTrajectories) {
  TrainingRequest r(TrainingLimits{});
  ASSERT_TRUE(r.Start(Start()).ok());
  v1::TrainingTrajectory one = Traj(0, 1);
  EXPECT_THAT(Fields(r.Add(one)), ElementsAre("trajectory.positions"));
  v1::TrainingTrajectory inf = Traj(0, 3);
  inf.set_positions(14, std::numeric_limits<double>::infinity());
  EXPECT_THAT(Fields(r.Add(inf)), ElementsAre("trajectory.positions[14]"));
  v1::TrainingTrajectory times = Traj(0, 3);
  times.mutable_times()->RemoveLast();
  EXPECT_THAT(Fields(r.Add(times)), ElementsAre("trajectory.times"));
  v1::TrainingTrajectory far = Traj(0, 3);
  far.set_positions(12 + 10, 0.6);  // rArmTrans beyond +-0.5 m
  EXPECT_THAT(Fields(r.Add(far)), ElementsAre("trajectory.positions"));
  v1::TrainingTrajectory late = Traj(0, 3);
  late.set_times(1, 1e300);
  EXPECT_THAT(Fields(r.Add(late)), ElementsAre("trajectory.times[1]"));
  EXPECT_EQ(r.trajectories(), 0);
}

TEST(TrainingRequest, EnforcesTheSizeLimits) {
  TrainingLimits limits;
  limits.max_postures = 10;
  TrainingRequest r(limits);
  ASSERT_TRUE(r.Start(Start()).ok());
  ASSERT_TRUE(r.Add(Traj(0, 6)).ok());
  EXPECT_EQ(r.Add(Traj(1, 6)).error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
}

TEST(WorkerPool, RefusesWorkBeyondItsBound) {
  WorkerPool pool("test", 1, 1);
  std::atomic<bool> release{false};
  std::atomic<int> ran{0};
  auto blocker = [&] {
    while (!release) std::this_thread::sleep_for(std::chrono::milliseconds(1));
    ++ran;
  };
  ASSERT_TRUE(pool.TrySubmit(blocker));
  ASSERT_TRUE(pool.TrySubmit(blocker));
  EXPECT_FALSE(pool.TrySubmit(blocker));
  release = true;
  EXPECT_TRUE(pool.Stop(std::chrono::seconds(60)));
  EXPECT_EQ(ran.load(), 2);
  EXPECT_FALSE(pool.TrySubmit(blocker));
}

TEST(WorkerPool, RunBatchRunsEveryJobOnceWithIdleWorkersHelping) {
  WorkerPool pool("test", 2, 4);
  std::vector<std::atomic<int>> runs(40);
  std::mutex mutex;
  std::set<std::thread::id> threads;
  // Jobs 0 and 1 wait (bounded) for each other: they meet only if an idle worker helps.
  std::atomic<int> arrived{0};
  pool.RunBatch(40, [&](int i) {
    ++runs[static_cast<size_t>(i)];
    {
      std::lock_guard<std::mutex> lock(mutex);
      threads.insert(std::this_thread::get_id());
    }
    if (i < 2) {
      ++arrived;
      for (int spin = 0; spin < 20000 && arrived < 2; ++spin) {
        std::this_thread::sleep_for(std::chrono::microseconds(500));
      }
    }
  });
  for (const std::atomic<int>& r : runs) EXPECT_EQ(r.load(), 1);
  EXPECT_EQ(arrived.load(), 2);
  EXPECT_GE(threads.size(), 2u);
}

// One session's K task plans once kept every idle worker until the whole batch was done, so a
// queued tick of another session waited for all of them.
TEST(WorkerPool, RunBatchHelpersReturnToTheQueueWhenOthersWait) {
  WorkerPool pool("test", 2, 4);
  std::atomic<bool> queued_ran{false};
  std::atomic<int> jobs_after_queued{0};
  std::atomic<bool> started_other{false};
  std::atomic<bool> batch_done{false};
  std::mutex mutex;
  std::set<std::thread::id> batch_threads;
  ASSERT_TRUE(pool.TrySubmit([&] {
    pool.RunBatch(200, [&](int i) {
      {
        std::lock_guard<std::mutex> lock(mutex);
        batch_threads.insert(std::this_thread::get_id());
      }
      if (i == 20 && !started_other.exchange(true)) {
        // Another task arrives while both workers are in the batch.
        ASSERT_TRUE(pool.TrySubmit([&] { queued_ran = true; }));
      }
      if (started_other && !queued_ran) ++jobs_after_queued;
      std::this_thread::sleep_for(std::chrono::microseconds(200));
    });
    batch_done = true;
  }));
  // Stop refuses new work: wait for the batch (bounded) before stopping the pool.
  for (int i = 0; i < 60000 && !batch_done; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  EXPECT_TRUE(pool.Stop(std::chrono::seconds(60)));
  EXPECT_TRUE(queued_ran.load());
  EXPECT_EQ(batch_threads.size(), 2u) << "an idle worker helps while nothing else waits";
  // The helper leaves after at most its current job; the caller goes on alone meanwhile, so a
  // few jobs (not the remaining ~180) run before the queued task gets the helper's worker.
  EXPECT_LT(jobs_after_queued.load(), 20);
}

// A helper busy with one job of a batch cannot give its worker back before the job ends: so that
// another session's tick never waits for a job, a batch leaves `reserve` idle workers alone.
TEST(WorkerPool, RunBatchLeavesReservedWorkersFreeForOtherTasks) {
  WorkerPool pool("test", 2, 4);
  std::atomic<bool> batch_running{false};
  std::atomic<bool> other_ran{false};
  std::atomic<bool> done{false};
  std::mutex mutex;
  std::set<std::thread::id> batch_threads;
  // The batch's caller is a worker of the pool, as a session's drain task is; the other worker
  // is idle and reserved.
  ASSERT_TRUE(pool.TrySubmit([&] {
    pool.RunBatch(
        4,
        [&](int) {
          {
            std::lock_guard<std::mutex> lock(mutex);
            batch_threads.insert(std::this_thread::get_id());
          }
          batch_running = true;
          // Every job waits (bounded) for the other task: it runs during the first job only if
          // a worker stayed free for it.
          for (int spin = 0; spin < 20000 && !other_ran; ++spin) {
            std::this_thread::sleep_for(std::chrono::microseconds(500));
          }
        },
        /*reserve=*/1);
    done = true;
  }));
  for (int i = 0; i < 60000 && !batch_running; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  ASSERT_TRUE(pool.TrySubmit([&] { other_ran = true; }));
  for (int i = 0; i < 60000 && !done; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  EXPECT_TRUE(pool.Stop(std::chrono::seconds(60)));
  EXPECT_TRUE(done.load());
  EXPECT_TRUE(other_ran.load());
  EXPECT_EQ(batch_threads.size(), 1u) << "the reserved worker must not help the batch";
}

TEST(WorkerPool, RunBatchFromABusyPoolRunsOnTheCallerAndRethrows) {
  WorkerPool pool("test", 1, 0);
  std::atomic<int> ran{0};
  std::atomic<bool> caught{false};
  std::atomic<bool> done{false};
  // The pool's only worker calls RunBatch: no worker is idle, so everything runs on it.
  ASSERT_TRUE(pool.TrySubmit([&] {
    try {
      pool.RunBatch(5, [&](int i) {
        ++ran;
        if (i == 3) throw std::runtime_error("job 3");
      });
    } catch (const std::runtime_error& e) {
      caught = std::string(e.what()) == "job 3";
    }
    done = true;
  }));
  EXPECT_TRUE(pool.Stop(std::chrono::seconds(60)));
  EXPECT_TRUE(done.load());
  EXPECT_EQ(ran.load(), 5);  // the batch finished before the exception came out
  EXPECT_TRUE(caught.load());
}

// ---- PlanningService settings ---------------------------------------------------------------

v1::SessionStart MinimalStart() {
  v1::SessionStart s;
  s.set_model_id("m");
  s.set_scene_id("pr2_two_cups");
  return s;
}

TEST(SessionSettings, DefaultsAreFilledIn) {
  server::SessionSettings s;
  ASSERT_TRUE(server::ParseSessionStart(MinimalStart(), &s).ok());
  EXPECT_EQ(s.tick_mode, v1::TICK_MODE_TIMED);
  EXPECT_DOUBLE_EQ(s.tick_period, 0.1);
  // TIMED: the period less what prediction, occupancy and delivery need.
  EXPECT_DOUBLE_EQ(s.planner.time_limit, server::kTimedDefaultBudgetShare * 0.1);
  EXPECT_LT(s.planner.time_limit, s.tick_period);
  EXPECT_EQ(s.execution, session::Execution::kSimulated);
  EXPECT_FLOAT_EQ(s.occupancy.threshold, 0.05f);
  EXPECT_FLOAT_EQ(s.occupancy.epsilon, 0.01f);
  EXPECT_EQ(s.occupancy.keyframe_interval, 50);
  v1::SessionStart client = MinimalStart();
  client.set_tick_mode(v1::TICK_MODE_CLIENT);
  client.mutable_planner()->set_waypoints(24);
  ASSERT_TRUE(server::ParseSessionStart(client, &s).ok());
  EXPECT_DOUBLE_EQ(s.planner.time_limit, server::kClientModeDefaultTimeLimit);
  EXPECT_EQ(s.planner.stomp.waypoints, 24);
  v1::PlannerParameters echoed;
  server::ToProto(s.planner, &echoed);
  EXPECT_TRUE(echoed.has_waypoints() && echoed.has_iterations() && echoed.has_rollouts() &&
              echoed.has_trajectory_duration() && echoed.has_occupancy_weight() &&
              echoed.has_obstacle_weight() && echoed.has_smoothness_weight() &&
              echoed.has_obstacle_margin() && echoed.has_time_limit() &&
              echoed.has_length_weight());
  EXPECT_EQ(s.planner.cost.length_weight, planning::CostParams().length_weight);
  client.mutable_planner()->set_length_weight(0.25);
  ASSERT_TRUE(server::ParseSessionStart(client, &s).ok());
  const planning::ReplannerParams r = server::ToReplannerParams(s);
  EXPECT_EQ(r.stomp.waypoints, 24);
  EXPECT_DOUBLE_EQ(r.cost.length_weight, 0.25);
  EXPECT_EQ(r.mode, planning::InterferenceMode::kPredicted);
  EXPECT_EQ(r.threads, 1);
}

TEST(SessionSettings, ThePlannerDefaultsAreCoresDefaults) {
  server::SessionSettings s;
  ASSERT_TRUE(server::ParseSessionStart(MinimalStart(), &s).ok());
  v1::PlannerParameters echoed;
  server::ToProto(s.planner, &echoed);
  const planning::StompParams stomp;
  const planning::CostParams cost;
  EXPECT_EQ(echoed.waypoints(), stomp.waypoints);
  EXPECT_EQ(echoed.iterations(), stomp.iterations);
  EXPECT_EQ(echoed.rollouts(), stomp.rollouts);
  EXPECT_EQ(echoed.trajectory_duration(), stomp.duration);
  EXPECT_EQ(echoed.occupancy_weight(), cost.interference_weight);
  EXPECT_EQ(echoed.obstacle_weight(), cost.obstacle_weight);
  EXPECT_EQ(echoed.smoothness_weight(), cost.smoothness_weight);
  EXPECT_EQ(echoed.obstacle_margin(), cost.clearance);
  EXPECT_EQ(echoed.length_weight(), cost.length_weight);
  // Every STOMP and cost field the API does not set reaches the planner as core's default.
  const planning::ReplannerParams r = server::ToReplannerParams(s);
  EXPECT_EQ(r.stomp.reused_rollouts, stomp.reused_rollouts);
  EXPECT_EQ(r.stomp.h, stomp.h);
  EXPECT_EQ(r.stomp.stddev, stomp.stddev);
  EXPECT_EQ(r.stomp.seed, s.seed) << "the session's seed, not core's";
  EXPECT_EQ(r.tick_duration, s.tick_period);
}

TEST(SessionSettings, TheServersTickCapLowersTheDefaultBudgetAndRefusesALargerOne) {
  constexpr double kCap = 0.5;  // s
  v1::SessionStart client = MinimalStart();
  client.set_tick_mode(v1::TICK_MODE_CLIENT);
  server::SessionSettings s;
  ASSERT_TRUE(server::ParseSessionStart(client, &s, kCap).ok());
  EXPECT_DOUBLE_EQ(s.planner.time_limit, kCap) << "the 10 s CLIENT default, lowered to the cap";
  v1::SessionStart timed = MinimalStart();
  timed.set_tick_period(2.0);
  ASSERT_TRUE(server::ParseSessionStart(timed, &s, kCap).ok());
  EXPECT_DOUBLE_EQ(s.planner.time_limit, kCap) << "the tick period, lowered to the cap";
  client.mutable_planner()->set_time_limit(0.25);
  ASSERT_TRUE(server::ParseSessionStart(client, &s, kCap).ok());
  EXPECT_DOUBLE_EQ(s.planner.time_limit, 0.25);
  client.mutable_planner()->set_time_limit(30.0);  // within CLIENT mode's range, above the cap
  const grpc::Status refused = server::ParseSessionStart(client, &s, kCap);
  EXPECT_EQ(refused.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(Fields(refused), ::testing::ElementsAre("start.planner.time_limit"));
  EXPECT_THAT(refused.error_message(), ::testing::HasSubstr("--max-tick-time"));
  EXPECT_DOUBLE_EQ(s.planner.time_limit, 0.25) << "a refused start leaves the output alone";
  client.mutable_planner()->set_time_limit(90.0);  // outside the range whatever the cap
  EXPECT_THAT(Fields(server::ParseSessionStart(client, &s, kCap)),
              ::testing::ElementsAre("start.planner.time_limit"));
}

TEST(SessionSettings, EveryBadFieldIsNamed) {
  v1::SessionStart s;
  s.set_tick_period(11.0);
  s.set_label(std::string(129, 'x'));
  s.add_tasks()->set_name("a");
  s.add_tasks()->set_name("a");
  // More values than any robot has joints (the robot's own count is checked with its scene).
  for (int j = 0; j <= planning::kMaxDof; ++j) s.mutable_tasks(1)->add_goal_positions(0.0);
  s.mutable_start_state()->add_positions(std::nan(""));
  s.mutable_start_state()->add_velocities(0.0);
  s.mutable_start_state()->add_velocities(0.0);
  s.mutable_planner()->set_rollouts(0);
  s.mutable_planner()->set_smoothness_weight(-1.0);
  s.mutable_planner()->set_obstacle_margin(std::numeric_limits<double>::infinity());
  s.mutable_planner()->set_length_weight(std::nan(""));
  s.mutable_occupancy()->set_epsilon(1.0f);
  server::SessionSettings out;
  const grpc::Status status = server::ParseSessionStart(s, &out);
  EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(
      Fields(status),
      ::testing::UnorderedElementsAre(
          "start.model_id", "start.scene", "start.tick_period", "start.label",
          "start.tasks[1].name", "start.tasks[1].goal_positions", "start.start_state.positions[0]",
          "start.start_state.velocities", "start.planner.rollouts",
          "start.planner.smoothness_weight", "start.planner.obstacle_margin",
          "start.planner.length_weight", "start.occupancy.epsilon"));
}

TEST(SessionSettings, PosesAndRobotStatesAreChecked) {
  v1::HumanPose pose;
  for (int d = 0; d < 12; ++d) pose.add_positions(0.02 * d);
  EXPECT_TRUE(server::CheckPose(pose, "pose").ok());
  pose.set_positions(7, std::numeric_limits<double>::quiet_NaN());
  EXPECT_THAT(Fields(server::CheckPose(pose, "pose")), ::testing::ElementsAre("pose.positions[7]"));
  pose.add_positions(0.0);
  EXPECT_THAT(Fields(server::CheckPose(pose, "pose")), ::testing::ElementsAre("pose.positions"));
  v1::RobotState state;
  for (int j = 0; j < 7; ++j) state.add_positions(0.0);
  EXPECT_TRUE(server::CheckRobotState(state, "robot_state").ok());
  state.add_joint_names("elbow");
  state.add_velocities(1.0);
  EXPECT_THAT(Fields(server::CheckRobotState(state, "robot_state")),
              ::testing::UnorderedElementsAre("robot_state.joint_names", "robot_state.velocities"));
}

// Finite values far beyond any person or arm once reached the classifier and silenced the
// session; every value is now bounded where it arrives.
TEST(SessionSettings, MagnitudesAreBoundedNotOnlyFiniteness) {
  v1::HumanPose pose;
  for (int d = 0; d < 12; ++d) pose.add_positions(0.02 * d);
  pose.set_positions(3, 1e154);
  grpc::Status s = server::CheckPose(pose, "pose");
  EXPECT_THAT(Fields(s), ElementsAre("pose.positions"));
  EXPECT_THAT(s.error_message(), HasSubstr("outside the human model's range"));
  pose.set_positions(3, 0.0);
  pose.set_time(1e300);
  EXPECT_THAT(Fields(server::CheckPose(pose, "pose")), ElementsAre("pose.time"));
  pose.set_time(1.7e9);  // a Unix time is fine
  EXPECT_TRUE(server::CheckPose(pose, "pose").ok());
  EXPECT_TRUE(server::CheckTickTime(1.7e9, "tick.time").ok());
  EXPECT_THAT(Fields(server::CheckTickTime(-1e300, "tick.time")), ElementsAre("tick.time"));

  v1::RobotState state;
  for (int j = 0; j < 7; ++j) state.add_positions(0.0);
  state.set_positions(4, 1e300);
  for (int j = 0; j < 7; ++j) state.add_velocities(j == 2 ? 1e200 : 0.0);
  state.set_time(1e200);
  EXPECT_THAT(Fields(server::CheckRobotState(state, "robot_state")),
              ::testing::UnorderedElementsAre("robot_state.positions[4]",
                                              "robot_state.velocities[2]", "robot_state.time"));

  v1::SessionStart start = MinimalStart();
  start.mutable_start_state()->add_positions(0.0);
  for (int j = 1; j < 7; ++j) start.mutable_start_state()->add_positions(j == 6 ? 2e4 : 0.0);
  server::SessionSettings out;
  EXPECT_THAT(Fields(server::ParseSessionStart(start, &out)),
              ElementsAre("start.start_state.positions[6]"));
  start = MinimalStart();
  start.set_scene_json(std::string(server::kMaxSceneJsonBytes + 1, ' '));
  EXPECT_THAT(Fields(server::ParseSessionStart(start, &out)), ElementsAre("start.scene_json"));
}

// A 10,000-character id was echoed back and overflowed the client's metadata limit.
TEST(SessionSettings, LongIdsAndNamesAreRefusedWithoutBeingEchoed) {
  v1::SessionStart start = MinimalStart();
  start.set_model_id(std::string(10000, 'm'));
  start.set_scene_id(std::string(10000, 's'));
  start.add_tasks()->set_name(std::string(10000, 't'));
  server::SessionSettings out;
  const grpc::Status s = server::ParseSessionStart(start, &out);
  EXPECT_THAT(Fields(s), ::testing::UnorderedElementsAre("start.model_id", "start.scene_id",
                                                         "start.tasks[0].name"));
  EXPECT_LT(s.error_message().size(), 600u) << s.error_message();
  EXPECT_LT(s.error_details().size(), 1200u);
  EXPECT_THAT(s.error_message(), HasSubstr("(10000 bytes)"));
}

TEST(SessionSettings, ATicksPlanningWorkIsCapped) {
  v1::SessionStart start = MinimalStart();
  start.set_tick_mode(v1::TICK_MODE_CLIENT);
  v1::PlannerParameters* p = start.mutable_planner();
  p->set_iterations(10000);
  p->set_rollouts(1000);
  p->set_waypoints(1000);
  start.add_tasks()->set_name("cup1");
  server::SessionSettings out;
  grpc::Status s = server::ParseSessionStart(start, &out);
  EXPECT_THAT(Fields(s), ElementsAre("start.planner"));
  EXPECT_THAT(s.error_message(), HasSubstr("--max-tick-work"));
  // The default settings with the scene's two tasks fit; the work counts every factor.
  ASSERT_TRUE(server::ParseSessionStart(MinimalStart(), &out).ok());
  EXPECT_LE(server::TickWork(out.planner, 2), server::kDefaultMaxTickWork);
  EXPECT_TRUE(server::CheckTickWork(out, 2, server::kDefaultMaxTickWork).ok());
  EXPECT_DOUBLE_EQ(server::TickWork(out.planner, 3), 1.5 * server::TickWork(out.planner, 2));
  const double two_tasks = server::TickWork(out.planner, 2);
  EXPECT_TRUE(server::CheckTickWork(out, 2, two_tasks).ok());
  EXPECT_THAT(Fields(server::CheckTickWork(out, 3, two_tasks)), ElementsAre("start.planner"));
}

TEST(Errors, StatusesStayWithinAClientsMetadataLimit) {
  EXPECT_EQ(server::Quoted("abc"), "'abc'");
  const std::string quoted = server::Quoted(std::string(10000, 'x'));
  EXPECT_LT(quoted.size(), 100u);
  EXPECT_THAT(quoted, HasSubstr("(10000 bytes)"));
  server::FieldViolations v;
  for (int i = 0; i < 1000; ++i) v.Add("field" + std::to_string(i), std::string(5000, 'd'));
  const grpc::Status s = v.ToStatus();
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  // Message and details together stay well inside gRPC's default 8 KiB of trailers.
  EXPECT_LT(s.error_message().size() + s.error_details().size(), 6000u);
  EXPECT_THAT(s.error_message(), HasSubstr("more"));
  EXPECT_FALSE(Fields(s).empty());
  EXPECT_EQ(Fields(s).front(), "field0");
}

// A label's carriage return or escape sequence was written raw to the operator's log.
TEST(Logging, ControlCharactersAreEscaped) {
  EXPECT_EQ(server::LogValue("plain"), "plain");
  EXPECT_EQ(server::LogValue("a b"), "\"a b\"");
  const std::string escaped = server::LogValue("x\r\x1b[31mred\ny\t\x7f");
  EXPECT_EQ(escaped, "\"x\\r\\x1b[31mred\\ny\\t\\x7f\"");
  for (const char c : escaped) {
    EXPECT_FALSE(static_cast<unsigned char>(c) < 0x20 || c == 0x7f) << static_cast<int>(c);
  }
}

TEST(SessionSettings, EveryStompStatusHasAPlanStatus) {
  using planning::StompStatus;
  EXPECT_EQ(server::ToPlanStatus(StompStatus::kSolved), v1::PLAN_STATUS_SOLVED);
  EXPECT_EQ(server::ToPlanStatus(StompStatus::kOutOfTime), v1::PLAN_STATUS_TIMED_OUT);
  EXPECT_EQ(server::ToPlanStatus(StompStatus::kCancelled), v1::PLAN_STATUS_CANCELLED);
  for (StompStatus s : {StompStatus::kInfeasible, StompStatus::kInvalidInput,
                        StompStatus::kStartInCollision, StompStatus::kGoalInCollision}) {
    EXPECT_EQ(server::ToPlanStatus(s), v1::PLAN_STATUS_INFEASIBLE);
  }
}

TEST(FieldViolations, AFieldIsNamedOnceInTheMessage) {
  server::FieldViolations v;
  v.Add("bundle", "bundle: not a Foresight model bundle (bad magic)");
  v.Add("start.scene_id", "unknown scene 'x'");
  v.Add("start", "start.tasks: kept, another field's name");
  const grpc::Status s = v.ToStatus();
  EXPECT_EQ(s.error_message(),
            "bundle: not a Foresight model bundle (bad magic); start.scene_id: unknown scene 'x'; "
            "start: start.tasks: kept, another field's name");
}

TEST(SceneStore, ListsTheSceneFilesAndLoadsOneWithItsText) {
  const std::string text =
      ReadFile(std::string(FORESIGHT_SOURCE_DIR) + "/scenes/pr2_two_cups.json");
  ASSERT_FALSE(text.empty());
  TempDir dir;
  dir.Write("cell.json", text);
  dir.Write("broken.json", "{");
  dir.Write("notes.txt", "not a scene");
  dir.Write("-bad-id.json", text);
  server::SceneStore store(dir.path());
  EXPECT_THAT(store.ListIds(), ElementsAre("broken", "cell"));
  const server::SceneStore::SceneFile file = store.Load("cell");
  EXPECT_EQ(file.json, text);
  EXPECT_EQ(file.scene.name, "PR2TwoCups");
  EXPECT_EQ(file.scene.goals.size(), 2u);
  EXPECT_THROW((void)store.Load("missing"), server::SceneNotFound);
  EXPECT_THROW((void)store.Load("broken"), std::invalid_argument);
  try {
    (void)store.Load("../cell");
    ADD_FAILURE() << "a path as an id";
  } catch (const server::SceneNotFound&) {
    ADD_FAILURE() << "a malformed id is not a missing scene";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), HasSubstr("not a valid scene id"));
  }
  EXPECT_TRUE(server::SceneStore("").ListIds().empty());
}

TEST(CallCounter, SlotsAreBoundedAndComeBack) {
  auto count = std::make_shared<std::atomic<int>>(0);
  std::shared_ptr<void> a = server::AcquireSlot(count, 2);
  std::shared_ptr<void> b = server::AcquireSlot(count, 2);
  EXPECT_TRUE(a && b);
  EXPECT_EQ(server::AcquireSlot(count, 2), nullptr);
  std::shared_ptr<void> copy = a;
  a.reset();
  EXPECT_EQ(server::AcquireSlot(count, 2), nullptr) << "a copy still holds the slot";
  copy.reset();
  EXPECT_NE(server::AcquireSlot(count, 2), nullptr);
  EXPECT_EQ(count->load(), 1);
}

// ---- Reactors: malformed messages and exceptions end one call, never the process ------------

// A stream whose messages after the start throw, as a bug met in one request would.
class ThrowingStream final : public BidiStream<v1::TrainModelRequest, v1::TrainModelResponse> {
 public:
  explicit ThrowingStream(grpc::CallbackServerContext* context) : BidiStream(context) {}

 private:
  void OnRequest(const v1::TrainModelRequest& message) override {
    if (!message.has_start()) throw std::logic_error("bug in a reaction");
    v1::TrainModelResponse ack;
    ack.mutable_progress()->set_classes_total(message.start().class_names_size());
    SendReliable(std::move(ack));
  }
  void OnReadsDone() override { FinishAfterPending(grpc::Status::OK); }
};

class ThrowingService final
    : public v1::ModelService::WithRawCallbackMethod_ListModels<
          v1::ModelService::WithRawCallbackMethod_TrainModel<v1::ModelService::Service>> {
 public:
  grpc::ServerUnaryReactor* ListModels(grpc::CallbackServerContext* context,
                                       const grpc::ByteBuffer* request,
                                       grpc::ByteBuffer* response) override {
    using Call = UnaryCall<v1::ListModelsRequest, v1::ListModelsResponse>;
    return ServeUnary<v1::ListModelsRequest, v1::ListModelsResponse>(
        context, request, response, [this](const std::shared_ptr<Call>& call) {
          if (calls_++ == 0) throw std::runtime_error("bug in a handler");
          call->response.add_models()->set_model_id("served");
          call->Finish(grpc::Status::OK);
        });
  }
  grpc::ServerBidiReactor<grpc::ByteBuffer, grpc::ByteBuffer>* TrainModel(
      grpc::CallbackServerContext* context) override {
    return BidiStream<v1::TrainModelRequest, v1::TrainModelResponse>::Start(
        std::make_shared<ThrowingStream>(context));
  }

 private:
  std::atomic<int> calls_{0};
};

struct InProcessServer {
  InProcessServer() {
    grpc::ServerBuilder builder;
    builder.RegisterService(&service);
    server = builder.BuildAndStart();
    channel = server->InProcessChannel(grpc::ChannelArguments());
  }
  ~InProcessServer() { server->Shutdown(std::chrono::system_clock::now()); }
  ThrowingService service;
  std::unique_ptr<grpc::Server> server;
  std::shared_ptr<grpc::Channel> channel;
};

TEST(Reactors, AnExceptionInAHandlerEndsThatCallWithInternal) {
  InProcessServer s;
  auto stub = v1::ModelService::NewStub(s.channel);
  v1::ListModelsResponse response;
  grpc::ClientContext first;
  const grpc::Status failed = stub->ListModels(&first, v1::ListModelsRequest{}, &response);
  EXPECT_EQ(failed.error_code(), grpc::StatusCode::INTERNAL);
  EXPECT_THAT(failed.error_message(), HasSubstr("bug in a handler"));
  grpc::ClientContext second;
  ASSERT_TRUE(stub->ListModels(&second, v1::ListModelsRequest{}, &response).ok());
  ASSERT_EQ(response.models_size(), 1);
  EXPECT_EQ(response.models(0).model_id(), "served");

  grpc::ClientContext stream_context;
  auto stream = stub->TrainModel(&stream_context);
  v1::TrainModelRequest start;
  start.mutable_start()->add_class_names("a");
  ASSERT_TRUE(stream->Write(start));
  v1::TrainModelResponse ack;
  ASSERT_TRUE(stream->Read(&ack));
  EXPECT_EQ(ack.progress().classes_total(), 1);
  v1::TrainModelRequest trajectory;
  trajectory.mutable_trajectory()->set_class_index(0);
  (void)stream->Write(trajectory);
  stream->WritesDone();
  while (stream->Read(&ack)) {
  }
  const grpc::Status ended = stream->Finish();
  EXPECT_EQ(ended.error_code(), grpc::StatusCode::INTERNAL);
  EXPECT_THAT(ended.error_message(), HasSubstr("bug in a reaction"));
}

TEST(Reactors, UnparseableMessagesAreInvalidArgumentNotAHalfClose) {
  InProcessServer s;
  const grpc::Status unary =
      testing::RawUnaryCall(s.channel, "/foresight.v1.ModelService/ListModels",
                            testing::Bytes("\x0a\x05"
                                           "ab"));
  EXPECT_EQ(unary.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(testing::ErrorReason(unary), "MALFORMED_MESSAGE");

  v1::TrainModelRequest start;
  start.mutable_start()->add_class_names("a");
  // A well-formed stream half-closes with OK ...
  {
    testing::RawStream stream(s.channel, "/foresight.v1.ModelService/TrainModel");
    ASSERT_TRUE(stream.WriteMessage(start));
    EXPECT_TRUE(stream.Close<v1::TrainModelResponse>().ok());
  }
  // ... one with bytes that are no TrainModelRequest in the middle does not.
  testing::RawStream stream(s.channel, "/foresight.v1.ModelService/TrainModel");
  ASSERT_TRUE(stream.WriteMessage(start));
  ASSERT_TRUE(stream.Write(testing::Bytes("\x08\x96")));  // a varint cut short
  const grpc::Status bad = stream.Close<v1::TrainModelResponse>();
  EXPECT_EQ(bad.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << bad.error_message();
  EXPECT_EQ(testing::ErrorReason(bad), "MALFORMED_MESSAGE");
  EXPECT_THAT(bad.error_message(), HasSubstr("message 2"));
}

}  // namespace
}  // namespace foresight::server
