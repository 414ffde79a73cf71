// End-to-end tests of foresight.v1.PlanningService: every test starts the real foresight-server
// process on a loopback port, runs planning sessions over gRPC and stops it with SIGTERM.
#include <gmock/gmock.h>
#include <google/protobuf/util/message_differencer.h>
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>
#include <octomap/AbstractOcTree.h>
#include <octomap/OcTree.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>
#include <map>
#include <memory>
#include <optional>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "core/model/bundle.h"
#include "core/model/training.h"
#include "core/motion/human_model.h"
#include "core/motion/joint_set.h"
#include "core/motion/keypoint_fit.h"
#include "core/motion/library.h"
#include "core/motion/synth.h"
#include "core/motion/trajectory.h"
#include "core/occupancy/grid_spec.h"
#include "core/planning/scene.h"
#include "foresight/v1/planning_service.grpc.pb.h"
#include "tests/server/raw_call.h"
#include "tests/server/rpc_errors.h"
#include "tests/server/server_process.h"
#include "tests/testing/temp_dir.h"

namespace foresight {
namespace {

using ::testing::ElementsAre;
using testing::ErrorReason;
using ::testing::HasSubstr;
using ::testing::IsSupersetOf;
using ::testing::Not;
using testing::ServerProcess;
using testing::TempDir;
using testing::ViolationFields;

constexpr char kPlanningService[] = "foresight.v1.PlanningService";
constexpr char kModelId[] = "synth";

// Quick training settings: `components` Gaussians per class, `samples` postures per trajectory,
// `regression` GMR samples, voxels of `voxel` m (swept volumes sampled at half that).
model::TrainingParams FastTraining(int components, int samples, int regression, double voxel) {
  model::TrainingParams tp;
  tp.gmm.components = components;
  tp.gmm.seed = 3;
  tp.samples_per_trajectory = samples;
  tp.regression_samples = regression;
  tp.grid.voxel_size = voxel;
  tp.swept.surface_step = voxel / 2;
  tp.threads = 2;
  tp.classifier.calibrate = false;
  return tp;
}

// A small synthetic three-class library and the bundle of a model trained on it, once per test
// program.
struct Synthetic {
  motion::MotionLibrary library;
  std::string bundle;
};

const Synthetic& Shared() {
  static const Synthetic* s = [] {
    auto out = new Synthetic;
    motion::SynthParams sp;
    sp.classes = 3;
    sp.per_class = 4;
    sp.seed = 7;
    out->library = motion::SynthesizeLibrary(sp);
    out->bundle = model::SerializeBundle(
        *model::TrainMotionModel(out->library, FastTraining(2, 30, 20, 0.1)));
    return out;
  }();
  return *s;
}

// A models directory holding the synthetic model as kModelId.
struct Models {
  Models() { dir.Write(std::string(kModelId) + ".fsb", Shared().bundle); }
  TempDir dir;
};

// A fast session: 24 waypoints, few iterations and rollouts, the paper's scene.
v1::SessionStart SmallStart(v1::TickMode mode, uint64_t seed = 5) {
  v1::SessionStart s;
  s.set_model_id(kModelId);
  s.set_scene_id("pr2_two_cups");
  s.set_tick_mode(mode);
  s.set_tick_period(mode == v1::TICK_MODE_TIMED ? 0.1 : 0.2);
  s.set_seed(seed);
  s.set_label("e2e");
  v1::PlannerParameters* p = s.mutable_planner();
  p->set_waypoints(24);
  p->set_iterations(5);
  p->set_rollouts(6);
  return s;
}

v1::SessionRequest StartRequest(const v1::SessionStart& start, uint64_t seq = 0) {
  v1::SessionRequest r;
  r.set_seq(seq);
  *r.mutable_start() = start;
  return r;
}

v1::SessionRequest PoseRequest(double time, const Eigen::Ref<const Eigen::VectorXd>& q,
                               uint64_t seq = 0) {
  v1::SessionRequest r;
  r.set_seq(seq);
  r.mutable_pose()->set_time(time);
  for (Eigen::Index d = 0; d < q.size(); ++d) r.mutable_pose()->add_positions(q[d]);
  return r;
}

v1::SessionRequest TickRequest(std::optional<double> time = std::nullopt, uint64_t seq = 0) {
  v1::SessionRequest r;
  r.set_seq(seq);
  r.mutable_tick();
  if (time) r.mutable_tick()->set_time(*time);
  return r;
}

// A client's view of the streamed occupancy: the voxel set it holds, patched update by update.
struct HeldOccupancy {
  std::map<uint32_t, float> voxels;
  uint64_t version = 0;
  bool valid = false;

  // Applies one update; false (and the set unchanged) when it cannot apply: a delta on another
  // version, mismatched arrays or indices that do not increase.
  bool Apply(const v1::OccupancyUpdate& u) {
    if (u.voxel_indices_size() != u.probabilities_size()) return false;
    for (int i = 1; i < u.voxel_indices_size(); ++i) {
      if (u.voxel_indices(i) <= u.voxel_indices(i - 1)) return false;
    }
    if (!u.keyframe() && (!valid || u.base_version() != version)) return false;
    if (u.keyframe()) voxels.clear();
    for (int i = 0; i < u.voxel_indices_size(); ++i) {
      if (u.probabilities(i) < u.threshold()) {
        voxels.erase(u.voxel_indices(i));
      } else {
        voxels[u.voxel_indices(i)] = u.probabilities(i);
      }
    }
    version = u.version();
    valid = true;
    return true;
  }
};

// One Session call with a blocking reader/writer.
class SessionClient {
 public:
  explicit SessionClient(const std::shared_ptr<grpc::Channel>& channel)
      : stub_(v1::PlanningService::NewStub(channel)) {
    ctx_.set_deadline(std::chrono::system_clock::now() + std::chrono::minutes(3));
    stream_ = stub_->Session(&ctx_);
  }

  bool Send(const v1::SessionRequest& r) { return stream_->Write(r); }

  // Sends start and reads SessionStarted; false when the stream ended instead.
  bool Start(const v1::SessionStart& start, v1::SessionStarted* started = nullptr) {
    if (!Send(StartRequest(start))) return false;
    v1::SessionResponse r;
    while (stream_->Read(&r)) {
      if (r.has_diagnostic()) diagnostics.push_back(r.diagnostic());
      if (r.has_started()) {
        if (started) *started = r.started();
        session_id = r.started().session_id();
        return true;
      }
    }
    return false;
  }

  // Reads until the next tick (diagnostics are kept); false at the end of the stream.
  bool ReadTick(v1::TickUpdate* tick) {
    v1::SessionResponse r;
    while (stream_->Read(&r)) {
      if (r.has_diagnostic()) diagnostics.push_back(r.diagnostic());
      if (r.has_tick()) {
        *tick = r.tick();
        return true;
      }
    }
    return false;
  }

  // Reads until the next octomap answer (ticks and diagnostics are kept); false at the end.
  bool ReadOctomap(v1::GetOccupancyResponse* out) {
    v1::SessionResponse r;
    while (stream_->Read(&r)) {
      if (r.has_diagnostic()) diagnostics.push_back(r.diagnostic());
      if (r.has_octomap()) {
        *out = r.octomap();
        return true;
      }
    }
    return false;
  }

  // CLIENT mode: one tick now.
  bool Tick(v1::TickUpdate* tick, std::optional<double> time = std::nullopt, uint64_t seq = 0) {
    return Send(TickRequest(time, seq)) && ReadTick(tick);
  }

  // Half-closes, reads what is left (ticks into `rest`) and returns the call's status.
  grpc::Status Close(std::vector<v1::TickUpdate>* rest = nullptr) {
    stream_->WritesDone();
    return Drain(rest);
  }

  // Reads to the end and returns the call's status (the server ended it).
  grpc::Status Drain(std::vector<v1::TickUpdate>* rest = nullptr) {
    v1::SessionResponse r;
    while (stream_->Read(&r)) {
      if (r.has_diagnostic()) diagnostics.push_back(r.diagnostic());
      if (r.has_tick() && rest) rest->push_back(r.tick());
    }
    return stream_->Finish();
  }

  grpc::ClientContext& context() { return ctx_; }

  std::string session_id;
  std::vector<v1::Diagnostic> diagnostics;

 private:
  std::unique_ptr<v1::PlanningService::Stub> stub_;
  grpc::ClientContext ctx_;
  std::unique_ptr<grpc::ClientReaderWriter<v1::SessionRequest, v1::SessionResponse>> stream_;
};

// Sends every posture of `t` up to `time` (shifted by `offset` s) from *next on.
void FeedUntil(SessionClient& c, const motion::Trajectory& t, double time, int* next,
               double offset = 0.0) {
  while (*next < t.size() && t.time[*next] + offset <= time) {
    ASSERT_TRUE(c.Send(PoseRequest(t.time[*next] + offset, t.q.col(*next))));
    ++*next;
  }
}

grpc::Status GetOccupancy(const std::shared_ptr<grpc::Channel>& channel, const std::string& id,
                          v1::OctomapFormat format, v1::GetOccupancyResponse* out,
                          float threshold = 0.f) {
  auto stub = v1::PlanningService::NewStub(channel);
  grpc::ClientContext ctx;
  ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(60));
  v1::GetOccupancyRequest req;
  req.set_session_id(id);
  req.set_format(format);
  req.set_occupancy_threshold(threshold);
  return stub->GetOccupancy(&ctx, req, out);
}

occupancy::GridSpec FromProto(const v1::GridSpec& g) {
  occupancy::GridSpec out;
  out.origin = Eigen::Vector3d(g.origin().x(), g.origin().y(), g.origin().z());
  out.dims = Eigen::Vector3i(g.nx(), g.ny(), g.nz());
  out.voxel_size = g.voxel_size();
  return out;
}

// Checks one tick's invariants against the session's settings.
void ExpectWellFormed(const v1::TickUpdate& t, const v1::SessionStarted& started) {
  ASSERT_EQ(t.class_probabilities_size(), started.model().classes_size());
  double sum = 0.0;
  for (double p : t.class_probabilities()) {
    EXPECT_GE(p, 0.0);
    EXPECT_LE(p, 1.0);
    sum += p;
  }
  EXPECT_NEAR(sum, 1.0, 1e-9);
  ASSERT_EQ(t.task_costs_size(), started.tasks_size());
  for (int k = 0; k < t.task_costs_size(); ++k) {
    EXPECT_EQ(t.task_costs(k).task_index(), k);
    EXPECT_EQ(t.task_costs(k).task_name(), started.tasks(k).name());
    EXPECT_NE(t.task_costs(k).status(), v1::PLAN_STATUS_UNSPECIFIED);
    EXPECT_GE(t.task_costs(k).iterations(), 0);
  }
  ASSERT_EQ(t.robot_state().positions_size(), started.robot_joint_names_size());
  if (t.has_best()) {
    const v1::RobotTrajectory& traj = t.best().trajectory();
    EXPECT_THAT(std::vector<std::string>(traj.joint_names().begin(), traj.joint_names().end()),
                ::testing::ElementsAreArray(started.robot_joint_names()));
    EXPECT_EQ(traj.points_size(), started.planner().waypoints());
    ASSERT_GE(traj.points_size(), 2);
    EXPECT_DOUBLE_EQ(traj.points(0).time(), t.time());
    for (int i = 0; i < traj.points_size(); ++i) {
      ASSERT_EQ(traj.points(i).positions_size(), traj.joint_names_size());
      if (i > 0) {
        EXPECT_GT(traj.points(i).time(), traj.points(i - 1).time()) << "point " << i;
      }
    }
    for (int j = 0; j < traj.joint_names_size(); ++j) {
      EXPECT_DOUBLE_EQ(traj.points(0).positions(j), t.robot_state().positions(j));
    }
    EXPECT_EQ(t.best().task_name(), started.tasks(t.best().task_index()).name());
  }
  const v1::TickTimings& tm = t.timings();
  EXPECT_GE(tm.compute(), tm.planning());
  EXPECT_GE(tm.queue(), 0.0);
}

// The held set must be exactly the served tree's voxel set, each within epsilon.
void ExpectHeldMatchesServer(const HeldOccupancy& held, const v1::GetOccupancyResponse& served,
                             float epsilon) {
  EXPECT_EQ(served.voxel_count(), static_cast<int64_t>(held.voxels.size()));
  std::istringstream in(served.octomap());
  std::unique_ptr<octomap::AbstractOcTree> tree(octomap::AbstractOcTree::read(in));
  ASSERT_NE(tree, nullptr);
  auto* octree = dynamic_cast<octomap::OcTree*>(tree.get());
  ASSERT_NE(octree, nullptr);
  const occupancy::GridSpec grid = FromProto(served.grid());
  EXPECT_NEAR(octree->getResolution(), grid.voxel_size, 1e-9);
  size_t leaves = 0;
  for (auto it = octree->begin_leafs(); it != octree->end_leafs(); ++it) ++leaves;
  EXPECT_EQ(leaves, held.voxels.size());
  for (const auto& [index, p] : held.voxels) {
    const Eigen::Vector3d c = grid.Center(index);
    octomap::OcTreeNode* node = octree->search(c.x(), c.y(), c.z());
    ASSERT_NE(node, nullptr) << "voxel " << index << " held by the client is not in the tree";
    EXPECT_NEAR(node->getOccupancy(), p, epsilon + 1e-5) << "voxel " << index;
  }
}

// Strips what may differ between two identical replays: the wall-clock timings.
v1::TickUpdate WithoutTimings(v1::TickUpdate t) {
  t.clear_timings();
  return t;
}

void ExpectCleanExit(ServerProcess& server) {
  const testing::ProcessExit e = server.Terminate();
  EXPECT_TRUE(e.exited) << "signal " << e.signal << "\n" << server.log();
  EXPECT_EQ(e.code, 0) << server.log();
}

TEST(PlanningE2e, ClientModeSessionStreamsConsistentTicksAndOccupancy) {
  Models models;
  ServerProcess server(models.dir.path());
  ASSERT_TRUE(server.WaitServing(kPlanningService)) << server.log();
  const motion::Trajectory& motion = Shared().library.classes[1].trajectories[0];

  SessionClient c(server.channel());
  v1::SessionStart start = SmallStart(v1::TICK_MODE_CLIENT);
  start.mutable_occupancy()->set_keyframe_interval(4);
  v1::SessionStarted started;
  ASSERT_TRUE(c.Start(start, &started)) << server.log();

  // Every default is filled in and echoed.
  EXPECT_THAT(started.session_id(), ::testing::MatchesRegex("s-[0-9a-f]{16}"));
  EXPECT_EQ(started.model().model_id(), kModelId);
  EXPECT_EQ(started.model().classes_size(), 3);
  EXPECT_EQ(started.scene_name(), "pr2_two_cups");
  EXPECT_EQ(started.robot_joint_names_size(), 7);
  EXPECT_EQ(started.robot_joint_names(0), "r_shoulder_pan_joint");
  ASSERT_EQ(started.tasks_size(), 2);
  EXPECT_EQ(started.tasks(0).name(), "cup1");
  EXPECT_EQ(started.tasks(1).goal_positions_size(), 7);
  EXPECT_EQ(started.tick_mode(), v1::TICK_MODE_CLIENT);
  EXPECT_EQ(started.execution(), v1::EXECUTION_MODE_SIMULATED);
  EXPECT_DOUBLE_EQ(started.tick_period(), 0.2);
  EXPECT_EQ(started.seed(), 5u);
  EXPECT_FLOAT_EQ(started.occupancy().threshold(), 0.05f);
  EXPECT_FLOAT_EQ(started.occupancy().epsilon(), 0.01f);
  EXPECT_EQ(started.occupancy().keyframe_interval(), 4);
  const v1::PlannerParameters& p = started.planner();
  EXPECT_EQ(p.waypoints(), 24);
  EXPECT_EQ(p.iterations(), 5);
  EXPECT_EQ(p.rollouts(), 6);
  EXPECT_TRUE(p.has_trajectory_duration() && p.trajectory_duration() > 0.0);
  EXPECT_TRUE(p.has_occupancy_weight() && p.has_obstacle_weight() && p.has_smoothness_weight() &&
              p.has_obstacle_margin());
  EXPECT_DOUBLE_EQ(p.time_limit(), 10.0);

  // Before the first tick there is no occupancy to serve.
  v1::GetOccupancyResponse served;
  EXPECT_EQ(
      GetOccupancy(server.channel(), c.session_id, v1::OCTOMAP_FORMAT_FULL, &served).error_code(),
      grpc::StatusCode::FAILED_PRECONDITION);

  HeldOccupancy held;
  int next = 0;
  uint64_t seq = 0;
  const double period = 0.2;
  std::vector<bool> keyframes;
  for (int i = 0; i < 9; ++i) {
    const double time = period * i;
    while (next < motion.size() && motion.time[next] <= time) {
      ASSERT_TRUE(c.Send(PoseRequest(motion.time[next], motion.q.col(next), ++seq)));
      ++next;
    }
    if (i == 6) {
      v1::SessionRequest k;
      k.set_seq(++seq);
      k.mutable_keyframe();
      ASSERT_TRUE(c.Send(k));
    }
    v1::TickUpdate t;
    ASSERT_TRUE(c.Tick(&t, time, ++seq)) << server.log();
    SCOPED_TRACE("tick " + std::to_string(t.tick()));
    EXPECT_EQ(t.tick(), static_cast<uint64_t>(i + 1));
    EXPECT_DOUBLE_EQ(t.time(), time);
    EXPECT_EQ(t.last_seq(), seq);
    EXPECT_EQ(t.poses_received(), static_cast<uint64_t>(next));
    EXPECT_EQ(t.skipped_ticks(), 0u);
    ExpectWellFormed(t, started);
    keyframes.push_back(t.occupancy().keyframe());
    ASSERT_TRUE(held.Apply(t.occupancy())) << "update does not apply to the held set";
    EXPECT_FLOAT_EQ(t.occupancy().threshold(), 0.05f);

    // The client's patched set is the server's current occupancy (within epsilon).
    ASSERT_TRUE(
        GetOccupancy(server.channel(), c.session_id, v1::OCTOMAP_FORMAT_FULL, &served).ok());
    EXPECT_EQ(served.tick(), t.tick());
    EXPECT_EQ(served.format(), v1::OCTOMAP_FORMAT_FULL);
    ExpectHeldMatchesServer(held, served, started.occupancy().epsilon());
  }
  // Keyframes: the first tick, every 4 ticks, and the requested one (tick 7); deltas otherwise.
  EXPECT_THAT(keyframes, ElementsAre(true, false, false, false, true, false, true, false, false));
  EXPECT_FALSE(held.voxels.empty()) << "the motion's poses predict no occupancy";
  EXPECT_TRUE(c.diagnostics.empty()) << c.diagnostics.front().message();

  // The .bt export is an OctoMap binary tree.
  ASSERT_TRUE(
      GetOccupancy(server.channel(), c.session_id, v1::OCTOMAP_FORMAT_UNSPECIFIED, &served, 0.3f)
          .ok());
  EXPECT_EQ(served.format(), v1::OCTOMAP_FORMAT_BINARY);
  EXPECT_THAT(served.octomap(), HasSubstr("# Octomap OcTree binary file"));

  std::vector<v1::TickUpdate> rest;
  EXPECT_TRUE(c.Close(&rest).ok());
  EXPECT_TRUE(rest.empty());
  // An ended session is gone.
  EXPECT_EQ(
      GetOccupancy(server.channel(), c.session_id, v1::OCTOMAP_FORMAT_FULL, &served).error_code(),
      grpc::StatusCode::NOT_FOUND);
  EXPECT_THAT(server.log(), HasSubstr("event=session_started session_id=" + c.session_id));
  ExpectCleanExit(server);
}

// Runs one CLIENT-mode session with a fixed message sequence and returns its ticks.
std::vector<v1::TickUpdate> Replay(const std::shared_ptr<grpc::Channel>& channel, uint64_t seed,
                                   grpc::Status* status) {
  const motion::Trajectory& motion = Shared().library.classes[2].trajectories[1];
  SessionClient c(channel);
  std::vector<v1::TickUpdate> ticks;
  if (!c.Start(SmallStart(v1::TICK_MODE_CLIENT, seed))) {
    *status = c.Drain();
    return ticks;
  }
  int next = 0;
  for (int i = 0; i < 6; ++i) {
    FeedUntil(c, motion, 0.25 * i, &next);
    v1::TickUpdate t;
    // Ticks without a time advance by the tick period.
    if (!c.Tick(&t, i == 0 ? std::optional<double>(0.0) : std::nullopt)) break;
    ticks.push_back(t);
  }
  *status = c.Close();
  return ticks;
}

TEST(PlanningE2e, SameSeedAndMessagesGiveIdenticalTicks) {
  Models models;
  ServerProcess server(models.dir.path());
  ASSERT_TRUE(server.WaitServing(kPlanningService)) << server.log();

  // Two sessions at once on their own connections, then one with another seed.
  std::vector<v1::TickUpdate> a, b;
  grpc::Status sa, sb, sc;
  std::thread ta([&] { a = Replay(server.NewChannel(), 9, &sa); });
  std::thread tb([&] { b = Replay(server.NewChannel(), 9, &sb); });
  ta.join();
  tb.join();
  const std::vector<v1::TickUpdate> c = Replay(server.channel(), 10, &sc);
  ASSERT_TRUE(sa.ok()) << sa.error_message();
  ASSERT_TRUE(sb.ok()) << sb.error_message();
  ASSERT_TRUE(sc.ok()) << sc.error_message();
  ASSERT_EQ(a.size(), 6u);
  ASSERT_EQ(b.size(), a.size());
  ASSERT_EQ(c.size(), a.size());
  bool plans_differ = false;
  for (size_t i = 0; i < a.size(); ++i) {
    std::string diff;
    google::protobuf::util::MessageDifferencer d;
    d.ReportDifferencesToString(&diff);
    EXPECT_TRUE(d.Compare(WithoutTimings(a[i]), WithoutTimings(b[i])))
        << "tick " << i + 1 << ": " << diff;
    EXPECT_DOUBLE_EQ(a[i].time(), 0.2 * static_cast<double>(i));
    if (a[i].has_best() && c[i].has_best() &&
        !google::protobuf::util::MessageDifferencer::Equals(a[i].best(), c[i].best())) {
      plans_differ = true;
    }
  }
  EXPECT_TRUE(plans_differ) << "another seed should change the planner's noise";
  ExpectCleanExit(server);
}

TEST(PlanningE2e, TimedSessionTicksOnTheServerClock) {
  Models models;
  ServerProcess server(models.dir.path());
  ASSERT_TRUE(server.WaitServing(kPlanningService)) << server.log();
  const motion::Trajectory& motion = Shared().library.classes[0].trajectories[2];

  SessionClient c(server.channel());
  v1::SessionStarted started;
  ASSERT_TRUE(c.Start(SmallStart(v1::TICK_MODE_TIMED), &started)) << server.log();
  EXPECT_EQ(started.tick_mode(), v1::TICK_MODE_TIMED);
  // 0.75 of the tick period: the rest of it is left for prediction, occupancy and delivery.
  EXPECT_DOUBLE_EQ(started.planner().time_limit(), 0.075);
  for (int i = 0; i < motion.size(); ++i)
    ASSERT_TRUE(c.Send(PoseRequest(motion.time[i], motion.q.col(i))));

  HeldOccupancy held;
  std::vector<v1::TickUpdate> ticks;
  while (ticks.size() < 8) {
    v1::TickUpdate t;
    ASSERT_TRUE(c.ReadTick(&t)) << server.log();
    ExpectWellFormed(t, started);
    ASSERT_TRUE(held.Apply(t.occupancy())) << "tick " << t.tick();
    ticks.push_back(t);
    if (ticks.size() == 3)
      std::this_thread::sleep_for(std::chrono::milliseconds(400));  // a slow read
  }
  for (size_t i = 1; i < ticks.size(); ++i) {
    EXPECT_GT(ticks[i].tick(), ticks[i - 1].tick());
    EXPECT_GE(ticks[i].skipped_ticks(), ticks[i - 1].skipped_ticks());
    // Tick times lie on the server's tick grid from the first tick on.
    const double steps = (ticks[i].time() - ticks[0].time()) / started.tick_period();
    EXPECT_NEAR(steps, std::round(steps), 1e-6);
    EXPECT_GE(steps, static_cast<double>(ticks[i].tick() - ticks[0].tick()) - 1e-6);
  }
  EXPECT_EQ(ticks.back().poses_received(), static_cast<uint64_t>(motion.size()));
  // A TickRequest has no place in a timed session.
  ASSERT_TRUE(c.Send(TickRequest()));
  const grpc::Status s = c.Drain();
  EXPECT_EQ(s.error_code(), grpc::StatusCode::FAILED_PRECONDITION) << s.error_message();

  // Half-closing a timed session ends it with OK.
  SessionClient d(server.channel());
  ASSERT_TRUE(d.Start(SmallStart(v1::TICK_MODE_TIMED)));
  v1::TickUpdate t;
  ASSERT_TRUE(d.ReadTick(&t));
  EXPECT_TRUE(d.Close().ok());
  ExpectCleanExit(server);
}

TEST(PlanningE2e, WholeIros8RawMotionSession) {
  const std::string dir = testing::DataDir("iros8-raw");
  if (dir.empty()) GTEST_SKIP() << "no ../shared/data/mainprice2013/iros8-raw";
  const motion::MotionLibrary lib = motion::LoadLibrary(dir);
  ASSERT_EQ(lib.classes.size(), 8u);
  TempDir models;
  models.Write("iros8.fsb", model::SerializeBundle(
                                *model::TrainMotionModel(lib, FastTraining(4, 40, 30, 0.08))));
  ServerProcess server(models.path());
  ASSERT_TRUE(server.WaitServing(kPlanningService)) << server.log();

  const int true_class = 5;
  const motion::Trajectory& motion = lib.classes[true_class].trajectories[3];
  SessionClient c(server.channel());
  v1::SessionStart start = SmallStart(v1::TICK_MODE_CLIENT);
  start.set_model_id("iros8");
  start.set_tick_period(0.1);
  v1::SessionStarted started;
  ASSERT_TRUE(c.Start(start, &started)) << server.log();
  ASSERT_EQ(started.model().classes_size(), 8);

  HeldOccupancy held;
  int next = 0;
  v1::TickUpdate last;
  const double t0 = motion.time[0];
  const int ticks = static_cast<int>(std::ceil((motion.time[motion.size() - 1] - t0) / 0.1)) + 1;
  for (int i = 0; i < ticks; ++i) {
    FeedUntil(c, motion, t0 + 0.1 * i, &next);
    ASSERT_TRUE(c.Tick(&last, t0 + 0.1 * i)) << server.log();
    ExpectWellFormed(last, started);
    ASSERT_TRUE(held.Apply(last.occupancy()));
  }
  EXPECT_EQ(last.poses_received(), static_cast<uint64_t>(motion.size()));
  int best = 0;
  for (int k = 1; k < last.class_probabilities_size(); ++k) {
    if (last.class_probabilities(k) > last.class_probabilities(best)) best = k;
  }
  EXPECT_EQ(best, true_class) << "the whole motion should be recognised";
  EXPECT_FALSE(held.voxels.empty());
  v1::GetOccupancyResponse served;
  ASSERT_TRUE(GetOccupancy(server.channel(), c.session_id, v1::OCTOMAP_FORMAT_FULL, &served).ok());
  ExpectHeldMatchesServer(held, served, started.occupancy().epsilon());
  EXPECT_TRUE(c.Close().ok());
  ExpectCleanExit(server);
}

// Most iros8-raw recordings wrap PelvisRotZ at +-pi (motion_030 and motion_037 among them):
// the server unwraps each session's poses against the previous one, so a client that streams the
// file as it is gets the ticks of the same file unwrapped, which `foresight replay` sends.
TEST(PlanningE2e, ARawRecordingStreamedAsItIsGivesTheTicksOfItsUnwrappedCopy) {
  const std::string dir = testing::DataDir("iros8-raw");
  if (dir.empty()) GTEST_SKIP() << "no ../shared/data/mainprice2013/iros8-raw";
  const motion::MotionLibrary lib = motion::LoadLibrary(dir);
  TempDir models;
  models.Write("iros8.fsb", model::SerializeBundle(
                                *model::TrainMotionModel(lib, FastTraining(4, 40, 30, 0.08))));
  ServerProcess server(models.path());
  ASSERT_TRUE(server.WaitServing(kPlanningService)) << server.log();

  auto run = [&](const motion::Trajectory& motion, std::vector<v1::TickUpdate>* ticks) {
    SessionClient c(server.NewChannel());
    v1::SessionStart start = SmallStart(v1::TICK_MODE_CLIENT, 21);
    start.set_model_id("iros8");
    ASSERT_TRUE(c.Start(start)) << server.log();
    int next = 0;
    const double t0 = motion.time[0];
    for (int i = 0; t0 + 0.1 * (i - 1) < motion.time[motion.size() - 1]; ++i) {
      FeedUntil(c, motion, t0 + 0.1 * i, &next);
      v1::TickUpdate t;
      ASSERT_TRUE(c.Tick(&t, t0 + 0.1 * i)) << server.log();
      ticks->push_back(WithoutTimings(t));
    }
    EXPECT_TRUE(c.Close().ok());
  };
  motion::LibraryLoadOptions as_recorded;
  as_recorded.unwrap_angles = false;
  for (const char* file : {"motion_030.csv", "motion_037.csv"}) {
    SCOPED_TRACE(file);
    const motion::Trajectory raw = motion::LoadRawFile(dir + "/" + file, as_recorded);
    const motion::Trajectory unwrapped = motion::LoadRawFile(dir + "/" + file, {});
    const int yaw = static_cast<int>(motion::HumanDof::kPelvisRotZ);
    ASSERT_GT((raw.q.row(yaw) - unwrapped.q.row(yaw)).cwiseAbs().maxCoeff(), 6.0)
        << "the recording wraps PelvisRotZ";
    std::vector<v1::TickUpdate> from_raw, from_unwrapped;
    run(raw, &from_raw);
    run(unwrapped, &from_unwrapped);
    ASSERT_EQ(from_raw.size(), from_unwrapped.size());
    ASSERT_GT(from_raw.size(), 10u);
    for (size_t i = 0; i < from_raw.size(); ++i) {
      std::string diff;
      google::protobuf::util::MessageDifferencer d;
      d.ReportDifferencesToString(&diff);
      EXPECT_TRUE(d.Compare(from_raw[i], from_unwrapped[i])) << "tick " << i + 1 << ": " << diff;
    }
  }
  ExpectCleanExit(server);
}

// Diagnostics and errors are for the client, in the API's words: no internal class names, and a
// field named once.
TEST(PlanningE2e, ErrorsAndDiagnosticsSpeakTheApisWords) {
  Models models;
  ServerProcess server(models.dir.path());
  ASSERT_TRUE(server.WaitServing(kPlanningService)) << server.log();
  const Eigen::VectorXd q = Shared().library.classes[0].trajectories[0].q.col(0);

  SessionClient c(server.channel());
  v1::SessionStart reported = SmallStart(v1::TICK_MODE_CLIENT);
  reported.set_execution(v1::EXECUTION_MODE_REPORTED);
  ASSERT_TRUE(c.Start(reported)) << server.log();
  ASSERT_TRUE(c.Send(PoseRequest(1.0, q, 1)));
  ASSERT_TRUE(c.Send(PoseRequest(0.5, q, 2)));
  v1::SessionRequest state;
  state.set_seq(3);
  for (int j = 0; j < 7; ++j) state.mutable_robot_state()->add_positions(j == 0 ? 100.0 : 0.0);
  ASSERT_TRUE(c.Send(state));
  v1::TickUpdate t;
  ASSERT_TRUE(c.Tick(&t, 2.0, 4)) << server.log();
  ASSERT_EQ(c.diagnostics.size(), 2u);
  EXPECT_EQ(c.diagnostics[0].message(),
            "pose time 0.5 s is before the previous pose's 1 s; pose ignored");
  EXPECT_THAT(c.diagnostics[1].message(),
              ::testing::StartsWith("robot state outside the joint limits: r_shoulder_pan_joint "
                                    "(joint 0) = 100 rad outside ["));
  for (const v1::Diagnostic& d : c.diagnostics) {
    EXPECT_THAT(d.message(), ::testing::Not(HasSubstr("::"))) << "an internal name";
  }
  EXPECT_TRUE(c.Close().ok());

  // An inline scene that does not load: the field is named once, then the scene's own field.
  v1::SessionStart broken = SmallStart(v1::TICK_MODE_CLIENT);
  broken.set_scene_json(R"({"format": "foresight-scene", "version": 1})");
  SessionClient b(server.channel());
  EXPECT_FALSE(b.Start(broken));
  const grpc::Status s = b.Drain();
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(ViolationFields(s), ElementsAre("start.scene_json"));
  EXPECT_THAT(s.error_message(), ::testing::StartsWith("start.scene_json: /"));
  EXPECT_THAT(s.error_message(), ::testing::Not(HasSubstr("start.scene_json: start.scene_json")));
  ExpectCleanExit(server);
}

grpc::Status ListScenes(const std::shared_ptr<grpc::Channel>& channel,
                        v1::ListScenesResponse* out) {
  auto stub = v1::PlanningService::NewStub(channel);
  grpc::ClientContext ctx;
  ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(60));
  return stub->ListScenes(&ctx, v1::ListScenesRequest(), out);
}

grpc::Status GetScene(const std::shared_ptr<grpc::Channel>& channel, const std::string& id,
                      v1::Scene* out) {
  auto stub = v1::PlanningService::NewStub(channel);
  grpc::ClientContext ctx;
  ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(60));
  v1::GetSceneRequest req;
  req.set_scene_id(id);
  v1::GetSceneResponse resp;
  grpc::Status s = stub->GetScene(&ctx, req, &resp);
  *out = resp.scene();
  return s;
}

TEST(PlanningE2e, ScenesAreListedAndReturnedWithTheFramesSessionsEcho) {
  Models models;
  const std::string path = std::string(FORESIGHT_SOURCE_DIR) + "/scenes/pr2_two_cups.json";
  const std::string text = testing::ReadFile(path);
  const planning::Scene expected = planning::LoadScene(path);
  TempDir scenes;
  scenes.Write("cell7.json", text);
  scenes.Write("broken.json", "{ not json");
  scenes.Write("notes.txt", "not a scene file");
  ServerProcess server(models.dir.path(), {"--scenes", scenes.path()});
  ASSERT_TRUE(server.WaitServing(kPlanningService)) << server.log();

  v1::ListScenesResponse list;
  ASSERT_TRUE(ListScenes(server.channel(), &list).ok());
  ASSERT_EQ(list.scenes_size(), 1);
  ASSERT_EQ(list.unreadable_size(), 1);
  EXPECT_EQ(list.unreadable(0).scene_id(), "broken");
  EXPECT_THAT(list.unreadable(0).reason(), HasSubstr("broken.json"));
  const v1::Scene& listed = list.scenes(0);
  EXPECT_EQ(listed.scene_id(), "cell7");
  EXPECT_EQ(listed.name(), expected.name);
  EXPECT_TRUE(listed.json().empty()) << "the list leaves the text to GetScene";
  ASSERT_EQ(listed.tasks_size(), static_cast<int>(expected.goals.size()));
  for (int k = 0; k < listed.tasks_size(); ++k) {
    EXPECT_EQ(listed.tasks(k).name(), expected.goals[static_cast<size_t>(k)].name);
    EXPECT_EQ(listed.tasks(k).goal_positions_size(), 7);
  }
  EXPECT_EQ(listed.start_positions_size(), 7);
  EXPECT_EQ(listed.robot_joint_names_size(), 7);
  const v1::SceneFrames& f = listed.frames();
  EXPECT_DOUBLE_EQ(f.human_frame().x(), expected.human_frame.x);
  EXPECT_DOUBLE_EQ(f.human_frame().y(), expected.human_frame.y);
  EXPECT_DOUBLE_EQ(f.human_frame().z(), expected.human_frame.z);
  EXPECT_DOUBLE_EQ(f.human_frame().yaw(), expected.human_frame.yaw);
  EXPECT_DOUBLE_EQ(f.human_pelvis().yaw(), expected.human_pelvis.yaw);
  EXPECT_DOUBLE_EQ(f.robot_base().x(), expected.robot.X_WB.translation().x());
  EXPECT_NEAR(f.robot_base().yaw(),
              std::atan2(expected.robot.X_WB(1, 0), expected.robot.X_WB(0, 0)), 1e-12);
  EXPECT_DOUBLE_EQ(f.workspace_min().z(), expected.workspace.min().z());
  EXPECT_DOUBLE_EQ(f.workspace_max().y(), expected.workspace.max().y());

  v1::Scene got;
  ASSERT_TRUE(GetScene(server.channel(), "cell7", &got).ok());
  EXPECT_EQ(got.json(), text);
  got.clear_json();
  EXPECT_TRUE(google::protobuf::util::MessageDifferencer::Equals(got, listed));
  EXPECT_EQ(GetScene(server.channel(), "nope", &got).error_code(), grpc::StatusCode::NOT_FOUND);
  EXPECT_THAT(ViolationFields(GetScene(server.channel(), "../x", &got)), ElementsAre("scene_id"));
  const grpc::Status unreadable = GetScene(server.channel(), "broken", &got);
  EXPECT_EQ(unreadable.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(unreadable.error_message(), HasSubstr("broken.json"));

  // A session echoes the frames of its scene, by id and sent inline.
  v1::SessionStart by_id = SmallStart(v1::TICK_MODE_CLIENT);
  by_id.set_scene_id("cell7");
  v1::SessionStart inline_scene = SmallStart(v1::TICK_MODE_CLIENT);
  inline_scene.set_scene_json(text);
  for (const v1::SessionStart& start : {by_id, inline_scene}) {
    SessionClient c(server.channel());
    v1::SessionStarted started;
    ASSERT_TRUE(c.Start(start, &started)) << c.Drain().error_message();
    EXPECT_TRUE(google::protobuf::util::MessageDifferencer::Equals(started.frames(), f));
    EXPECT_TRUE(c.Close().ok());
  }
  ExpectCleanExit(server);
}

TEST(PlanningE2e, ScenesComeFromTheScenesDirectoryOrInline) {
  Models models;
  const std::string scene =
      testing::ReadFile(std::string(FORESIGHT_SOURCE_DIR) + "/scenes/pr2_two_cups.json");
  ASSERT_FALSE(scene.empty());
  TempDir scenes;
  scenes.Write("cell7.json", scene);
  ServerProcess server(models.dir.path(), {"--scenes", scenes.path()});
  ASSERT_TRUE(server.WaitServing(kPlanningService)) << server.log();

  v1::SessionStart by_id = SmallStart(v1::TICK_MODE_CLIENT);
  by_id.set_scene_id("cell7");
  v1::SessionStart inline_scene = SmallStart(v1::TICK_MODE_CLIENT);
  inline_scene.set_scene_json(scene);
  for (const v1::SessionStart& start : {by_id, inline_scene, inline_scene}) {
    SessionClient c(server.channel());
    v1::SessionStarted started;
    ASSERT_TRUE(c.Start(start, &started)) << c.Drain().error_message();
    EXPECT_EQ(started.scene_name(), start.has_scene_json() ? "PR2TwoCups" : "cell7");
    v1::TickUpdate t;
    ASSERT_TRUE(c.Tick(&t, 0.0));
    EXPECT_EQ(t.task_costs_size(), 2);
    EXPECT_TRUE(c.Close().ok());
  }
  // The repository's scene is not in this directory.
  SessionClient c(server.channel());
  EXPECT_FALSE(c.Start(SmallStart(v1::TICK_MODE_CLIENT)));
  const grpc::Status s = c.Drain();
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(ViolationFields(s), ElementsAre("start.scene_id"));
  EXPECT_THAT(s.error_message(), HasSubstr("unknown scene 'pr2_two_cups'"));
  ExpectCleanExit(server);
}

// A sphere obstacle, inline or from the scenes directory, once aborted the whole server (the
// obstacle loop asked the sphere for an orientation it may not have).
TEST(PlanningE2e, SphereObstaclesPlanAndLeaveOtherSessionsRunning) {
  Models models;
  std::string scene =
      testing::ReadFile(std::string(FORESIGHT_SOURCE_DIR) + "/scenes/pr2_two_cups.json");
  const std::string anchor = "\"obstacles\": [";
  ASSERT_NE(scene.find(anchor), std::string::npos);
  scene.insert(scene.find(anchor) + anchor.size(),
               "\n    {\"name\": \"ball\", \"type\": \"sphere\", \"position\": [2, 2, 2], "
               "\"radius\": 0.05},");
  TempDir scenes;
  scenes.Write("ball.json", scene);
  ServerProcess server(models.dir.path(), {"--scenes", scenes.path()});
  ASSERT_TRUE(server.WaitServing(kPlanningService)) << server.log();

  SessionClient bystander(server.NewChannel());
  v1::SessionStart plain = SmallStart(v1::TICK_MODE_CLIENT);
  plain.set_scene_json(
      testing::ReadFile(std::string(FORESIGHT_SOURCE_DIR) + "/scenes/pr2_two_cups.json"));
  ASSERT_TRUE(bystander.Start(plain)) << bystander.Drain().error_message();

  v1::SessionStart by_id = SmallStart(v1::TICK_MODE_CLIENT);
  by_id.set_scene_id("ball");
  v1::SessionStart inline_scene = SmallStart(v1::TICK_MODE_CLIENT);
  inline_scene.set_scene_json(scene);
  for (const v1::SessionStart& start : {by_id, inline_scene}) {
    SessionClient c(server.channel());
    ASSERT_TRUE(c.Start(start)) << c.Drain().error_message();
    v1::TickUpdate t;
    ASSERT_TRUE(c.Tick(&t, 0.0));
    EXPECT_EQ(t.task_costs_size(), 2);
    EXPECT_TRUE(c.Close().ok());
  }
  v1::TickUpdate t;
  ASSERT_TRUE(bystander.Tick(&t, 0.0)) << server.log();
  EXPECT_EQ(t.tick(), 1u);
  EXPECT_TRUE(bystander.Close().ok());
  ExpectCleanExit(server);
}

// One session that sends `messages` (after a valid start unless `no_start`), then half-closes;
// returns how the server ended it.
grpc::Status RunBadSession(const std::shared_ptr<grpc::Channel>& channel,
                           const std::vector<v1::SessionRequest>& messages) {
  SessionClient c(channel);
  for (const v1::SessionRequest& m : messages) {
    if (!c.Send(m)) break;
  }
  return c.Close();
}

TEST(PlanningE2e, MalformedAndOutOfOrderMessagesEndTheStream) {
  Models models;
  ServerProcess server(models.dir.path());
  ASSERT_TRUE(server.WaitServing(kPlanningService)) << server.log();
  const auto ch = server.channel();
  const v1::SessionStart good = SmallStart(v1::TICK_MODE_CLIENT);
  const Eigen::VectorXd q = Shared().library.classes[0].trajectories[0].q.col(0);
  struct Case {
    std::string name;
    std::vector<v1::SessionRequest> messages;
    grpc::StatusCode code;
    std::vector<std::string> fields;
  };
  std::vector<Case> cases;
  cases.push_back({"nothing", {}, grpc::StatusCode::FAILED_PRECONDITION, {}});
  cases.push_back(
      {"pose before start", {PoseRequest(0.0, q)}, grpc::StatusCode::FAILED_PRECONDITION, {}});
  cases.push_back({"second start",
                   {StartRequest(good), StartRequest(good)},
                   grpc::StatusCode::FAILED_PRECONDITION,
                   {}});
  {
    v1::SessionStart timed = SmallStart(v1::TICK_MODE_TIMED);
    cases.push_back({"tick in timed mode",
                     {StartRequest(timed), TickRequest()},
                     grpc::StatusCode::FAILED_PRECONDITION,
                     {}});
  }
  {
    v1::SessionRequest rs;
    for (int j = 0; j < 7; ++j) rs.mutable_robot_state()->add_positions(0.0);
    cases.push_back({"robot state when simulated",
                     {StartRequest(good), rs},
                     grpc::StatusCode::FAILED_PRECONDITION,
                     {}});
    v1::SessionStart reported = good;
    reported.set_execution(v1::EXECUTION_MODE_REPORTED);
    rs.mutable_robot_state()->add_positions(0.0);
    cases.push_back({"robot state with 8 joints",
                     {StartRequest(reported), rs},
                     grpc::StatusCode::INVALID_ARGUMENT,
                     {"robot_state.positions"}});
  }
  {
    v1::SessionStart s = good;
    s.set_model_id("nope");
    cases.push_back({"unknown model",
                     {StartRequest(s)},
                     grpc::StatusCode::INVALID_ARGUMENT,
                     {"start.model_id"}});
  }
  {
    v1::SessionStart s = good;
    s.set_scene_id("no_such_scene");
    cases.push_back({"unknown scene",
                     {StartRequest(s)},
                     grpc::StatusCode::INVALID_ARGUMENT,
                     {"start.scene_id"}});
    s.set_scene_id("../etc/passwd");
    cases.push_back({"scene id with a path",
                     {StartRequest(s)},
                     grpc::StatusCode::INVALID_ARGUMENT,
                     {"start.scene_id"}});
    s.set_scene_json("{\"format\": \"foresight-scene\", \"version\": 1}");
    cases.push_back({"incomplete inline scene",
                     {StartRequest(s)},
                     grpc::StatusCode::INVALID_ARGUMENT,
                     {"start.scene_json"}});
    // A valid scene whose 1 cm distance field (millions of nodes) is more than a client may ask
    // the server to build.
    std::string fine =
        testing::ReadFile(std::string(FORESIGHT_SOURCE_DIR) + "/scenes/pr2_two_cups.json");
    const std::string coarse = "\"resolution\": 0.03";
    ASSERT_NE(fine.find(coarse), std::string::npos);
    fine.replace(fine.find(coarse), coarse.size(), "\"resolution\": 0.01");
    s.set_scene_json(fine);
    cases.push_back({"inline scene too fine",
                     {StartRequest(s)},
                     grpc::StatusCode::INVALID_ARGUMENT,
                     {"start.scene_json"}});
    s.clear_scene_json();
    cases.push_back(
        {"no scene", {StartRequest(s)}, grpc::StatusCode::INVALID_ARGUMENT, {"start.scene"}});
  }
  {
    v1::SessionStart s = good;
    s.add_tasks()->set_name("cup9");
    cases.push_back({"unknown task",
                     {StartRequest(s)},
                     grpc::StatusCode::INVALID_ARGUMENT,
                     {"start.tasks[0].name"}});
    s.mutable_tasks(0)->set_name("far");
    for (int j = 0; j < 7; ++j) s.mutable_tasks(0)->add_goal_positions(j == 1 ? 5.0 : 0.0);
    cases.push_back({"goal outside the limits",
                     {StartRequest(s)},
                     grpc::StatusCode::INVALID_ARGUMENT,
                     {"start.tasks[0].goal_positions"}});
  }
  {
    v1::SessionStart s = good;
    s.mutable_planner()->set_waypoints(2);
    s.mutable_planner()->set_iterations(0);
    s.mutable_planner()->set_time_limit(-1.0);
    s.set_tick_period(-0.5);
    s.mutable_occupancy()->set_threshold(2.f);
    s.mutable_occupancy()->set_keyframe_interval(-3);
    cases.push_back(
        {"bad parameters",
         {StartRequest(s)},
         grpc::StatusCode::INVALID_ARGUMENT,
         {"start.planner.waypoints", "start.planner.iterations", "start.planner.time_limit",
          "start.tick_period", "start.occupancy.threshold", "start.occupancy.keyframe_interval"}});
    v1::SessionStart t = SmallStart(v1::TICK_MODE_TIMED);
    t.mutable_planner()->set_time_limit(0.5);  // longer than the tick period
    cases.push_back({"time limit above the period",
                     {StartRequest(t)},
                     grpc::StatusCode::INVALID_ARGUMENT,
                     {"start.planner.time_limit"}});
  }
  {
    cases.push_back({"11 DoF",
                     {StartRequest(good), PoseRequest(0.0, q.head(11))},
                     grpc::StatusCode::INVALID_ARGUMENT,
                     {"pose.positions"}});
    Eigen::VectorXd nan = q;
    nan[3] = std::numeric_limits<double>::quiet_NaN();
    cases.push_back({"NaN",
                     {StartRequest(good), PoseRequest(0.0, nan)},
                     grpc::StatusCode::INVALID_ARGUMENT,
                     {"pose.positions[3]"}});
    cases.push_back({"infinite time",
                     {StartRequest(good), PoseRequest(INFINITY, q)},
                     grpc::StatusCode::INVALID_ARGUMENT,
                     {"pose.time"}});
  }
  for (const Case& k : cases) {
    SCOPED_TRACE(k.name);
    const grpc::Status s = RunBadSession(ch, k.messages);
    EXPECT_EQ(s.error_code(), k.code) << s.error_message();
    if (!k.fields.empty()) {
      EXPECT_THAT(ViolationFields(s), IsSupersetOf(k.fields)) << s.error_message();
    }
  }

  // Recoverable problems become diagnostics; the session goes on and completes.
  SessionClient c(ch);
  ASSERT_TRUE(c.Start(good));
  ASSERT_TRUE(c.Send(PoseRequest(1.0, q, 5)));
  ASSERT_TRUE(c.Send(PoseRequest(0.5, q, 6)));  // back in time: ignored
  ASSERT_TRUE(c.Send(PoseRequest(1.1, q, 4)));  // seq not increasing: ignored
  ASSERT_TRUE(c.Send(v1::SessionRequest()));    // empty envelope: ignored
  v1::TickUpdate t;
  ASSERT_TRUE(c.Tick(&t, 2.0, 9));
  EXPECT_EQ(t.poses_received(), 1u);
  EXPECT_EQ(t.last_seq(), 9u);
  ASSERT_TRUE(c.Send(TickRequest(1.0, 10)));  // before the previous tick: ignored
  ASSERT_TRUE(c.Tick(&t, 3.0, 11));
  EXPECT_EQ(t.tick(), 2u);
  EXPECT_EQ(t.last_seq(), 11u);
  std::vector<uint64_t> seqs;
  for (const v1::Diagnostic& d : c.diagnostics) seqs.push_back(d.seq());
  EXPECT_THAT(seqs, IsSupersetOf({6u, 4u, 0u, 10u}));
  for (const v1::Diagnostic& d : c.diagnostics) {
    EXPECT_NE(d.code(), 0);
    EXPECT_FALSE(d.message().empty());
  }
  EXPECT_TRUE(c.Close().ok());

  // GetOccupancy's own errors.
  v1::GetOccupancyResponse r;
  EXPECT_EQ(GetOccupancy(ch, "s-0000000000000000", v1::OCTOMAP_FORMAT_FULL, &r).error_code(),
            grpc::StatusCode::NOT_FOUND);
  EXPECT_THAT(ViolationFields(GetOccupancy(ch, "", v1::OCTOMAP_FORMAT_FULL, &r)),
              ElementsAre("session_id"));
  EXPECT_THAT(ViolationFields(GetOccupancy(ch, "x", v1::OCTOMAP_FORMAT_FULL, &r, 1.5f)),
              ElementsAre("occupancy_threshold"));
  ExpectCleanExit(server);
}

TEST(PlanningE2e, ConcurrentSessionsOneFailingOneCompleting) {
  Models models;
  ServerProcess server(models.dir.path(), {"--planning-threads", "2"});
  ASSERT_TRUE(server.WaitServing(kPlanningService)) << server.log();
  const motion::Trajectory& motion = Shared().library.classes[1].trajectories[2];
  std::atomic<int> good_ticks{0};
  grpc::Status good_status, bad_status;
  std::thread good([&] {
    SessionClient c(server.NewChannel());
    if (!c.Start(SmallStart(v1::TICK_MODE_CLIENT))) return;
    int next = 0;
    for (int i = 0; i < 8; ++i) {
      FeedUntil(c, motion, 0.2 * i, &next);
      v1::TickUpdate t;
      if (!c.Tick(&t, 0.2 * i)) break;
      if (t.tick() == static_cast<uint64_t>(i) + 1) ++good_ticks;
    }
    good_status = c.Close();
  });
  std::thread bad([&] {
    SessionClient c(server.NewChannel());
    if (!c.Start(SmallStart(v1::TICK_MODE_CLIENT))) return;
    v1::TickUpdate t;
    (void)c.Tick(&t, 0.0);
    Eigen::VectorXd q = motion.q.col(0);
    q[0] = std::numeric_limits<double>::infinity();
    (void)c.Send(PoseRequest(0.1, q));
    bad_status = c.Drain();
  });
  good.join();
  bad.join();
  EXPECT_EQ(bad_status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_TRUE(good_status.ok()) << good_status.error_message();
  EXPECT_EQ(good_ticks.load(), 8);
  ExpectCleanExit(server);
}

TEST(PlanningE2e, ClientThatDisconnectsMidStreamFreesItsSlot) {
  Models models;
  ServerProcess server(models.dir.path(), {"--max-sessions", "1"});
  ASSERT_TRUE(server.WaitServing(kPlanningService)) << server.log();
  {
    auto channel = server.NewChannel();
    SessionClient c(channel);
    ASSERT_TRUE(c.Start(SmallStart(v1::TICK_MODE_CLIENT)));
    v1::TickUpdate t;
    ASSERT_TRUE(c.Tick(&t, 0.0));
    ASSERT_TRUE(c.Send(TickRequest()));  // a tick in flight when the client vanishes
    c.context().TryCancel();
    EXPECT_EQ(c.Drain().error_code(), grpc::StatusCode::CANCELLED);
  }
  // The slot comes back once the server has seen the cancellation (bounded wait).
  grpc::Status last;
  for (int attempt = 0; attempt < 300; ++attempt) {
    SessionClient c(server.channel());
    if (c.Start(SmallStart(v1::TICK_MODE_CLIENT))) {
      v1::TickUpdate t;
      EXPECT_TRUE(c.Tick(&t, 0.0));
      last = c.Close();
      break;
    }
    last = c.Drain();
    if (last.error_code() != grpc::StatusCode::RESOURCE_EXHAUSTED) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  EXPECT_TRUE(last.ok()) << last.error_message();
  ExpectCleanExit(server);
}

TEST(PlanningE2e, SessionCapGivesResourceExhausted) {
  Models models;
  ServerProcess server(models.dir.path(), {"--max-sessions", "2"});
  ASSERT_TRUE(server.WaitServing(kPlanningService)) << server.log();
  auto first = std::make_unique<SessionClient>(server.NewChannel());
  SessionClient second(server.NewChannel());
  ASSERT_TRUE(first->Start(SmallStart(v1::TICK_MODE_CLIENT)));
  ASSERT_TRUE(second.Start(SmallStart(v1::TICK_MODE_TIMED)));
  {
    SessionClient third(server.NewChannel());
    EXPECT_FALSE(third.Start(SmallStart(v1::TICK_MODE_CLIENT)));
    const grpc::Status s = third.Drain();
    EXPECT_EQ(s.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
    EXPECT_EQ(ErrorReason(s), "SESSION_CAP_REACHED");
  }
  // The held sessions are undisturbed.
  v1::TickUpdate t;
  EXPECT_TRUE(first->Tick(&t, 0.0));
  EXPECT_TRUE(first->Close().ok());
  first.reset();
  grpc::Status last;
  for (int attempt = 0; attempt < 300; ++attempt) {
    SessionClient again(server.channel());
    if (again.Start(SmallStart(v1::TICK_MODE_CLIENT))) {
      last = again.Close();
      break;
    }
    last = again.Drain();
    if (last.error_code() != grpc::StatusCode::RESOURCE_EXHAUSTED) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  EXPECT_TRUE(last.ok()) << last.error_message();
  EXPECT_TRUE(second.ReadTick(&t));
  EXPECT_TRUE(second.Close().ok());
  ExpectCleanExit(server);
}

TEST(PlanningE2e, SigtermEndsLiveSessionsWithUnavailableAndExitsZero) {
  Models models;
  // Caps raised so that a tick may run for long, as an operator may allow.
  ServerProcess server(models.dir.path(), {"--max-tick-work", "1e9", "--max-tick-time", "10"});
  ASSERT_TRUE(server.WaitServing(kPlanningService)) << server.log();
  SessionClient timed(server.NewChannel());
  SessionClient client(server.NewChannel());
  ASSERT_TRUE(timed.Start(SmallStart(v1::TICK_MODE_TIMED)));
  v1::SessionStart slow = SmallStart(v1::TICK_MODE_CLIENT);
  slow.mutable_planner()->set_iterations(10000);  // a tick that would run for long
  slow.mutable_planner()->set_waypoints(200);
  slow.mutable_planner()->set_rollouts(50);
  ASSERT_TRUE(client.Start(slow));
  v1::TickUpdate t;
  ASSERT_TRUE(timed.ReadTick(&t));
  ASSERT_TRUE(client.Send(TickRequest(0.0)));

  const testing::ProcessExit e = server.Terminate(std::chrono::seconds(5));
  std::vector<v1::TickUpdate> rest;
  const grpc::Status a = timed.Drain(&rest);
  const grpc::Status b = client.Drain();
  EXPECT_EQ(a.error_code(), grpc::StatusCode::UNAVAILABLE) << a.error_message();
  EXPECT_EQ(b.error_code(), grpc::StatusCode::UNAVAILABLE) << b.error_message();
  // Both resumable, with what a client needs to resume: the timed one at its next tick boundary,
  // the long client-ticked one once its tick was cut short (not sent: it would differ from the
  // tick a resumed session computes).
  EXPECT_EQ(ErrorReason(a), "SESSION_DRAINING");
  EXPECT_EQ(ErrorReason(b), "SESSION_DRAINING");
  const std::map<std::string, std::string> meta = testing::ErrorMetadata(a);
  EXPECT_EQ(meta.count("resume_key"), 1u);
  EXPECT_EQ(meta.count("session_id") ? meta.at("session_id") : "", timed.session_id);
  const uint64_t last = rest.empty() ? t.tick() : rest.back().tick();
  EXPECT_EQ(meta.count("ticks") ? meta.at("ticks") : "", std::to_string(last));
  EXPECT_EQ(testing::ErrorMetadata(b).count("ticks") ? testing::ErrorMetadata(b).at("ticks") : "",
            "0");
  EXPECT_TRUE(e.exited) << "not exited within 5 s of SIGTERM\n" << server.log();
  EXPECT_EQ(e.code, 0) << server.log();
  RecordProperty("shutdown_seconds", std::to_string(e.seconds));
  EXPECT_THAT(server.log(), HasSubstr("event=shutdown_done"));
}

// The poses of `motion` sent before index `next`, as a resume history.
void AddHistory(const motion::Trajectory& motion, int next, v1::SessionResume* resume) {
  for (int i = 0; i < next; ++i) {
    v1::HumanPose* p = resume->add_poses();
    p->set_time(motion.time[i]);
    for (int d = 0; d < motion::kHumanDof; ++d) p->add_positions(motion.q(d, i));
  }
}

TEST(PlanningE2e, AResumedSessionContinuesTheLostOne) {
  Models models;
  ServerProcess server(models.dir.path());
  ASSERT_TRUE(server.WaitServing(kPlanningService)) << server.log();
  const motion::Trajectory& motion = Shared().library.classes[1].trajectories[1];
  const double period = 0.2;
  constexpr int kTicks = 8;
  constexpr int kLost = 4;  // ticks the lost session delivered
  const auto tick_time = [&](int k) { return motion.time[0] + k * period; };

  // The uninterrupted session.
  std::vector<v1::TickUpdate> whole;
  {
    SessionClient c(server.NewChannel());
    ASSERT_TRUE(c.Start(SmallStart(v1::TICK_MODE_CLIENT))) << server.log();
    int next = 0;
    for (int k = 1; k <= kTicks; ++k) {
      FeedUntil(c, motion, tick_time(k), &next);
      v1::TickUpdate u;
      ASSERT_TRUE(c.Tick(&u, tick_time(k)));
      whole.push_back(u);
    }
    ASSERT_TRUE(c.Close().ok());
  }

  // The same session lost after kLost ticks, with the poses of the next tick already sent.
  v1::SessionStarted lost_started;
  v1::TickUpdate last;
  int next = 0;
  {
    SessionClient c(server.NewChannel());
    ASSERT_TRUE(c.Start(SmallStart(v1::TICK_MODE_CLIENT), &lost_started));
    EXPECT_THAT(lost_started.resume_key(), ::testing::MatchesRegex("[0-9a-f]{16}"));
    EXPECT_EQ(lost_started.resumed_poses(), 0u);
    for (int k = 1; k <= kLost; ++k) {
      FeedUntil(c, motion, tick_time(k), &next);
      ASSERT_TRUE(c.Tick(&last, tick_time(k)));
    }
    FeedUntil(c, motion, tick_time(kLost + 1), &next);
    c.context().TryCancel();
    (void)c.Drain();
  }

  // Resumed: seeded with every pose sent, from the robot state of the last tick received.
  v1::SessionStart start = SmallStart(v1::TICK_MODE_CLIENT);
  v1::SessionResume* resume = start.mutable_resume();
  resume->set_resume_key(lost_started.resume_key());
  resume->set_previous_session_id(lost_started.session_id());
  resume->set_ticks(last.tick());
  AddHistory(motion, next, resume);
  *start.mutable_start_state() = last.robot_state();
  SessionClient c(server.NewChannel());
  v1::SessionStarted started;
  ASSERT_TRUE(c.Start(start, &started)) << server.log();
  EXPECT_EQ(started.resumed_poses(), static_cast<uint64_t>(next));
  EXPECT_EQ(started.resume_key(), lost_started.resume_key());
  EXPECT_NE(started.session_id(), lost_started.session_id());
  for (int k = kLost + 1; k <= kTicks; ++k) {
    FeedUntil(c, motion, tick_time(k), &next);
    v1::TickUpdate u;
    ASSERT_TRUE(c.Tick(&u, tick_time(k)));
    const v1::TickUpdate& want = whole[static_cast<size_t>(k - 1)];
    EXPECT_EQ(u.tick(), want.tick()) << "tick numbers continue the lost session's";
    EXPECT_EQ(u.poses_received(), want.poses_received());
    ASSERT_EQ(u.class_probabilities_size(), want.class_probabilities_size());
    for (int m = 0; m < u.class_probabilities_size(); ++m) {
      EXPECT_NEAR(u.class_probabilities(m), want.class_probabilities(m), 1e-12)
          << "tick " << k << " class " << m;
    }
    if (k == kLost + 1) {
      // The plans continue from where the robot was.
      ASSERT_EQ(u.robot_state().positions_size(), last.robot_state().positions_size());
      for (int j = 0; j < u.robot_state().positions_size(); ++j) {
        EXPECT_DOUBLE_EQ(u.robot_state().positions(j), last.robot_state().positions(j));
      }
    }
  }
  EXPECT_TRUE(c.Close().ok());
  EXPECT_THAT(server.log(), HasSubstr("resumes=" + lost_started.session_id()));
}

TEST(PlanningE2e, ResumeHistoryFromAnotherModelOrSceneOrOverTheCapIsRefused) {
  Models models;
  // Another model: the same library trained with another seed (other content, so another key).
  model::TrainingParams other = FastTraining(2, 30, 20, 0.1);
  other.gmm.seed = 4;
  models.dir.Write("other.fsb",
                   model::SerializeBundle(*model::TrainMotionModel(Shared().library, other)));
  ServerProcess server(models.dir.path(), {"--max-resume-poses", "5"});
  ASSERT_TRUE(server.WaitServing(kPlanningService)) << server.log();
  v1::SessionStarted started;
  {
    SessionClient c(server.NewChannel());
    ASSERT_TRUE(c.Start(SmallStart(v1::TICK_MODE_CLIENT), &started));
    EXPECT_EQ(started.max_resume_poses(), 5u);
    ASSERT_TRUE(c.Close().ok());
  }
  const motion::Trajectory& motion = Shared().library.classes[0].trajectories[0];
  const auto refused = [&](const v1::SessionStart& start) {
    SessionClient c(server.NewChannel());
    EXPECT_FALSE(c.Start(start));
    return c.Drain();
  };
  v1::SessionStart base = SmallStart(v1::TICK_MODE_CLIENT);
  base.mutable_resume()->set_resume_key(started.resume_key());
  AddHistory(motion, 4, base.mutable_resume());

  v1::SessionStart other_model = base;
  other_model.set_model_id("other");
  grpc::Status s = refused(other_model);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << s.error_message();
  EXPECT_THAT(ViolationFields(s), ElementsAre("start.resume.resume_key"));

  v1::SessionStart other_scene = base;
  other_scene.set_scene_id("pr2_two_cups_facing");
  s = refused(other_scene);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << s.error_message();
  EXPECT_THAT(ViolationFields(s), ElementsAre("start.resume.resume_key"));

  v1::SessionStart no_key = base;
  no_key.mutable_resume()->clear_resume_key();
  EXPECT_THAT(ViolationFields(refused(no_key)), ElementsAre("start.resume.resume_key"));

  v1::SessionStart too_long = base;
  AddHistory(motion, 2, too_long.mutable_resume());  // 6 poses, the cap is 5
  s = refused(too_long);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED) << s.error_message();
  EXPECT_EQ(ErrorReason(s), "RESUME_HISTORY_TOO_LONG");

  // The server goes on, and the valid history is taken.
  SessionClient c(server.NewChannel());
  v1::SessionStarted resumed;
  ASSERT_TRUE(c.Start(base, &resumed)) << server.log();
  EXPECT_EQ(resumed.resumed_poses(), 4u);
  EXPECT_TRUE(c.Close().ok());
}

TEST(PlanningE2e, MaxSessionAgeEndsSessionsResumablyAtATickBoundary) {
  Models models;
  ServerProcess server(models.dir.path(), {"--max-session-age", "1"});
  ASSERT_TRUE(server.WaitServing(kPlanningService)) << server.log();
  SessionClient c(server.NewChannel());
  ASSERT_TRUE(c.Start(SmallStart(v1::TICK_MODE_TIMED)));
  std::vector<v1::TickUpdate> ticks;
  const grpc::Status s = c.Drain(&ticks);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::UNAVAILABLE) << s.error_message();
  EXPECT_EQ(ErrorReason(s), "SESSION_EXPIRED");
  ASSERT_FALSE(ticks.empty());
  const std::map<std::string, std::string> meta = testing::ErrorMetadata(s);
  EXPECT_EQ(meta.count("ticks") ? meta.at("ticks") : "", std::to_string(ticks.back().tick()));
  EXPECT_EQ(meta.count("session_id") ? meta.at("session_id") : "", c.session_id);
  // The server keeps serving.
  SessionClient next(server.NewChannel());
  EXPECT_TRUE(next.Start(SmallStart(v1::TICK_MODE_CLIENT)));
}

TEST(PlanningE2e, TheSessionStreamServesItsOwnOctomap) {
  Models models;
  ServerProcess server(models.dir.path());
  ASSERT_TRUE(server.WaitServing(kPlanningService)) << server.log();
  const motion::Trajectory& motion = Shared().library.classes[2].trajectories[0];
  SessionClient c(server.NewChannel());
  ASSERT_TRUE(c.Start(SmallStart(v1::TICK_MODE_CLIENT)));
  v1::SessionRequest ask;
  ask.mutable_octomap()->set_format(v1::OCTOMAP_FORMAT_FULL);
  // Before the first tick: a diagnostic, and the session goes on.
  ASSERT_TRUE(c.Send(ask));
  int next = 0;
  FeedUntil(c, motion, motion.time[0] + 0.4, &next);
  v1::TickUpdate u;
  ASSERT_TRUE(c.Tick(&u, motion.time[0] + 0.4));
  ASSERT_EQ(c.diagnostics.size(), 1u);
  EXPECT_EQ(c.diagnostics[0].code(), static_cast<int>(grpc::StatusCode::FAILED_PRECONDITION));
  ASSERT_TRUE(c.Send(ask));
  v1::GetOccupancyResponse on_stream;
  ASSERT_TRUE(c.ReadOctomap(&on_stream));
  v1::GetOccupancyResponse unary;
  ASSERT_TRUE(GetOccupancy(server.channel(), c.session_id, v1::OCTOMAP_FORMAT_FULL, &unary).ok());
  EXPECT_EQ(on_stream.tick(), u.tick());
  EXPECT_EQ(on_stream.format(), v1::OCTOMAP_FORMAT_FULL);
  EXPECT_EQ(on_stream.voxel_count(), unary.voxel_count());
  EXPECT_EQ(on_stream.octomap(), unary.octomap());
  EXPECT_GT(on_stream.voxel_count(), 0);
  // A malformed request ends the stream like any malformed message.
  v1::SessionRequest bad;
  bad.mutable_octomap()->set_occupancy_threshold(2.0f);
  ASSERT_TRUE(c.Send(bad));
  const grpc::Status s = c.Drain();
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(ViolationFields(s), ElementsAre("octomap.occupancy_threshold"));
  ExpectCleanExit(server);
}

// ---- Hostile and clumsy clients -----------------------------------------------------------

constexpr char kSessionMethod[] = "/foresight.v1.PlanningService/Session";

// A client scene file: the repository's scene with `obstacles` (JSON array items) added.
std::string SceneWith(const std::string& obstacles) {
  std::string scene =
      testing::ReadFile(std::string(FORESIGHT_SOURCE_DIR) + "/scenes/pr2_two_cups.json");
  const std::string anchor = "\"obstacles\": [";
  scene.insert(scene.find(anchor) + anchor.size(), obstacles + ",");
  return scene;
}

// Starts a session with `start` and returns how the server ended it (after a tick if it began).
grpc::Status StartAndClose(const std::shared_ptr<grpc::Channel>& channel,
                           const v1::SessionStart& start) {
  SessionClient c(channel);
  if (!c.Start(start)) return c.Drain();
  v1::TickUpdate t;
  if (!c.Tick(&t, 0.0)) return c.Drain();
  return c.Close();
}

// One finite pose value of 1e154 once made every class score -inf: the session delivered no
// tick ever again while its stream stayed open.
TEST(PlanningE2e, PoseValuesBeyondTheHumanModelEndOnlyTheirSession) {
  Models models;
  ServerProcess server(models.dir.path());
  ASSERT_TRUE(server.WaitServing(kPlanningService)) << server.log();
  const motion::Trajectory& motion = Shared().library.classes[0].trajectories[0];
  SessionClient bystander(server.NewChannel());
  ASSERT_TRUE(bystander.Start(SmallStart(v1::TICK_MODE_CLIENT)));
  for (const double huge : {1e154, -1e300, 50.0}) {
    SessionClient c(server.NewChannel());
    ASSERT_TRUE(c.Start(SmallStart(v1::TICK_MODE_CLIENT)));
    ASSERT_TRUE(c.Send(PoseRequest(0.0, motion.q.col(0))));
    Eigen::VectorXd q = motion.q.col(1);
    q[1] = huge;  // pelvis y, +-10 m in the human model
    (void)c.Send(PoseRequest(0.1, q));
    (void)c.Send(TickRequest(0.1));
    const grpc::Status s = c.Drain();
    EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << huge;
    EXPECT_THAT(ViolationFields(s), ElementsAre("pose.positions")) << huge;
  }
  SessionClient timing(server.NewChannel());
  ASSERT_TRUE(timing.Start(SmallStart(v1::TICK_MODE_CLIENT)));
  ASSERT_TRUE(timing.Send(PoseRequest(1e300, motion.q.col(0))));
  EXPECT_THAT(ViolationFields(timing.Drain()), ElementsAre("pose.time"));
  v1::TickUpdate t;
  ASSERT_TRUE(bystander.Tick(&t, 0.0)) << server.log();
  EXPECT_EQ(t.tick(), 1u);
  EXPECT_TRUE(bystander.Close().ok());
  ExpectCleanExit(server);
}

// One unparseable message mid-stream once passed for the client's half-close: the session ended
// OK with the later poses and the tick dropped.
TEST(PlanningE2e, AMalformedMessageMidStreamFailsTheSession) {
  Models models;
  ServerProcess server(models.dir.path());
  ASSERT_TRUE(server.WaitServing(kPlanningService)) << server.log();
  const motion::Trajectory& motion = Shared().library.classes[0].trajectories[0];
  testing::RawStream stream(server.channel(), kSessionMethod);
  ASSERT_TRUE(stream.WriteMessage(StartRequest(SmallStart(v1::TICK_MODE_CLIENT))));
  ASSERT_TRUE(stream.WriteMessage(PoseRequest(0.0, motion.q.col(0))));
  ASSERT_TRUE(stream.Write(testing::Bytes("\x12\x05\x0a\xff")));  // a truncated pose
  (void)stream.WriteMessage(PoseRequest(0.1, motion.q.col(1)));
  (void)stream.WriteMessage(TickRequest(0.1));
  std::vector<v1::SessionResponse> responses;
  const grpc::Status s = stream.Close(&responses);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << s.error_message();
  EXPECT_EQ(ErrorReason(s), "MALFORMED_MESSAGE");
  EXPECT_THAT(s.error_message(), HasSubstr("message 3"));
  for (const v1::SessionResponse& r : responses) EXPECT_FALSE(r.has_tick());
  // GetOccupancy's body is parsed by the server too.
  const grpc::Status unary = testing::RawUnaryCall(
      server.channel(), "/foresight.v1.PlanningService/GetOccupancy", testing::Bytes("\xff"));
  EXPECT_EQ(unary.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(ErrorReason(unary), "MALFORMED_MESSAGE");
  ExpectCleanExit(server);
}

TEST(PlanningE2e, LongIdsAreInvalidArgumentAndLabelsAreEscapedInTheLog) {
  Models models;
  ServerProcess server(models.dir.path());
  ASSERT_TRUE(server.WaitServing(kPlanningService)) << server.log();
  v1::GetOccupancyResponse served;
  const grpc::Status s =
      GetOccupancy(server.channel(), std::string(10000, 's'), v1::OCTOMAP_FORMAT_BINARY, &served);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << s.error_message();
  EXPECT_THAT(ViolationFields(s), ElementsAre("session_id"));
  v1::SessionStart start = SmallStart(v1::TICK_MODE_CLIENT);
  start.set_model_id(std::string(10000, 'm'));
  const grpc::Status m = StartAndClose(server.channel(), start);
  EXPECT_EQ(m.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_LT(m.error_message().size(), 300u);

  start = SmallStart(v1::TICK_MODE_CLIENT);
  start.set_label("cell\r\x1b[2Jforged event=session_failed");
  EXPECT_TRUE(StartAndClose(server.channel(), start).ok());
  const std::string log = server.log();
  EXPECT_THAT(log, HasSubstr("label=\"cell\\r\\x1b[2Jforged event=session_failed\""));
  EXPECT_EQ(log.find('\x1b'), std::string::npos);
  EXPECT_EQ(log.find('\r'), std::string::npos);
  ExpectCleanExit(server);
}

// A scene could read any file the server can, and its errors told whether the file existed.
TEST(PlanningE2e, SceneFilesResolveInsideTheScenesDirectoryOnly) {
  Models models;
  TempDir scenes, outside;
  {
    octomap::OcTree tree(0.05);
    tree.updateNode(octomap::point3d(2.0f, 2.0f, 2.0f), true);
    std::ostringstream bytes;
    ASSERT_TRUE(tree.writeBinaryConst(bytes));
    scenes.Write("maps/block.bt", bytes.str());
    outside.Write("secret.bt", bytes.str());
    const std::string whole = bytes.str();
    scenes.Write("maps/cut.bt", whole.substr(0, whole.size() - 2));
  }
  ServerProcess server(models.dir.path(), {"--scenes", scenes.path()});
  ASSERT_TRUE(server.WaitServing(kPlanningService)) << server.log();
  const auto octree = [](const std::string& file) {
    return "{\"name\": \"map\", \"type\": \"octree\", \"position\": [0, 0, 0], \"file\": \"" +
           file + "\"}";
  };
  v1::SessionStart start = SmallStart(v1::TICK_MODE_CLIENT);
  start.set_scene_json(SceneWith(octree("maps/block.bt")));
  EXPECT_TRUE(StartAndClose(server.channel(), start).ok()) << server.log();

  std::vector<std::string> messages;
  for (const std::string& file :
       {outside.File("secret.bt"), outside.File("missing.bt"), std::string("/etc/hostname"),
        std::string("../secret.bt"), std::string("maps/../../secret.bt")}) {
    start.set_scene_json(SceneWith(octree(file)));
    const grpc::Status s = StartAndClose(server.channel(), start);
    EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << file;
    EXPECT_THAT(ViolationFields(s), ElementsAre("start.scene_json")) << file;
    EXPECT_THAT(s.error_message(),
                HasSubstr("must be a relative path inside the scenes directory"));
    EXPECT_THAT(s.error_message(), Not(HasSubstr(scenes.path())));
    EXPECT_THAT(s.error_message(), Not(HasSubstr("not found")));
  }
  // Inside the directory: a missing file is named as the scene names it, a damaged one refused.
  start.set_scene_json(SceneWith(octree("maps/none.bt")));
  grpc::Status s = StartAndClose(server.channel(), start);
  EXPECT_THAT(s.error_message(), HasSubstr("'maps/none.bt' not found in the scenes directory"));
  start.set_scene_json(SceneWith(octree("maps/cut.bt")));
  s = StartAndClose(server.channel(), start);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(s.error_message(), HasSubstr("octree 'maps/cut.bt'"));
  EXPECT_THAT(s.error_message(), HasSubstr("truncated"));
  EXPECT_THAT(s.error_message(), Not(HasSubstr(scenes.path())));
  ExpectCleanExit(server);
}

// A cylinder of radius 1e308 was ignored, a field of 1 m over +-1e12 m lost every obstacle, and
// 20k boxes within 5 m of everything held a planning worker for minutes.
TEST(PlanningE2e, AbsurdAndCostlyInlineScenesAreRefusedBeforeAnyBuild) {
  Models models;
  ServerProcess server(models.dir.path());
  ASSERT_TRUE(server.WaitServing(kPlanningService)) << server.log();
  v1::SessionStart start = SmallStart(v1::TICK_MODE_CLIENT);
  start.set_scene_json(SceneWith(
      "{\"name\": \"huge\", \"type\": \"cylinder\", \"position\": [0, 0, 0], \"radius\": 1e308, "
      "\"length\": 1}"));
  grpc::Status s = StartAndClose(server.channel(), start);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(s.error_message(), HasSubstr("/obstacles/0/radius"));

  std::string wide = SceneWith(
      "{\"name\": \"box\", \"type\": \"box\", \"position\": [0, 0, 0], \"size\": [1, 1, 1]}");
  const std::string field = "\"distance_field\": {\"resolution\": 0.03, \"max_distance\": 0.5}";
  ASSERT_NE(wide.find(field), std::string::npos);
  wide.replace(wide.find(field), field.size(),
               "\"distance_field\": {\"resolution\": 1, \"min\": [-1e12, -1e12, -1e12], "
               "\"max\": [1e12, 1e12, 1e12]}");
  start.set_scene_json(wide);
  s = StartAndClose(server.channel(), start);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(s.error_message(), HasSubstr("/distance_field/min/0"));

  std::string boxes;
  for (int i = 0; i < 4000; ++i) {
    if (i > 0) boxes += ",";
    boxes += "{\"name\": \"b" + std::to_string(i) +
             "\", \"type\": \"box\", \"position\": [0.4, 0, 0.8], \"size\": [0.01, 0.01, 0.01]}";
  }
  std::string costly = SceneWith(boxes);
  costly.replace(costly.find(field), field.size(),
                 "\"distance_field\": {\"resolution\": 0.03, \"max_distance\": 5}");
  start.set_scene_json(costly);
  s = StartAndClose(server.channel(), start);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(s.error_message(), ::testing::AnyOf(HasSubstr("primitive-node evaluations"),
                                                  HasSubstr("obstacles exceed the limit")));
  start.set_scene_json(std::string(2 << 20, ' '));
  s = StartAndClose(server.channel(), start);
  EXPECT_THAT(ViolationFields(s), ElementsAre("start.scene_json"));
  // The server is unharmed.
  EXPECT_TRUE(StartAndClose(server.channel(), SmallStart(v1::TICK_MODE_CLIENT)).ok());
  ExpectCleanExit(server);
}

// A start that lists no tasks plans every goal of its scene: the cap counts those too.
TEST(PlanningE2e, TheTickWorkCapCountsTheScenesGoalsWhenNoTaskIsListed) {
  Models models;
  // SmallStart: 24 waypoints x 5 iterations x 6 rollouts = 720 per task; the scene has 2 goals.
  ServerProcess server(models.dir.path(), {"--max-tick-work", "1000"});
  ASSERT_TRUE(server.WaitServing(kPlanningService)) << server.log();
  grpc::Status s = StartAndClose(server.channel(), SmallStart(v1::TICK_MODE_CLIENT));
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << s.error_message();
  EXPECT_THAT(ViolationFields(s), ElementsAre("start.planner"));
  EXPECT_THAT(s.error_message(), HasSubstr("--max-tick-work"));
  v1::SessionStart one = SmallStart(v1::TICK_MODE_CLIENT);
  one.add_tasks()->set_name("cup1");
  s = StartAndClose(server.channel(), one);
  EXPECT_TRUE(s.ok()) << s.error_message();
  ExpectCleanExit(server);
}

// A keypoint pose: every joint of `set` that stands for a point of the model, where a person
// `scale` times the model's size in posture q shows it, with confidence 1.
v1::SessionRequest KeypointPoseRequest(double time, const Eigen::Ref<const Eigen::VectorXd>& q,
                                       const motion::JointSet& set, double scale = 1.0,
                                       uint64_t seq = 0) {
  const motion::HumanModel model;
  const motion::KeypointFrame frame = motion::RenderKeypoints(model, set, q, scale);
  v1::SessionRequest r;
  r.set_seq(seq);
  r.mutable_pose()->set_time(time);
  for (std::size_t j = 0; j < set.joints.size(); ++j) {
    if (set.joints[j].landmark.empty()) continue;
    v1::Keypoint* k = r.mutable_pose()->add_keypoints();
    k->set_name(set.joints[j].name);
    const Eigen::Index c = static_cast<Eigen::Index>(j);
    k->mutable_position()->set_x(frame.p(0, c));
    k->mutable_position()->set_y(frame.p(1, c));
    k->mutable_position()->set_z(frame.p(2, c));
    k->set_confidence(1.0);
  }
  return r;
}

TEST(PlanningE2e, KeypointPosesAreFittedAndClassifiedAsTheirPostures) {
  Models models;
  ServerProcess server(models.dir.path());
  ASSERT_TRUE(server.WaitServing(kPlanningService)) << server.log();
  const auto ch = server.channel();
  const motion::JointSet& set = motion::AzureKinectJointSet();
  const double scale = 1.1;  // a taller person than the model, estimated over the first second
  for (const motion::MotionClass& c : Shared().library.classes) {
    const motion::Trajectory& t = c.trajectories[1];
    SCOPED_TRACE(t.source);
    SessionClient angles(ch);
    SessionClient keypoints(ch);
    v1::SessionStarted started;
    ASSERT_TRUE(angles.Start(SmallStart(v1::TICK_MODE_CLIENT)));
    ASSERT_TRUE(keypoints.Start(SmallStart(v1::TICK_MODE_CLIENT), &started));
    EXPECT_EQ(started.keypoint_joint_set(), "azure_kinect");
    EXPECT_EQ(started.keypoint_joint_names_size(), 32);
    v1::TickUpdate a;
    v1::TickUpdate k;
    for (int i = 0; i < t.size(); ++i) {
      ASSERT_TRUE(angles.Send(PoseRequest(t.time[i], t.q.col(i))));
      ASSERT_TRUE(keypoints.Send(KeypointPoseRequest(t.time[i], t.q.col(i), set, scale)));
      if (i % 20 != 19 && i + 1 != t.size()) continue;
      ASSERT_TRUE(angles.Tick(&a, t.time[i]));
      ASSERT_TRUE(keypoints.Tick(&k, t.time[i]));
      ASSERT_TRUE(k.has_keypoint_fit());
      EXPECT_FALSE(a.has_keypoint_fit());
      EXPECT_EQ(k.poses_received(), a.poses_received());
      EXPECT_EQ(k.keypoint_fit().poses_fitted(), static_cast<uint64_t>(i + 1));
      EXPECT_EQ(k.keypoint_fit().poses_ignored(), 0u);
      // Exact keypoints: what is left is the motion model's lag, well under a centimetre.
      EXPECT_LT(k.keypoint_fit().residual_rms(), 0.01);
      EXPECT_EQ(k.keypoint_fit().body_scale_settled(), t.time[i] - t.time[0] >= 1.0);
      if (k.keypoint_fit().body_scale_settled()) {
        EXPECT_NEAR(k.keypoint_fit().body_scale(), scale, 0.01);
      }
    }
    // The fitted postures tell the classes apart as the postures themselves do.
    ASSERT_EQ(k.class_probabilities_size(), a.class_probabilities_size());
    double l1 = 0.0;
    for (int i = 0; i < a.class_probabilities_size(); ++i) {
      l1 += std::abs(k.class_probabilities(i) - a.class_probabilities(i));
    }
    EXPECT_LT(l1, 0.1);
    EXPECT_TRUE(angles.Close().ok());
    EXPECT_TRUE(keypoints.Close().ok());
    EXPECT_TRUE(keypoints.diagnostics.empty());
  }
  ExpectCleanExit(server);
}

TEST(PlanningE2e, MalformedKeypointPosesEndTheStreamAndUnfittableOnesAreIgnored) {
  Models models;
  ServerProcess server(models.dir.path());
  ASSERT_TRUE(server.WaitServing(kPlanningService)) << server.log();
  const auto ch = server.channel();
  const v1::SessionStart good = SmallStart(v1::TICK_MODE_CLIENT);
  const motion::JointSet& set = motion::AzureKinectJointSet();
  const motion::Trajectory& t = Shared().library.classes[0].trajectories[0];
  const v1::SessionRequest pose = KeypointPoseRequest(0.0, t.q.col(0), set);
  struct Case {
    std::string name;
    std::vector<v1::SessionRequest> messages;
    std::string field;
  };
  std::vector<Case> cases;
  {
    v1::SessionRequest r = pose;
    r.mutable_pose()->mutable_keypoints(2)->set_name("KNEE_SIDEWAYS");
    cases.push_back({"unknown joint", {StartRequest(good), r}, "pose.keypoints[2].name"});
    r = pose;
    *r.mutable_pose()->add_keypoints() = r.pose().keypoints(0);
    cases.push_back({"a joint twice",
                     {StartRequest(good), r},
                     "pose.keypoints[" + std::to_string(r.pose().keypoints_size() - 1) + "].name"});
    r = pose;
    r.mutable_pose()->mutable_keypoints(1)->mutable_position()->set_y(NAN);
    cases.push_back({"NaN position", {StartRequest(good), r}, "pose.keypoints[1].position"});
    r = pose;
    r.mutable_pose()->mutable_keypoints(3)->mutable_position()->set_z(-INFINITY);
    cases.push_back({"infinite position", {StartRequest(good), r}, "pose.keypoints[3].position"});
    r = pose;
    r.mutable_pose()->mutable_keypoints(0)->set_confidence(1.5);
    cases.push_back(
        {"confidence above 1", {StartRequest(good), r}, "pose.keypoints[0].confidence"});
    r.mutable_pose()->mutable_keypoints(0)->set_confidence(-0.1);
    cases.push_back(
        {"negative confidence", {StartRequest(good), r}, "pose.keypoints[0].confidence"});
    r = pose;
    r.mutable_pose()->add_positions(0.0);
    cases.push_back({"positions and keypoints", {StartRequest(good), r}, "pose.positions"});
    r = pose;
    r.mutable_pose()->set_time(NAN);
    cases.push_back({"NaN time", {StartRequest(good), r}, "pose.time"});
    // Finite but far, as an angle pose's values are bounded: a coordinate of 1e154 m and a time
    // of 1e300 s are refused before they reach the fit's motion model.
    r = pose;
    r.mutable_pose()->mutable_keypoints(2)->mutable_position()->set_x(1e154);
    cases.push_back({"far position", {StartRequest(good), r}, "pose.keypoints[2].position"});
    r = pose;
    r.mutable_pose()->set_time(1e300);
    cases.push_back({"far time", {StartRequest(good), r}, "pose.time"});
    // BODY_25 joints in a session that reads Azure Kinect's.
    cases.push_back(
        {"another tracker's joints",
         {StartRequest(good), KeypointPoseRequest(0.0, t.q.col(0), motion::Body25JointSet())},
         "pose.keypoints[0].name"});
  }
  {
    v1::SessionStart s = good;
    s.mutable_keypoints()->set_joint_set("kinect_v1");
    cases.push_back({"unknown joint set", {StartRequest(s)}, "start.keypoints.joint_set"});
    s = good;
    s.mutable_keypoints()->set_joint_map_json("{\"name\": \"lab\", \"joints\": [");
    cases.push_back({"malformed joint map", {StartRequest(s)}, "start.keypoints.joint_map_json"});
    s.mutable_keypoints()->set_joint_map_json(
        R"({"name": "lab", "joints": [{"name": "RSHO", "landmark": "right_shoulder"},)"
        R"( {"name": "RKNE", "landmark": "right_knee"}]})");
    cases.push_back({"joint map naming no point of the model",
                     {StartRequest(s)},
                     "start.keypoints.joint_map_json"});
    s.mutable_keypoints()->set_joint_map_json(
        R"({"name": "lab", "joints": [{"name": "RSHO", "landmark": "right_shoulder"},)"
        R"( {"name": "RSHO", "landmark": "right_elbow"}]})");
    cases.push_back(
        {"joint map naming a joint twice", {StartRequest(s)}, "start.keypoints.joint_map_json"});
    s = good;
    s.mutable_keypoints()->set_body_scale(2.0);
    cases.push_back({"body scale out of range", {StartRequest(s)}, "start.keypoints.body_scale"});
    s.mutable_keypoints()->set_body_scale(NAN);
    cases.push_back({"NaN body scale", {StartRequest(s)}, "start.keypoints.body_scale"});
    s.mutable_keypoints()->set_body_scale(1e300);
    cases.push_back({"far body scale", {StartRequest(s)}, "start.keypoints.body_scale"});
    s = good;
    s.mutable_keypoints()->set_joint_map_json(
        R"({"name": "lab", "joints": [{"name": "RSHO", "landmark": "right_shoulder", )"
        R"("weight": 1e300}, {"name": "RELB", "landmark": "right_elbow"}]})");
    cases.push_back(
        {"joint map with a far weight", {StartRequest(s)}, "start.keypoints.joint_map_json"});
  }
  for (const Case& k : cases) {
    SCOPED_TRACE(k.name);
    const grpc::Status s = RunBadSession(ch, k.messages);
    EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << s.error_message();
    EXPECT_THAT(ViolationFields(s), ElementsAre(k.field)) << s.error_message();
  }

  // A joint-map session: the keypoints of the map's joints only.
  {
    v1::SessionStart s = good;
    s.mutable_keypoints()->set_joint_map_json(
        R"({"name": "lab_mocap", "joints": [{"name": "PELV", "landmark": "mid_hip"},)"
        R"( {"name": "RHIP", "landmark": "right_hip"}, {"name": "LHIP", "landmark": "left_hip"},)"
        R"( {"name": "STRN", "landmark": "chest"}, {"name": "RSHO", "landmark": "right_shoulder"},)"
        R"( {"name": "LSHO", "landmark": "left_shoulder"}, {"name": "RELB", "landmark": "right_elbow"},)"
        R"( {"name": "RWRA", "landmark": "right_wrist"}, {"name": "RFIN", "landmark": "right_hand"},)"
        R"( {"name": "LKNE"}]})");
    s.mutable_keypoints()->set_body_scale(1.0);
    SessionClient c(ch);
    v1::SessionStarted started;
    ASSERT_TRUE(c.Start(s, &started));
    EXPECT_EQ(started.keypoint_joint_set(), "lab_mocap");
    EXPECT_EQ(started.keypoint_joint_names_size(), 10);
    const motion::JointSet lab = motion::ParseJointMap(s.keypoints().joint_map_json(), "test");
    for (int i = 0; i < 10; ++i) {
      ASSERT_TRUE(c.Send(KeypointPoseRequest(t.time[i], t.q.col(i), lab)));
    }
    v1::TickUpdate u;
    ASSERT_TRUE(c.Tick(&u, t.time[9]));
    EXPECT_EQ(u.poses_received(), 10u);
    EXPECT_LT(u.keypoint_fit().residual_rms(), 0.01);
    EXPECT_TRUE(u.keypoint_fit().body_scale_settled());
    EXPECT_DOUBLE_EQ(u.keypoint_fit().body_scale(), 1.0);
    EXPECT_TRUE(c.Close().ok());
  }

  // Keypoints that no human shape has: a Diagnostic, the pose ignored, the session goes on.
  SessionClient c(ch);
  ASSERT_TRUE(c.Start(good));
  ASSERT_TRUE(c.Send(KeypointPoseRequest(t.time[0], t.q.col(0), set, 1.0, 1)));
  v1::SessionRequest far = KeypointPoseRequest(t.time[1], t.q.col(1), set, 1.0, 2);
  for (v1::Keypoint& k : *far.mutable_pose()->mutable_keypoints()) {
    if (k.name() == "WRIST_RIGHT" || k.name() == "HAND_RIGHT" || k.name() == "HANDTIP_RIGHT") {
      k.mutable_position()->set_x(k.position().x() + 3.0);  // 3 m beyond the arm's reach
    }
  }
  ASSERT_TRUE(c.Send(far));
  ASSERT_TRUE(
      c.Send(KeypointPoseRequest(t.time[0] - 1.0, t.q.col(2), set, 1.0, 3)));  // back in time
  ASSERT_TRUE(c.Send(KeypointPoseRequest(t.time[3], t.q.col(3), set, 1.0, 4)));
  v1::TickUpdate u;
  ASSERT_TRUE(c.Tick(&u, t.time[3], 5));
  EXPECT_EQ(u.poses_received(), 2u);
  EXPECT_EQ(u.keypoint_fit().poses_fitted(), 2u);
  EXPECT_EQ(u.keypoint_fit().poses_ignored(), 1u);
  EXPECT_LT(u.keypoint_fit().residual_rms(), 0.01);
  ASSERT_EQ(c.diagnostics.size(), 2u);
  EXPECT_EQ(c.diagnostics[0].seq(), 2u);
  EXPECT_THAT(c.diagnostics[0].message(), HasSubstr("no posture of the human model fits"));
  ASSERT_EQ(c.diagnostics[0].field_violations_size(), 1);
  EXPECT_EQ(c.diagnostics[0].field_violations(0).field(), "pose.keypoints");
  EXPECT_EQ(c.diagnostics[1].seq(), 3u);
  ASSERT_EQ(c.diagnostics[1].field_violations_size(), 1);
  EXPECT_EQ(c.diagnostics[1].field_violations(0).field(), "pose.time");
  EXPECT_TRUE(c.Close().ok());
  ExpectCleanExit(server);
}

// A scene costly to build but within the inline caps (2000 obstacles with the scene's own):
// 1990 small boxes whose distances reach `reach` m (about 1e8 primitive-node evaluations at
// 0.55 m, a second or more of one core).
std::string CostlyScene(double reach) {
  std::string boxes;
  for (int i = 0; i < 1990; ++i) {
    if (i > 0) boxes += ",";
    const double x = 0.3 + 0.0002 * i;
    boxes += "{\"name\": \"b" + std::to_string(i) + "\", \"type\": \"box\", \"position\": [" +
             std::to_string(x) + ", 0.5, 1.5], \"size\": [0.01, 0.01, 0.01]}";
  }
  std::string scene = SceneWith(boxes);
  const std::string field = "\"distance_field\": {\"resolution\": 0.03, \"max_distance\": 0.5}";
  scene.replace(scene.find(field), field.size(),
                "\"distance_field\": {\"resolution\": 0.03, \"max_distance\": " +
                    std::to_string(reach) + "}");
  return scene;
}

// Whether a line of the server's log holds both `event` and `detail`.
bool LogHas(ServerProcess& server, const std::string& event, const std::string& detail) {
  std::istringstream in(server.log());
  for (std::string line; std::getline(in, line);) {
    if (line.find(event) != std::string::npos && line.find(detail) != std::string::npos) {
      return true;
    }
  }
  return false;
}

// Waits (bounded) until a line of the server's log holds `event` and `detail`.
bool WaitForLog(ServerProcess& server, const std::string& event, const std::string& detail) {
  for (int i = 0; i < 6000; ++i) {
    if (LogHas(server, event, detail)) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  return false;
}

// Two inline scenes that took seconds to build once held both planning workers: no other
// session ticked or started meanwhile.
TEST(PlanningE2e, SceneBuildsHoldNoPlanningWorker) {
  Models models;
  // One planning worker: a build on it would stop every tick.
  ServerProcess server(models.dir.path(), {"--planning-threads", "1", "--scene-threads", "1"});
  ASSERT_TRUE(server.WaitServing(kPlanningService)) << server.log();
  SessionClient ticking(server.channel());
  ASSERT_TRUE(ticking.Start(SmallStart(v1::TICK_MODE_CLIENT))) << server.log();

  v1::SessionStart costly = SmallStart(v1::TICK_MODE_CLIENT);
  costly.set_scene_json(CostlyScene(0.55));
  SessionClient building(server.channel());
  ASSERT_TRUE(building.Send(StartRequest(costly)));
  ASSERT_TRUE(WaitForLog(server, "event=scene_build_started", "scene=inline")) << server.log();
  // The build runs; the other session ticks through it, and a session of a scene built already
  // starts.
  v1::TickUpdate t;
  for (int i = 0; i < 5; ++i) ASSERT_TRUE(ticking.Tick(&t, 0.1 * i)) << server.log();
  SessionClient another(server.channel());
  ASSERT_TRUE(another.Start(SmallStart(v1::TICK_MODE_CLIENT))) << server.log();
  ASSERT_TRUE(another.Tick(&t, 0.0));
  EXPECT_TRUE(another.Close().ok());
  EXPECT_FALSE(LogHas(server, "event=scene_built", "scene=inline"))
      << "the build ended before the ticks: make the scene costlier\n"
      << server.log();
  EXPECT_FALSE(LogHas(server, "event=session_failed", "")) << "the costly scene was refused\n"
                                                           << server.log();

  // The build stops when its client gives up, and its thread takes the next scene's build.
  building.context().TryCancel();
  EXPECT_EQ(building.Drain().error_code(), grpc::StatusCode::CANCELLED);
  EXPECT_TRUE(WaitForLog(server, "event=scene_build_cancelled", "scene=inline")) << server.log();
  v1::SessionStart other = SmallStart(v1::TICK_MODE_CLIENT);
  other.set_scene_json(SceneWith(
      R"({"name": "small", "type": "box", "position": [0.3, 0.5, 1.5], "size": [0.01, 0.01, 0.01]})"));
  SessionClient after(server.channel());
  ASSERT_TRUE(after.Start(other)) << server.log();
  ASSERT_TRUE(after.Tick(&t, 0.0)) << server.log();
  EXPECT_TRUE(after.Close().ok());
  EXPECT_TRUE(ticking.Close().ok());
  ExpectCleanExit(server);
}

}  // namespace
}  // namespace foresight

namespace foresight {
namespace {

using ::testing::AllOf;

// The interpolation TrajectoryPoint documents (cubic Hermite between consecutive points), done
// here from the API's fields alone: joint j's position and velocity at time t (session clock).
void SampleTrajectory(const v1::RobotTrajectory& traj, double t, int j, double* q, double* v,
                      double* a) {
  const int n = traj.points_size();
  if (t <= traj.points(0).time()) {
    *q = traj.points(0).positions(j);
    *v = traj.points(0).velocities(j);
    *a = traj.points(0).accelerations(j);
    return;
  }
  if (t >= traj.points(n - 1).time()) {
    *q = traj.points(n - 1).positions(j);
    *v = 0.0;
    *a = 0.0;
    return;
  }
  int i = 0;
  while (i + 2 < n && traj.points(i + 1).time() <= t) ++i;
  const v1::TrajectoryPoint& p0 = traj.points(i);
  const v1::TrajectoryPoint& p1 = traj.points(i + 1);
  const double h = p1.time() - p0.time();
  const double s = t - p0.time();
  const double d = (p1.positions(j) - p0.positions(j)) / h;
  const double c2 = (3.0 * d - 2.0 * p0.velocities(j) - p1.velocities(j)) / h;
  const double c3 = (p0.velocities(j) + p1.velocities(j) - 2.0 * d) / (h * h);
  *q = p0.positions(j) + s * (p0.velocities(j) + s * (c2 + s * c3));
  *v = p0.velocities(j) + s * (2.0 * c2 + 3.0 * s * c3);
  *a = 2.0 * c2 + 6.0 * c3 * s;
}

// Replays a motion through a CLIENT-mode session at `scale` of the limits and checks every
// returned trajectory against the robot's limits (resampled every millisecond along the
// documented interpolation) and every splice (the new plan starts where and as fast as the
// executing one is at the tick): to 1e-9 in position and 1e-6 in velocity.
void ExpectExecutableSplicedTrajectories(ServerProcess& server, double scale) {
  const motion::Trajectory& motion = Shared().library.classes[0].trajectories[1];
  SessionClient c(server.channel());
  v1::SessionStart start = SmallStart(v1::TICK_MODE_CLIENT);
  start.set_tick_period(0.25);
  start.mutable_planner()->set_velocity_scale(scale);
  start.mutable_planner()->set_acceleration_scale(scale);
  v1::SessionStarted started;
  ASSERT_TRUE(c.Start(start, &started)) << server.log();
  EXPECT_DOUBLE_EQ(started.planner().velocity_scale(), scale);
  EXPECT_DOUBLE_EQ(started.planner().collision_check_step(), 0.01);
  const v1::RobotInfo& robot = started.robot();
  ASSERT_EQ(robot.joints_size(), 7);
  EXPECT_EQ(robot.base_link(), "base_footprint");
  EXPECT_EQ(robot.joints(3).name(), "r_elbow_flex_joint");
  EXPECT_EQ(robot.joints(3).acceleration_source(), "default");
  EXPECT_DOUBLE_EQ(robot.joints(3).acceleration(), robot.default_acceleration());
  EXPECT_EQ(robot.collision_spheres(), 25);

  int next = 0;
  int spliced = 0;
  int checked = 0;
  std::optional<v1::RobotTrajectory> executing;
  for (int k = 0; k < 24; ++k) {
    const double time = 0.25 * k;
    FeedUntil(c, motion, time, &next);
    v1::TickUpdate t;
    ASSERT_TRUE(c.Tick(&t, time)) << server.log();
    // The robot state the tick planned from is where the executing trajectory is now.
    if (executing) {
      for (int j = 0; j < 7; ++j) {
        double q, v, a;
        SampleTrajectory(*executing, time, j, &q, &v, &a);
        ASSERT_NEAR(t.robot_state().positions(j), q, 1e-9) << "tick " << k << " joint " << j;
        ASSERT_NEAR(t.robot_state().velocities(j), v, 1e-6) << "tick " << k << " joint " << j;
      }
    }
    if (!t.has_best()) continue;
    const v1::RobotTrajectory& traj = t.best().trajectory();
    ASSERT_GE(traj.points_size(), 2);
    ASSERT_EQ(traj.points(0).positions_size(), 7);
    ASSERT_EQ(traj.points(0).velocities_size(), 7);
    ASSERT_EQ(traj.points(0).accelerations_size(), 7);
    EXPECT_DOUBLE_EQ(traj.points(0).time(), time);
    // The new plan starts at the tick's state, position and velocity.
    for (int j = 0; j < 7; ++j) {
      EXPECT_EQ(traj.points(0).positions(j), t.robot_state().positions(j));
      EXPECT_NEAR(traj.points(0).velocities(j), t.robot_state().velocities(j), 1e-12);
      EXPECT_EQ(traj.points(traj.points_size() - 1).velocities(j), 0.0);
    }
    spliced += executing ? 1 : 0;
    // Every limit, every millisecond.
    const double end = traj.points(traj.points_size() - 1).time();
    for (double s = time; s <= end; s += 1e-3) {
      for (int j = 0; j < 7; ++j) {
        const v1::RobotJoint& limit = robot.joints(j);
        double q, v, a;
        SampleTrajectory(traj, s, j, &q, &v, &a);
        ASSERT_GE(q, limit.lower() - 1e-9) << limit.name() << " at " << s;
        ASSERT_LE(q, limit.upper() + 1e-9) << limit.name() << " at " << s;
        ASSERT_LE(std::abs(v), scale * limit.velocity() * (1 + 1e-9))
            << limit.name() << " at " << s;
        ASSERT_LE(std::abs(a), scale * limit.acceleration() * (1 + 1e-9))
            << limit.name() << " at " << s;
      }
      ++checked;
    }
    executing = traj;
  }
  EXPECT_GE(spliced, 10);
  EXPECT_GT(checked, 1000);
  EXPECT_TRUE(c.Close().ok());
}

TEST(PlanningE2e, TrajectoriesAreExecutableAndSpliceWithoutAJump) {
  Models models;
  ServerProcess server(models.dir.path());
  ASSERT_TRUE(server.WaitServing(kPlanningService)) << server.log();
  ExpectExecutableSplicedTrajectories(server, 1.0);
  ExpectExecutableSplicedTrajectories(server, 0.4);
  ExpectCleanExit(server);
}

TEST(PlanningE2e, RobotsComeFromTheSearchPathAndBadOnesAreRefusedWithTheField) {
  Models models;
  TempDir robots;
  ServerProcess server(models.dir.path(), {"--robot-path", robots.path()});
  ASSERT_TRUE(server.WaitServing(kPlanningService)) << server.log();
  const std::string scene =
      testing::ReadFile(std::string(FORESIGHT_SOURCE_DIR) + "/scenes/pr2_two_cups.json");
  const std::string urdf_key =
      "\"urdf\": \"package://drake_models/pr2_description/urdf/pr2_simplified.urdf\"";
  ASSERT_NE(scene.find(urdf_key), std::string::npos);
  // A scene whose robot section is edited: the URDF reference replaced by `urdf`.
  const auto with_urdf = [&](const std::string& replacement) {
    std::string s = scene;
    s.replace(s.find(urdf_key), urdf_key.size(), replacement);
    return s;
  };
  struct Case {
    std::string what;
    std::string scene;
    std::string message;
  };
  std::vector<Case> cases = {
      {"outside the search path", with_urdf("\"urdf\": \"package://../../etc/passwd\""),
       "must be a relative path inside the robot search path"},
      {"absolute path", with_urdf("\"urdf\": \"/etc/passwd\""), "robot search path"},
      {"missing file", with_urdf("\"urdf\": \"package://nowhere/robot.urdf\""),
       "not found in the robot search path"},
      {"malformed inline XML", with_urdf("\"urdf_xml\": \"<robot name='x'><link>\""),
       "malformed XML"},
      {"inline URDF naming a mesh",
       with_urdf("\"urdf_xml\": \"<robot name='x'><link name='base_footprint'/><link "
                 "name='r_gripper_tool_frame'><collision><geometry><mesh "
                 "filename='package://drake_models/x.obj'/></geometry></collision></link><joint "
                 "name='j' type='revolute'><parent link='base_footprint'/><child "
                 "link='r_gripper_tool_frame'/><axis xyz='0 0 1'/><limit lower='-1' upper='1' "
                 "velocity='1' effort='1'/></joint></robot>\""),
       "an inline URDF may not name files"},
  };
  for (const Case& k : cases) {
    SessionClient c(server.channel());
    v1::SessionStart start = SmallStart(v1::TICK_MODE_CLIENT);
    start.set_scene_json(k.scene);
    EXPECT_FALSE(c.Start(start)) << k.what;
    const grpc::Status s = c.Drain();
    EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << k.what;
    EXPECT_THAT(ViolationFields(s), ElementsAre("start.scene_json")) << k.what;
    EXPECT_THAT(s.error_message(), AllOf(HasSubstr("/robot"), HasSubstr(k.message))) << k.what;
  }
  // A robot state of another robot's joints ends the stream with the field.
  SessionClient reported(server.channel());
  v1::SessionStart start = SmallStart(v1::TICK_MODE_CLIENT);
  start.set_execution(v1::EXECUTION_MODE_REPORTED);
  ASSERT_TRUE(reported.Start(start)) << server.log();
  v1::SessionRequest r;
  for (int j = 0; j < 6; ++j) r.mutable_robot_state()->add_positions(0.0);
  ASSERT_TRUE(reported.Send(r));
  const grpc::Status s = reported.Drain();
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(ViolationFields(s), ElementsAre("robot_state.positions"));
  // The server kept serving: a good session still plans.
  SessionClient after(server.channel());
  ASSERT_TRUE(after.Start(SmallStart(v1::TICK_MODE_CLIENT))) << server.log();
  v1::TickUpdate t;
  EXPECT_TRUE(after.Tick(&t, 0.0));
  EXPECT_TRUE(after.Close().ok());
  ExpectCleanExit(server);
}

}  // namespace
}  // namespace foresight
