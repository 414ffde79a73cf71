#include "core/session/session.h"

#include <gtest/gtest.h>

#include <cmath>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "core/model/training.h"
#include "core/motion/synth.h"
#include "core/motion/trajectory.h"
#include "core/planning/robot_model.h"

namespace foresight::session {
namespace {

struct Fixture {
  motion::MotionLibrary library;
  std::shared_ptr<const model::MotionModel> model;
  std::shared_ptr<const PlanningWorld> world;
};

// One small synthetic model and the paper's scene, built once for every test.
const Fixture& Shared() {
  static const Fixture* fixture = [] {
    auto f = new Fixture;
    motion::SynthParams sp;
    sp.classes = 3;
    sp.per_class = 5;
    sp.seed = 7;
    f->library = motion::SynthesizeLibrary(sp);
    model::TrainingParams tp;
    tp.gmm.components = 4;
    tp.threads = 2;
    tp.classifier.calibrate = false;
    f->model = model::TrainMotionModel(f->library, tp);
    f->world = BuildPlanningWorld(
        planning::LoadScene(std::string(FORESIGHT_SOURCE_DIR) + "/scenes/pr2_two_cups.json"));
    return f;
  }();
  return *fixture;
}

SessionConfig SmallConfig(
    planning::InterferenceMode mode = planning::InterferenceMode::kPredicted) {
  SessionConfig config;
  config.model = Shared().model;
  config.world = Shared().world;
  config.planner.mode = mode;
  config.planner.stomp.waypoints = 24;
  config.planner.stomp.iterations = 8;
  config.planner.tick_duration = 0.2;
  config.planner.seed = 11;
  return config;
}

const motion::Trajectory& SomeMotion() { return Shared().library.classes[1].trajectories[0]; }

// Streams the motion's postures up to `time_s` into the session.
void FeedUntil(PlanningSession& session, const motion::Trajectory& t, double time_s, int* next) {
  while (*next < t.q.cols() && t.time[*next] <= time_s) {
    (void)session.AddPose(t.time[*next], t.q.col(*next));
    ++*next;
  }
}

TEST(PlanningSession, TicksPlanEveryTaskAndMoveTheRobot) {
  PlanningSession session(SmallConfig());
  ASSERT_EQ(session.tasks().size(), 2u);  // the scene's two cups
  const motion::Trajectory& t = SomeMotion();
  int next = 0;
  const Eigen::VectorXd start = session.configuration();
  for (int i = 0; i < 5; ++i) {
    FeedUntil(session, t, 0.2 * i, &next);
    const SessionTick tick = session.Tick(0.2 * i);
    EXPECT_EQ(tick.tick, i + 1);
    EXPECT_EQ(tick.poses, next);
    ASSERT_EQ(tick.posterior.size(), Shared().model->num_classes());
    EXPECT_NEAR(tick.posterior.sum(), 1.0, 1e-9);
    ASSERT_EQ(tick.plan.tasks.size(), 2u);
    EXPECT_GE(tick.plan.best_task, 0) << tick.plan.message;
    EXPECT_EQ(tick.occupancy_version, session.occupancy().version());
  }
  EXPECT_GT((session.configuration() - start).norm(), 1e-3);
  // The predicted field is the posterior-weighted sum of the class volumes.
  const Eigen::VectorXd p = session.posterior();
  const occupancy::OccupancyPredictor& occ = session.occupancy();
  for (int m = 0; m < occ.num_classes(); ++m) {
    const int64_t voxel = occ.class_volume(m).indices().front();
    double expected = 0.0;
    for (int c = 0; c < occ.num_classes(); ++c) {
      if (occ.class_volume(c).Contains(voxel)) expected += p[c];
    }
    EXPECT_NEAR(occ.value(voxel), expected, 1e-5);
  }
}

TEST(PlanningSession, DeterministicForTheSameCalls) {
  const motion::Trajectory& t = SomeMotion();
  auto run = [&] {
    PlanningSession session(SmallConfig());
    int next = 0;
    std::vector<Eigen::MatrixXd> plans;
    for (int i = 0; i < 4; ++i) {
      FeedUntil(session, t, 0.25 * i, &next);
      const SessionTick tick = session.Tick(0.25 * i);
      for (const planning::TaskPlan& plan : tick.plan.tasks)
        plans.push_back(plan.result.trajectory);
    }
    return plans;
  };
  const std::vector<Eigen::MatrixXd> a = run();
  const std::vector<Eigen::MatrixXd> b = run();
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) EXPECT_EQ(a[i], b[i]) << "plan " << i;
}

TEST(PlanningSession, BadPosesThrowAndLeaveTheSessionUnchanged) {
  PlanningSession session(SmallConfig());
  const motion::Trajectory& t = SomeMotion();
  ASSERT_TRUE(session.AddPose(1.0, t.q.col(0)));
  const Eigen::VectorXd before = session.posterior();
  EXPECT_THROW((void)session.AddPose(1.1, Eigen::VectorXd::Zero(11)), std::invalid_argument);
  Eigen::VectorXd nan = t.q.col(1);
  nan[3] = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THROW((void)session.AddPose(1.1, nan), std::invalid_argument);
  EXPECT_THROW((void)session.AddPose(0.5, t.q.col(1)), std::invalid_argument);
  EXPECT_EQ(session.poses(), 1);
  EXPECT_EQ(session.posterior(), before);
  EXPECT_EQ(session.last_pose(), Eigen::VectorXd(t.q.col(0)));
}

TEST(PlanningSession, AWrappedRecordingGivesTheTicksOfItsUnwrappedCopy) {
  // The motion with every angle DoF wrapped at the middle of its range, as a recording wraps at
  // +-pi: the values past it move by a turn, so each DoF jumps by 2 pi where it crosses it.
  const motion::Trajectory& t = SomeMotion();
  motion::Trajectory wrapped = t;
  for (int d = 0; d < motion::kHumanDof; ++d) {
    if (!motion::IsAngleDof(d)) continue;
    const double cut = 0.5 * (t.q.row(d).minCoeff() + t.q.row(d).maxCoeff());
    const bool first_below = t.q(d, 0) <= cut;
    for (int i = 0; i < wrapped.size(); ++i) {
      double& v = wrapped.q(d, i);
      if (first_below && v > cut) v -= 2 * M_PI;
      if (!first_below && v <= cut) v += 2 * M_PI;
    }
  }
  motion::Trajectory unwrapped = wrapped;
  motion::UnwrapAngles(&unwrapped.q);
  ASSERT_GT((wrapped.q - unwrapped.q).cwiseAbs().maxCoeff(), 6.0) << "the copy must wrap";
  ASSERT_LT((unwrapped.q - t.q).cwiseAbs().maxCoeff(), 1e-9);
  auto run = [](const motion::Trajectory& motion) {
    PlanningSession session(SmallConfig());
    std::vector<SessionTick> ticks;
    int next = 0;
    for (int i = 0; i < 4; ++i) {
      FeedUntil(session, motion, 0.3 * i, &next);
      ticks.push_back(session.Tick(0.3 * i));
    }
    return ticks;
  };
  const std::vector<SessionTick> a = run(unwrapped);
  const std::vector<SessionTick> b = run(wrapped);
  for (size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i].posterior, b[i].posterior) << "tick " << i + 1;
    ASSERT_EQ(a[i].plan.tasks.size(), b[i].plan.tasks.size());
    for (size_t k = 0; k < a[i].plan.tasks.size(); ++k) {
      EXPECT_EQ(a[i].plan.tasks[k].result.trajectory, b[i].plan.tasks[k].result.trajectory);
    }
  }
}

// One finite value of 1e154 once made every class score -inf, and every later tick was ignored.
TEST(PlanningSession, PosesAndTimesBeyondTheHumanModelAreRefusedAndTheSessionGoesOn) {
  PlanningSession session(SmallConfig());
  const motion::Trajectory& t = SomeMotion();
  ASSERT_TRUE(session.AddPose(1.0, t.q.col(0)));
  const Eigen::VectorXd before = session.posterior();
  for (const double huge : {1e154, -1e200, 11.0}) {
    Eigen::VectorXd q = t.q.col(1);
    q[0] = huge;  // pelvis x, +-10 m in the human model
    EXPECT_THROW((void)session.AddPose(1.1, q), std::invalid_argument) << huge;
  }
  EXPECT_THROW((void)session.AddPose(2e10, t.q.col(1)), std::invalid_argument);
  EXPECT_EQ(session.poses(), 1);
  EXPECT_EQ(session.posterior(), before);
  EXPECT_THROW((void)session.Tick(1e300), std::invalid_argument);
  (void)session.AddPose(1.1, t.q.col(t.q.cols() / 2));
  EXPECT_EQ(session.poses(), 2);
  const SessionTick tick = session.Tick(1.1);
  EXPECT_TRUE(tick.posterior.allFinite());
  EXPECT_NEAR(tick.posterior.sum(), 1.0, 1e-9);
}

TEST(PlanningSession, TickTimeMustNotGoBackwards) {
  PlanningSession session(SmallConfig(planning::InterferenceMode::kNaive));
  (void)session.Tick(1.0);
  EXPECT_THROW((void)session.Tick(0.5), std::invalid_argument);
  EXPECT_EQ(session.ticks(), 1);
  const SessionTick next = session.Tick();  // previous + tick_duration
  EXPECT_DOUBLE_EQ(next.time, 1.2);
}

TEST(PlanningSession, NaiveModeIgnoresThePerson) {
  PlanningSession session(SmallConfig(planning::InterferenceMode::kNaive));
  const motion::Trajectory& t = SomeMotion();
  int next = 0;
  FeedUntil(session, t, t.time[t.q.cols() - 1], &next);
  const SessionTick tick = session.Tick();
  for (const planning::TaskPlan& plan : tick.plan.tasks) {
    EXPECT_EQ(plan.breakdown.interference, 0.0);
  }
}

TEST(PlanningSession, CurrentModeSeesOnlyTheBodyNow) {
  // With the person's whole motion seen, the predicted field covers the swept volume while the
  // current field covers the last posture's body only: never more voxels.
  SessionConfig config = SmallConfig(planning::InterferenceMode::kCurrent);
  PlanningSession session(config);
  const motion::Trajectory& t = SomeMotion();
  int next = 0;
  FeedUntil(session, t, t.time[t.q.cols() - 1], &next);
  const SessionTick tick = session.Tick();
  EXPECT_GE(tick.plan.best_task, 0);
  const occupancy::SweptVolume body = occupancy::CurrentOccupancy(
      Shared().model->human_model(), session.last_pose(), Shared().model->grid());
  EXPECT_GT(body.size(), 0);
  EXPECT_LE(body.size(), Shared().model->classes()[1].swept_volume->size());
}

TEST(PlanningSession, ReportedModePlansFromTheReportedState) {
  SessionConfig config = SmallConfig();
  config.execution = Execution::kReported;
  PlanningSession session(config);
  const planning::Scene& scene = Shared().world->scene;
  Eigen::VectorXd reported = 0.5 * (scene.start + scene.goals[0].configuration);
  session.ReportRobotState(reported);
  const SessionTick tick = session.Tick(0.0);
  EXPECT_EQ(tick.plan.start, reported);
  EXPECT_EQ(session.configuration(), reported);  // reported mode: no simulated motion
  Eigen::VectorXd outside = reported;
  outside[3] = 10.0;
  EXPECT_THROW(session.ReportRobotState(outside), std::invalid_argument);
  EXPECT_THROW(session.ReportRobotState(Eigen::VectorXd::Zero(3)), std::invalid_argument);
  EXPECT_EQ(session.configuration(), reported);

  PlanningSession simulated(SmallConfig());
  EXPECT_THROW(simulated.ReportRobotState(reported), std::invalid_argument);
}

TEST(PlanningSession, RejectsBadConfigs) {
  SessionConfig no_model = SmallConfig();
  no_model.model = nullptr;
  EXPECT_THROW(PlanningSession{no_model}, std::invalid_argument);
  SessionConfig unknown_goal = SmallConfig();
  unknown_goal.tasks.push_back(planning::ReplannerTask{"teapot", Eigen::VectorXd()});
  try {
    PlanningSession session(unknown_goal);
    ADD_FAILURE() << "an unknown scene goal was accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("tasks[0]"), std::string::npos) << e.what();
  }
  SessionConfig bad_start = SmallConfig();
  bad_start.start = Eigen::VectorXd::Constant(7, 100.0);  // the PR2 arm
  EXPECT_THROW(PlanningSession{bad_start}, std::invalid_argument);
}

}  // namespace
}  // namespace foresight::session
