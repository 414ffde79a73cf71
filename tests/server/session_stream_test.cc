// Unit tests of the session stream's pieces: the occupancy keyframe/delta encoder, the event
// queue and its drain scheduling, the TIMED tick grid and the tick -> TickUpdate conversion.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <map>
#include <memory>
#include <random>
#include <vector>

#include "core/occupancy/grid_spec.h"
#include "core/occupancy/occupancy_predictor.h"
#include "core/occupancy/swept_volume.h"
#include "server/occupancy_stream.h"
#include "server/session_clock.h"
#include "server/session_convert.h"
#include "server/session_queue.h"

namespace foresight::server {
namespace {

using ::testing::ElementsAre;

// ---- OccupancyStreamEncoder -----------------------------------------------------------------

// Three overlapping class volumes on a small grid, and a predictor over them.
class EncoderTest : public ::testing::Test {
 protected:
  EncoderTest() : field_(Volumes()) {}

  static std::vector<std::shared_ptr<const occupancy::SweptVolume>> Volumes() {
    occupancy::GridSpec grid;
    grid.dims = Eigen::Vector3i(6, 6, 6);
    std::vector<std::shared_ptr<const occupancy::SweptVolume>> out;
    for (int m = 0; m < 3; ++m) {
      std::vector<int64_t> members;
      for (int64_t i = int64_t{20} * m; i < int64_t{20} * m + 60; i += 1 + m) members.push_back(i);
      out.push_back(std::make_shared<const occupancy::SweptVolume>(grid, members));
    }
    return out;
  }

  // Sets the posterior and returns the snapshot a tick would stream.
  occupancy::OccupancySnapshot Step(double a, double b) {
    Eigen::VectorXd p(3);
    p << a, b, 1.0 - a - b;
    field_.Update(p);
    return field_.Snapshot(params_.threshold);
  }

  OccupancyStreamParams params_;
  occupancy::OccupancyPredictor field_;
};

// What a client holds: the voxels it was sent, at the version it was sent.
struct Client {
  std::map<int64_t, float> voxels;
  uint64_t version = 0;
  bool has = false;

  // Applies a message as the proto tells a client to; false if a delta does not apply.
  bool Apply(const OccupancyMessage& m) {
    if (m.keyframe) {
      voxels.clear();
    } else if (!has || m.base_version != version) {
      return false;
    }
    for (const occupancy::VoxelProbability& v : m.voxels) {
      if (v.probability < m.threshold) {
        voxels.erase(v.index);
      } else {
        voxels[v.index] = v.probability;
      }
    }
    version = m.version;
    has = true;
    return true;
  }

  // Holds exactly the snapshot's voxels, each within `epsilon` of its probability.
  ::testing::AssertionResult Matches(const occupancy::OccupancySnapshot& s, float epsilon) const {
    if (voxels.size() != s.voxels.size()) {
      return ::testing::AssertionFailure()
             << "holds " << voxels.size() << " voxels, the field has " << s.voxels.size();
    }
    for (const occupancy::VoxelProbability& v : s.voxels) {
      const auto it = voxels.find(v.index);
      if (it == voxels.end()) return ::testing::AssertionFailure() << "misses voxel " << v.index;
      if (std::abs(it->second - v.probability) > epsilon) {
        return ::testing::AssertionFailure() << "voxel " << v.index << " holds " << it->second
                                             << ", the field has " << v.probability;
      }
    }
    return ::testing::AssertionSuccess();
  }
};

TEST_F(EncoderTest, TheFirstTickIsAKeyframeAndLaterDeltasKeepTheClientWithinEpsilon) {
  OccupancyStreamEncoder encoder(params_);
  Client client;
  const occupancy::OccupancySnapshot first = Step(0.6, 0.3);
  const OccupancyMessage m1 = encoder.Encode(1, first, field_, false);
  EXPECT_TRUE(m1.keyframe);
  EXPECT_EQ(m1.base_version, 0u);
  EXPECT_EQ(m1.version, first.version);
  EXPECT_EQ(m1.voxels, first.voxels);
  ASSERT_TRUE(client.Apply(m1));
  for (int tick = 2; tick <= 10; ++tick) {
    const double a = 0.6 - 0.05 * tick;
    const occupancy::OccupancySnapshot s = Step(a, 0.3);
    const OccupancyMessage m = encoder.Encode(tick, s, field_, false);
    EXPECT_FALSE(m.keyframe) << "tick " << tick;
    EXPECT_EQ(m.base_version, client.version) << "a delta applies to what the client holds";
    EXPECT_EQ(m.version, s.version);
    ASSERT_TRUE(client.Apply(m));
    EXPECT_TRUE(client.Matches(s, params_.epsilon)) << "tick " << tick;
  }
}

TEST_F(EncoderTest, AKeyframeComesEveryIntervalTicksAndWhenRequested) {
  params_.keyframe_interval = 3;
  OccupancyStreamEncoder encoder(params_);
  std::vector<int> keyframes;
  for (int tick = 1; tick <= 10; ++tick) {
    if (tick == 5) encoder.RequestKeyframe();
    const OccupancyMessage m = encoder.Encode(tick, Step(0.5, 0.02 * tick), field_, false);
    if (m.keyframe) keyframes.push_back(tick);
  }
  // 1: first; 4: three after 1; 5: requested; 8: three after 5.
  EXPECT_THAT(keyframes, ElementsAre(1, 4, 5, 8));
}

TEST_F(EncoderTest, ADeltaAfterASkippedDeltaIsRebasedOnWhatTheClientHolds) {
  OccupancyStreamEncoder encoder(params_);
  Client client;
  ASSERT_TRUE(client.Apply(encoder.Encode(1, Step(0.8, 0.1), field_, false)));
  const uint64_t held_version = client.version;
  const OccupancyMessage unsent = encoder.Encode(2, Step(0.5, 0.3), field_, false);
  ASSERT_FALSE(unsent.keyframe);
  // Tick 3 replaces tick 2 before it was written: the client still holds tick 1.
  const occupancy::OccupancySnapshot s3 = Step(0.2, 0.3);
  const OccupancyMessage m3 = encoder.Encode(3, s3, field_, true);
  EXPECT_FALSE(m3.keyframe) << "a skip rebases the delta instead of forcing a keyframe";
  EXPECT_EQ(m3.base_version, held_version);
  ASSERT_TRUE(client.Apply(m3));
  EXPECT_TRUE(client.Matches(s3, params_.epsilon));
}

TEST_F(EncoderTest, ASkippedKeyframeIsResentAsAKeyframe) {
  params_.keyframe_interval = 2;
  OccupancyStreamEncoder encoder(params_);
  Client client;
  ASSERT_TRUE(client.Apply(encoder.Encode(1, Step(0.8, 0.1), field_, false)));
  ASSERT_FALSE(encoder.Encode(2, Step(0.7, 0.1), field_, false).keyframe);
  ASSERT_TRUE(encoder.Encode(3, Step(0.6, 0.1), field_, true).keyframe) << "the interval";
  // Tick 4 replaces the keyframe of tick 3, which never reached the client.
  const occupancy::OccupancySnapshot s4 = Step(0.5, 0.1);
  const OccupancyMessage m4 = encoder.Encode(4, s4, field_, true);
  EXPECT_TRUE(m4.keyframe);
  ASSERT_TRUE(client.Apply(m4));
  EXPECT_TRUE(client.Matches(s4, params_.epsilon));
  const occupancy::OccupancySnapshot s5 = Step(0.3, 0.2);
  const OccupancyMessage m5 = encoder.Encode(5, s5, field_, false);
  EXPECT_FALSE(m5.keyframe) << "the interval counts from the keyframe that was sent";
  ASSERT_TRUE(client.Apply(m5));
  EXPECT_TRUE(client.Matches(s5, params_.epsilon));
}

TEST_F(EncoderTest, ASkippedFirstTickLeavesTheNextOneAKeyframe) {
  OccupancyStreamEncoder encoder(params_);
  ASSERT_TRUE(encoder.Encode(1, Step(0.8, 0.1), field_, false).keyframe);
  EXPECT_TRUE(encoder.Encode(2, Step(0.4, 0.1), field_, true).keyframe);
}

TEST_F(EncoderTest, UnderRandomSkipsTheDeliveredMessagesAlwaysApplyAndTrackTheField) {
  params_.keyframe_interval = 7;
  OccupancyStreamEncoder encoder(params_);
  Client client;
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::optional<OccupancyMessage> pending;  // encoded, not yet written
  occupancy::OccupancySnapshot pending_snapshot;
  int delivered = 0;
  int skipped = 0;
  for (int tick = 1; tick <= 300; ++tick) {
    const double a = u(rng);
    const occupancy::OccupancySnapshot s = Step(a, (1.0 - a) * u(rng));
    const bool replacing = pending.has_value();
    pending = encoder.Encode(tick, s, field_, replacing);
    pending_snapshot = s;
    if (replacing) ++skipped;
    if (u(rng) < 0.6) {  // the writer takes it before the next tick
      ASSERT_TRUE(client.Apply(*pending)) << "tick " << tick;
      ASSERT_TRUE(client.Matches(pending_snapshot, params_.epsilon)) << "tick " << tick;
      pending.reset();
      ++delivered;
    }
  }
  EXPECT_GT(delivered, 100);
  EXPECT_GT(skipped, 50);
}

// ---- SessionEventQueue --------------------------------------------------------------------

SessionEvent Event(SessionEvent::Kind kind, uint64_t seq = 0) {
  SessionEvent e;
  e.kind = kind;
  e.seq = seq;
  return e;
}

using Push = SessionEventQueue::PushResult;
using Take = SessionEventQueue::TakeResult;
using Kind = SessionEvent::Kind;

TEST(SessionEventQueue, OnlyThePushThatFindsNoDrainTaskStartsOne) {
  SessionEventQueue q(10);
  EXPECT_EQ(q.Push(Event(Kind::kPose)), Push::kStartDrain);
  EXPECT_EQ(q.Push(Event(Kind::kPose)), Push::kQueued);
  SessionEvent e;
  EXPECT_EQ(q.Take(false, &e), Take::kEvent);
  EXPECT_EQ(q.Take(false, &e), Take::kEvent);
  EXPECT_EQ(q.Take(false, &e), Take::kIdle);
  EXPECT_EQ(q.Push(Event(Kind::kPose)), Push::kStartDrain) << "the idle task ended";
}

TEST(SessionEventQueue, EventsComeOutInArrivalOrderAndAFullQueueRefuses) {
  SessionEventQueue q(3);
  for (uint64_t seq = 1; seq <= 3; ++seq) EXPECT_NE(q.Push(Event(Kind::kPose, seq)), Push::kFull);
  EXPECT_EQ(q.Push(Event(Kind::kPose, 4)), Push::kFull);
  SessionEvent e;
  std::vector<uint64_t> order;
  while (q.Take(false, &e) == Take::kEvent) order.push_back(e.seq);
  EXPECT_THAT(order, ElementsAre(1, 2, 3));
  EXPECT_NE(q.Push(Event(Kind::kPose, 5)), Push::kFull) << "room again once taken";
}

TEST(SessionEventQueue, ADrainTaskRunsOneTickThenYieldsWithoutLosingItsTurn) {
  SessionEventQueue q(10);
  ASSERT_EQ(q.Push(Event(Kind::kPose, 1)), Push::kStartDrain);
  ASSERT_EQ(q.Push(Event(Kind::kTick, 2)), Push::kQueued);
  ASSERT_EQ(q.Push(Event(Kind::kPose, 3)), Push::kQueued);
  SessionEvent e;
  ASSERT_EQ(q.Take(false, &e), Take::kEvent);
  EXPECT_EQ(e.seq, 1u);
  ASSERT_EQ(q.Take(false, &e), Take::kEvent);
  EXPECT_EQ(e.kind, Kind::kTick);
  q.TickDone();
  EXPECT_EQ(q.Take(true, &e), Take::kYield);
  EXPECT_EQ(q.Push(Event(Kind::kPose, 4)), Push::kQueued) << "the yielding task stays scheduled";
  ASSERT_EQ(q.Take(false, &e), Take::kEvent);  // the next task
  EXPECT_EQ(e.seq, 3u);
}

TEST(SessionEventQueue, ATickIsPendingUntilTheLastQueuedTickIsDone) {
  SessionEventQueue q(10);
  EXPECT_FALSE(q.tick_pending());
  (void)q.Push(Event(Kind::kTick));
  (void)q.Push(Event(Kind::kPose));
  (void)q.Push(Event(Kind::kTick));
  EXPECT_TRUE(q.tick_pending());
  SessionEvent e;
  ASSERT_EQ(q.Take(false, &e), Take::kEvent);
  EXPECT_TRUE(q.tick_pending()) << "being computed";
  q.TickDone();
  EXPECT_TRUE(q.tick_pending()) << "another tick waits";
  ASSERT_EQ(q.Take(false, &e), Take::kEvent);
  ASSERT_EQ(q.Take(false, &e), Take::kEvent);
  q.TickDone();
  EXPECT_FALSE(q.tick_pending());
}

TEST(SessionEventQueue, AHalfClosedSessionCompletesOnceEverythingIsFoldedIn) {
  SessionEventQueue idle(10);
  EXPECT_TRUE(idle.CloseReads()) << "nothing waits and no task runs: complete now";
  EXPECT_TRUE(idle.reads_closed());

  SessionEventQueue busy(10);
  ASSERT_EQ(busy.Push(Event(Kind::kPose)), Push::kStartDrain);
  EXPECT_FALSE(busy.CloseReads()) << "the drain task completes it";
  SessionEvent e;
  EXPECT_EQ(busy.Take(false, &e), Take::kEvent);
  EXPECT_EQ(busy.Take(false, &e), Take::kComplete);

  SessionEventQueue running(10);
  ASSERT_EQ(running.Push(Event(Kind::kPose)), Push::kStartDrain);
  ASSERT_EQ(running.Take(false, &e), Take::kEvent);
  EXPECT_FALSE(running.CloseReads()) << "a task is still folding the last event in";
  EXPECT_EQ(running.Take(false, &e), Take::kComplete);
}

TEST(SessionEventQueue, DroppingEventsNeverLetsASecondDrainTaskStart) {
  SessionEventQueue q(10);
  ASSERT_EQ(q.Push(Event(Kind::kTick)), Push::kStartDrain);
  q.DropWaiting();  // the call ended while its task runs
  EXPECT_EQ(q.Push(Event(Kind::kPose)), Push::kQueued);
  q.StopDraining();  // the task saw the session finishing
  EXPECT_FALSE(q.tick_pending());
  SessionEvent e;
  EXPECT_EQ(q.Take(false, &e), Take::kIdle) << "stopping dropped the waiting events";
  EXPECT_EQ(q.Push(Event(Kind::kPose)), Push::kStartDrain);
  q.DrainNotStarted();  // the pool refused the task
  EXPECT_EQ(q.Push(Event(Kind::kPose)), Push::kStartDrain);
}

TEST(SessionEventQueue, AStopRequestEndsTheDrainAtItsNextStepAndCountsOnce) {
  SessionEventQueue idle(10);
  EXPECT_TRUE(idle.RequestStop()) << "no task runs: the caller ends the session now";
  EXPECT_FALSE(idle.RequestStop()) << "only the first request counts";

  SessionEventQueue busy(10);
  ASSERT_EQ(busy.Push(Event(Kind::kTick)), Push::kStartDrain);
  ASSERT_EQ(busy.Push(Event(Kind::kPose)), Push::kQueued);
  SessionEvent e;
  ASSERT_EQ(busy.Take(false, &e), Take::kEvent);  // the tick being computed
  EXPECT_FALSE(busy.RequestStop()) << "the running task ends it at the tick boundary";
  EXPECT_EQ(busy.Take(false, &e), Take::kStop) << "before the pose that waits";
}

// ---- TimedTickClock -----------------------------------------------------------------------

using Clock = std::chrono::steady_clock;

TEST(TimedTickClock, WakeUpsOnTimeTakeConsecutiveGridPoints) {
  TimedTickClock clock(0.1);
  const Clock::time_point t0 = Clock::now();
  Clock::time_point due = t0;
  for (int64_t k = 0; k < 5; ++k) {
    const TimedTickClock::Wake w = clock.Advance(due, due + std::chrono::milliseconds(3));
    EXPECT_EQ(w.index, k);
    EXPECT_EQ(w.lost, 0);
    EXPECT_EQ(w.next_due, due + clock.period_duration());
    due = w.next_due;
  }
}

TEST(TimedTickClock, ATickerThatFellBehindLosesTheGridPointsThatPassed) {
  TimedTickClock clock(0.1);
  const Clock::time_point due = Clock::now();
  const Clock::duration p = clock.period_duration();
  const TimedTickClock::Wake late = clock.Advance(due, due + 3 * p + p / 2);
  EXPECT_EQ(late.index, 0);
  EXPECT_EQ(late.lost, 2);  // grid points 1 and 2 passed whole
  EXPECT_EQ(late.next_due, due + 3 * p);
  EXPECT_EQ(clock.Advance(late.next_due, late.next_due).index, 3);
}

TEST(TimedTickClock, APeriodThatRoundsToZeroStillMovesForward) {
  TimedTickClock clock(1e-15);
  const Clock::time_point due = Clock::now();
  const TimedTickClock::Wake w = clock.Advance(due, due + std::chrono::microseconds(1));
  EXPECT_GT(w.next_due, due);
  EXPECT_GE(w.next_due + clock.period_duration(), due + std::chrono::microseconds(1));
}

TEST(TimedTickClock, TicksKeepTheirGridTimesAcrossGaps) {
  TimedTickClock clock(0.25);
  EXPECT_EQ(clock.TimeOf(0), std::nullopt) << "the first tick's time is the session's choice";
  clock.Anchor(2, 5.0);
  EXPECT_DOUBLE_EQ(*clock.TimeOf(2), 5.0);
  EXPECT_DOUBLE_EQ(*clock.TimeOf(5), 5.75);
  clock.Anchor(3, 99.0);
  EXPECT_DOUBLE_EQ(*clock.TimeOf(3), 5.25) << "only the first tick anchors the grid";
}

// ---- tick -> TickUpdate -------------------------------------------------------------------

planning::TaskPlan Plan(const std::string& name, int waypoints, double duration) {
  planning::TaskPlan p;
  p.name = name;
  p.duration = duration;
  p.result.status = planning::StompStatus::kSolved;
  p.result.valid = true;
  p.result.iterations = 7;
  p.result.trajectory = Eigen::MatrixXd::Zero(7, waypoints);
  for (int i = 0; i < waypoints; ++i) p.result.trajectory(0, i) = 0.1 * i;
  // The trajectory core timed, here by hand: points every duration / (waypoints - 1).
  planning::TimedTrajectory& t = p.trajectory;
  t.positions = p.result.trajectory;
  t.velocities = Eigen::MatrixXd::Constant(7, waypoints, 0.5);
  t.accelerations = Eigen::MatrixXd::Constant(7, waypoints, -0.25);
  t.times = Eigen::VectorXd::LinSpaced(waypoints, 0.0, duration);
  p.timing.within_limits = true;
  p.breakdown.total = 3.0;
  p.breakdown.interference = 1.0;
  p.breakdown.obstacle = 0.5;
  p.breakdown.smoothness = 0.25;
  p.breakdown.length = 1.25;
  return p;
}

session::SessionTick Tick(int best_task) {
  session::SessionTick tick;
  tick.tick = 4;
  tick.time = 2.5;
  tick.posterior = Eigen::Vector3d(0.2, 0.3, 0.5);
  tick.plan.tasks = {Plan("cup1", 4, 1.5), Plan("cup2", 6, 2.5)};
  tick.plan.tasks[0].result.status = planning::StompStatus::kOutOfTime;
  tick.plan.best_task = best_task;
  tick.plan.start = Eigen::VectorXd::LinSpaced(7, 0.0, 0.6);
  tick.plan.start_velocity = Eigen::VectorXd::Constant(7, 0.5);
  return tick;
}

const std::vector<std::string> kJoints = {"j0", "j1", "j2", "j3", "j4", "j5", "j6"};

TEST(FillTickUpdate, CopiesTheTickAndCoresTimedTrajectory) {
  v1::TickUpdate u;
  FillTickUpdate(Tick(1), TickCounters{9, 17}, kJoints, &u);
  EXPECT_EQ(u.tick(), 4u);
  EXPECT_DOUBLE_EQ(u.time(), 2.5);
  EXPECT_EQ(u.last_seq(), 9u);
  EXPECT_EQ(u.poses_received(), 17u);
  EXPECT_THAT(u.class_probabilities(), ElementsAre(0.2, 0.3, 0.5));
  ASSERT_EQ(u.task_costs_size(), 2);
  EXPECT_EQ(u.task_costs(0).task_name(), "cup1");
  EXPECT_EQ(u.task_costs(0).status(), v1::PLAN_STATUS_TIMED_OUT);
  EXPECT_EQ(u.task_costs(1).task_index(), 1);
  EXPECT_EQ(u.task_costs(1).status(), v1::PLAN_STATUS_SOLVED);
  EXPECT_DOUBLE_EQ(u.task_costs(1).occupancy(), 1.0);
  EXPECT_DOUBLE_EQ(u.task_costs(1).length(), 1.25);
  EXPECT_EQ(u.task_costs(1).iterations(), 7);
  ASSERT_TRUE(u.has_best());
  EXPECT_EQ(u.best().task_index(), 1);
  EXPECT_EQ(u.best().task_name(), "cup2");
  const v1::RobotTrajectory& traj = u.best().trajectory();
  EXPECT_THAT(traj.joint_names(), ElementsAre("j0", "j1", "j2", "j3", "j4", "j5", "j6"));
  ASSERT_EQ(traj.points_size(), 6);
  EXPECT_DOUBLE_EQ(traj.points(0).time(), 2.5) << "the trajectory starts at the tick's time";
  EXPECT_DOUBLE_EQ(traj.points(5).time(), 5.0) << "and its times are core's";
  EXPECT_DOUBLE_EQ(traj.points(3).positions(0), 0.3);
  EXPECT_EQ(traj.points(3).positions_size(), 7);
  EXPECT_THAT(traj.points(3).velocities(), ::testing::Each(0.5));
  EXPECT_THAT(traj.points(3).accelerations(), ::testing::Each(-0.25));
  EXPECT_DOUBLE_EQ(u.robot_state().time(), 2.5);
  EXPECT_DOUBLE_EQ(u.robot_state().positions(6), 0.6);
  EXPECT_THAT(u.robot_state().velocities(), ::testing::Each(0.5));
  EXPECT_EQ(u.robot_state().joint_names_size(), 7);
}

TEST(FillTickUpdate, APlanThatFailsItsTimingIsInfeasibleAndNoBestLeavesTheTrajectoryUnset) {
  session::SessionTick tick = Tick(-1);
  tick.plan.tasks[1].check.valid = false;
  tick.plan.tasks[1].check.reason = "sphere 'x' penetrates a static obstacle";
  v1::TickUpdate u;
  FillTickUpdate(tick, TickCounters{}, kJoints, &u);
  EXPECT_FALSE(u.has_best());
  ASSERT_EQ(u.task_costs_size(), 2);
  EXPECT_EQ(u.task_costs(1).status(), v1::PLAN_STATUS_INFEASIBLE);
}

TEST(OccupancyMessageToProto, CopiesEveryField) {
  OccupancyMessage m;
  m.keyframe = false;
  m.base_version = 3;
  m.version = 5;
  m.threshold = 0.05f;
  m.voxels = {{4, 0.5f}, {9, 0.01f}};
  v1::OccupancyUpdate u;
  ToProto(m, &u);
  EXPECT_FALSE(u.keyframe());
  EXPECT_EQ(u.base_version(), 3u);
  EXPECT_EQ(u.version(), 5u);
  EXPECT_FLOAT_EQ(u.threshold(), 0.05f);
  EXPECT_THAT(u.voxel_indices(), ElementsAre(4u, 9u));
  EXPECT_THAT(u.probabilities(), ElementsAre(0.5f, 0.01f));
}

}  // namespace
}  // namespace foresight::server
